"""``lfd view``: its arguments and handler."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from lfd.viz.viewer import view


def cmd_view(args) -> int:
    return view(args.run_dir, web=args.web, dry_run=args.print_only) or 0


def add_parsers(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Add ``view``: ``add(name, **kwargs)`` returns a new subparser."""

    p = add(
        "view",
        description="Open every .rrd file of a run folder in a rerun viewer of its own, on "
        "127.0.0.1 (they share one recording id, so they show as one recording).",
    )
    p.add_argument("run_dir", help="results/<sweep>/<run>")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 and print its address")
    p.add_argument("--print-only", action="store_true", help="print the viewer command instead of running it")
    p.set_defaults(func=cmd_view)
