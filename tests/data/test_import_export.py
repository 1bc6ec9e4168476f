"""lfd import / lfd export / lfd bench import on the command line: files in, files out, one-line errors."""

import json

import numpy as np
import pytest
import yaml
from synthetic import make_demos

from lfd.cli.main import main
from lfd.data import LASA, TURTLEBOT, RawDemos
from lfd.evaluation.rollout import TRACE_FIELDS, Rollout, save_traces


def _run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 and out.out.strip().startswith("{") else out.out), out.err


def test_export_then_import_todays_demos(tmp_path, capsys):
    demos = make_demos(1, 2)
    RawDemos(demos, {"task": "task1"}).save(tmp_path / "demos.npz")
    code, summary, _ = _run(
        capsys,
        [
            "export",
            str(tmp_path / "demos.npz"),
            "--out",
            str(tmp_path / "d.bag"),
            "--jitter",
            "0.002",
            "--drop",
            "0.01",
            "--odom-offset",
            "1",
            "2",
            "0.5",
        ],
    )
    assert code == 0 and summary["n_demos"] == 2 and summary["map"] == "task1" and summary["format"] == "bag"
    code, summary, _ = _run(
        capsys,
        ["import", str(tmp_path / "d.bag"), "--out", str(tmp_path / "back.npz"), "--sector", "-3.1416", "3.1416"],
    )
    assert code == 0 and summary["kind"] == "bag" and summary["n_demos"] == 2 and summary["streams"] == ["commands"]
    back = RawDemos.load(tmp_path / "back.npz")
    assert back.layout == TURTLEBOT and back[0].frame == "map"
    np.testing.assert_allclose(back[0]["x"][[0, -1]], demos[0]["x"][[0, -1]], atol=5e-3)
    # lfd fit takes the imported channels as they are, as it takes lfd demos' files
    for name in ("back", "demos"):
        code, fitted, _ = _run(
            capsys,
            [
                "fit",
                "--demos",
                str(tmp_path / f"{name}.npz"),
                "--out",
                str(tmp_path / f"{name}_m.npz"),
                "--components",
                "2",
                "--samples",
                "40",
            ],
        )
        assert code == 0 and fitted["n_demos"] == 2 and fitted["columns"][:3] == ["t", "x", "y"], fitted


def test_import_csv_and_lasa(tmp_path, capsys):
    for i in range(2):
        (tmp_path / f"run{i}.csv").write_text("t [s],x [m],y [m]\n0,0,0\n0.1,0.1,0\n0.2,0.2,0.1\n")
    code, summary, _ = _run(capsys, ["import", str(tmp_path / "run*.csv"), "--out", str(tmp_path / "c.npz")])
    assert code == 0 and summary["n_demos"] == 2 and summary["channels"] == ["x [m]", "y [m]"]
    code, summary, _ = _run(capsys, ["import", "lasa:Angle", "lasa:Sine", "--out", str(tmp_path / "l.npz")])
    lasa = RawDemos.load(tmp_path / "l.npz")
    assert code == 0 and len(lasa) == 14 and lasa.layout == LASA and lasa.meta["shapes"] == ["Angle", "Sine"]


def test_import_a_map_server_map(tmp_path, capsys):
    occ = np.zeros((40, 60), dtype=bool)
    occ[10:30, 25:30] = True
    img = np.where(occ, 0, 254).astype(np.uint8)[::-1]
    (tmp_path / "room.pgm").write_bytes(b"P5\n60 40\n255\n" + img.tobytes())
    (tmp_path / "room.yaml").write_text(
        yaml.safe_dump(
            {
                "image": "room.pgm",
                "resolution": 0.1,
                "origin": [-2.0, -1.0, 0.0],
                "negate": 0,
                "occupied_thresh": 0.65,
                "free_thresh": 0.196,
            }
        )
    )
    code, summary, _ = _run(
        capsys,
        [
            "import",
            str(tmp_path / "room.yaml"),
            "--out",
            str(tmp_path / "room_lfd.yaml"),
            "--goal",
            "3.0",
            "1.0",
            "--start-region",
            "-1.5",
            "-0.5",
            "0.0",
            "2.0",
        ],
    )
    assert code == 0 and summary["boxes"] == 1 and summary["arena"] == [6.0, 4.0]
    assert summary["goal"] == [5.0, 2.0]  # shifted by -origin into the lfd frame


