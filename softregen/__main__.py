"""`python -m softregen ...` runs the command-line interface."""

from .cli import main

raise SystemExit(main())
