"""Rerun recordings: written with lfd.viz.recording, read back with rerun's own reader (rerun.chunk.RrdReader)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from lfd.cli.main import main
from lfd.viz import ellipses, viewer
from lfd.viz import recording as record
from lfd.world.maps import load_map

MAP_ENTITIES = {"world/map/arena", "world/map/obstacles", "world/map/goal", "world/map/start_region"}


def test_ellipse_outlines_lie_on_the_mahalanobis_contour():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 2, 2))
    cov = a @ np.swapaxes(a, 1, 2) + 0.05 * np.eye(2)  # rotated, anisotropic
    means = rng.normal(size=(5, 2))
    out = ellipses.ellipse_outlines(means, cov, n_sigma=2.0, n_points=40)
    assert out.shape == (5, 40, 2)
    np.testing.assert_allclose(out[:, 0], out[:, -1], atol=1e-12)  # closed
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
    """Four files as the notebooks write them: each gets the map from open_recording, none logs it itself."""
    m = load_map("task1")
    t = np.linspace(0.0, 4.0, 41)
    xy = np.column_stack([0.5 + t, 3.0 + 0.1 * np.sin(t)])
    with record.open_recording(run_dir, "01_demonstrations", run_name, m) as rec:
        rec.log_demos([xy, xy + 0.1], "raw")
    with record.open_recording(run_dir, "03_gmm_encoding", run_name, m) as rec:
        rec.log_gmm(xy[::10], np.tile(np.diag([0.04, 0.01]), (5, 1, 1)), np.full(5, 0.2))
    with record.open_recording(run_dir, "04_gmr_retrieval", run_name, m) as rec:
        rec.log_demos([xy], "processed")
        rec.log_gmr(t, xy, np.tile(np.eye(2) * 0.01, (len(t), 1, 1)))
        rec.log_controls(t, np.full_like(t, 0.5), np.sin(t), "computed")
        rec.log_controls(t[::2], np.full_like(t[::2], 0.5), np.sin(t[::2]), "recorded")
    with record.open_recording(run_dir, "06_generalization", run_name, m) as rec:
        for i, outcome in enumerate(["goal", "contact", "timeout", "goal"]):
            rec.log_rollout("static/demo", i, t, np.column_stack([xy, np.zeros_like(t)]), outcome)
        # one robot's particles and tracks (two slots, the second empty until half-way)
        k = len(t)
        valid = np.column_stack([np.ones(k, bool), t > 2.0])
        perception = {
            "t": t,
            "particles": np.repeat(np.column_stack([xy, np.zeros_like(t)])[:, None, :], 5, axis=1),
            "track_position": np.repeat(xy[:, None, :] + 1.0, 2, axis=1),
            "track_velocity": np.full((k, 2, 2), 0.1),
            "track_half_size": np.full((k, 2, 2), 0.2),
            "track_valid": valid,
        }
        rec.log_perception("moving/demo", np.column_stack([t, xy, xy + 0.01]), perception)
        rec.log_success_maps(_success_map(m), main="time")
    return t


def _success_map(m):
    """A success map of one policy on 1 m cells, two headings each, every other start reaching the goal."""
    from lfd.evaluation.grid import GridResult, free_space_grid

    grid = free_space_grid(m, 1.0, 2)
    outcome = (np.arange(grid.n_starts) % 2).astype(np.int8)
    run = {
        "outcome": outcome,
        "time_to_goal": np.where(outcome == 0, 5.0, np.nan),
        "min_clearance": np.ones(len(outcome)),
    }
    return GridResult(m.name, grid, 0, {("time", "static"): run})


def _rgb(packed: int) -> int:
    return packed >> 8  # rerun packs colours as 0xRRGGBBAA


def test_recordings_read_back_with_entities_times_and_one_id(tmp_path):
    run_dir = tmp_path / "task1-K6-s0"
    t = _write_run(run_dir, "sweep/task1-K6-s0")
    files = record.recording_files(run_dir)
    assert [f.stem for f in files] == ["01_demonstrations", "03_gmm_encoding", "04_gmr_retrieval", "06_generalization"]
    assert not list((run_dir / "recordings").glob(".*"))  # no temporary files left
    rec = viewer.read_recording(run_dir)
    # All files belong to one recording, named after the run: the viewer merges them under that name.
    assert rec.recording_ids == {record.recording_id("sweep/task1-K6-s0")}
    assert rec.application_ids == {record.APPLICATION_ID}
    assert rec.names == {"sweep/task1-K6-s0"}
    static = [
        *MAP_ENTITIES,
        "world",
        "world/demos/raw/0",
        "world/demos/raw/1",
        "world/demos/processed/0",
        "world/gmm/components/0",
        "world/gmm/components/4",
        "world/gmr/mean",
        "world/gmr/tube",
        "world/rollouts/static/demo/3/path",
        "notes/gmm",
        "notes/legend",
    ]
    for entity in static:
        assert entity in rec.entities, entity
        assert rec.entities[entity] == {}, f"{entity} should be static"
    timed = {
        "controls/computed/v": t,
        "controls/computed/omega": t,
        "controls/recorded/v": t[::2],
        "controls/recorded/omega": t[::2],
        "world/gmr/now": t,
        "world/rollouts/static/demo/3/pose": t,
        "world/rollouts/static/demo/3/heading": t,
        "world/perception/moving/demo/particles": t,
        "world/perception/moving/demo/truth": t,
        "world/perception/moving/demo/estimate": t,
        "world/perception/moving/demo/tracks": t,
        "world/perception/moving/demo/track_velocities": t,
    }
    for entity, times in timed.items():
        np.testing.assert_allclose(rec.times(entity), times, atol=1e-9, err_msg=entity)
    assert "Scalars:scalars" in rec.components["controls/computed/v"]
    assert "Points2D:positions" in rec.components["world/rollouts/static/demo/3/pose"]
    assert "Boxes2D:half_sizes" in rec.components["world/map/obstacles"]
    assert "Boxes2D:centers" in rec.components["world/perception/moving/demo/tracks"]
    assert "Arrows2D:vectors" in rec.components["world/perception/moving/demo/track_velocities"]


def test_every_file_opens_alone_with_map_y_up_transform_layout_and_name(tmp_path):
    run_dir = tmp_path / "run"
    _write_run(run_dir, "s/run")
    m = load_map("task1")
    for path in record.recording_files(run_dir):
        rec = viewer.read_recording(path)
        assert set(rec.entities) >= MAP_ENTITIES, (path.name, MAP_ENTITIES - set(rec.entities))
        assert rec.names == {"s/run"}, path.name
        # The world is mirrored in y: rerun's 2-D views draw +y downwards, so the mirror puts it up.
        scale = np.array(rec.static["world"]["Transform3D:scale"][0])
        np.testing.assert_array_equal(scale, [1.0, -1.0, 1.0])
        goal_in_view = scale[:2] * m.goal
        assert goal_in_view[0] == m.goal[0] and goal_in_view[1] == -m.goal[1] < 0
        _check_solid_obstacles(rec.static["world/map/obstacles"], m.boxes)
        _check_layout(rec.views[path.name], path.name)
        assert rec.time_panel_timelines == {record.TIMELINE}


def _check_solid_obstacles(boxes2d, boxes):
    """rerun draws box outlines: the obstacles are filled with concentric ones whose outer edge is the box."""
    half = np.array(boxes2d["Boxes2D:half_sizes"])
    centers = np.array(boxes2d["Boxes2D:centers"])
    stroke = boxes2d["Boxes2D:radii"][0]
    for box in boxes:
        rings = half[np.all(np.isclose(centers, box.center), axis=1)]
        assert len(rings) > 1
        np.testing.assert_allclose(rings.max(axis=0) + stroke, box.half_extents, rtol=1e-6)  # outer edge
        steps = -np.diff(np.sort(rings[:, 0])[::-1])
        assert np.all(steps[steps > 0] < 2 * stroke)  # neighbouring rings overlap
        assert rings.min(axis=0).min() <= stroke  # and they reach the middle


def _check_layout(views, where):
    by_name = {v.name: v for v in views}
    maps = ["Demonstrations", "GMM", "GMR", "Rollouts"]
    assert set(maps) <= set(by_name), (where, sorted(by_name))
    for name in maps:
        view = by_name[name]
        assert view.kind == "2D"
        # Rooted at "/" so that the transform logged on "world" applies to everything drawn.
        assert view.origin == "/" and {"+ /world", "+ /world/map/**"} <= set(view.contents), (where, view)
    assert "+ /world/demos/processed/**" in by_name["Rollouts"].contents  # demos drawn over the rollouts
    # The moving box only where the rollouts that met it are.
    assert all(("- /world/map/moving_obstacle" in by_name[n].contents) == (n != "Rollouts") for n in maps)
    assert "+ /world/gmm/**" in by_name["GMM"].contents and "+ /world/gmr/**" in by_name["GMR"].contents
    v, omega = by_name["v [m/s]"], by_name["\u03c9 [rad/s]"]
    assert v.kind == omega.kind == "TimeSeries"
    assert set(v.contents) == {"+ /controls/computed/v", "+ /controls/recorded/v"}
    assert set(omega.contents) == {"+ /controls/computed/omega", "+ /controls/recorded/omega"}
    assert {by_name["GMM components"].kind, by_name["Legend"].kind} == {"TextDocument"}
    for view in views:
        for query in view.contents:
            # rerun's queries know a trailing "/**" only; a "*" elsewhere silently matches nothing.
            assert "*" not in query.removesuffix("/**"), (view.name, query)


def test_blueprint_queries_match_logged_entities(tmp_path):
    _write_run(tmp_path / "run", "s/run")
    rec = viewer.read_recording(tmp_path / "run")
    entities = {"/" + e for e in rec.entities}
    views = rec.views["04_gmr_retrieval.rrd"]
    for view in views:
        for query in view.contents:
            if query.startswith("- "):
                continue
            path = query.removeprefix("+ ")
            if path.endswith("/**"):
                hit = any(e == path[:-3] or e.startswith(path[:-2]) for e in entities)
            else:
                hit = path in entities
            assert hit or view.kind == "TextDocument" or path == "/world", (view.name, query)
    for view in views:
        if view.kind == "TextDocument":
            assert any(e.startswith(view.origin) for e in entities), view


def test_series_are_named_and_coloured_by_kind(tmp_path):
    _write_run(tmp_path / "run", "s/run")
    static = viewer.read_recording(tmp_path / "run").static
    names = {e: static[e]["SeriesLines:names"] for e in static if e.startswith("controls/")}
    assert names == {
        "controls/computed/v": ["computed v [m/s]"],
        "controls/recorded/v": ["recorded v [m/s]"],
        "controls/computed/omega": ["computed \u03c9 [rad/s]"],
        "controls/recorded/omega": ["recorded \u03c9 [rad/s]"],
    }
    color = {e: static[e]["SeriesLines:colors"][0] for e in names}
    # Computed and recorded differ in each plot, and each kind keeps its colour across the two plots.
    assert color["controls/computed/v"] != color["controls/recorded/v"]
    assert color["controls/computed/omega"] != color["controls/recorded/omega"]
    assert color["controls/computed/v"] == color["controls/computed/omega"]


def test_rollouts_coloured_by_outcome_under_the_demos(tmp_path):
    _write_run(tmp_path / "run", "s/run")
    rec = viewer.read_recording(tmp_path / "run")
    base = "world/rollouts/static/demo"
    outcomes = ["goal", "contact", "timeout", "goal"]
    for i, outcome in enumerate(outcomes):
        rgb = _rgb(int.from_bytes(bytes([*record.OUTCOMES[outcome][0], 255]), "big"))
        assert _rgb(rec.static[f"{base}/{i}/pose"]["Points2D:colors"][0]) == rgb, outcome
        assert _rgb(rec.static[f"{base}/{i}/heading"]["Arrows2D:colors"][0]) == rgb, outcome
    path_rgb = [_rgb(rec.static[f"{base}/{i}/path"]["LineStrips2D:colors"][0]) for i in range(4)]
    assert len(set(path_rgb[:3])) == 3 and path_rgb[3] == path_rgb[0]  # one colour per outcome
    # A successful path is paler than its robot marker (a hundred of them stay in the background).
    pale = [(path_rgb[0] >> s) & 255 for s in (16, 8, 0)]
    full = record.OUTCOMES["goal"][0]
    assert all(p >= f for p, f in zip(pale, full)) and sum(pale) > sum(full)
    # Draw order: the demonstrations above every rollout path, the failed paths above the successful ones.
    demo = rec.static["world/demos/processed/0"]["LineStrips2D:draw_order"]
    orders = [rec.static[f"{base}/{i}/path"]["LineStrips2D:draw_order"] for i in range(4)]
    assert demo > max(orders) and orders[1] > orders[0]
    legend = rec.static["notes/legend"]["TextDocument:text"][0]
    for outcome, (_, colour) in record.OUTCOMES.items():
        assert colour in legend, (outcome, legend)


def test_gmm_labels_do_not_pile_up_and_priors_are_a_note(tmp_path):
    _write_run(tmp_path / "run", "s/run")
    static = viewer.read_recording(tmp_path / "run").static
    for k in range(5):
        labels = static[f"world/gmm/components/{k}"]["LineStrips2D:labels"]
        assert [x for x in labels if x] == [str(k)], labels  # one label per component, on the outline
    note = static["notes/gmm"]["TextDocument:text"][0]
    assert note.count("| 0.200 |") == 5 and "5 components" in note


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_recording_files_are_as_readable_as_the_umask_says(tmp_path, umask):
    old = os.umask(umask)
    try:
        _write_run(tmp_path / "run", "s/run")
        src = record.recording_files(tmp_path / "run")[0]
        copy = record.restamp(src, tmp_path / "b" / "recordings" / src.name, "s/b")
    finally:
        os.umask(old)
    for path in [*record.recording_files(tmp_path / "run"), copy]:
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path


def test_restamp_moves_a_recording_to_another_run(tmp_path):
    _write_run(tmp_path / "a", "s/a")
    src = record.recording_files(tmp_path / "a")[-1]
    dst = record.restamp(src, tmp_path / "b" / "recordings" / src.name, "s/b")
    a, b = viewer.read_recording(src), viewer.read_recording(dst)
    assert b.recording_ids == {record.recording_id("s/b")} != a.recording_ids
    assert b.names == {"s/b"} and a.names == {"s/a"}
    assert set(a.entities) == set(b.entities)
    assert a.static["world/rollouts/static/demo/1/path"] == b.static["world/rollouts/static/demo/1/path"]
    _check_layout(b.views[dst.name], dst.name)
    assert not list(dst.parent.glob(".*"))


def test_failed_block_leaves_no_recording(tmp_path):
    with pytest.raises(RuntimeError), record.open_recording(tmp_path, "05_control_policy", "s/x") as rec:
        rec.log_controls([0.0, 0.1], [0.1, 0.2], [0.0, 0.0])
        raise RuntimeError("notebook cell failed")
    assert list((tmp_path / "recordings").iterdir()) == []


def test_bad_inputs_are_clear_errors(tmp_path):
    with record.open_recording(tmp_path, "x", "s/x") as rec:
        with pytest.raises(ValueError, match="omega"):
            rec.log_controls([0.0, 0.1, 0.2], [0.1, 0.2, 0.3], [0.0, 0.0])
        with pytest.raises(ValueError, match="kind"):
            rec.log_demos([np.zeros((3, 2))], "smoothed")
        with pytest.raises(ValueError, match="'crashed'"):
            rec.log_rollout("static/demo", 0, [0.0, 0.1], np.zeros((2, 3)), "crashed")
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not a recording")
    with pytest.raises(record.RecordingError, match="bad.rrd"):
        viewer.read_recording(bad)
    with pytest.raises(ValueError, match="active_tab"):
        record.blueprint("Everything")


def _listeners() -> dict[int, str]:
    """Port -> local address of every listening IPv4 TCP socket (Linux /proc/net/tcp)."""
    out = {}
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        if state == "0A":
            addr, port = local.split(":")
            out[int(port, 16)] = socket.inet_ntoa(bytes.fromhex(addr)[::-1])
    return out


def test_view_command(tmp_path, capsys):
    _write_run(tmp_path / "run", "s/run")
    files = [str(f) for f in record.recording_files(tmp_path / "run")]
    assert viewer.view(tmp_path / "run", dry_run=True) == 0
    printed = capsys.readouterr().out.split()
    assert printed[-len(files) :] == files
    assert "rerun" in printed[0] or "-m rerun" in " ".join(printed)
    assert printed[printed.index("--bind") + 1] == "127.0.0.1"
    assert "--serve-web" not in printed and int(printed[printed.index("--port") + 1]) > 0
    assert viewer.view(tmp_path / "run", web=True, dry_run=True) == 0
    printed = capsys.readouterr().out.split()
    assert "--serve-web" in printed and printed[printed.index("--bind") + 1] == "127.0.0.1"
    assert printed[printed.index("--port") + 1] != printed[printed.index("--web-viewer-port") + 1]
    with pytest.raises(record.RecordingError, match="no recordings"):
        (tmp_path / "empty").mkdir()
        viewer.view(tmp_path / "empty", dry_run=True)
    with pytest.raises(record.RecordingError, match="no such run folder"):
        viewer.view(tmp_path / "missing", dry_run=True)


def test_view_without_a_display_is_one_line_saying_what_to_do(tmp_path, monkeypatch, capsys):
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is for Linux (X11 or Wayland)")
    _write_run(tmp_path / "run", "s/run")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(subprocess, "call", lambda *a, **k: pytest.fail("started a viewer without a display"))
    assert main(["view", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "DISPLAY" in err and "lfd view RUN --web" in err, err


@pytest.mark.skipif(not Path("/proc/net/tcp").is_file(), reason="reads listening sockets from /proc/net/tcp")
def test_view_web_serves_its_own_viewer_on_loopback(tmp_path):
    """`lfd view RUN --web` with another "viewer" on rerun's default port: it starts its own and says where."""
    _write_run(tmp_path / "run", "s/run")
    squatter = socket.socket()
    try:
        squatter.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        squatter.bind(("127.0.0.1", 9876))
        squatter.listen()
    except OSError:
        squatter.close()
        squatter = None  # something already listens on 9876: the same situation
    # Ctrl-C's default action even when the suite was started in a shell's background (with SIGINT ignored, an
    # ignore every child inherits)
    # A session of its own: if the test fails, the viewer process `lfd view` started goes with it.
    proc = subprocess.Popen(
        [sys.executable, "-m", "lfd", "view", str(tmp_path / "run"), "--web"],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("lfd view: the web viewer of ") and "Ctrl-C" in line, line
        url = line.split(" is at ")[1].split()[0]
        assert url.startswith("http://127.0.0.1:")
        web_port = int(url.split(":")[2].split("/")[0])
        grpc_port = int(url.split("%3A")[-1].split("%2F")[0])
        assert 9876 not in (web_port, grpc_port)
        with urllib.request.urlopen(url, timeout=10) as response:
            assert b"<html" in response.read().lower()
        listening = _listeners()
        assert listening.get(web_port) == "127.0.0.1" and listening.get(grpc_port) == "127.0.0.1", listening
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 130  # generous: a loaded 2-core CI machine is slow to stop the viewer
        assert web_port not in _listeners()  # the viewer it started is gone with it
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        if squatter is not None:
            squatter.close()


def _timed_rows(path, entity, component):
    """(times [s], rows) of a temporal component of ``entity`` in one recording file, sorted by time."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    times, rows = [], []
    for store in reader.recordings():
        for chunk in reader.stream(store=store):
            if chunk.entity_path.lstrip("/") != entity or chunk.is_static:
                continue
            batch = chunk.to_record_batch()
            times += (batch.column(record.TIMELINE).cast("int64").to_numpy() * 1e-9).tolist()
            rows += batch.column(component).to_pylist()
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], [rows[i] for i in order]


def test_a_group_of_rollouts_is_one_entity_per_outcome(tmp_path):
    """log_rollouts: paths, and every robot's pose at every time of the group, ended robots where they ended."""
    m = load_map("task1")
    dt = 0.05
    runs = []
    for i, (n, outcome) in enumerate([(5, "goal"), (3, "contact"), (8, "goal"), (4, "timeout")]):
        t = np.arange(n) * dt
        runs.append((t, np.column_stack([1.0 + 0.1 * np.arange(n), np.full(n, 2.0 + i), 0.1 * np.arange(n)]), outcome))
    with record.open_recording(tmp_path, "06_generalization", "s/r", m) as rec:
        rec.log_rollouts("stable/static/demo", runs)
    rec = viewer.read_recording(tmp_path)
    base = "world/rollouts/stable/static/demo"
    rollout_entities = {e for e in rec.entities if e.startswith("world/rollouts/")}
    assert rollout_entities == {
        f"{base}/{o}/{kind}" for o in ("goal", "contact", "timeout") for kind in ("paths", "poses", "headings")
    }
    strips = rec.static[f"{base}/goal/paths"]["LineStrips2D:strips"]
    np.testing.assert_allclose(strips[0], runs[0][1][:, :2], atol=1e-6)
    np.testing.assert_allclose(strips[1], runs[2][1][:, :2], atol=1e-6)
    assert _rgb(rec.static[f"{base}/contact/poses"]["Points2D:colors"][0]) == _rgb(
        int.from_bytes(bytes([*record.OUTCOMES["contact"][0], 255]), "big")
    )
    times, rows = _timed_rows(
        tmp_path / "recordings" / "06_generalization.rrd", f"{base}/goal/poses", "Points2D:positions"
    )
    np.testing.assert_allclose(times, runs[2][0], atol=1e-9)  # the union of the two goal runs' times
    for k, row in enumerate(rows):
        first = runs[0][1][min(k, 4), :2]  # ended at k = 4: stays there
        np.testing.assert_allclose(row, [first, runs[2][1][k, :2]], atol=1e-6)
    _, headings = _timed_rows(
        tmp_path / "recordings" / "06_generalization.rrd", f"{base}/goal/headings", "Arrows2D:vectors"
    )
    np.testing.assert_allclose(headings[6][1], 0.3 * np.array([np.cos(0.6), np.sin(0.6)]), atol=1e-6)
    with record.open_recording(tmp_path / "bad", "x", "s/x") as bad, pytest.raises(ValueError, match="'crashed'"):
        bad.log_rollouts("static/demo", [(runs[0][0], runs[0][1], "crashed")])


def test_success_maps_are_images_on_their_cells_under_the_map(tmp_path):
    """One image per (policy, condition), one pixel per cell: placed on the grid's cells in metres (row 0 the
    bottom row, which the world's mirrored y draws at the bottom), under the map, the main policy's on top;
    cells off the grid transparent; red for no success, green for all."""
    from lfd.evaluation.grid import GridResult, free_space_grid

    m = load_map("task1")
    grid = free_space_grid(m, 1.0, 2)
    outcome = np.zeros(grid.n_starts, dtype=np.int8)
    outcome[grid.cells[:, 0].repeat(2) == 0] = 1  # the bottom row of cells fails
    run = {
        "outcome": outcome,
        "time_to_goal": np.where(outcome == 0, 5.0, np.nan),
        "min_clearance": np.ones(len(outcome)),
    }
    result = GridResult("task1", grid, 0, {("time", "static"): run, ("state", "static"): dict(run)})
    with record.Recorder(tmp_path / "g.rrd", "g", m) as rec:
        rec.log_success_maps(result, main="time")
    rgba = record.success_rgba(result, "time")
    assert rgba.shape == (6, 6, 4) and rgba.dtype == np.uint8
    assert np.all(rgba[0, [c for c in range(6) if (0, c) in map(tuple, grid.cells)], :3] == (215, 35, 35))
    iy, ix = grid.cells[-1]
    assert tuple(rgba[iy, ix, :3]) == (20, 150, 60) and rgba[iy, ix, 3] > 0
    off = np.ones((6, 6), dtype=bool)
    off[grid.cells[:, 0], grid.cells[:, 1]] = False
    assert off.any() and np.all(rgba[off, 3] == 0)
    contents = viewer.read_recording(tmp_path / "g.rrd")
    image = contents.static["world/grid/time/static"]
    assert image["Image:format"][0]["width"] == 6 and image["Image:format"][0]["height"] == 6
    assert image["Transform3D:translation"] == [[0.0, 0.0, 0.0]] and image["Transform3D:scale"] == [[1.0, 1.0, 1.0]]
    below = contents.static["world/grid/state/static"]["Image:draw_order"][0]
    assert below < image["Image:draw_order"][0] < contents.static["world/map/obstacles"]["Boxes2D:draw_order"][0]
    views = {v.name: v for views in contents.views.values() for v in views}
    assert "+ /world/grid/**" in views["Rollouts"].contents