def test_export_rollout_traces(tmp_path, capsys):
    rollouts = []
    for k in range(2):
        t = np.arange(0, 2, 0.05)
        trace = np.zeros((len(t), len(TRACE_FIELDS)))
        col = {f: i for i, f in enumerate(TRACE_FIELDS)}
        trace[:, col["t"]], trace[:, col["x"]], trace[:, col["y"]] = t, 1 + 0.3 * t, 3.0 + k
        trace[:, col["v_cmd"]], trace[:, col["obstacle_distance"]] = 0.3, 2.0
        rollouts.append(
            Rollout(
                start=np.array([1.0, 3.0 + k, 0.0]),
                success=True,
                outcome="goal",
                min_clearance=0.5,
                path_length=0.6,
                reference_length=0.6,
                time_to_goal=2.0,
                trace=trace,
            )
        )
    save_traces(tmp_path / "traces.npz", {("time", "static", "demo"): rollouts}, {"task": "task1", "seed": 0})
    code, summary, _ = _run(capsys, ["export", str(tmp_path / "traces.npz"), "--out", str(tmp_path / "r_mcap")])
    assert code == 0 and summary["n_demos"] == 2 and summary["format"] == "mcap"
    code, summary, _ = _run(capsys, ["import", str(tmp_path / "r_mcap"), "--out", str(tmp_path / "r.npz")])
    back = RawDemos.load(tmp_path / "r.npz")
    np.testing.assert_allclose(back[1]["y"], 4.0, atol=1e-9)
    np.testing.assert_allclose(back[0]["goal_dx"], 5.0 - back[0]["x"], atol=1e-9)  # task1's goal


@pytest.mark.parametrize(
    "argv, message",
    [
        (["import", "{tmp}/a.csv", "{tmp}/b.bag", "--out", "{tmp}/o.npz"], "inputs mix bag and csv"),
        (["import", "{tmp}/notes.txt", "--out", "{tmp}/o.npz"], "unsupported format '.txt'"),
        (["import", "{tmp}/a.csv", "--out", "{tmp}/o.csv"], "demonstrations are written as .npz"),
        (["import", "{tmp}/none*.bag", "--out", "{tmp}/o.npz"], "none\\*.bag: no file matches"),
        (["import", "lasa:Circle", "--out", "{tmp}/o.npz"], "unknown LASA shape 'Circle'"),
        (["import", "{tmp}/b.bag", "--out", "{tmp}/o.npz"], "b.bag: not a readable ROS 1 bag"),
        (["export", "{tmp}/a.csv", "--out", "{tmp}/o.bag"], "not a readable .npz file"),
        (["export", "{tmp}/raw.npz", "--out", "{tmp}/o.bag", "--drop", "2"], "drop must be a fraction"),
        (["export", "{tmp}/raw.npz", "--out", "{tmp}/o.bag", "--format", "mcap"], "a ROS 1 bag is a .bag file"),
    ],
)
def test_bad_inputs_are_one_line_errors(tmp_path, capsys, argv, message):
    (tmp_path / "a.csv").write_text("t [s],x [m]\n0,1\n1,2\n")
    (tmp_path / "b.bag").write_bytes(b"not a bag")
    (tmp_path / "notes.txt").write_text("hello")
    RawDemos(make_demos(1, 1)).save(tmp_path / "raw.npz")
    code, _, err = _run(capsys, [a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert code == 2 and message.replace("\\", "") in err.replace("\\", "") and err.count("\n") == 1
    assert not (tmp_path / "o.npz").exists() and not (tmp_path / "o.bag").exists()


def test_bench_import_measures_both_readers(monkeypatch):
    from lfd.bench import bag_import

    rows = bag_import.run(quick=True, n_demos=1)
    assert [r["format"] for r in rows] == ["bag", "mcap"]
    for r in rows:
        assert r["demos"] == 1 and r["messages"] > 500 and r["lfd_msgs_per_s"] > 0 and r["ratio"] > 0
    assert "lfd / rosbags speed" in bag_import.format_table(rows)


def test_notebook_01_takes_a_source_of_bags(tmp_path, lfd_kernel):
    from pathlib import Path

    import papermill as pm

    from lfd.data.loading import load_source
    from lfd.data.sources import rosbag
    from lfd.world.maps import load_map

    raw = RawDemos(make_demos(1, 4))
    for i in (0, 1):
        rosbag.write_bag(tmp_path / f"run{i}.bag", raw[2 * i : 2 * i + 2], jitter=0.002, seed=i)
    m = load_map("task1")
    train, heldout = load_source(str(tmp_path / "run*.bag"), m, n_demos=3, n_heldout=1)
    assert len(train) == 3 and len(heldout) == 1 and train[0].map_name == "task1"
    assert train[0].meta["path_length"] > 1.0 and train[0].meta["arrival_time"] <= train[0].duration
    assert train[0].names == TURTLEBOT.names and train[0].meta["file"] == str(tmp_path / "run0.bag")
    with pytest.raises(Exception, match="4 demonstrations, n_demos \\+ n_heldout = 6 needed"):
        load_source(str(tmp_path / "run*.bag"), m, n_demos=5, n_heldout=1)
    root = Path(__file__).resolve().parents[2]
    pm.execute_notebook(
        str(root / "notebooks" / "01_demonstrations.ipynb"),
        str(tmp_path / "01.ipynb"),
        parameters={
            "source": str(tmp_path / "run*.bag"),
            "n_demos": 3,
            "n_heldout": 1,
            "run_dir": str(tmp_path / "run"),
        },
        kernel_name="lfd",
        progress_bar=False,
        cwd=str(tmp_path),
    )
    demos = RawDemos.load(tmp_path / "run" / "demos.npz")
    assert len(demos) == 3 and demos.meta["task"] == "task1" and demos[0].meta["retries"] == 0
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())["01_demonstrations"]
    assert metrics["n_demos"] == 3 and metrics["n_heldout"] == 1
