"""Rerun recordings: written with lfd.record, read back with rerun's own reader (rerun.chunk.RrdReader)."""
from __future__ import annotations

import numpy as np
import pytest

from lfd import record
from lfd.figures import ellipses
from lfd.maps import load_map


def test_ellipse_outlines_lie_on_the_mahalanobis_contour():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 2, 2))
    cov = a @ np.swapaxes(a, 1, 2) + 0.05 * np.eye(2)     # rotated, anisotropic
    means = rng.normal(size=(5, 2))
    out = ellipses.ellipse_outlines(means, cov, n_sigma=2.0, n_points=40)
    assert out.shape == (5, 40, 2)
    np.testing.assert_allclose(out[:, 0], out[:, -1], atol=1e-12)     # closed
    d = out - means[:, None, :]
    maha = np.einsum("kni,kij,knj->kn", d, np.linalg.inv(cov), d)
    np.testing.assert_allclose(maha, 4.0, rtol=1e-9)
    # The outline spans the principal axes: its extent along the major axis is 2 sigma each way.
    w, v = np.linalg.eigh(cov)
    along = np.einsum("kni,ki->kn", d, v[:, :, 1])
    np.testing.assert_allclose(along.max(axis=1), 2 * np.sqrt(w[:, 1]), rtol=1e-3)


def test_recording_id_is_deterministic_and_distinct():
    assert record.recording_id("paper/task1-K6-s0") == record.recording_id("paper/task1-K6-s0")
    assert record.recording_id("paper/task1-K6-s0") != record.recording_id("paper/task1-K6-s1")
    with pytest.raises(ValueError):
        record.recording_id("")


def _write_run(run_dir, run_name):
    m = load_map("task1")
    t = np.linspace(0.0, 4.0, 41)
    xy = np.column_stack([0.5 + t, 3.0 + 0.1 * np.sin(t)])
    with record.open_recording(run_dir, "01_demonstrations", run_name) as rec:
        rec.log_map(m)
        rec.log_demos([xy, xy + 0.1], "raw")
    with record.open_recording(run_dir, "04_gmr_retrieval", run_name) as rec:
        rec.log_demos([xy], "processed")
        rec.log_gmm(xy[::10], np.tile(np.diag([0.04, 0.01]), (5, 1, 1)), np.full(5, 0.2))
        rec.log_gmr(t, xy, np.tile(np.eye(2) * 0.01, (len(t), 1, 1)))
        rec.log_controls(t, np.full_like(t, 0.5), np.sin(t), "computed")
        rec.log_controls(t[::2], np.full_like(t[::2], 0.5), np.sin(t[::2]), "recorded")
        rec.log_rollout("static/demo", 3, t, np.column_stack([xy, np.zeros_like(t)]), success=True)
    return t


def test_recordings_read_back_with_entities_times_and_one_id(tmp_path):
    run_dir = tmp_path / "task1-K6-s0"
    t = _write_run(run_dir, "sweep/task1-K6-s0")
    files = record.recording_files(run_dir)
    assert [f.name for f in files] == ["01_demonstrations.rrd", "04_gmr_retrieval.rrd"]
    assert not list((run_dir / "recordings").glob(".*"))           # no temporary files left
    rec = record.read_recording(run_dir)
    # Both files belong to one recording: the viewer merges them.
    assert rec.recording_ids == {record.recording_id("sweep/task1-K6-s0")}
    assert rec.application_ids == {record.APPLICATION_ID}
    static = ["world/map/arena", "world/map/obstacles", "world/map/goal", "world/map/start_region",
              "world/demos/raw/0", "world/demos/raw/1", "world/demos/processed/0", "world/gmm/components/0",
              "world/gmm/components/4", "world/gmr/mean", "world/gmr/tube", "world/rollouts/static/demo/3/path"]
    for entity in static:
        assert entity in rec.entities, entity
        assert rec.entities[entity] == {}, f"{entity} should be static"
    timed = {"controls/computed/v": t, "controls/computed/omega": t, "controls/recorded/v": t[::2],
             "controls/recorded/omega": t[::2], "world/gmr/now": t, "world/rollouts/static/demo/3/pose": t}
    for entity, times in timed.items():
        np.testing.assert_allclose(rec.times(entity), times, atol=1e-9, err_msg=entity)
    assert "Scalars:scalars" in rec.components["controls/computed/v"]
    assert "Points2D:positions" in rec.components["world/rollouts/static/demo/3/pose"]
    assert "Boxes2D:half_sizes" in rec.components["world/map/obstacles"]


def test_restamp_moves_a_recording_to_another_run(tmp_path):
    _write_run(tmp_path / "a", "s/a")
    src = record.recording_files(tmp_path / "a")[0]
    dst = record.restamp(src, tmp_path / "b" / "recordings" / src.name, "s/b")
    a, b = record.read_recording(src), record.read_recording(dst)
    assert b.recording_ids == {record.recording_id("s/b")} != a.recording_ids
    assert set(a.entities) == set(b.entities)


def test_failed_block_leaves_no_recording(tmp_path):
    with pytest.raises(RuntimeError):
        with record.open_recording(tmp_path, "05_control_policy", "s/x") as rec:
            rec.log_controls([0.0, 0.1], [0.1, 0.2], [0.0, 0.0])
            raise RuntimeError("notebook cell failed")
    assert list((tmp_path / "recordings").iterdir()) == []


def test_bad_inputs_are_clear_errors(tmp_path):
    with record.open_recording(tmp_path, "x", "s/x") as rec:
        with pytest.raises(ValueError, match="omega"):
            rec.log_controls([0.0, 0.1, 0.2], [0.1, 0.2, 0.3], [0.0, 0.0])
        with pytest.raises(ValueError, match="kind"):
            rec.log_demos([np.zeros((3, 2))], "smoothed")
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    with pytest.raises(record.RecordingError, match="bad.rrd"):
        record.read_recording(bad)


def test_view_command(tmp_path, capsys):
    _write_run(tmp_path / "run", "s/run")
    assert record.view(tmp_path / "run", dry_run=True) == 0
    printed = capsys.readouterr().out.strip()
    assert printed.split()[-2:] == [str(f) for f in record.recording_files(tmp_path / "run")]
    assert "rerun" in printed.split()[0] or "-m rerun" in printed
    with pytest.raises(record.RecordingError, match="no recordings"):
        (tmp_path / "empty").mkdir()
        record.view(tmp_path / "empty", dry_run=True)
    with pytest.raises(record.RecordingError, match="no such run folder"):
        record.view(tmp_path / "missing", dry_run=True)
