"""Read MCAP logs (docs/log-format.md) and generic tables into columnar data.

Three levels, each built on the one before:

- :func:`read_messages` -- every message of any MCAP file as columnar arrays, in
  log-time order. Chunked or not, zstd / lz4 / uncompressed, any index layout; CRCs
  checked; a file cut short yields every complete message and a
  :class:`~ident.errors.DataLossWarning`; a corrupt chunk is named (offset, topics)
  and, with ``skip_corrupt=True``, skipped.
- :func:`read_log` -- an ident log as one table per entity (states, commands,
  module events, declared attributes), times in float seconds from the first message.
- :func:`inspect` -- what ``ident info`` prints: topics with message counts, entities
  with sample counts and time spans. Works on any MCAP file (ROS 2, Foxglove, ...).

:func:`read_table` reads a generic input/output table (CSV or anything pandas reads).

The reader is layered in modules, lowest first: :mod:`ident.mcaprecords` (one
record: layout, parsers, bounded decompression), :mod:`ident.mcapfile` (the walk over
a file: chunks, CRCs, cut-file recovery, corruption reports; why ident walks the
records itself instead of using ``mcap.reader`` is measured there),
:mod:`ident.logdata` (the tables' types), :mod:`ident.columns` (the streaming
columnar path of :func:`read_log`), this module (the general path and the entry
points) and :mod:`ident.tables` (:func:`read_table`). Every public name is importable
from here.

Notes
-----
:func:`read_log` streams: the file is memory-mapped, each chunk is decompressed,
checked and decoded (msgspec, into numpy columns) before the next, so memory holds
the output columns, a chunk and a batch of payloads, not the file. Where its strict
decoder refuses a payload (non-standard ``NaN``, a wrong type, a missing field) the
general path reads the file instead -- every payload through Python's ``json`` --
which gives the same tables and names the bad message; both paths give identical
results wherever the streaming one finishes (``tests/test_columns.py``).
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pandas as pd

from ident.columns import Fallback, log_from_columns, stream_columns
from ident.errors import SchemaMismatchError
from ident.logdata import (
    _ATTRIBUTE_FIELDS,
    _COMMAND_COLUMNS,
    _IDENT_TOPICS,
    _MODULE_COLUMNS,
    _STATE_COLUMNS,
    EntityInfo,
    EntityLog,
    Log,
    LogInfo,
    _channel_notes,
    _empty,
    _unit_rows,
    require_topic,
)
from ident.logformat import ATTRIBUTES_TOPIC, COMMAND_TOPIC, MODULE_TOPIC, STATE_TOPIC
from ident.mcapfile import read_messages
from ident.mcaprecords import ChannelInfo, Messages, TopicInfo, topic_infos, topic_infos_of
from ident.tables import read_table

__all__ = [
    "ChannelInfo",
    "EntityInfo",
    "EntityLog",
    "Log",
    "LogInfo",
    "Messages",
    "TopicInfo",
    "inspect",
    "read_log",
    "read_messages",
    "read_table",
    "require_topic",
    "topic_infos",
]

_log_from_columns = log_from_columns  # the fast assembly, for tests and benchmarks


# --------------------------------------------------------------------------- the general path
class _Topic:
    """The decoded messages of one ident topic, and where to point when one is wrong."""

    def __init__(self, path: str, topic: str, messages: Messages, rows: np.ndarray) -> None:
        self.path = path
        self.topic = topic
        self.rows = rows  # indices into messages, in log-time order
        self.log_time = messages.log_time_ns[rows]
        self.sequence = messages.sequence[rows]
        payloads = [messages.data[i] for i in rows.tolist()]
        self.objs, self.blob = self._decode(payloads)
        # JSON true/false anywhere means numeric columns must be checked for booleans
        self.has_bools = b"true" in self.blob or b"false" in self.blob

    def where(self, i: int) -> str:
        return (
            f"{self.path}: {self.topic} message {i} "
            f"(log_time {int(self.log_time[i])} ns, sequence {int(self.sequence[i])})"
        )

    def fail(self, i: int, what: str) -> SchemaMismatchError:
        return SchemaMismatchError(f"{self.where(i)}: {what}")

    def _decode(self, payloads: list[bytes]) -> tuple[list[dict], bytes]:
        blob = b"[" + b",".join(payloads) + b"]"
        try:
            objs = json.loads(blob)
            if len(objs) == len(payloads) and all(type(o) is dict for o in objs):
                return objs, blob
        except (ValueError, RecursionError):
            pass
        # locate the bad message
        objs = []
        for i, payload in enumerate(payloads):
            try:
                obj = json.loads(payload)
            except (ValueError, RecursionError) as exc:
                raise self.fail(i, f"not valid JSON ({exc})") from exc
            if type(obj) is not dict:
                raise self.fail(i, f"not a JSON object ({type(obj).__name__})")
            objs.append(obj)
        return objs, blob

    # -- columns
    def values(self, name: str) -> list:
        return [o.get(name) for o in self.objs]

    def groups(self) -> dict[str, np.ndarray]:
        """Rows of each entity, in order of first appearance (time order kept within)."""
        values = self.values("entity")
        if not values:
            return {}
        if not set(map(type, values)) <= {str, int}:
            for i, v in enumerate(values):
                if v is None:
                    raise self.fail(i, "lacks the required field 'entity'")
                if type(v) not in (str, int):
                    raise self.fail(i, f"'entity' must be a string or an integer, not {_short(v)}")
        codes, uniques = pd.factorize(np.array(values, dtype=object))
        names = [u if type(u) is str else str(u) for u in uniques.tolist()]
        if len(set(names)) < len(names):  # 7 and "7" are one entity
            merged, names = pd.factorize(np.array(names, dtype=object))
            codes, names = merged[codes], names.tolist()
        order = np.argsort(codes, kind="stable")
        bounds = np.cumsum(np.bincount(codes, minlength=len(names)))
        return {
            name: order[(bounds[k - 1] if k else 0) : bounds[k]] for k, name in enumerate(names)
        }

    def vectors(self, name: str, required: bool) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) float array (NaN where absent) and the presence mask."""
        values = self.values(name)
        n = len(values)
        present = [v for v in values if v is not None]
        out = np.full((n, 3), np.nan)
        if len(present) == n:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.fromiter((v is not None for v in values), dtype=bool, count=n)
            if required:
                raise self.fail(int(np.argmin(mask)), f"lacks the required field {name!r}")
        if not present:
            return out, mask
        arr = None
        try:
            arr = np.array(present)
        except (ValueError, TypeError, OverflowError):
            pass
        if (
            arr is None
            or arr.ndim != 2
            or arr.shape[1] != 3
            or arr.dtype.kind not in "iuf"
            or (self.has_bools and any(type(x) is bool for v in present for x in v))
        ):
            rows = []
            for i, v in enumerate(values):
                if v is None:
                    continue
                if (
                    type(v) is not list
                    or len(v) != 3
                    or not all(type(x) in (int, float) for x in v)
                ):
                    raise self.fail(i, f"{name!r} is not 3 numbers: {_short(v)}")
                rows.append([_float(x) for x in v])
            arr = np.array(rows, dtype=float)
        out[mask] = arr
        return out, mask

    def numbers(self, name: str, required: bool) -> np.ndarray:
        values = self.values(name)
        arr = None
        try:
            arr = np.array(values)
        except (ValueError, TypeError, OverflowError):
            pass
        if (
            arr is not None
            and arr.ndim == 1
            and arr.dtype.kind in "iuf"
            and not (self.has_bools and any(type(v) is bool for v in values))
        ):
            return arr.astype(float)
        out = np.empty(len(values))
        for i, v in enumerate(values):
            if v is None:
                if required:
                    raise self.fail(i, f"lacks the required field {name!r}")
                out[i] = np.nan
            elif type(v) in (int, float):
                out[i] = _float(v)
            else:
                raise self.fail(i, f"{name!r} is not a number: {_short(v)}")
        return out

    def strings(self, name: str, required: bool) -> list:
        values = self.values(name)
        if all(type(v) is str for v in values):
            return values
        for i, v in enumerate(values):
            if v is None and required:
                raise self.fail(i, f"lacks the required field {name!r}")
            if v is not None and type(v) is not str:
                raise self.fail(i, f"{name!r} is not a string: {_short(v)}")
        return values

    def ticks(self) -> np.ndarray | None:
        """The optional server tick number (format 1.1) as floats, NaN where absent;
        None when no message has one. A tick that is not a non-negative integer is
        bad input (SchemaMismatchError naming the message)."""
        values = self.values("tick")
        if all(v is None for v in values):
            return None
        out = np.full(len(values), np.nan)
        for i, v in enumerate(values):
            if v is None:
                continue
            if type(v) is not int or v < 0 or v > _MAX_TICK:
                raise self.fail(i, f"'tick' is not a non-negative integer: {_short(v)}")
            out[i] = float(v)
        return out

    def booleans(self, name: str) -> np.ndarray:
        values = self.values(name)
        if not all(type(v) is bool for v in values):
            for i, v in enumerate(values):
                if v is None:
                    raise self.fail(i, f"lacks the required field {name!r}")
                if type(v) is not bool:
                    raise self.fail(i, f"{name!r} is not true or false: {_short(v)}")
        return np.array(values, dtype=bool)


