"""`python -m collision_sensing` runs the `cs` command line."""

from .cli.app import main

main()
