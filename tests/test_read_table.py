"""read.read_table: generic input/output tables (CSV and what pandas reads)."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from ident.errors import IdentError, LogReadError, SchemaMismatchError, TopicNotFoundError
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
