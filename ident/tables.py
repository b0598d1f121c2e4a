"""Read a generic input/output table (SPEC section 4, last paragraph): CSV or anything
pandas reads, for the first-order-plus-dead-time model of any process."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from ident.errors import LogReadError, SchemaMismatchError, TopicNotFoundError

__all__ = ["read_table"]


def _read_any(path: str, suffix: str) -> pd.DataFrame:
    if suffix in (".parquet", ".pq"):
        return pd.read_parquet(path)
    if suffix in (".feather",):
        return pd.read_feather(path)
    if suffix in (".json", ".jsonl", ".ndjson"):
        return pd.read_json(path, lines=suffix != ".json")
    if suffix in (".xlsx", ".xls", ".xlsm", ".ods"):
        return pd.read_excel(path)
    if suffix in (".tsv", ".tab"):
        sep = "\t"
    elif suffix in (".txt", ".dat"):
        sep = r"\s+"
    else:
        sep = ","
    frame = pd.read_csv(path, sep=sep)
    # a table without a header row: its first row became the column names
    if len(frame.columns) and all(_is_number(c) for c in frame.columns):
        frame = pd.read_csv(path, sep=sep, header=None)
        frame.columns = [str(c) for c in frame.columns]
    return frame


def _is_number(text: object) -> bool:
    try:
        float(str(text))
    except ValueError:
        return False
    return True


def read_table(path: str | os.PathLike, *, time: str, input: str, output: str) -> pd.DataFrame:
    """Read a generic input/output table (SPEC section 4, last paragraph).

    Parameters
    ----------
    path : str or PathLike
        CSV (or TSV; whitespace-separated ``.txt`` / ``.dat``; ``.json``,
        ``.parquet``, ``.feather``, Excel, by extension). A file without a header row
        has columns named ``"0"``, ``"1"``, ...
    time : str
        Name of the time column, s.
    input : str
        Name of the input column u (any unit).
    output : str
        Name of the output column y (any unit).

    Returns
    -------
    pandas.DataFrame
        Columns ``t_s``, ``u``, ``y`` (float), in file order. Rows with NaN are kept
        (the fit stage reports them).

    Raises
    ------
    LogReadError
        The file is missing, empty or cannot be parsed.
    TopicNotFoundError
        A named column is absent (the message lists the columns there are).
    SchemaMismatchError
        A named column holds something that is not a number (row and value named).
    """
    path = os.fspath(path)
    p = Path(path)
    if not p.exists():
        raise LogReadError(f"{path}: no such file")
    if p.is_dir():
        raise LogReadError(f"{path}: is a directory, not a file")
    if p.stat().st_size == 0:
        raise LogReadError(f"{path}: empty file")
    try:
        frame = _read_any(path, p.suffix.lower())
    except pd.errors.EmptyDataError as exc:
        raise LogReadError(f"{path}: empty file (no columns)") from exc
    except ImportError as exc:
        raise LogReadError(f"{path}: cannot read {p.suffix} files ({exc})") from exc
    except (OSError, ValueError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise LogReadError(f"{path}: cannot parse as a table ({reason})") from exc
    except Exception as exc:  # pandas' readers raise many things; none may escape raw
        raise LogReadError(
            f"{path}: cannot parse as a table ({type(exc).__name__}: {exc})"
        ) from exc
    frame.columns = [str(c).strip() for c in frame.columns]
    out = {}
    for role, name, key in (("time", time, "t_s"), ("input", input, "u"), ("output", output, "y")):
        if name not in frame.columns:
            listing = ", ".join(repr(c) for c in frame.columns)
            raise TopicNotFoundError(f"{path}: no {role} column {name!r} (columns: {listing})")
        column = frame[name]
        values = pd.to_numeric(column, errors="coerce")
        bad = values.isna() & column.notna()
        if bad.any():
            i = int(np.argmax(bad.to_numpy()))
            raise SchemaMismatchError(
                f"{path}: column {name!r}, data row {i + 1}: {column.iloc[i]!r} is not a number"
            )
        out[key] = values.to_numpy(dtype=float)
    if not len(frame):
        raise LogReadError(f"{path}: no data rows")
    return pd.DataFrame(out)