#: largest tick number read exactly as a float (2**53)
_MAX_TICK = 1 << 53


def _float(x: int | float) -> float:
    """A JSON number as a float; an integer beyond the float range becomes +-inf, as
    the same number written with an exponent (``1e400``) does."""
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _short(value: object) -> str:
    text = json.dumps(value) if not isinstance(value, bytes) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _log_from_messages(messages: Messages) -> Log:
    path = messages.path
    topics = topic_infos(messages)
    notes = list(messages.warnings)
    t0 = messages.log_time_ns[0] if len(messages) else np.uint64(0)
    t_all = (messages.log_time_ns - t0).astype(np.float64) / 1e9

    by_topic: dict[str, list[ChannelInfo]] = {}
    for info in messages.channels:
        by_topic.setdefault(info.topic, []).append(info)
    decoded: dict[str, _Topic] = {}
    for topic in _IDENT_TOPICS:
        infos = by_topic.get(topic)
        if not infos:
            continue
        notes += _channel_notes(path, topic, infos)
        ids = [info.id for info in infos]
        rows = np.flatnonzero(np.isin(messages.channel_id, ids))
        if len(rows):
            decoded[topic] = _Topic(path, topic, messages, rows)

    tables: dict[str, dict] = {}
    first_row: dict[str, int] = {}

    def groups_of(topic: _Topic) -> dict[str, np.ndarray]:
        groups = topic.groups()
        for name, rows in groups.items():
            row = int(topic.rows[rows[0]])
            if row < first_row.get(name, row + 1):
                first_row[name] = row
            tables.setdefault(name, {})
        return groups

    if STATE_TOPIC in decoded:
        d = decoded[STATE_TOPIC]
        groups = groups_of(d)
        vel, vmask = d.vectors("velocity", required=False)
        pos, pmask = d.vectors("position", required=False)
        neither = ~(vmask | pmask)
        if neither.any():
            raise d.fail(int(np.argmax(neither)), "has neither 'velocity' nor 'position'")
        tick = d.ticks()
        t = t_all[d.rows]
        for name, rows in groups.items():
            columns = {
                "t_s": t[rows],
                "vx": vel[rows, 0],
                "vy": vel[rows, 1],
                "vz": vel[rows, 2],
                "x": pos[rows, 0],
                "y": pos[rows, 1],
                "z": pos[rows, 2],
            }
            if tick is not None:
                columns["tick"] = tick[rows]
            tables[name]["states"] = pd.DataFrame(columns)
    if COMMAND_TOPIC in decoded:
        d = decoded[COMMAND_TOPIC]
        groups = groups_of(d)
        direction, _ = d.vectors("direction", required=True)
        fraction = d.numbers("speed_fraction", required=True)
        mode = np.array(d.strings("mode", required=False), dtype=object)
        unit = _unit_rows(direction)
        t = t_all[d.rows]
        for name, rows in groups.items():
            tables[name]["commands"] = pd.DataFrame(
                {
                    "t_s": t[rows],
                    "dx": unit[rows, 0],
                    "dy": unit[rows, 1],
                    "dz": unit[rows, 2],
                    "speed_fraction": fraction[rows],
                    "mode": pd.Series(mode[rows], dtype=object),
                }
            )
    if MODULE_TOPIC in decoded:
        d = decoded[MODULE_TOPIC]
        groups = groups_of(d)
        module = np.array(d.strings("module", required=True), dtype=object)
        active = d.booleans("active")
        mass = d.numbers("mass_addition_kg", required=True)
        thrust = d.numbers("thrust_n", required=True)
        factor = d.numbers("speed_factor", required=True)
        t = t_all[d.rows]
        for name, rows in groups.items():
            tables[name]["modules"] = pd.DataFrame(
                {
                    "t_s": t[rows],
                    "module": pd.Series(module[rows], dtype=object),
                    "active": active[rows],
                    "mass_addition_kg": mass[rows],
                    "thrust_n": thrust[rows],
                    "speed_factor": factor[rows],
                }
            )
    if ATTRIBUTES_TOPIC in decoded:
        d = decoded[ATTRIBUTES_TOPIC]
        groups = groups_of(d)
        for name, rows in groups.items():
            declared: dict = {}
            for i in rows.tolist():
                obj = d.objs[i]
                for key in _ATTRIBUTE_FIELDS:
                    value = obj.get(key)
                    if value is None:
                        continue
                    if key == "type_name":
                        if type(value) is not str:
                            raise d.fail(i, f"'type_name' is not a string: {_short(value)}")
                    elif type(value) not in (int, float):
                        raise d.fail(i, f"{key!r} is not a number: {_short(value)}")
                    else:
                        value = _float(value)
                    declared[key] = value
            tables[name]["attributes"] = declared

    entities = {}
    for name in sorted(tables, key=first_row.__getitem__):
        parts = tables[name]
        entities[name] = EntityLog(
            entity=name,
            states=parts.get("states", _empty(_STATE_COLUMNS)),
            commands=parts.get("commands", _empty(_COMMAND_COLUMNS)),
            modules=parts.get("modules", _empty(_MODULE_COLUMNS)),
            attributes=parts.get("attributes", {}),
        )
    return Log(
        path=path,
        t0_ns=int(t0),
        topics=topics,
        entities=entities,
        warnings=tuple(notes),
    )


