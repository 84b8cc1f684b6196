"""The Typer command-line layer: one thin file per command over the Python API."""
