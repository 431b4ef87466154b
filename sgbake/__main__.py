from sgbake.cli import main

main()
