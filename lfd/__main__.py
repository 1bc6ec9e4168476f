"""``python -m lfd``: the command line (:mod:`lfd.cli.main`)."""

from lfd.cli.main import main

if __name__ == "__main__":
    raise SystemExit(main())
