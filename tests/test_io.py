"""Demo files: round trip, and every corrupt or wrong file refused with a clear error, never unpickled."""

import os

import numpy as np
import pytest

from lfd.io import (
    COMMAND_FIELDS,
    SAMPLE_FIELDS,
    Demo,
    LfdFileError,
    atomic_write_npz,
    load_demos,
    read_npz,
    results_path,
    save_demos,
)


def _demo(n=30, seed=0):
    rng = np.random.default_rng(seed)
    samples = rng.normal(size=(n, len(SAMPLE_FIELDS)))
    samples[:, 0] = np.arange(n) * 0.1
    commands = np.c_[np.arange(2 * n) * 0.05, rng.normal(size=(2 * n, 2))]
    return Demo(
        samples=samples,
        commands=commands,
        start=np.array([1.0, 2.0, 0.1]),
        seed=seed,
        map_name="task1",
        info={"retries": 0},
    )


def test_round_trip_is_exact(tmp_path):
    demos = [_demo(30, 0), _demo(41, 1)]
    path = save_demos(tmp_path / "demos.npz", demos, meta={"task": "task1"})
    loaded, meta = load_demos(path)
    assert meta["task"] == "task1"
    for a, b in zip(demos, loaded):
        assert np.array_equal(a.samples, b.samples) and np.array_equal(a.commands, b.commands)
        assert np.array_equal(a.start, b.start) and a.seed == b.seed and a.map_name == b.map_name
        assert b.info == {"retries": 0}
    assert np.array_equal(loaded[0]["x"], demos[0].samples[:, 1])
    assert np.array_equal(loaded[0]["command_omega"], demos[0].commands[:, 2])
    with pytest.raises(KeyError, match="unknown demo field"):
        loaded[0]["speed"]
    assert len(SAMPLE_FIELDS) == 10 and COMMAND_FIELDS == ("t", "v", "omega")
    assert not list(tmp_path.glob("*.tmp*")), "temporary files left behind"
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask


def test_refuses_nan_empty_and_bad_shapes(tmp_path):
    d = _demo()
    d.samples[5, SAMPLE_FIELDS.index("obstacle_distance")] = np.nan
    with pytest.raises(ValueError, match="'obstacle_distance' is nan at row 5"):
        save_demos(tmp_path / "x.npz", [d])
    assert not (tmp_path / "x.npz").exists()
    # Written by hand to look like a demos file: the loader must catch what the saver would have refused.
    good = _demo()
    arrays = {
        "samples_0": good.samples.copy(),
        "commands_0": good.commands,
        "starts": good.start[None],
        "seeds": np.array([0]),
        "map_names": np.array(["task1"]),
    }
    arrays["samples_0"][3, 1] = np.inf
    atomic_write_npz(tmp_path / "inf.npz", "lfd.demos/1", arrays)
    with pytest.raises(LfdFileError, match="inf.npz: demo 0: samples field 'x' is inf at row 3"):
        load_demos(tmp_path / "inf.npz")
    arrays["samples_0"] = good.samples[:1]
    atomic_write_npz(tmp_path / "empty.npz", "lfd.demos/1", arrays)
    with pytest.raises(LfdFileError, match="empty demonstration"):
        load_demos(tmp_path / "empty.npz")
    arrays["samples_0"] = good.samples[:, :4]
    atomic_write_npz(tmp_path / "shape.npz", "lfd.demos/1", arrays)
    with pytest.raises(LfdFileError, match=r"shape \(n, 10\)"):
        load_demos(tmp_path / "shape.npz")
    with pytest.raises(ValueError, match="no demonstrations"):
        save_demos(tmp_path / "none.npz", [])


def test_refuses_wrong_schema_corrupt_and_pickled_files(tmp_path):
    atomic_write_npz(tmp_path / "model.npz", "lfd.mixture/1", {"weights": np.ones(2)})
    with pytest.raises(LfdFileError, match="schema is 'lfd.mixture/1', expected 'lfd.demos/1'"):
        load_demos(tmp_path / "model.npz")
    np.savez(tmp_path / "plain.npz", a=np.ones(3))
    with pytest.raises(LfdFileError, match="no schema field"):
        load_demos(tmp_path / "plain.npz")
    (tmp_path / "junk.npz").write_bytes(b"this is not a zip archive")
    with pytest.raises(LfdFileError, match="not a readable .npz"):
        load_demos(tmp_path / "junk.npz")
    path = save_demos(tmp_path / "demos.npz", [_demo()])
    data = path.read_bytes()
    (tmp_path / "truncated.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(LfdFileError, match="truncated.npz"):
        load_demos(tmp_path / "truncated.npz")
    np.savez(tmp_path / "pickled.npz", __schema__=np.array("lfd.demos/1"), starts=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(LfdFileError, match="pickled objects, which are never loaded"):
        read_npz(tmp_path / "pickled.npz", "lfd.demos/1")
    with pytest.raises(LfdFileError, match="no such file"):
        load_demos(tmp_path / "missing.npz")
    with pytest.raises(TypeError, match="dtype object"):
        atomic_write_npz(tmp_path / "obj.npz", "x/1", {"a": np.array([None], dtype=object)})


def test_results_path_stays_inside_results(tmp_path):
    assert results_path("paper", "task1-K6-s0", root=tmp_path) == tmp_path / "paper" / "task1-K6-s0"
    for bad in (("..", "x"), ("/etc",), ("a/../../b",), ("",)):
        with pytest.raises(ValueError):
            results_path(*bad, root=tmp_path)
