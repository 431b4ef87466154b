"""``sgbake.light``: the user-facing name of :mod:`sgbake.lighting` (``sgbake.light.load_prefiltered``)."""

from sgbake.lighting import *  # noqa: F401,F403
from sgbake.lighting import __all__  # noqa: F401
