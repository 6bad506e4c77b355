"""`python -m app`: the same as the `blindgrasp` command."""

from app.cli import main

raise SystemExit(main())
