"""Files: an .npz round trip is exact and atomic, and every corrupt or wrong file is refused with a clear error,
never unpickled (the demonstration files on top of it: tests/data/test_data.py, tests/data/test_v1_files.py)."""

import os

import numpy as np
import pytest

from lfd.io import LfdFileError, atomic_write_npz, read_npz, results_path


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    arrays = {"samples": rng.normal(size=(30, 10)), "seeds": np.arange(3), "names": np.array(["task1", "task2"])}
    path = atomic_write_npz(tmp_path / "demos.npz", "lfd.test/1", arrays, {"task": "task1", "info": [{"a": 0.1}]})
    loaded, meta = read_npz(path, "lfd.test/1")
    assert meta == {"task": "task1", "info": [{"a": 0.1}]}
    assert sorted(loaded) == sorted(arrays)
    for key, value in arrays.items():
        assert loaded[key].dtype == value.dtype and np.array_equal(loaded[key], value)
    assert not list(tmp_path.glob("*.tmp*")), "temporary files left behind"
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask


def test_refuses_wrong_schema_corrupt_and_pickled_files(tmp_path):
    atomic_write_npz(tmp_path / "model.npz", "lfd.mixture/1", {"weights": np.ones(2)})
    with pytest.raises(LfdFileError, match="schema is 'lfd.mixture/1', expected 'lfd.test/1'"):
        read_npz(tmp_path / "model.npz", "lfd.test/1")
    np.savez(tmp_path / "plain.npz", a=np.ones(3))
    with pytest.raises(LfdFileError, match="no schema field"):
        read_npz(tmp_path / "plain.npz", "lfd.test/1")
    (tmp_path / "junk.npz").write_bytes(b"this is not a zip archive")
    with pytest.raises(LfdFileError, match="not a readable .npz"):
        read_npz(tmp_path / "junk.npz", "lfd.test/1")
    path = atomic_write_npz(tmp_path / "demos.npz", "lfd.test/1", {"a": np.random.default_rng(1).normal(size=5000)})
    data = path.read_bytes()
    (tmp_path / "truncated.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(LfdFileError, match="truncated.npz"):
        read_npz(tmp_path / "truncated.npz", "lfd.test/1")
    np.savez(tmp_path / "pickled.npz", __schema__=np.array("lfd.test/1"), starts=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(LfdFileError, match="pickled objects, which are never loaded"):
        read_npz(tmp_path / "pickled.npz", "lfd.test/1")
    with pytest.raises(LfdFileError, match="no such file"):
        read_npz(tmp_path / "missing.npz", "lfd.test/1")
    with pytest.raises(TypeError, match="dtype object"):
        atomic_write_npz(tmp_path / "obj.npz", "x/1", {"a": np.array([None], dtype=object)})


def test_results_path_stays_inside_results(tmp_path):
    assert results_path("paper", "task1-K6-s0", root=tmp_path) == tmp_path / "paper" / "task1-K6-s0"
    for bad in (("..", "x"), ("/etc",), ("a/../../b",), ("",)):
        with pytest.raises(ValueError):
            results_path(*bad, root=tmp_path)