# --------------------------------------------------------------------------- entry points
def read_log(path: str | os.PathLike, *, strict: bool = False, skip_corrupt: bool = False) -> Log:
    """Read an ident log (docs/log-format.md) into one set of tables per entity.

    Parameters
    ----------
    path : str or PathLike
        MCAP file with ident's JSON topics (``/ship/state``, ``/ship/command``,
        ``/ship/module``, ``/ship/attributes``). Other topics are listed in
        :attr:`Log.topics` and otherwise ignored; a file without ident topics (a ROS 2
        bag, say) gives a Log without entities (see :func:`require_topic`).
    strict, skip_corrupt : bool
        As for :func:`read_messages`.

    Returns
    -------
    Log
        Per-entity tables with times in float seconds from the file's first message.

    Raises
    ------
    LogReadError, CorruptLogError
        As for :func:`read_messages`.
    SchemaMismatchError
        An ident topic is not JSON-encoded, or one of its messages is not a JSON
        object, lacks a required field, or has a vector that is not 3 numbers; the
        message names the file, the topic, and the message (index within the topic,
        log time and sequence number).

    Notes
    -----
    The file is read in one pass, a chunk at a time (memory-mapped; peak memory is
    about the output tables plus a few chunks, whatever the file's size): payloads
    are decoded in batches by msgspec's typed JSON decoder into numpy columns, and
    each entity's table is a slice of one frame per topic. A file the strict decoder
    refuses is read again by the general path: each topic's payloads in one
    ``json.loads`` call over the joined payloads, and only when that fails (or does
    not give one object per message) each message alone, to name the bad one.
    Python's JSON reader accepts the non-standard ``NaN`` and ``Infinity``; they are
    kept as float nan / inf. Both paths give the same tables, warnings and errors.
    """
    return _read_log(path, strict=strict, skip_corrupt=skip_corrupt)


