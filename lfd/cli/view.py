"""``lfd view``: its arguments and handler."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable

from lfd.io import all_or_nothing
from lfd.params import ParameterError
from lfd.viz.viewer import view


def cmd_view(args) -> int:
    if args.cell is None:
        for option in ("policy", "condition", "grid", "model"):
            if getattr(args, option) is not None:
                raise ParameterError(f"--{option} is an option of --cell only")
    else:
        # Imported when a cell is asked for: what runs the rollouts imports every layer, `lfd view` alone none.
        cells = importlib.import_module("lfd.cli.grid")
        with all_or_nothing():
            path = cells.view_cell_command(
                args.run_dir,
                args.cell,
                policy=args.policy,
                condition=args.condition or "static",
                grid_path=args.grid,
                model_path=args.model,
            )
        x, y = args.cell
        print(f"lfd view: the rollouts from the cell at ({x:g}, {y:g}) m are in {path}", file=sys.stderr, flush=True)
    return view(args.run_dir, web=args.web, dry_run=args.print_only) or 0


def add_parsers(add: Callable[..., argparse.ArgumentParser]) -> None:
    """Add ``view``: ``add(name, **kwargs)`` returns a new subparser."""

    p = add(
        "view",
        description="Open every .rrd file of a run folder in a rerun viewer of its own, on "
        "127.0.0.1 (they share one recording id, so they show as one recording).",
    )
    p.add_argument("run_dir", help="results/<sweep>/<run>, or the folder of 'lfd rollout --grid --out'")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 and print its address")
    p.add_argument("--print-only", action="store_true", help="print the viewer command instead of running it")
    p.add_argument(
        "--cell",
        nargs=2,
        type=float,
        metavar=("X", "Y"),
        default=None,
        help="run the rollouts from the success map's cell at (X, Y) m again (bit for bit those of the map) and "
        "show them with the run's recordings (written to recordings/grid_cell.rrd)",
    )
    p.add_argument("--policy", default=None, help="with --cell: one policy of the map (default every one)")
    p.add_argument("--condition", default=None, help="with --cell: one condition of the map (default static)")
    p.add_argument("--grid", default=None, help="with --cell: the map's .npz (default RUN/grid.npz)")
    p.add_argument("--model", default=None, help="with --cell: the model (default the map's, or RUN/model.npz)")
    p.set_defaults(func=cmd_view)
