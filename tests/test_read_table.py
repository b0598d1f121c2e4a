"""read.read_table: generic input/output tables (CSV and what pandas reads)."""

from __future__ import annotations

import re
import sys

import numpy as np
import pandas as pd
import pytest

from ident.errors import (
    ConfigError,
    IdentError,
    LogReadError,
    SchemaMismatchError,
    TopicNotFoundError,
)
from ident.read import read_table


def test_tclab_csv(data_dir):
    path = data_dir / "tclab" / "initial_models.csv"
    table = read_table(path, time="Time", input="H1", output="T1")
    raw = pd.read_csv(path)
    assert list(table.columns) == ["t_s", "u", "y"]
    assert len(table) == 600
    assert (table.dtypes == np.float64).all()
    np.testing.assert_array_equal(table["t_s"], raw["Time"])
    np.testing.assert_array_equal(table["u"], raw["H1"])
    np.testing.assert_array_equal(table["y"], raw["T1"])
    assert sorted(set(table["u"])) == [0.0, 50.0, 70.0, 90.0]


def test_daisy_headerless_dat_equals_csv(data_dir):
    dat = read_table(data_dir / "daisy" / "heating_system.dat", time="0", input="1", output="2")
    csv = read_table(data_dir / "daisy" / "heating_system.csv", time="t", input="u", output="y")
    assert len(dat) == len(csv) == 801
    pd.testing.assert_frame_equal(dat, csv)
    assert dat["t_s"].iloc[-1] == 1600.0


def test_missing_column_lists_the_columns(data_dir):
    path = data_dir / "tclab" / "initial_models.csv"
    listing = "'Time', 'H1', 'H2', 'T1', 'T2'"
    with pytest.raises(
        TopicNotFoundError,
        match=re.escape(f"{path}: no output column 'T9' (columns: {listing})"),
    ):
        read_table(path, time="Time", input="H1", output="T9")


def test_nan_rows_are_kept_and_text_is_rejected(tmp_path):
    path = tmp_path / "gaps.csv"
    path.write_text("t,u,y\n0,1,2\n1,1,\n2,1,nan\n3,1,4\n")
    table = read_table(path, time="t", input="u", output="y")
    assert len(table) == 4
    assert table["y"].isna().tolist() == [False, True, True, False]
    path.write_text("t,u,y\n0,1,2\n1,1,abc\n")
    with pytest.raises(
        SchemaMismatchError,
        match=re.escape(f"{path}: column 'y', data row 2: 'abc' is not a number"),
    ):
        read_table(path, time="t", input="u", output="y")


def test_other_formats(tmp_path):
    frame = pd.DataFrame({"time": [0.0, 1.0, 2.0], "in": [0, 1, 1], "out": [0.0, 0.5, 0.8]})
    frame.to_json(tmp_path / "t.json", orient="records")
    frame.to_csv(tmp_path / "t.tsv", sep="\t", index=False)
    for name in ("t.json", "t.tsv"):
        table = read_table(tmp_path / name, time="time", input="in", output="out")
        np.testing.assert_array_equal(table.to_numpy(), frame.to_numpy(dtype=float))


def test_bad_files(tmp_path, data_dir):
    with pytest.raises(LogReadError, match=re.escape(f"{tmp_path / 'no.csv'}: no such file")):
        read_table(tmp_path / "no.csv", time="t", input="u", output="y")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(LogReadError, match="empty file"):
        read_table(empty, time="t", input="u", output="y")
    header_only = tmp_path / "header.csv"
    header_only.write_text("t,u,y\n")
    with pytest.raises(LogReadError, match="no data rows"):
        read_table(header_only, time="t", input="u", output="y")
    with pytest.raises(LogReadError, match="is a directory"):
        read_table(tmp_path, time="t", input="u", output="y")
    with pytest.raises(LogReadError, match="cannot parse as a table"):
        read_table(data_dir / "ros2" / "cmd_vel_only.mcap", time="t", input="u", output="y")
    with pytest.raises(IdentError, match="heating_system.txt"):  # prose, not a table
        read_table(data_dir / "daisy" / "heating_system.txt", time="0", input="1", output="2")
    parquet = tmp_path / "t.parquet"
    parquet.write_bytes(b"PAR1 not really")
    with pytest.raises(LogReadError, match=re.escape(str(parquet))):
        read_table(parquet, time="t", input="u", output="y")


# --------------------------------------------------------------------------- tables as people have them

FRAME = pd.DataFrame(
    {"t": [0.0, 0.5, 1.0, 1.5], "u": [0.0, 2.5, 2.5, 2.5], "y": [1.25, 1.5, 2.0, 2.75]}
)


def as_table(frame):
    return frame.to_numpy(dtype=float)


@pytest.mark.parametrize(
    ("suffix", "sep", "decimal", "notes"),
    [
        (".csv", ";", ",", ["semicolon-separated table (detected)", "decimal comma (detected)"]),
        (".csv", "\t", ".", ["tab-separated table (detected)"]),
        (".csv", "|", ".", ["pipe-separated table (detected)"]),
        (".txt", " ", ".", ["whitespace-separated table (detected)"]),
        (".csv", ",", ".", []),
    ],
)
def test_separator_and_decimal_are_detected(tmp_path, suffix, sep, decimal, notes):
    path = tmp_path / f"t{suffix}"
    FRAME.to_csv(path, sep=sep, decimal=decimal, index=False)
    table = read_table(path, time="t", input="u", output="y")
    np.testing.assert_array_equal(table.to_numpy(), as_table(FRAME))
    assert table.attrs["notes"] == notes


