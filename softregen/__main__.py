"""`python -m softregen ...` runs the command-line interface."""

from .cli import main

if __name__ == "__main__":  # not when a worker process (softregen.sim2d) imports this module
    raise SystemExit(main())
