"""The command line: every subcommand has --help; user mistakes are one line on stderr and exit code 2."""

import subprocess
import sys

import pytest

from lfd.cli.main import UsageError, build_parser, main

SUBCOMMANDS = ("demos", "fit", "rollout", "sweep", "report", "view", "bench")


def test_every_subcommand_is_listed_and_has_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out
        with pytest.raises(SystemExit) as exit_:
            main([name, "--help"])
        assert exit_.value.code == 0
        assert f"usage: lfd {name}" in capsys.readouterr().out


def test_bad_arguments_are_rejected_by_the_parser(capsys):
    for argv in (
        ["fit", "--demos", "d.npz", "--out", "m.npz", "--components", "0"],
        ["fit", "--demos", "d.npz", "--out", "m.npz", "--components", "six"],
        ["demos", "--task", "task1", "--n", "-3", "--out", "x"],
        ["bench", "everything"],
    ):
        with pytest.raises(UsageError):
            build_parser().parse_args(argv)
        assert main(argv) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("lfd fit: error: argument --components: 0 is below the minimum 1")
    assert "'six' is not a whole number" in err[1] and "or 'auto'" in err[1]


def test_module_entry_point_runs():
    out = subprocess.run([sys.executable, "-m", "lfd", "--help"], capture_output=True, text=True, check=True)
    assert "usage: lfd" in out.stdout
