"""Read MCAP logs (SPEC section 4) and generic tables into columnar data.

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

Notes
-----
The reader walks the file's records itself (an MCAP record is a 1-byte opcode, a
uint64 length and a body) instead of going through ``mcap.reader``: the library's
indexed reader fails on valid files whose summary does not repeat the channels
(112 of the 416 conformance files), its streaming reader stops at the first bad
byte without saying where, and neither can recover the messages of a cut chunk.
Walking the records also lets every length field be checked against the bytes that
are really there before anything is allocated, so a hostile file cannot make the
reader allocate more than the decompressed size its chunks actually produce.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ident.columns import Fallback, StreamedLog, TopicColumns, stream_columns
from ident.errors import EntityNotFoundError, SchemaMismatchError, TopicNotFoundError
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    MODULE_TOPIC,
    SCHEMA_NAMES,
    STATE_TOPIC,
)
from ident.mcapfile import TopicInfo, read_messages, topic_infos, topic_infos_of
from ident.mcaprecords import ChannelInfo, Messages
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


# --------------------------------------------------------------------------- results
@dataclass(frozen=True, slots=True, eq=False)
class EntityLog:
    """Everything an ident log records about one entity, one table per topic.

    Times ``t_s`` are float seconds from the first message of the file
    (:attr:`Log.t0_ns`). Every table is sorted by time (stable: messages with equal
    times keep their order in the file). Nothing is filtered: NaN or infinite values
    and repeated or backwards timestamps are kept for the fit stage to report.

    Attributes
    ----------
    entity : str
        Entity id (an integer id is given as its decimal string).
    states : pandas.DataFrame
        ``/ship/state``: columns ``t_s`` (s), ``vx, vy, vz`` (m/s), ``x, y, z`` (m);
        NaN where a message lacks velocity or position.
    commands : pandas.DataFrame
        ``/ship/command``: columns ``t_s`` (s), ``dx, dy, dz`` (the commanded direction,
        normalised to unit length; a zero direction stays zero and means stop),
        ``speed_fraction`` (f in [0, 1] as recorded), ``mode`` (str, or None where the
        message has none).
    modules : pandas.DataFrame
        ``/ship/module``: columns ``t_s`` (s), ``module`` (str), ``active`` (bool),
        ``mass_addition_kg`` (kg), ``thrust_n`` (N), ``speed_factor`` (fraction).
    attributes : dict
        Declared attributes from ``/ship/attributes``: any of ``type_name`` (str),
        ``mass_kg`` (kg), ``inertia_modifier`` (s per million kg), ``max_velocity_mps``
        (m/s). Where several messages declare a field, the last one wins.
    """

    entity: str
    states: pd.DataFrame
    commands: pd.DataFrame
    modules: pd.DataFrame
    attributes: dict = field(default_factory=dict)


@dataclass(frozen=True, slots=True, eq=False)
class Log:
    """An ident log, read into per-entity tables (see :func:`read_log`).

    Attributes
    ----------
    path : str
        The file read.
    t0_ns : int
        Log time of the earliest message in the file, integer ns (0 for a file without
        messages). Every ``t_s`` column counts seconds from it.
    topics : tuple of TopicInfo
        Every topic in the file, ident's or not, with its message count.
    entities : dict of str to EntityLog
        One entry per entity, in order of first appearance (by log time).
    warnings : tuple of str
        Data loss (cut file, skipped chunks) and format notes (e.g. an unexpected
        schema name); empty for a sound ident log.
    """

    path: str
    t0_ns: int
    topics: tuple[TopicInfo, ...]
    entities: dict[str, EntityLog]
    warnings: tuple[str, ...] = ()

    def entity(self, entity: str) -> EntityLog:
        """The tables of ``entity``; :class:`~ident.errors.EntityNotFoundError` if absent."""
        try:
            return self.entities[str(entity)]
        except KeyError:
            known = ", ".join(repr(e) for e in self.entities) or "none"
            raise EntityNotFoundError(
                f"{self.path}: no entity {str(entity)!r} (entities: {known})"
            ) from None


@dataclass(frozen=True, slots=True)
class EntityInfo:
    """An entity of a log: number of state samples and their time span (s)."""

    entity: str
    samples: int
    t_start_s: float | None
    t_end_s: float | None

    def to_dict(self) -> dict:
        """``{"entity", "samples", "t_start_s", "t_end_s"}`` (times None without samples)."""
        return {
            "entity": self.entity,
            "samples": self.samples,
            "t_start_s": self.t_start_s,
            "t_end_s": self.t_end_s,
        }


@dataclass(frozen=True, slots=True)
class LogInfo:
    """What ``ident info`` reports about a log (see :func:`inspect`).

    Attributes
    ----------
    path : str
        The file read.
    topics : tuple of TopicInfo
        Every topic with its schema name and message count.
    entities : tuple of EntityInfo
        The entities of an ident log (none for other MCAP files), in order of first
        appearance, with the number of ``/ship/state`` samples and their time span
        in s from the first message of the file.
    warnings : tuple of str
        Data loss and format notes.
    """

    path: str
    topics: tuple[TopicInfo, ...]
    entities: tuple[EntityInfo, ...]
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """JSON-safe: ``{"path", "topics": [...], "entities": [...]}``."""
        return {
            "path": self.path,
            "topics": [t.to_dict() for t in self.topics],
            "entities": [e.to_dict() for e in self.entities],
        }

    def summary(self) -> str:
        """A readable text block: topics with counts, entities with spans, warnings."""
        lines = [f"log: {self.path}"]
        n = sum(t.messages for t in self.topics)
        lines.append(f"topics: {len(self.topics)} ({n} messages)")
        width = max((len(t.topic) for t in self.topics), default=0)
        swidth = max((len(t.schema or "-") for t in self.topics), default=0)
        for t in self.topics:
            lines.append(f"  {t.topic:<{width}}  {t.schema or '-':<{swidth}}  {t.messages:>8d}")
        lines.append(f"entities: {len(self.entities)}")
        width = max((len(e.entity) for e in self.entities), default=0)
        for e in self.entities:
            if e.samples:
                span = f"{e.t_start_s:10.3f} s .. {e.t_end_s:10.3f} s"
            else:
                span = "no state samples"
            lines.append(f"  {e.entity:<{width}}  {e.samples:>8d} samples  {span}")
        for i, w in enumerate(self.warnings, 1):
            lines.append(f"warning {i}: {w}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()


# --------------------------------------------------------------------------- ident logs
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

    def booleans(self, name: str) -> np.ndarray:
        values = self.values(name)
        if not all(type(v) is bool for v in values):
            for i, v in enumerate(values):
                if v is None:
                    raise self.fail(i, f"lacks the required field {name!r}")
                if type(v) is not bool:
                    raise self.fail(i, f"{name!r} is not true or false: {_short(v)}")
        return np.array(values, dtype=bool)


def _float(x: int | float) -> float:
    """A JSON number as a float; an integer beyond the float range becomes +-inf, as
    the same number written with an exponent (``1e400``) does."""
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _unit_rows(direction: np.ndarray) -> np.ndarray:
    """Each row scaled to unit length; a zero row stays zero (stop), NaN stays NaN.

    Rows are divided by their largest component first, so directions like
    ``[1e308, 1e308, 0]`` normalise instead of overflowing.
    """
    with np.errstate(invalid="ignore", over="ignore"):  # inf components: NaN, for the fit
        scale = np.max(np.abs(direction), axis=1)
        scaled = direction / np.where(scale > 0, scale, 1.0)[:, None]
        norm = np.sqrt(np.sum(scaled * scaled, axis=1))
        return scaled / np.where(norm > 0, norm, 1.0)[:, None]


def _short(value: object) -> str:
    text = json.dumps(value) if not isinstance(value, bytes) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_STATE_COLUMNS = ("t_s", "vx", "vy", "vz", "x", "y", "z")
_COMMAND_COLUMNS = ("t_s", "dx", "dy", "dz", "speed_fraction", "mode")
_MODULE_COLUMNS = ("t_s", "module", "active", "mass_addition_kg", "thrust_n", "speed_factor")
_ATTRIBUTE_FIELDS = ("type_name", "mass_kg", "inertia_modifier", "max_velocity_mps")


_EMPTY: dict[tuple[str, ...], pd.DataFrame] = {}


def _empty(columns: tuple[str, ...]) -> pd.DataFrame:
    """An empty table with ``columns``: a copy of one built once (~100x cheaper)."""
    template = _EMPTY.get(columns)
    if template is None:
        dtypes = {"mode": object, "module": object, "active": bool}
        template = pd.DataFrame({c: pd.Series([], dtype=dtypes.get(c, float)) for c in columns})
        _EMPTY[columns] = template
    return template.copy(deep=True)


def read_log(path: str | os.PathLike, *, strict: bool = False, skip_corrupt: bool = False) -> Log:
    """Read an ident log (SPEC section 4) into one set of tables per entity.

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
    Each topic's payloads are decoded in one ``json.loads`` call over the joined
    payloads; only when that fails (or does not give one object per message) is each
    message decoded alone, to name the bad one. Python's JSON reader accepts the
    non-standard ``NaN`` and ``Infinity``; they are kept as float nan / inf.
    """
    try:
        streamed = stream_columns(path, strict=strict, skip_corrupt=skip_corrupt)
    except Fallback:
        messages = read_messages(path, strict=strict, skip_corrupt=skip_corrupt)
        return _log_from_messages(messages)
    return _log_from_columns(streamed)


def _log_from_columns(streamed: StreamedLog) -> Log:
    """The :class:`Log` of a streamed file: the same tables as :func:`_log_from_messages`."""
    path = streamed.path
    notes = list(streamed.warnings)
    by_topic: dict[str, list[ChannelInfo]] = {}
    for info in streamed.channels:
        by_topic.setdefault(info.topic, []).append(info)
    for topic in _IDENT_TOPICS:
        if by_topic.get(topic):
            notes += _channel_notes(path, topic, by_topic[topic])
    t0 = np.uint64(streamed.t0_ns)
    names = streamed.entities
    n_entities = len(names)
    # per entity: (log time, file position) of its first message in any ident topic
    first_time = np.full(n_entities, np.iinfo(np.uint64).max, np.uint64)
    first_position = np.full(n_entities, np.iinfo(np.int64).max, np.int64)
    tables: dict[int, dict] = {}

    def groups_of(columns: TopicColumns) -> tuple[np.ndarray, list[tuple[int, np.ndarray]]]:
        """The topic's time order, and each entity's rows (indices into that order)."""
        order = np.lexsort((columns.position, columns.log_time))  # stable by file order
        codes = columns.entity[order]
        by_code = np.argsort(codes, kind="stable")
        counts = np.bincount(codes, minlength=n_entities)
        bounds = np.concatenate([[0], np.cumsum(counts)])
        present = np.flatnonzero(counts)
        groups = []
        for code in present.tolist():
            rows = by_code[bounds[code] : bounds[code + 1]]
            groups.append((code, rows))
            at = order[rows[0]]
            key = (columns.log_time[at], columns.position[at])
            if key < (first_time[code], first_position[code]):
                first_time[code], first_position[code] = key
            tables.setdefault(code, {})
        return order, groups

    def seconds(columns: TopicColumns, order: np.ndarray) -> np.ndarray:
        return (columns.log_time[order] - t0).astype(np.float64) / 1e9

    topics = streamed.topics
    if STATE_TOPIC in topics:
        d = topics[STATE_TOPIC]
        order, groups = groups_of(d)
        t = seconds(d, order)
        # one (7, n) float block, rows in the order of _STATE_COLUMNS: each entity's
        # table is one block (a frame from a dict of columns costs 4x more)
        block = np.empty((7, len(order)))
        block[0] = t
        block[1:4] = d.fields["velocity"][order].T
        block[4:7] = d.fields["xyz"][order].T
        index = pd.Index(_STATE_COLUMNS)
        for code, rows in groups:
            tables[code]["states"] = pd.DataFrame(block[:, rows].T, columns=index, copy=False)
    if COMMAND_TOPIC in topics:
        d = topics[COMMAND_TOPIC]
        order, groups = groups_of(d)
        t = seconds(d, order)
        unit = _unit_rows(d.fields["direction"][order])
        fraction = d.fields["speed_fraction"][order]
        mode = d.fields["mode"][order]
        for code, rows in groups:
            tables[code]["commands"] = pd.DataFrame(
                {
                    "t_s": t[rows],
                    "dx": unit[rows, 0],
                    "dy": unit[rows, 1],
                    "dz": unit[rows, 2],
                    "speed_fraction": fraction[rows],
                    "mode": pd.Series(mode[rows], dtype=object),
                }
            )
    if MODULE_TOPIC in topics:
        d = topics[MODULE_TOPIC]
        order, groups = groups_of(d)
        t = seconds(d, order)
        f = {name: column[order] for name, column in d.fields.items()}
        for code, rows in groups:
            tables[code]["modules"] = pd.DataFrame(
                {
                    "t_s": t[rows],
                    "module": pd.Series(f["module"][rows], dtype=object),
                    "active": f["active"][rows],
                    "mass_addition_kg": f["mass_addition_kg"][rows],
                    "thrust_n": f["thrust_n"][rows],
                    "speed_factor": f["speed_factor"][rows],
                }
            )
    if ATTRIBUTES_TOPIC in topics:
        d = topics[ATTRIBUTES_TOPIC]
        order, groups = groups_of(d)
        for code, rows in groups:
            declared: dict = {}
            for i in order[rows].tolist():
                declared.update(d.declared[i])
            tables[code]["attributes"] = declared

    codes = sorted(tables, key=lambda c: (int(first_time[c]), int(first_position[c])))
    entities = {}
    for code in codes:
        parts = tables[code]
        name = names[code]
        entities[name] = EntityLog(
            entity=name,
            states=parts["states"] if "states" in parts else _empty(_STATE_COLUMNS),
            commands=parts["commands"] if "commands" in parts else _empty(_COMMAND_COLUMNS),
            modules=parts["modules"] if "modules" in parts else _empty(_MODULE_COLUMNS),
            attributes=parts.get("attributes", {}),
        )
    return Log(
        path=path,
        t0_ns=int(t0),
        topics=topic_infos_of(streamed.channels, streamed.counts),
        entities=entities,
        warnings=tuple(notes),
    )


_IDENT_TOPICS = (STATE_TOPIC, COMMAND_TOPIC, MODULE_TOPIC, ATTRIBUTES_TOPIC)


def _channel_notes(path: str, topic: str, infos: list[ChannelInfo]) -> list[str]:
    """Notes on an ident topic's channels; SchemaMismatchError unless JSON-encoded."""
    notes = []
    for info in infos:
        if info.message_encoding != "json":
            raise SchemaMismatchError(
                f"{path}: topic {topic} has message encoding "
                f"{info.message_encoding!r}; ident logs use 'json'"
            )
        expected = SCHEMA_NAMES[topic]
        if info.schema_name not in (expected, ""):
            notes.append(
                f"{path}: topic {topic} has schema {info.schema_name!r}, "
                f"expected {expected!r}; read as {expected}"
            )
    return notes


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
        t = t_all[d.rows]
        for name, rows in groups.items():
            tables[name]["states"] = pd.DataFrame(
                {
                    "t_s": t[rows],
                    "vx": vel[rows, 0],
                    "vy": vel[rows, 1],
                    "vz": vel[rows, 2],
                    "x": pos[rows, 0],
                    "y": pos[rows, 1],
                    "z": pos[rows, 2],
                }
            )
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


def require_topic(log: Log | LogInfo, topic: str) -> TopicInfo:
    """The :class:`TopicInfo` of ``topic``; :class:`~ident.errors.TopicNotFoundError` if
    the log has no messages on it.

    Examples
    --------
    >>> require_topic(log, "/ship/state")  # doctest: +SKIP
    TopicInfo(topic='/ship/state', schema='ident.ShipState', messages=6000)
    """
    for info in log.topics:
        if info.topic == topic and info.messages > 0:
            return info
    listing = ", ".join(f"{t.topic} ({t.messages})" for t in log.topics) or "none"
    raise TopicNotFoundError(f"{log.path}: no {topic!r} topic (topics: {listing})")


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
