"""`python -m blindgrasp.app` (in a clone also `python -m app`): the same as the `blindgrasp` command."""

from blindgrasp.app.cli import main

raise SystemExit(main())
