"""Demonstration files of earlier versions (schema ``lfd.demos/1``) load as demonstrations of the Turtlebot layout,
with the same numbers, and their defects are one-line errors naming the file, demo, field and row."""

import io
import json

import numpy as np
import pytest
from synthetic import commands_of, make_demos, samples_of

from lfd import pipeline
from lfd.data import TURTLEBOT, TURTLEBOT_COMMANDS, RawDemos
from lfd.data.loading import load_any_demos
from lfd.data.sources import sim
from lfd.io import LfdFileError
from lfd.models.mixture import Mixture

#: The columns of ``samples_<i>`` and ``commands_<i>`` in an ``lfd.demos/1`` file, as that version named them.
V1_SAMPLE_FIELDS = ("t", "x", "y", "theta", "v", "omega", "obstacle_distance", "obstacle_bearing", "goal_dx", "goal_dy")
V1_COMMAND_FIELDS = ("t", "v", "omega")


def write_v1(path, samples, commands, starts, seeds, map_names, infos, meta):
    """An ``lfd.demos/1`` file laid out as that version's ``save_demos`` wrote it: float arrays ``samples_<i>``
    (n, 10) and ``commands_<i>`` (m, 3), ``starts`` (N, 3) float, ``seeds`` int64, ``map_names`` text, the schema
    and the JSON meta (sorted keys) with ``demo_info``, compressed."""
    arrays = {}
    for i, (s, c) in enumerate(zip(samples, commands)):
        arrays[f"samples_{i}"] = np.asarray(s, dtype=float)
        arrays[f"commands_{i}"] = np.asarray(c, dtype=float)
    arrays["starts"] = np.array(starts, dtype=float)
    arrays["seeds"] = np.array(seeds, dtype=np.int64)
    arrays["map_names"] = np.array(map_names)
    arrays["__schema__"] = np.array("lfd.demos/1")
    arrays["__meta__"] = np.array(json.dumps({**meta, "demo_info": infos}, sort_keys=True))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    path.write_bytes(buffer.getvalue())
    return path


def _old_file(path, n=4):
    demos = make_demos(1, n, noise=0.003)
    samples = [samples_of(d) for d in demos]
    commands = [commands_of(d) for d in demos]
    starts = [[0.5 + 0.1 * i, 3.0 - 0.2 * i, 0.05 * i] for i in range(n)]
    infos = [{"retries": i % 2, "failures": ["no path"] * (i % 2), "path_length": 6.0 + i} for i in range(n)]
    meta = {
        "task": "task1",
        "seed": 0,
        "map_source": "params/task1.yaml",
        "role": "train",
        "sample_fields": list(V1_SAMPLE_FIELDS),
        "command_fields": list(V1_COMMAND_FIELDS),
    }
    write_v1(path, samples, commands, starts, list(range(7, 7 + n)), ["task1"] * n, infos, meta)
    return samples, commands, starts, infos


def test_an_old_file_loads_as_turtlebot_demonstrations(tmp_path):
    samples, commands, starts, infos = _old_file(tmp_path / "old.npz")
    raw = load_any_demos(tmp_path / "old.npz")
    assert isinstance(raw, RawDemos) and len(raw) == 4
    assert raw.layout == TURTLEBOT and raw[0].frame == "map"
    assert raw.meta == {"task": "task1", "seed": 0, "map_source": "params/task1.yaml", "role": "train"}
    for i, d in enumerate(raw):
        np.testing.assert_array_equal(d.time, samples[i][:, 0])
        for j, name in enumerate(V1_SAMPLE_FIELDS):
            np.testing.assert_array_equal(d[name], samples[i][:, j])  # every column, by its name, bit for bit
            assert d.unit(name) == ("s" if name == "t" else TURTLEBOT.unit(name))
        cmd = d.streams["commands"]
        assert cmd.layout == TURTLEBOT_COMMANDS
        np.testing.assert_array_equal(cmd.time, commands[i][:, 0])
        np.testing.assert_array_equal(cmd["v"], commands[i][:, 1])
        np.testing.assert_array_equal(cmd["omega"], commands[i][:, 2])
        assert d.meta == {**infos[i], "seed": 7 + i, "map_name": "task1", "start": starts[i]}
        assert d.map_name == "task1"
    again = sim.read_v1(tmp_path / "old.npz")
    assert all(np.array_equal(a.values, b.values) and a.meta == b.meta for a, b in zip(raw, again))


def test_an_old_file_fits_the_model_its_demonstrations_give(tmp_path):
    _old_file(tmp_path / "old.npz")
    raw = load_any_demos(tmp_path / "old.npz")
    RawDemos(list(raw), raw.meta).save(tmp_path / "new.npz")
    old = pipeline.fit(pipeline.preprocess(raw, n_samples=50), n_components=3).mixture
    new = pipeline.fit(pipeline.preprocess(RawDemos.load(tmp_path / "new.npz"), n_samples=50), n_components=3).mixture
    np.testing.assert_array_equal(old.means, new.means)
    np.testing.assert_array_equal(old.covariances, new.covariances)

    from lfd.cli.pipeline import fit_command

    options = dict(n_components=3, n_samples=50, n_folds=2)
    fit_command(tmp_path / "old.npz", tmp_path / "m_old.npz", **options)
    fit_command(tmp_path / "new.npz", tmp_path / "m_new.npz", **options)
    a, b = Mixture.load(tmp_path / "m_old.npz"), Mixture.load(tmp_path / "m_new.npz")
    np.testing.assert_array_equal(a.means, b.means)
    assert a.info == b.info and a.info["map_names"] == ["task1"]


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda s, c, st: s[0].__setitem__((3, 1), np.inf), r"old.npz: demo 0: samples field 'x' is inf at row 3"),
        (lambda s, c, st: s[1].__setitem__((2, 6), 2e6), r"demo 1: samples field 'obstacle_distance' is 2000000.0"),
        (lambda s, c, st: c[0].__setitem__((1, 2), np.nan), r"demo 0: commands field 'omega' is nan at row 1"),
        (lambda s, c, st: s.__setitem__(0, s[0][:1]), r"demo 0: 1 samples, at least 2 needed"),
        (lambda s, c, st: s.__setitem__(0, s[0][:, :4]), r"demo 0: samples must have shape \(n, 10\)"),
        (lambda s, c, st: s.__setitem__(0, s[0][::-1]), r"demo 0: sample times are not strictly increasing at row 1"),
        (lambda s, c, st: st[1].__setitem__(0, np.nan), r"demo 1: start must be 3 finite numbers"),
    ],
)
def test_defects_of_an_old_file_are_one_line_errors(tmp_path, change, message):
    demos = make_demos(1, 2)
    samples, commands = [samples_of(d) for d in demos], [commands_of(d) for d in demos]
    starts = [[1.0, 3.0, 0.0], [1.0, 2.5, 0.1]]
    change(samples, commands, starts)
    write_v1(tmp_path / "old.npz", samples, commands, starts, [0, 1], ["task1"] * 2, [{}, {}], {})
    with pytest.raises(LfdFileError, match=message):
        load_any_demos(tmp_path / "old.npz")
