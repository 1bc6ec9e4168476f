"""Every command that writes files writes all of them or none: a full disk at any of its writes, or any other
failure after it made its output folder, leaves no file and no folder of its own behind, and the files it would
have replaced keep their content; the same command run again completes.

The disk is made full by :class:`faults.DiskFull` (``OSError(ENOSPC)`` from the n-th write of lfd's atomic writers
on), at every n a clean run writes. The commands run in-process (``lfd.cli.main.main``)."""

from __future__ import annotations

import errno
import shutil

import pytest
import yaml
from faults import DiskFull, tree
from helpers import write_strokes
from matplotlib.figure import Figure
from synthetic import make_demos

from lfd import io as lfd_io
from lfd.cli import pipeline as cli_pipeline
from lfd.cli.main import main
from lfd.data import RawDemos
from lfd.world.maps import PARAMS_DIR

FULL = "no space left on the device: free some space or write to another disk"


def one_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.fixture(scope="module")
def demos_file(tmp_path_factory):
    return RawDemos(make_demos(1, 4)).save(tmp_path_factory.mktemp("demos") / "demos.npz")


# --------------------------------------------------------------------------------------------- the mechanism
def test_files_of_a_block_land_together_and_a_failed_block_leaves_nothing(tmp_path):
    (tmp_path / "old.txt").write_text("old")
    with lfd_io.all_or_nothing():
        lfd_io.atomic_write_text(tmp_path / "old.txt", "new")
        lfd_io.atomic_write_text(tmp_path / "new" / "deep" / "a.txt", "a")
        lfd_io.atomic_write_text(tmp_path / "new" / "deep" / "a.txt", "a, again")  # the last content wins
        assert (tmp_path / "old.txt").read_text() == "old"  # nothing in place before the block ends
        assert not (tmp_path / "new" / "deep" / "a.txt").exists()
    assert tree(tmp_path) == {"old.txt": b"new", "new/deep/a.txt": b"a, again"}

    with pytest.raises(RuntimeError), lfd_io.all_or_nothing():
        lfd_io.prepare_output(tmp_path / "out" / "run", folder=True)
        lfd_io.atomic_write_text(tmp_path / "out" / "run" / "b.txt", "b")
        lfd_io.atomic_write_text(tmp_path / "old.txt", "newer")
        (tmp_path / "out" / "run" / "written-directly").write_text("x")  # not through lfd.io: removed too
        with lfd_io.all_or_nothing():  # an inner block is part of the outer one
            lfd_io.atomic_write_text(tmp_path / "new" / "c.txt", "c")
        raise RuntimeError("the command failed")
    assert tree(tmp_path) == {"old.txt": b"new", "new/deep/a.txt": b"a, again"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new", "old.txt"]


# --------------------------------------------------------------------------------------------- a full disk
def _writes(argv) -> int:
    with DiskFull() as disk:
        assert main(argv) == 0
    return disk.count


def test_fit_on_a_full_disk_at_every_write(demos_file, tmp_path, capsys):
    """A model into a folder the command makes (it goes again), and one that replaces a model (kept as it was)."""
    replaced = tmp_path / "old" / "model.npz"
    replaced.parent.mkdir()
    replaced.write_bytes(b"the old model")
    before = tree(tmp_path)
    for out in (tmp_path / "new" / "sub" / "model.npz", replaced):
        argv = ["fit", "--demos", str(demos_file), "--out", str(out), "--components", "2", "--samples", "30"]
        n_writes = _writes(argv)
        assert n_writes == 1
        out.unlink()
        if out == replaced:
            out.write_bytes(b"the old model")
        else:
            shutil.rmtree(tmp_path / "new")
        for n in range(1, n_writes + 1):
            capsys.readouterr()
            with DiskFull(n):
                code = main(argv)
            assert (code, one_error(capsys)) == (2, f"lfd fit: error: {out}: {FULL}")
            assert tree(tmp_path) == before and sorted(p.name for p in tmp_path.iterdir()) == ["old"]
    assert main(argv) == 0 and replaced.stat().st_size > 1000


def test_fit_layouts_writes_both_models_or_neither(tmp_path, capsys, monkeypatch):
    """Two files (the TP-GMM and its world-frame baseline): a full disk at the second leaves neither."""
    from lfd.cli import layouts

    class Fake:
        def __init__(self, name):
            self.name, self.info = name, {}

        def save(self, path):
            return lfd_io.atomic_write_text(path, self.name)

    class Fit:
        world, model = Fake("world"), Fake("tp")
        selection, layouts = None, [0]

    monkeypatch.setattr(layouts, "load_any_demos", lambda path: [])
    monkeypatch.setattr(layouts, "fit_layouts", lambda demos, **kw: Fit())
    out = tmp_path / "models" / "tp.npz"
    with DiskFull(2), pytest.raises(OSError) as err, lfd_io.all_or_nothing():
        layouts.fit_layouts_command("demos.npz", out)
    assert err.value.errno == errno.ENOSPC and err.value.filename == str(out)
    assert list(tmp_path.iterdir()) == []


def test_demos_on_a_full_disk_at_every_write(tmp_path, capsys, monkeypatch):
    out = tmp_path / "d"
    argv = ["demos", "--task", "task1", "--out", str(out), "--n", "2", "--heldout", "1"]
    recorded = []
    real = cli_pipeline.record_demos

    def record_once(*args, **kwargs):  # the simulation once; every later call gets the same demonstrations
        if not recorded:
            recorded.append(real(*args, **kwargs))
        return recorded[0]

    monkeypatch.setattr(cli_pipeline, "record_demos", record_once)
    # A blank figure: what is tested is that demos.png lands with the demos or not at all, not its drawing.
    monkeypatch.setattr(cli_pipeline, "demos_figure", lambda *args, **kwargs: Figure(figsize=(1, 1)))
    n_writes = _writes(argv)
    written = tree(out)
    assert sorted(written) == ["demos.npz", "demos.png", "heldout.npz"] and n_writes == 3
    shutil.rmtree(out)
    for n in range(1, n_writes + 1):
        capsys.readouterr()
        with DiskFull(n):
            code = main(argv)
        line = one_error(capsys)
        assert code == 2 and line.startswith(f"lfd demos: error: {out}/") and line.endswith(FULL), line
        assert list(tmp_path.iterdir()) == []  # no demos.npz without heldout.npz, no empty --out
    assert main(argv) == 0 and sorted(tree(out)) == sorted(written)


def test_demos_that_cannot_be_recorded_leave_no_folder(tmp_path, capsys):
    """The goal out of reach in the time limit: every attempt fails, and the --out folder made at the start goes."""
    data = yaml.safe_load((PARAMS_DIR / "task1.yaml").read_text())
    data["simulation"]["time_limit"] = 1.0
    task = tmp_path / "short.yaml"
    task.write_text(yaml.safe_dump(data))
    code = main(["demos", "--task", str(task), "--out", str(tmp_path / "new" / "d"), "--n", "2", "--heldout", "0"])
    line = one_error(capsys)
    assert code == 2 and "did not reach the goal within time_limit=1.0 s" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.yaml"]


# --------------------------------------------------------------------------------------------- the other commands
def test_update_rollout_import_export_leave_no_folder_when_they_fail(demos_file, tmp_path, capsys):
    model = tmp_path / "model.npz"
    assert main(["fit", "--demos", str(demos_file), "--out", str(model), "--components", "2", "--samples", "30"]) == 0
    csvs = write_strokes(tmp_path)
    keep = tree(tmp_path)
    capsys.readouterr()
    new = tmp_path / "new"
    cases = [
        (
            ["update", "--model", str(model), "--demos", str(demos_file), "--out", f"{new}/m.npz"],
            f"{new}/m.npz: {FULL}",
        ),
        (
            ["rollout", "--task", "task1", "--model", str(model), "--starts", "1", "--regions", "demo"]
            + ["--traces", f"{new}/traces.npz"],
            f"{new}/traces.npz: {FULL}",
        ),
        (["import", *map(str, csvs), "--out", f"{new}/demos.npz"], f"{new}/demos.npz: {FULL}"),
    ]
    for argv, message in cases:
        with DiskFull(1):
            code = main(argv)
        assert (code, one_error(capsys)) == (2, f"lfd {argv[0]}: error: {message}")
        assert tree(tmp_path) == keep and not new.exists(), argv
    # export writes its bag itself; a source that cannot be read fails after the output folder was made
    code = main(["export", str(csvs[0]), "--out", f"{new}/demos.bag"])
    assert code == 2 and str(csvs[0]) in one_error(capsys)
    assert tree(tmp_path) == keep and not new.exists()
