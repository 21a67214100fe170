"""One module per command (the CLI, app/cli.py, parses and dispatches to them)."""
