"""The command line: every subcommand has --help; user mistakes are one line on stderr and exit code 2."""

import json
import subprocess
import sys

import pytest

from lfd.cli.main import UsageError, build_parser, main

SUBCOMMANDS = ("demos", "fit", "update", "rollout", "sweep", "report", "view", "import", "export", "bench", "ros")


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


#: Each command and the groups its ``--help`` imports: in this order in one process (``fit`` last: it is the one
#: that loads scikit-learn).
HELP_GROUPS = [
    (None, set()),
    ("view", {"lfd.cli.view"}),
    ("bench", {"lfd.cli.bench"}),
    ("sweep", {"lfd.cli.sweep", "lfd.cli.options"}),
    ("fit", {"lfd.cli.pipeline", "lfd.cli.layouts", "lfd.cli.grid", "lfd.cli.options"}),
]


@pytest.fixture(scope="module")
def help_imports() -> dict:
    """What ``lfd --help`` and each ``lfd <command> --help`` of :data:`HELP_GROUPS` import, one after the other in
    one fresh interpreter: before each, every command group (``lfd.cli.*`` but ``lfd.cli.main``) is dropped from
    ``sys.modules``, so that each ``--help`` imports its groups anew, as in a process of its own (five processes
    were 1 s of CPU more)."""
    code = (
        "import json, sys\nfrom lfd.cli.main import main\nout = {}\n"
        f"for command in {[c for c, _ in HELP_GROUPS]!r}:\n"
        "    for m in [m for m in sys.modules if m.startswith('lfd.cli.') and m != 'lfd.cli.main']:\n"
        "        del sys.modules[m]\n"
        "    before = set(sys.modules)\n"
        "    try:\n        main([command, '--help'] if command else ['--help'])\n    except SystemExit:\n        pass\n"
        "    new = sorted(m for m in set(sys.modules) - before if m.startswith('lfd.cli.'))\n"
        "    out[str(command)] = {'groups': new, 'sklearn': [m for m in sys.modules if m.startswith('sklearn')]}\n"
        "print(json.dumps(out), file=sys.stderr)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(done.stderr.splitlines()[-1])


@pytest.mark.parametrize("command, group", HELP_GROUPS)
def test_help_imports_only_the_commands_group(command, group, help_imports):
    """``lfd --help`` imports no command group and ``lfd <command> --help`` only its own: the groups between them
    import every layer of lfd (the simulator, scikit-learn, papermill). ``lfd sweep`` (the runner, the lock, the
    parameter check) loads no scikit-learn: every sweep, each of its workers and the tests' many sweep processes
    would pay its 1.5 s of CPU."""
    out = help_imports[str(command)]
    assert set(out["groups"]) == group
    assert command == "fit" or not out["sklearn"]


def test_a_missing_optional_dependency_is_one_line(monkeypatch, capsys):
    from lfd.cli import view as cli_view
    from lfd.optional import require

    monkeypatch.setattr(cli_view, "view", lambda *args, **kwargs: require("lfd_no_such_package.sub"))
    assert main(["view", "results/some/run"]) == 2
    assert capsys.readouterr().err == "lfd view: error: lfd_no_such_package is not installed: pip install 'lfd[all]'\n"
