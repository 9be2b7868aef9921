"""The `cs` command line: thin Typer commands over the library, with one error edge."""
