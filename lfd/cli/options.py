"""The command line's argparse types (a pipeline parameter's text checked against its declaration, a count), its
one-line notes on stderr, and :func:`writes_outputs`, the all-or-nothing rule of the commands that write files."""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable

from lfd.io import all_or_nothing
from lfd.pipeline.parameters import PARAMS


def parameter(name: str) -> Callable[[str], object]:
    """An argparse type for pipeline parameter ``name``: parse the text, then check it against its declaration.

    The parser is where an option's value is checked (once): a refused value is a usage error naming the option,
    ``argument --samples: 10000000 is above the limit 2000 (allowed: ...)``, before anything runs.
    """

    param = PARAMS[name]

    def parse(text: str):
        specials = {str(v): v for v in param.special}
        if text in specials:
            value = specials[text]
        elif param.nullable and text.lower() in ("none", "null"):
            value = None
        elif param.kind is int:
            try:
                value = int(text)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"{text!r} is not a whole number (allowed: {param.allowed()})"
                ) from None
        elif param.kind is float:
            try:
                value = float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{text!r} is not a number (allowed: {param.allowed()})") from None
        else:
            value = text
        problem = param.problem(value)
        if problem is not None:
            raise argparse.ArgumentTypeError(f"{value!r} {problem} (allowed: {param.allowed()})")
        return value

    parse.__name__ = name
    return parse


def parameter_help(name: str, text: str | None = None) -> str:
    """An option's help: ``text`` (default the declaration's doc), its default and its allowed values."""
    param = PARAMS[name]
    return f"{text or param.doc} (default {param.default!r}; allowed: {param.allowed()})".replace("%", "%%")


def positive_int(value: str) -> int:
    """An argparse type: a whole number of at least 1."""
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {n}")
    return n


def note(command: str, text: str) -> None:
    """One line on stderr, ``lfd <command>: <text>``: what a command chose for the user (stdout stays the JSON)."""
    print(f"lfd {command}: {' '.join(str(text).split())}", file=sys.stderr, flush=True)


def writes_outputs(handler: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """A command handler whose files land together or not at all (:func:`lfd.io.all_or_nothing`).

    A command that fails (an error, a full disk, Ctrl-C) leaves no file of its own behind, new or half-written, and
    removes the output folders it created; the files it replaces keep their old content.
    """

    @functools.wraps(handler)
    def run(args: argparse.Namespace) -> int:
        with all_or_nothing():
            return handler(args)

    return run
