"""`blindgrasp`: the command line, one module per subcommand (main.py builds the parser)."""

from blindgrasp.app.cli.main import main

__all__ = ["main"]
