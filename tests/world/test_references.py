"""The demonstrator's planned path length per start, in memory and in a store folder shared across processes."""

import dataclasses

import numpy as np
import pytest

from lfd import metrics
from lfd.io import read_npz
from lfd.world import references
from lfd.world.demonstrator import plan_path
from lfd.world.maps import load_map


@pytest.fixture
def fresh(monkeypatch):
    """As in a new process: nothing planned in memory."""
    monkeypatch.setattr(references, "_LENGTHS", {})
    monkeypatch.setattr(references, "_COSTMAPS", {})


STARTS = np.array([[1.0, 3.0], [0.8, 2.2], [1.0, 3.0], [3.2, 3.0]])  # a repeat, and one inside the obstacle


def test_lengths_are_the_planners(fresh):
    m = load_map("task1")
    got = references.reference_lengths(m, STARTS)
    for xy, length in zip(STARTS[:2], got[:2]):
        assert length == metrics.path_length(plan_path(m, xy))
    assert got[2] == got[0]
    assert np.isnan(got[3])  # the demonstrator plans nothing from inside a box


def test_store_serves_another_process(fresh, tmp_path, monkeypatch):
    m = load_map("task1")
    first = references.reference_lengths(m, STARTS, store=tmp_path)
    path = references.store_file(tmp_path, m)
    assert path.is_file() and path.parent == tmp_path
    monkeypatch.setattr(references, "_LENGTHS", {})
    monkeypatch.setattr(references, "_plan_length", lambda *a: pytest.fail("planned a stored start"))
    np.testing.assert_array_equal(references.reference_lengths(m, STARTS[::-1], store=tmp_path), first[::-1])


def test_store_merges_what_processes_add(fresh, tmp_path, monkeypatch):
    m = load_map("task2")
    a = references.reference_lengths(m, STARTS[:1], store=tmp_path)
    monkeypatch.setattr(references, "_LENGTHS", {})
    b = references.reference_lengths(m, STARTS[1:2], store=tmp_path)
    monkeypatch.setattr(references, "_LENGTHS", {})
    monkeypatch.setattr(references, "_plan_length", lambda *a: pytest.fail("planned a stored start"))
    np.testing.assert_array_equal(references.reference_lengths(m, STARTS[:2], store=tmp_path), [a[0], b[0]])


def test_another_map_or_planner_gets_its_own_file(fresh, tmp_path, monkeypatch):
    m = load_map("task1")
    moved = dataclasses.replace(m, goal=(m.goal[0], m.goal[1] - 0.5))
    assert references.store_file(tmp_path, moved) != references.store_file(tmp_path, m)
    here = references.reference_lengths(m, STARTS[:1], store=tmp_path)
    there = references.reference_lengths(moved, STARTS[:1], store=tmp_path)
    assert here[0] != there[0]
    assert there[0] == metrics.path_length(plan_path(moved, STARTS[0]))
    # the digest covers the planner's source: a changed module is another file
    before = references.store_file(tmp_path, m)
    monkeypatch.setattr(references, "_DIGESTS", {})
    monkeypatch.setattr(references, "PLANNER_MODULES", ("lfd.world.demonstrator", "lfd.world.maps"))
    assert references.store_file(tmp_path, m) != before


def test_unreadable_store_is_replaced(fresh, tmp_path):
    m = load_map("task1")
    path = references.store_file(tmp_path, m)
    path.write_bytes(b"not a zip")
    with pytest.warns(UserWarning, match="unreadable"):
        got = references.reference_lengths(m, STARTS[:1], store=tmp_path)
    assert got[0] == metrics.path_length(plan_path(m, STARTS[0]))
    arrays, meta = read_npz(path, references.SCHEMA)
    np.testing.assert_array_equal(arrays["xy"], STARTS[:1])
    assert meta["map"] == "task1"


def test_evaluate_keeps_its_yardstick_in_the_store(fresh, tmp_path, monkeypatch):
    """A rollout's path ratio is the same with and without the store, and the second process plans nothing."""
    from helpers import Constant

    from lfd.evaluation import conditions, rollout

    m = load_map("task1")
    starts = conditions.sample_starts(m, 2, "demo", seed=1)
    kw = dict(condition="static", time_limit=2.0)
    _, plain = rollout.evaluate(m, Constant(0.3, 0.0), starts, **kw)
    monkeypatch.setattr(references, "_LENGTHS", {})
    _, stored = rollout.evaluate(m, Constant(0.3, 0.0), starts, reference_store=tmp_path, **kw)
    monkeypatch.setattr(references, "_LENGTHS", {})
    monkeypatch.setattr(references, "_plan_length", lambda *a: pytest.fail("planned a stored start"))
    _, again = rollout.evaluate(m, Constant(0.3, 0.0), starts, reference_store=tmp_path, **kw)
    for a, b, c in zip(plain, stored, again):
        assert np.isfinite(a.reference_length)
        assert a.reference_length == b.reference_length == c.reference_length


def test_beside_run_stays_beside_it(tmp_path):
    from lfd.pipeline import artifacts as notebook

    assert notebook.beside_run(tmp_path / "run", "_references") == tmp_path.resolve() / "_references"
    assert notebook.beside_run(tmp_path / "run", "") is None
    for bad in ("..", ".", "a/b", "../x"):
        with pytest.raises(ValueError, match="not a plain folder name"):
            notebook.beside_run(tmp_path / "run", bad)
