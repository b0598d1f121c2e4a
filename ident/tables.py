"""Read a generic input/output table (docs/tables.md): CSV or anything
pandas reads, for the first-order-plus-dead-time model of any process.

Tables as people have them: the separator (comma, semicolon, tab, ``|``, whitespace)
and the decimal mark (point or comma) are detected unless given; a time column of
date-times (ISO strings, pandas datetimes, with or without a time zone) becomes float
seconds from the first sample; a unit in a header (``T1 [degC]``, ``H1 (%)``) is taken
off the name (the column is addressed as ``T1``) and reported. Parquet and Feather
need pyarrow (the ``parquet`` extra).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pandas as pd

from ident._dist import install_hint
from ident.errors import ConfigError, LogReadError, SchemaMismatchError, TopicNotFoundError

__all__ = [
    "TABLE_SUFFIXES",
    "is_table_path",
    "output_only_tables",
    "read_table",
    "require_columns",
    "table_columns",
]

#: File name endings read as tables (anything else is taken for an MCAP log).
TABLE_SUFFIXES = (
    ".csv", ".tsv", ".tab", ".txt", ".dat", ".json", ".jsonl", ".ndjson",
    ".parquet", ".pq", ".feather", ".xlsx", ".xls", ".xlsm", ".ods",
)  # fmt: skip
_TEXT_SUFFIXES = (".csv", ".tsv", ".tab", ".txt", ".dat")
_SEPARATORS = ("\t", ";", ",", "|", r"\s+")  # preference order when several fit
_SEP_NAMES = {"\t": "tab", ";": "semicolon", ",": "comma", "|": "pipe", r"\s+": "whitespace"}
_SEP_ALIASES = {"tab": "\t", "\\t": "\t", "semicolon": ";", "comma": ",", "pipe": "|",
                "whitespace": r"\s+", "space": r"\s+", " ": r"\s+"}  # fmt: skip
_DECIMAL_COMMA = re.compile(r"^[+-]?\d+,\d+(?:[eE][+-]?\d+)?$")
_DECIMAL_POINT = re.compile(r"^[+-]?\d*\.\d+(?:[eE][+-]?\d+)?$")
_UNIT = re.compile(r"^(?P<name>.*?\S)\s*(?:\[(?P<u1>[^\[\]]*)\]|\((?P<u2>[^()]*)\))$")
_SNIFF_BYTES = 1 << 16
_PARQUET_HINT = f"{install_hint('parquet')} (pyarrow)"


def is_table_path(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a table by its ending (``.csv``, ``.parquet``, ...)."""
    return Path(os.fspath(path)).suffix.lower() in TABLE_SUFFIXES


