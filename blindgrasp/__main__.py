"""`python -m blindgrasp`: the same as the `blindgrasp` command."""

from blindgrasp.app.cli import main

raise SystemExit(main())
