"""CSV demonstrations: channels and units from the header, one file per demo or a demo column, one-line errors."""

import numpy as np
import pytest

from lfd.data.sources.csv import CsvError, parse_header, read_csv


def _write(path, text):
    path.write_text(text)
    return path


def test_one_file_per_demo_with_units(tmp_path):
    a = _write(
        tmp_path / "a.csv",
        "# recorded by hand\nt [ms], x [m], y [m], heading [rad], gain\n"
        "0, 0.0, 1.0, 0.1, 2\n100, 0.5, 1.5, 0.2, 2\n200, 1.0, 2.0, 0.3, 2\n",
    )
    b = _write(tmp_path / "b.csv", "t [ms],x [m],y [m],heading [rad],gain\n0,5,5,0,1\n50,6,6,0,1\n")
    demos = read_csv([a, b], frame="map")
    assert len(demos) == 2 and demos.names == ("x", "y", "heading", "gain")
    assert demos.units == ("m", "m", "rad", "") and demos[0].frame == "map"
    np.testing.assert_allclose(demos[0].time, [0.0, 0.1, 0.2])  # ms -> s
    np.testing.assert_allclose(demos[1].channels(["x", "y"]), [[5, 5], [6, 6]])
    assert demos[0].meta == {"source": "csv", "file": str(a), "demo": "a"}


def test_one_file_with_a_demo_column(tmp_path):
    text = "demo,t [s],x [mm]\n7,0,1\n7,1,2\n3,0,10\n3,0.5,11\n7,2,3\n3,1,12\n"
    demos = read_csv([_write(tmp_path / "all.csv", text)], demo_column="demo")
    assert [d.meta["demo"] for d in demos] == ["7", "3"] and demos.names == ("x",) and demos.unit("x") == "mm"
    np.testing.assert_array_equal(demos[0]["x"], [1, 2, 3])
    np.testing.assert_array_equal(demos[1].time, [0, 0.5, 1])


@pytest.mark.parametrize(
    "text, kwargs, message",
    [
        ("", {}, "empty file"),
        ("t [s],x [m]\n", {}, "header but no rows"),
        ("t [s],x [m],x [m]\n0,1,1\n1,2,2\n", {}, "header names column 'x' twice"),
        ("t [s],x [m\n0,1\n1,2\n", {}, r"header column 2 'x \[m' is not 'name' or 'name \[unit\]'"),
        ("time [s],x [m]\n0,1\n1,2\n", {}, r"no time column 't' \(columns: time, x\)"),
        ("t,x [m]\n0,1\n1,2\n", {}, r"time column 't' has unit ''; write it as 't \[s\]'"),
        ("t [h],x [m]\n0,1\n1,2\n", {}, "time column 't' has unit 'h'"),
        ("t [s],x [m]\n0,1\n1,2,3\n", {}, "line 3 has 3 fields, the header has 2"),
        ("t [s],x [m]\n0,1\n1,abc\n", {}, "line 3, column 'x' is 'abc', not a number"),
        ("t [s],x [m]\n0,1\n1,\n", {}, "line 3, column 'x' is empty"),
        ("t [s],x [m]\n0,1\n1,nan\n", {}, "line 3, column 'x' is nan"),
        ("t [s],x [m]\n0,1\n1,2\n1,3\n", {}, r"line 4: time 1.0 s does not increase \(previous 1.0 s\)"),
        ("t [s],x [m]\n0,1\n", {}, "1 rows, at least 2 needed"),
        ("t [s],x [m]\n0,1\n1,2\n", {"demo_column": "run"}, r"no demo column 'run' \(columns: t, x\)"),
        ("t [s],x [m]\n0,1\n1,2\n", {"time": "time"}, "no time column 'time'"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path, text, kwargs, message):
    path = _write(tmp_path / "demo.csv", text)
    with pytest.raises(CsvError, match=message) as info:
        read_csv([path], **kwargs)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_files_must_agree_and_exist(tmp_path):
    a = _write(tmp_path / "a.csv", "t [s],x [m]\n0,1\n1,2\n")
    b = _write(tmp_path / "b.csv", "t [s],x [mm]\n0,1\n1,2\n")
    with pytest.raises(CsvError, match=r"b.csv: channels \[x \[mm\]\] differ from .*a.csv's \[x \[m\]\]"):
        read_csv([a, b])
    with pytest.raises(CsvError, match="missing.csv: no such file"):
        read_csv([tmp_path / "missing.csv"])
    (tmp_path / "latin.csv").write_bytes("t [s],\xb5 [m]\n0,1\n1,2\n".encode("latin-1"))
    with pytest.raises(CsvError, match="latin.csv: not UTF-8 text"):
        read_csv([tmp_path / "latin.csv"])
    with pytest.raises(CsvError, match="no CSV files given"):
        read_csv([])
    assert parse_header(["a [m/s^2]", " b "], "x") == (["a", "b"], ["m/s^2", ""])