def test_separator_and_decimal_given(tmp_path):
    path = tmp_path / "t.csv"
    # one column only: nothing to detect a separator from, and 1,25 reads as 1.25 only
    # when told; the same file with the wrong decimal mark is a clear error
    path.write_text("y\n1,25\n1,5\n2\n")
    table = read_table(path, time="y", input=None, output="y", sep=";", decimal=",")
    np.testing.assert_array_equal(table["y"], [1.25, 1.5, 2.0])
    path.write_text("t;u;y\n0;0;1,25\n1;1;2,5\n")
    for sep in (";", "semicolon"):
        table = read_table(path, time="t", input="u", output="y", sep=sep, decimal=",")
        np.testing.assert_array_equal(table["y"], [1.25, 2.5])
    with pytest.raises(SchemaMismatchError, match=r"'1,25' is not a number"):
        read_table(path, time="t", input="u", output="y", decimal=".")
    with pytest.raises(TopicNotFoundError, match=re.escape("(columns: 't;u;y')")):
        read_table(path, time="t", input="u", output="y", sep=",")
    with pytest.raises(ConfigError, match="--decimal must be one character"):
        read_table(path, time="t", input="u", output="y", decimal=",,")


def test_units_from_headers(tmp_path):
    path = tmp_path / "tclab.csv"
    path.write_text("Time (s),H1 (%),T1 [degC],plain\n0,0,20.5,1\n1,50,20.75,2\n")
    table = read_table(path, time="Time", input="H1", output="T1")
    np.testing.assert_array_equal(table.to_numpy(), [[0, 0, 20.5], [1, 50, 20.75]])
    assert table.attrs["units"] == {"t_s": "s", "u": "%", "y": "degC"}
    assert table.attrs["columns"] == {"t_s": "Time (s)", "u": "H1 (%)", "y": "T1 [degC]"}
    assert table.attrs["notes"] == [
        "units from the headers: 'Time (s)' in s, 'H1 (%)' in %, 'T1 [degC]' in degC"
    ]
    # the whole header works too; a column without a unit has ""
    table = read_table(path, time="Time (s)", input="plain", output="T1 [degC]")
    assert table.attrs["units"] == {"t_s": "s", "u": "", "y": "degC"}
    with pytest.raises(TopicNotFoundError, match=re.escape("'T1 [degC]'")):
        read_table(path, time="Time", input="H1", output="T2")


def test_iso_time_strings_become_seconds(tmp_path):
    path = tmp_path / "iso.csv"
    path.write_text(
        "when,u,y\n"
        "2026-03-29T00:59:59+00:00,0,1\n"
        "2026-03-29T03:00:00+02:00,1,2\n"  # the same instant +1 s, after a DST change
        "2026-03-29T01:00:02Z,1,3\n"
    )
    table = read_table(path, time="when", input="u", output="y")
    np.testing.assert_array_equal(table["t_s"], [0.0, 1.0, 3.0])
    assert table.attrs["units"]["t_s"] == "s"
    assert table.attrs["notes"] == [
        "time column 'when': date-times converted to seconds from 2026-03-29 00:59:59+00:00"
    ]
    path.write_text("when,u,y\n2026-01-01 12:00:00,0,1\n2026-01-01 12:00:00.25,1,2\n,1,3\n")
    table = read_table(path, time="when", input="u", output="y")
    np.testing.assert_array_equal(table["t_s"][:2], [0.0, 0.25])
    assert np.isnan(table["t_s"][2])  # kept; the fit stage reports it
    path.write_text("when,u,y\n2026-01-01 12:00:00,0,1\nlunch,1,2\n")
    with pytest.raises(
        SchemaMismatchError,
        match=re.escape(
            f"{path}: time column 'when', data row 2: 'lunch' is neither a number nor an "
            "ISO date-time"
        ),
    ):
        read_table(path, time="when", input="u", output="y")


def test_parquet_without_pyarrow_is_one_line(tmp_path, monkeypatch):
    path = tmp_path / "t.parquet"
    path.write_bytes(b"PAR1 whatever")
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    for name in ("t.parquet", "t.feather"):
        (tmp_path / name).write_bytes(b"PAR1 whatever")
        kind = "Parquet" if name.endswith("parquet") else "Feather"
        with pytest.raises(LogReadError) as info:
            read_table(tmp_path / name, time="t", input="u", output="y")
        assert str(info.value) == (
            f"{tmp_path / name}: reading {kind} needs pyarrow: pip install 'ident-sysid[parquet]' "
            "(pyarrow)"
        )


def test_parquet_with_zoned_datetimes(tmp_path):
    pytest.importorskip("pyarrow")  # the test extra installs it: this runs in the suite
    when = pd.date_range("2026-10-25 00:30", periods=4, freq="30min", tz="Europe/Berlin")
    frame = pd.DataFrame({"when": when, "u [V]": [0.0, 1.0, 1.0, 1.0], "y": [0, 0.5, 0.75, 0.9]})
    path = tmp_path / "t.parquet"
    frame.to_parquet(path)
    table = read_table(path, time="when", input="u", output="y")
    np.testing.assert_array_equal(table["t_s"], [0.0, 1800.0, 3600.0, 5400.0])
    np.testing.assert_array_equal(table["u"], frame["u [V]"])
    assert table.attrs["units"] == {"t_s": "s", "u": "V", "y": ""}
    naive = frame.assign(when=when.tz_localize(None))
    naive.to_feather(tmp_path / "t.feather")
    table = read_table(tmp_path / "t.feather", time="when", input="u", output="y")
    np.testing.assert_array_equal(table["t_s"], [0.0, 1800.0, 3600.0, 5400.0])