def _sniff(path: str, sep: str | None, decimal: str | None) -> tuple[str, str, list[str]]:
    """Separator and decimal mark of a text table, from its first lines."""
    notes: list[str] = []
    with open(path, "rb") as fh:
        head = fh.read(_SNIFF_BYTES)
    text = head.decode("utf-8", errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if len(head) == _SNIFF_BYTES and len(lines) > 1:
        lines = lines[:-1]  # the last line may be cut
    lines = lines[:50]
    if sep is None:
        sep = ","
        for cand in _SEPARATORS:
            counts = {len(_split(ln, cand)) for ln in lines}
            if len(counts) == 1 and counts.pop() > 1:
                sep = cand
                break
        if sep != ",":
            notes.append(f"{_SEP_NAMES[sep]}-separated table (detected)")
    if decimal is None:
        decimal = "."
        if sep != ",":
            fields = [f.strip().strip('"') for ln in lines[1:] for f in _split(ln, sep)]
            if any(_DECIMAL_COMMA.match(f) for f in fields) and not any(
                _DECIMAL_POINT.match(f) for f in fields
            ):
                decimal = ","
                notes.append("decimal comma (detected)")
    return sep, decimal, notes


def _split(line: str, sep: str) -> list[str]:
    return line.split() if sep == r"\s+" else line.split(sep)


def _read_any(
    path: str, suffix: str, sep: str | None, decimal: str | None
) -> tuple[pd.DataFrame, list[str]]:
    if suffix in (".parquet", ".pq", ".feather"):
        try:
            import pyarrow  # noqa: F401  (pandas' engine for both formats)
        except ImportError as exc:
            kind = "Feather" if suffix == ".feather" else "Parquet"
            raise LogReadError(f"{path}: reading {kind} needs pyarrow: {_PARQUET_HINT}") from exc
        reader = pd.read_feather if suffix == ".feather" else pd.read_parquet
        return reader(path), []
    if suffix in (".json", ".jsonl", ".ndjson"):
        return pd.read_json(path, lines=suffix != ".json"), []
    if suffix in (".xlsx", ".xls", ".xlsm", ".ods"):
        return pd.read_excel(path), []
    if sep is None and suffix in (".tsv", ".tab"):
        sep = "\t"
    sep, decimal, notes = _sniff(path, sep, decimal)
    kwargs = dict(sep=sep, decimal=decimal, comment="#")
    frame = pd.read_csv(path, **kwargs)
    # a table without a header row: its first row became the column names
    if len(frame.columns) and all(_is_number(c, decimal) for c in frame.columns):
        frame = pd.read_csv(path, header=None, **kwargs)
        frame.columns = [str(c) for c in frame.columns]
    return frame, notes


def _is_number(text: object, decimal: str = ".") -> bool:
    try:
        float(str(text).replace(decimal, ".") if decimal != "." else str(text))
    except ValueError:
        return False
    return True


def _normalise_sep(sep: str | None) -> str | None:
    if sep is None:
        return None
    sep = _SEP_ALIASES.get(sep.lower() if len(sep) > 1 else sep, sep)
    if not sep:
        raise ConfigError("--sep must not be empty")
    return sep


def _load(path: str | os.PathLike, sep: str | None, decimal: str | None):
    path = os.fspath(path)
    p = Path(path)
    if not p.exists():
        raise LogReadError(f"{path}: no such file")
    if p.is_dir():
        raise LogReadError(f"{path}: is a directory, not a file")
    if p.stat().st_size == 0:
        raise LogReadError(f"{path}: empty file")
    if decimal is not None and len(decimal) != 1:
        raise ConfigError(f"--decimal must be one character, got {decimal!r}")
    try:
        frame, notes = _read_any(path, p.suffix.lower(), _normalise_sep(sep), decimal)
    except (LogReadError, ConfigError):
        raise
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
    return path, frame, notes


def _units(columns: list[str]) -> dict[str, tuple[str, str]]:
    """Map each way of naming a column (whole header, bare name) to (header, unit)."""
    names: dict[str, tuple[str, str]] = {c: (c, "") for c in columns}
    bare_seen: dict[str, list[str]] = {}
    for c in columns:
        m = _UNIT.match(c)
        if m:
            unit = (m["u1"] if m["u1"] is not None else m["u2"]).strip()
            names[c] = (c, unit)
            bare_seen.setdefault(m["name"], []).append(c)
    for bare, headers in bare_seen.items():
        if bare not in names and len(headers) == 1:
            names[bare] = names[headers[0]]
    return names


def table_columns(
    path: str | os.PathLike, *, sep: str | None = None, decimal: str | None = None
) -> list[str]:
    """The column names of a table as it would be read (units stripped: ``T1 [degC]``
    is listed as ``T1 [degC]``, addressed as ``T1``)."""
    return list(_load(path, sep, decimal)[1].columns)


def _time_seconds(path: str, name: str, column: pd.Series, notes: list[str]) -> np.ndarray:
    """Float seconds: numbers as they are, date-times from the first sample."""
    if pd.api.types.is_datetime64_any_dtype(column):
        stamps = column
    else:
        values = pd.to_numeric(column, errors="coerce")
        bad = values.isna() & column.notna()
        if not bad.any():
            return values.to_numpy(dtype=float)
        if pd.api.types.is_numeric_dtype(column):  # pragma: no cover - numbers coerce
            return values.to_numpy(dtype=float)
        try:
            stamps = pd.to_datetime(column, format="ISO8601", utc=True)
        except (ValueError, TypeError):
            parsed = pd.to_datetime(column, format="ISO8601", utc=True, errors="coerce")
            not_time = (bad & parsed.isna()).to_numpy()
            i = int(np.argmax(not_time)) if not_time.any() else int(np.argmax(bad.to_numpy()))
            raise SchemaMismatchError(
                f"{path}: time column {name!r}, data row {i + 1}: {column.iloc[i]!r} is "
                "neither a number nor an ISO date-time"
            ) from None
    valid = stamps.notna().to_numpy()
    if not valid.any():
        raise SchemaMismatchError(f"{path}: time column {name!r} holds no date-time")
    first = stamps[valid].iloc[0]
    seconds = (stamps - first).dt.total_seconds().to_numpy(dtype=float)
    notes.append(f"time column {name!r}: date-times converted to seconds from {first}")
    return seconds


def read_table(
    path: str | os.PathLike,
    *,
    time: str,
    input: str | None,  # noqa: A002 - the column's role
    output: str,
    sep: str | None = None,
    decimal: str | None = None,
) -> pd.DataFrame:
    """Read a generic input/output table (docs/tables.md).

    Parameters
    ----------
    path : str or PathLike
        CSV (any separator; a headerless file has columns ``"0"``, ``"1"``, ...),
        TSV, whitespace-separated ``.txt`` / ``.dat``, ``.json``, ``.parquet``,
        ``.feather`` (these two need pyarrow), Excel, by extension.
    time : str
        Name of the time column: seconds, or date-times (converted to s from the
        first sample).
    input : str or None
        Name of the input column u (any unit); None for an output-only table.
    output : str
        Name of the output column y (any unit).
    sep : str, optional
        Field separator of a text table (``","``, ``";"``, ``"tab"``,
        ``"whitespace"``, ...); detected when not given.
    decimal : str, optional
        Decimal mark (``"."`` or ``","``); detected when not given.

    Returns
    -------
    pandas.DataFrame
        Columns ``t_s``, ``u`` (unless ``input`` is None), ``y`` (float), in file
        order. Rows with NaN are kept (the fit stage reports them).
        ``frame.attrs["units"]`` maps ``t_s``/``u``/``y`` to the unit in the header
        (``""`` if none; ``"s"`` for converted date-times), ``frame.attrs["columns"]``
        to the headers read, and ``frame.attrs["notes"]`` lists what reading did
        (detected separator, decimal comma, date-times converted).

    Raises
    ------
    LogReadError
        The file is missing, empty or cannot be parsed (or Parquet without pyarrow).
    TopicNotFoundError
        A named column is absent (the message lists the columns there are).
    SchemaMismatchError
        A named column holds something that is not a number (row and value named).
    ConfigError
        An unusable ``sep`` or ``decimal``.
    """
    path, frame, notes = _load(path, sep, decimal)
    names = _units(list(frame.columns))
    out: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    headers: dict[str, str] = {}
    from_header: dict[str, str] = {}
    roles = (("time", time, "t_s"), ("input", input, "u"), ("output", output, "y"))
    for role, name, key in roles:
        if name is None and role == "input":
            continue
        if name not in names:
            listing = ", ".join(repr(c) for c in frame.columns)
            raise TopicNotFoundError(f"{path}: no {role} column {name!r} (columns: {listing})")
        header, unit = names[name]
        if unit:
            from_header[header] = unit
        column = frame[header]
        if role == "time":
            converted = len(notes)
            out[key] = _time_seconds(path, name, column, notes)
            unit = "s" if len(notes) > converted else unit
        else:
            values = pd.to_numeric(column, errors="coerce")
            bad = values.isna() & column.notna()
            if bad.any():
                i = int(np.argmax(bad.to_numpy()))
                raise SchemaMismatchError(
                    f"{path}: column {name!r}, data row {i + 1}: {column.iloc[i]!r} is not a number"
                )
            out[key] = values.to_numpy(dtype=float)
        units[key] = unit
        headers[key] = header
    if not len(frame):
        raise LogReadError(f"{path}: no data rows")
    if from_header:
        shown = ", ".join(f"{h!r} in {u}" for h, u in from_header.items())
        notes.append(f"units from the headers: {shown}")
    table = pd.DataFrame(out)
    table.attrs.update(units=units, columns=headers, notes=notes)
    return table


def require_columns(
    path: str | os.PathLike,
    *,
    time: str | None,
    output: str | None,
    sep: str | None = None,
    decimal: str | None = None,
) -> None:
    """Raise a ConfigError naming the flags a table needs and its columns.

    Raises
    ------
    ConfigError
        ``time`` or ``output`` is missing (the message lists the table's columns, or
        the reason it cannot be read).
    """
    if time and output:
        return
    try:
        listing = ", ".join(repr(c) for c in table_columns(path, sep=sep, decimal=decimal))
        listing = f"columns: {listing}"
    except (LogReadError, ConfigError) as exc:
        listing = str(exc).removeprefix(f"{os.fspath(path)}: ")
    raise ConfigError(
        f"{os.fspath(path)}: a table needs --time-col and --output-col, and --input-col "
        f"for an input/output fit ({listing})"
    )


def output_only_tables(frame: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """States, commands and modules of an output-only table (a speed trace).

    The output is taken for the speed along x, m/s in the ship model's terms; there
    are no commands, so the pipeline segments it blindly.

    Parameters
    ----------
    frame : DataFrame
        :func:`read_table`'s result without an input (columns ``t_s, y``).

    Returns
    -------
    states, commands, modules : DataFrame
        As :class:`ident.read.EntityLog` holds them.
    """
    from ident.logdata import _COMMAND_COLUMNS, _MODULE_COLUMNS, _empty

    n = len(frame)
    nan = np.full(n, np.nan)
    states = pd.DataFrame(
        {
            "t_s": frame["t_s"].to_numpy(dtype=float),
            "vx": frame["y"].to_numpy(dtype=float),
            "vy": np.zeros(n),
            "vz": np.zeros(n),
            "x": nan,
            "y": nan.copy(),
            "z": nan.copy(),
        }
    )
    return states, _empty(_COMMAND_COLUMNS), _empty(_MODULE_COLUMNS)
