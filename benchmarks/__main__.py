"""``python -m benchmarks``: run the suite (quick mode by default); see ``benchmarks/README.md``."""

import sys

from benchmarks.harness import main

sys.exit(main())
