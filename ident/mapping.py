"""read, by mapping: any MCAP recording (ROS 2, protobuf, JSON) as command/state tables.

A mapping names, per axis, the field of a command topic and the field of a state topic
it drives, e.g. ``/cmd_vel:linear.x`` -> ``/odom:twist.twist.linear.x``. Messages are
decoded by their channel's ``message_encoding`` with the library made for it: ROS 2
CDR with ``mcap-ros2-support``, protobuf with ``mcap-protobuf-support`` (both in the
``ros`` extra), JSON with the standard library. Other encodings are an error naming
the encoding.

The mapping specifications and presets live in :mod:`ident.mapping_spec`, the access
to a decoded message's fields (dotted paths, ``[i]`` elements, suffix matching) in
:mod:`ident.mapping_fields`; their public names are re-exported here.

Like :mod:`ident.read`, this module imports mcap and its support libraries (the only
other place besides the reader modules and :mod:`ident.write`). Fitting the tables is
:mod:`ident.mapped`'s job; :func:`identify_mapped` is re-exported from there.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident._dist import DISTRIBUTION, install_hint
from ident.errors import (
    ConfigError,
    EntityNotFoundError,
    LogReadError,
    SchemaMismatchError,
    TopicNotFoundError,
)
from ident.mapping_fields import _resolve, _stamp_ns, get_field, numeric_fields
from ident.mapping_spec import PRESETS, AxisMap, Preset, parse_axes, resolve_preset

__all__ = [
    "DISTRIBUTION",
    "PRESETS",
    "AxisData",
    "AxisMap",
    "MappedRecording",
    "Preset",
    "describe",
    "parse_axes",
    "read_mapped",
    "resolve_preset",
]

_ROS_HINT = install_hint("ros")

#: Encodings this module decodes.
ENCODINGS = ("cdr", "protobuf", "json")

#: Time sources: the MCAP log time, or the message's own stamp.
TIME_SOURCES = ("log", "header")


# --------------------------------------------------------------------------- decoding


def _decoder_for(path: str, channel: Any, schema: Any, cache: dict) -> Any:
    enc = channel.message_encoding
    if enc == "json":
        return json.loads
    if enc == "cdr":
        try:
            from mcap_ros2.decoder import DecoderFactory
        except ImportError as exc:
            raise ConfigError(
                f"{path}: topic {channel.topic} is ROS 2 CDR; decoding it needs "
                f"mcap-ros2-support ({_ROS_HINT})"
            ) from exc
    elif enc == "protobuf":
        try:
            from mcap_protobuf.decoder import DecoderFactory
        except ImportError as exc:
            raise ConfigError(
                f"{path}: topic {channel.topic} is protobuf; decoding it needs "
                f"mcap-protobuf-support ({_ROS_HINT})"
            ) from exc
    else:
        raise SchemaMismatchError(
            f"{path}: topic {channel.topic} has message encoding {enc!r}, which ident "
            f"cannot decode (it decodes {', '.join(ENCODINGS)})"
        )
    factory = cache.setdefault(enc, DecoderFactory())
    try:
        decode = factory.decoder_for(enc, schema)
    except Exception as exc:  # the libraries raise their own errors on a bad schema
        raise SchemaMismatchError(
            f"{path}: topic {channel.topic}: cannot parse schema "
            f"{getattr(schema, 'name', '?')!r} ({type(exc).__name__}: {exc})"
        ) from exc
    if decode is None:
        raise SchemaMismatchError(
            f"{path}: topic {channel.topic}: no {enc} decoder for schema encoding "
            f"{getattr(schema, 'encoding', '')!r}"
        )
    return decode


def _open_reader(path: str, fh: Any) -> Any:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    head = fh.read(8)
    fh.seek(0)
    if not head:
        raise LogReadError(f"{path}: empty file")
    if head != b"\x89MCAP0\r\n":
        raise LogReadError(f"{path}: not an MCAP file (invalid magic {head!r})")
    try:
        return make_reader(fh)
    except (McapError, ValueError, OSError) as exc:
        raise LogReadError(f"{path}: cannot read MCAP ({exc})") from exc


def _iter_records(path: str, topics: Sequence[str] | None) -> Iterable[tuple[Any, Any, Any]]:
    """(schema, channel, message) for the topics, streaming; library errors wrapped."""
    from mcap.exceptions import McapError

    try:
        fh = open(path, "rb")  # noqa: SIM115 - closed in the finally below
    except OSError as exc:
        raise LogReadError(f"{path}: {exc.strerror or exc}") from exc
    try:
        reader = _open_reader(path, fh)
        try:
            yield from reader.iter_messages(topics=topics, log_time_order=False)
        except (McapError, ValueError, EOFError, KeyError) as exc:
            raise LogReadError(f"{path}: cannot read MCAP ({type(exc).__name__}: {exc})") from exc
    finally:
        fh.close()


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True, slots=True)
class AxisData:
    """One entity's axis: the command events and the state samples.

    Attributes
    ----------
    entity : str
        Entity name ("" for a single-robot log).
    axis : AxisMap
    command_t_s : ndarray, shape (m,)
        Times of the command messages, s from the recording's first used message.
    command : ndarray, shape (m,)
        Command values, in the command field's unit.
    t_s : ndarray, shape (n,)
        State sample times, s, same origin.
    y : ndarray, shape (n,)
        State values (velocity, or position when ``axis.measured`` is "position").
    command_field, state_field : str
        The full field paths the mapping resolved to.
    """

    entity: str
    axis: AxisMap
    command_t_s: NDArray
    command: NDArray
    t_s: NDArray
    y: NDArray
    command_field: str
    state_field: str

    @property
    def name(self) -> str:
        """``entity/axis`` (or just the axis for a single-robot log)."""
        return f"{self.entity}/{self.axis.label}" if self.entity else self.axis.label

    def table(self) -> pd.DataFrame:
        """Tidy table ``t_s, u, y``: each state sample with the command in force.

        Samples before the first command have ``u`` NaN.
        """
        idx = np.searchsorted(self.command_t_s, self.t_s, side="right") - 1
        u = np.where(idx >= 0, self.command[np.clip(idx, 0, None)], np.nan)
        return pd.DataFrame({"t_s": self.t_s, "u": u, "y": self.y})


@dataclass(frozen=True, slots=True)
class MappedRecording:
    """A recording read through a mapping: per entity and axis, commands and states.

    Attributes
    ----------
    path : str
    time : {"log", "header"}
    t0_ns : int
        The time origin, ns (first used message).
    axes : tuple of AxisData
        In order of entity, then axis.
    notes : tuple of str
    """

    path: str
    time: str
    t0_ns: int
    axes: tuple[AxisData, ...]
    notes: tuple[str, ...] = field(default=())

    def tables(self) -> pd.DataFrame:
        """All axes as one tidy table: ``entity, axis, t_s, u, y``."""
        frames = []
        for a in self.axes:
            df = a.table()
            df.insert(0, "axis", a.axis.label)
            df.insert(0, "entity", a.entity)
            frames.append(df)
        return pd.concat(frames, ignore_index=True)


@dataclass
class _TopicPlan:
    fields: list[str]  # as given
    entity_field: str | None
    resolved: list[str] | None = None
    entity_resolved: str | None = None
    times: list[int] = field(default_factory=list)
    values: list[list[float]] = field(default_factory=list)
    entities: list[str] = field(default_factory=list)


def _entity_fields(entity: Sequence[str] | str | None) -> tuple[str | None, dict[str, str]]:
    """``--entity FIELD`` (every topic) and ``--entity TOPIC:FIELD`` (one topic)."""
    if entity is None:
        return None, {}
    specs = [entity] if isinstance(entity, str) else list(entity)
    default, per_topic = None, {}
    for s in specs:
        topic, sep, f = s.partition(":")
        if sep and topic.startswith("/"):
            per_topic[topic] = f
        else:
            default = s
    return default, per_topic


def _entity_value(msg: Any, path: str | None) -> str:
    if path is None:
        return ""
    v = get_field(msg, path)
    return v.decode() if isinstance(v, bytes) else str(v)


def read_mapped(
    path: str | os.PathLike,
    *,
    command: Sequence[str],
    state: Sequence[str],
    entity: Sequence[str] | str | None = None,
    time: str = "log",
) -> MappedRecording:
    """Read command and state fields of any MCAP recording, per entity and axis.

    Parameters
    ----------
    path : str or PathLike
        An MCAP file; channels encoded as ROS 2 CDR, protobuf or JSON.
    command, state : sequence of str
        ``TOPIC:FIELD`` per axis (see :func:`parse_axes`).
    entity : str or sequence of str, optional
        A field naming the robot in multi-robot logs (``header.frame_id``,
        ``child_frame_id``), for every topic that has it, or ``TOPIC:FIELD`` for one
        topic. A topic without the field applies to every entity.
    time : {"log", "header"}
        ``"log"``: the MCAP log time; ``"header"``: the message's ``header.stamp``
        (sec + nanosec; ``timestamp`` for protobuf messages).

    Returns
    -------
    MappedRecording

    Raises
    ------
    LogReadError
        Not an MCAP file, or unreadable.
    TopicNotFoundError
        A topic or field is absent (the message lists what there is).
    SchemaMismatchError
        An encoding ident cannot decode, or a message that does not decode.
    EntityNotFoundError
        An entity field is missing from a message.
    ConfigError
        A malformed mapping or time source.
    """
    path = os.fspath(path)
    if time not in TIME_SOURCES:
        raise ConfigError(f"--time {time!r}: expected one of {', '.join(TIME_SOURCES)}")
    axes = parse_axes(command, state)
    default_entity, entity_per_topic = _entity_fields(entity)
    plans: dict[str, _TopicPlan] = {}
    for a in axes:
        for topic, f in ((a.command_topic, a.command_field), (a.state_topic, a.state_field)):
            plan = plans.setdefault(
                topic, _TopicPlan([], entity_per_topic.get(topic, default_entity))
            )
            if f not in plan.fields:
                plan.fields.append(f)
    _check_topics(path, plans)
    decoders: dict[int, Any] = {}
    factories: dict[str, Any] = {}
    for schema, channel, message in _iter_records(path, list(plans)):
        plan = plans[channel.topic]
        decode = decoders.get(channel.id)
        if decode is None:
            decode = decoders[channel.id] = _decoder_for(path, channel, schema, factories)
        where = f"{path}: topic {channel.topic}"
        try:
            msg = decode(message.data)
        except Exception as exc:  # each library raises its own decode errors
            raise SchemaMismatchError(
                f"{where}: message at log time {message.log_time} ns does not decode "
                f"({type(exc).__name__}: {exc})"
            ) from exc
        if plan.resolved is None:
            plan.resolved = [_resolve(msg, f, where) for f in plan.fields]
            plan.entity_resolved = _resolve_entity(msg, plan.entity_field, where, entity)
        try:
            row = [float(get_field(msg, f)) for f in plan.resolved]
            ent = _entity_value(msg, plan.entity_resolved)
        except (KeyError, IndexError, TypeError, ValueError, AttributeError) as exc:
            raise SchemaMismatchError(
                f"{where}: message at log time {message.log_time} ns lacks a mapped field "
                f"({type(exc).__name__}: {exc})"
            ) from exc
        if time == "header":
            stamp = _stamp_ns(msg)
            if stamp is None:
                raise SchemaMismatchError(
                    f"{where}: --time header, but the message has no header.stamp "
                    f"(schema {getattr(schema, 'name', '?')!r}); use --time log"
                )
            plan.times.append(stamp)
        else:
            plan.times.append(int(message.log_time))
        plan.values.append(row)
        plan.entities.append(ent)
    return _assemble(path, time, axes, plans)


def _resolve_entity(msg: Any, f: str | None, where: str, asked: Any) -> str | None:
    if f is None:
        return None
    try:
        get_field(msg, f)
        return f
    except (KeyError, IndexError, TypeError, AttributeError):
        pass
    if isinstance(asked, str) or (asked and all(":" not in a for a in asked)):
        return None  # a default entity field this topic does not carry: shared by all
    raise EntityNotFoundError(f"{where}: no entity field {f!r}")


def _check_topics(path: str, plans: dict[str, _TopicPlan]) -> None:
    from mcap.exceptions import McapError

    try:
        fh = open(path, "rb")  # noqa: SIM115
    except OSError as exc:
        raise LogReadError(f"{path}: {exc.strerror or exc}") from exc
    with fh:
        reader = _open_reader(path, fh)
        try:
            summary = reader.get_summary()
        except (McapError, ValueError, EOFError) as exc:
            raise LogReadError(f"{path}: cannot read MCAP summary ({exc})") from exc
    if summary is None:
        return  # no summary section: topics are checked by what the stream holds
    present = {c.topic for c in summary.channels.values()}
    for topic in plans:
        if topic not in present:
            listing = ", ".join(sorted(present)) or "none"
            raise TopicNotFoundError(f"{path}: no topic {topic!r} (topics: {listing})")


def _assemble(
    path: str, time: str, axes: list[AxisMap], plans: dict[str, _TopicPlan]
) -> MappedRecording:
    for topic, plan in plans.items():
        if not plan.times:
            raise TopicNotFoundError(f"{path}: topic {topic!r} has no messages")
    t0 = min(min(p.times) for p in plans.values())
    notes: list[str] = []
    out: list[AxisData] = []
    columns = {}
    for topic, plan in plans.items():
        order = np.argsort(np.asarray(plan.times, dtype=np.int64), kind="stable")
        t = (np.asarray(plan.times, dtype=np.int64)[order] - t0) * 1e-9
        columns[topic] = (t, np.asarray(plan.values, dtype=float)[order], np.asarray(
            plan.entities, dtype=object)[order])  # fmt: skip
    state_entities = []
    for a in axes:
        _t, _v, e = columns[a.state_topic]
        state_entities.extend(x for x in dict.fromkeys(e) if x not in state_entities)
    for ent in state_entities:
        for a in axes:
            cp, sp = plans[a.command_topic], plans[a.state_topic]
            ct, cv, ce = columns[a.command_topic]
            st, sv, se = columns[a.state_topic]
            cmask = (ce == ent) | (ce == "") if cp.entity_resolved else np.ones(ct.size, bool)
            smask = se == ent
            if not cmask.any():
                notes.append(
                    f"entity {ent!r}: no {a.command_topic} command; axis {a.label} skipped"
                )
                continue
            out.append(
                AxisData(
                    entity=ent,
                    axis=a,
                    command_t_s=_ro(ct[cmask]),
                    command=_ro(cv[cmask, cp.fields.index(a.command_field)]),
                    t_s=_ro(st[smask]),
                    y=_ro(sv[smask, sp.fields.index(a.state_field)]),
                    command_field=cp.resolved[cp.fields.index(a.command_field)],
                    state_field=sp.resolved[sp.fields.index(a.state_field)],
                )
            )
    return MappedRecording(path=path, time=time, t0_ns=int(t0), axes=tuple(out), notes=tuple(notes))


def _ro(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- info


@dataclass(frozen=True, slots=True)
class TopicMapping:
    """What ident can map on one topic (for ``ident info``).

    Attributes
    ----------
    topic, schema, encoding : str
    decodable : bool
    fields : tuple of str
        Numeric fields of the first message (empty if not decodable).
    reason : str
        Why not decodable, or "".
    """

    topic: str
    schema: str
    encoding: str
    decodable: bool
    fields: tuple[str, ...]
    reason: str = ""

    def to_dict(self) -> dict:
        return {
            "topic": self.topic,
            "schema": self.schema,
            "encoding": self.encoding,
            "decodable": self.decodable,
            "fields": list(self.fields),
            "reason": self.reason,
        }

    def line(self) -> str:
        if not self.decodable:
            return f"  {self.topic} {self.schema}: not mappable ({self.reason})"
        return f"  {self.topic} {self.schema}: {' '.join(self.fields) or '(no numeric fields)'}"


def describe(path: str | os.PathLike) -> tuple[TopicMapping, ...]:
    """Per topic: its message type, whether ident decodes it, its numeric fields.

    The fields are those of each topic's first message; any of them can be given to
    ``--command``/``--state`` as ``TOPIC:FIELD``.
    """
    path = os.fspath(path)
    firsts: dict[str, tuple[Any, Any, Any]] = {}
    for schema, channel, message in _iter_records(path, None):
        if channel.topic not in firsts:
            firsts[channel.topic] = (schema, channel, message)
    out = []
    factories: dict[str, Any] = {}
    for topic in sorted(firsts):
        schema, channel, message = firsts[topic]
        name = getattr(schema, "name", "") or ""
        enc = channel.message_encoding
        try:
            msg = _decoder_for(path, channel, schema, factories)(message.data)
            fields = tuple(numeric_fields(msg))
            out.append(TopicMapping(topic, name, enc, True, fields))
        except ConfigError as exc:
            out.append(TopicMapping(topic, name, enc, False, (), str(exc).split(": ", 1)[-1]))
        except Exception as exc:  # undecodable: say why, keep listing
            reason = str(exc).split(": ", 2)[-1] if str(exc) else type(exc).__name__
            out.append(TopicMapping(topic, name, enc, False, (), reason))
    return tuple(out)


def describe_text(mappings: Sequence[TopicMapping]) -> str:
    """The ``ident info`` paragraph for a recording that is not an ident log."""
    if not mappings:
        return "mappable: no messages"
    lines = [
        "not an ident log (no /ship/state); ident can map these fields with "
        "--command TOPIC:FIELD --state TOPIC:FIELD (or --preset, see docs/mapping.md):"
    ]
    lines += [m.line() for m in mappings]
    return "\n".join(lines)


def __getattr__(name: str) -> Any:  # PEP 562: the fit lives in a later stage
    if name == "identify_mapped":
        from ident.mapped import identify_mapped

        return identify_mapped
    raise AttributeError(f"module 'ident.mapping' has no attribute {name!r}")