def _read_log(path, *, strict: bool, skip_corrupt: bool, pool=None, stacklevel: int = 5) -> Log:
    """:func:`read_log`, the payloads decoded in ``pool`` if given
    (:func:`ident.parallel.read_log`); the warnings point at the caller's caller."""
    try:
        streamed = stream_columns(
            path, strict=strict, skip_corrupt=skip_corrupt, pool=pool, stacklevel=stacklevel
        )
    except Fallback:
        messages = read_messages(path, strict=strict, skip_corrupt=skip_corrupt)
        return _log_from_messages(messages)
    return _log_from_columns(streamed)


def inspect(
    path: str | os.PathLike, *, strict: bool = False, skip_corrupt: bool = False
) -> LogInfo:
    """Summarise any MCAP file for ``ident info``: topics, counts, entities.

    Parameters
    ----------
    path : str or PathLike
        Any MCAP file. For an ident log the entities are listed too.
    strict, skip_corrupt : bool
        As for :func:`read_messages`.

    Returns
    -------
    LogInfo
        Topics with schema names and message counts; entities with the number of
        ``/ship/state`` samples and the first and last sample time (s from the file's
        first message). If the ident topics cannot be decoded, the entities are left
        out and the reason is the last of :attr:`LogInfo.warnings`.

    Raises
    ------
    LogReadError, CorruptLogError
        As for :func:`read_messages`.
    """
    try:
        streamed = stream_columns(path, strict=strict, skip_corrupt=skip_corrupt)
    except Fallback:
        messages = read_messages(path, strict=strict, skip_corrupt=skip_corrupt)
        try:
            log = _log_from_messages(messages)
        except SchemaMismatchError as exc:
            return LogInfo(
                path=messages.path,
                topics=topic_infos(messages),
                entities=(),
                warnings=(*messages.warnings, f"entities not listed: {exc}"),
            )
    else:
        try:
            log = _log_from_columns(streamed)
        except SchemaMismatchError as exc:
            return LogInfo(
                path=streamed.path,
                topics=topic_infos_of(streamed.channels, streamed.counts),
                entities=(),
                warnings=(*streamed.warnings, f"entities not listed: {exc}"),
            )
    entities = []
    for name, entity in log.entities.items():
        t = entity.states["t_s"].to_numpy()
        entities.append(
            EntityInfo(
                entity=name,
                samples=len(t),
                t_start_s=float(t[0]) if len(t) else None,
                t_end_s=float(t[-1]) if len(t) else None,
            )
        )
    return LogInfo(
        path=log.path, topics=log.topics, entities=tuple(entities), warnings=log.warnings
    )
