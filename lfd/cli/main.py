"""Command line: ``python -m lfd`` (installed as ``lfd``): the parser, the error handling and the dispatch.

Each command belongs to a command group, one module of :mod:`lfd.cli` with its arguments (``add_parsers``), its
handlers and the functions they run; only the group of the command being run is imported, so ``lfd --help`` and
``lfd <command> --help`` import no more than they show.

Errors of the user's making (a bad option, map field or file, a folder that cannot be written, a full disk, an
optional dependency that is not installed) print one line, ``lfd <command>: error: <what and what to do>``, and
exit 2; anything else prints one line too and exits 1. ``--debug`` (or ``LFD_DEBUG=1``) shows the traceback as well.
Warnings print one line each too, ``lfd <command>: warning: <what>``, without the source line Python adds (with
``--debug``, Python's own form, file and line included).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
import warnings
from collections.abc import Iterable

from lfd.io import describe_os_error, results_root
from lfd.optional import MissingDependency

#: Every command: its group's module and its line in ``lfd --help``, in the order that lists them (a group's
#: commands together, in the order its ``add_parsers`` adds them).
COMMANDS = {
    "demos": ("lfd.cli.pipeline", "record demonstrations in the simulator"),
    "fit": ("lfd.cli.pipeline", "fit a GMM or a stable dynamical system to demonstrations"),
    "update": ("lfd.cli.pipeline", "add demonstrations to a model without the old ones"),
    "rollout": ("lfd.cli.pipeline", "run a learned policy in closed loop from new starts"),
    "predict": ("lfd.cli.model", "query a fitted model: GMR means and covariances, or a stable model's velocities"),
    "plot": ("lfd.cli.model", "draw a fitted model and its demonstrations in the data's units (PNG)"),
    "sweep": ("lfd.cli.sweep", "execute the notebooks over a parameter grid with papermill"),
    "report": ("lfd.cli.sweep", "aggregate a sweep into summary.csv, summary.md and plots"),
    "view": ("lfd.cli.view", "open a run's rerun recordings in the viewer"),
    "import": ("lfd.cli.data", "import ROS bags, CSV files, LASA shapes or a map_server map"),
    "export": ("lfd.cli.data", "write demonstrations or rollouts as a ROS 1 .bag or ROS 2 bag"),
    "bench": ("lfd.cli.bench", "benchmarks against peers, measured in one run"),
    "ros": ("lfd.cli.ros", "the learned policy on a ROS 1 graph: sim, drive, try, demonstrate"),
}
#: Commands with subcommands of their own: their errors and warnings name the subcommand too (``lfd ros try``).
GROUPS_WITH_SUBCOMMANDS = {"ros"}


class UsageError(Exception):
    """A command line argparse refused; the message is the whole line to print."""


class _Parser(argparse.ArgumentParser):
    # argparse prints the usage and then the error, two lines or more; one line is what a user and a script need
    # (``--help`` still shows the usage).
    def error(self, message):
        raise UsageError(f"{self.prog}: error: {message}")


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The parser of ``lfd``: every command's arguments, or only those of ``commands`` (the others are then just
    a name and a line for ``lfd --help``)."""

    groups = {COMMANDS[name][0] for name in (COMMANDS if commands is None else commands)}
    debug = _Parser(add_help=False)
    debug.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the traceback of an error too (or set LFD_DEBUG=1)",
    )
    parser = _Parser(
        prog="lfd",
        parents=[debug],
        description="Learning obstacle avoidance from demonstration with Gaussian mixture models (Zhang et al. 2016).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, **kwargs) -> argparse.ArgumentParser:
        return sub.add_parser(name, parents=[debug], help=COMMANDS[name][1], **kwargs)

    for name, (module, _) in COMMANDS.items():
        if name in sub.choices:
            continue  # added with its group
        if module in groups:
            # The exception to imports at the top (with lfd.cli.bench's of the benchmark it runs): a command
            # group's module, named as a string in COMMANDS, is imported here, when its command runs (or shows its
            # --help); the groups between them import every layer of lfd (the simulator, scikit-learn, papermill),
            # which `lfd --help` does not need.
            importlib.import_module(module).add_parsers(add)
        else:
            add(name)
    return parser


def _one_line(text: str) -> str:
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[0] if lines else ""


def explain(exc: BaseException) -> tuple[str, int]:
    """The one line a user sees for ``exc`` and the exit code: 2 for their mistakes, 1 for anything else."""

    if isinstance(exc, MissingDependency):  # "<package> is not installed: pip install 'lfd[<extra>]'"
        return _one_line(exc), 2
    if isinstance(exc, OSError):
        return describe_os_error(exc), 2
    if isinstance(exc, ValueError):  # every lfd error class: maps, files, parameters, sweeps, demos, ...
        return _one_line(exc) or type(exc).__name__, 2
    if isinstance(exc, MemoryError):
        return "out of memory: ask for fewer demos, samples, starts or components", 2
    return f"internal error {type(exc).__name__}: {_one_line(exc)} (run with --debug for the traceback)", 1


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("LFD_DEBUG", "") not in ("", "0")
    # The command is the first word that is not an option (the only options before it are --debug and --help).
    words = [a for a in argv if not a.startswith("-")]
    command = words[0] if words else None
    prog = f"lfd {command}" if command in COMMANDS else "lfd"
    if command in GROUPS_WITH_SUBCOMMANDS and len(words) > 1:
        prog += f" {words[1]}"
    with warnings.catch_warnings():
        if not debug:
            warnings.showwarning = _one_line_warning(prog)
        return _run(argv, command, prog, debug)


def _one_line_warning(prog: str):
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{prog}: warning: {_one_line(message)}", file=sys.stderr if file is None else file, flush=True)

    return show


def _run(argv: list[str], command: str | None, prog: str, debug: bool) -> int:
    try:
        parser = build_parser([command] if command in COMMANDS else [])
        args, extra = parser.parse_known_args(argv)
        if extra:
            # argparse reports these from the top-level parser ("lfd: error:"); they belong to the subcommand.
            raise UsageError(f"lfd {args.command}: error: unrecognized arguments: {' '.join(extra)}")
        results_root()  # LFD_RESULTS="" is an error, whatever the command
        return args.func(args)
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        message, code = explain(exc)
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {message}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
