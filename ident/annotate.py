"""Write results back into MCAP: the recording, copied, plus what ident fitted.

``ident fit LOG --annotate OUT.mcap`` calls :func:`write_annotated`: every record of
the recording is copied (schemas, channels, every message with its log time, publish
time and sequence, attachments, metadata, the header's profile), and per entity the
fit is added on five JSON channels (``message_encoding`` ``json``, schemas of
encoding ``jsonschema``) that Foxglove plots directly (``docs/foxglove.md``):

``/ident/fit``
    The fitted response at every fitted sample: ``entity``, ``t_s`` (s from the
    origin) and one number per axis (``vx, vy, vz`` for a ship's velocity, ``x, y, z`` for a
    position fit, ``output`` for a process or a mapped axis).
``/ident/residual``
    The residual (measured minus fitted) at the same samples, same fields.
``/ident/segments``
    One message per segment, at its start: times, status, samples, residual RMS,
    the command (``speed_fraction``, ``direction_x/y/z``, ``mode``), the modules.
``/ident/events``
    One message per detected event (:class:`ident.events.Event`), at its start,
    where the result carries ``events``.
``/ident/parameters``
    Per configuration, every estimate with its standard error (the columns of
    :meth:`ident.results.EntityResult.rows`: ``tau_s``, ``vmax_mps``, ``gain``,
    ``dead_time_s``, ``inertia_modifier``, ``mass_kg``, ... and ``*_stderr``),
    written at the entity's first and at its last fitted sample, so that a plot
    draws each as a level across the fit.

Every message's ``log_time`` is its sample time on the recording's own clock
(nanoseconds): ``t0_ns + round(t_s * 1e9)``, where ``t0_ns`` is the origin of the
fit's times (the recording's first message for an ident log; the first mapped
message for a mapped recording, :attr:`ident.mapping.MappedRecording.t0_ns`). A
fitted sample's message so has the log time of the state message it was fitted to.
Numbers a fit does not have are JSON ``null``; every field is flat, so a plot path is
``/ident/fit.vx`` or ``/ident/parameters.tau_s``.

This is the result writer: like the reader modules, :mod:`ident.write` and
:mod:`ident.mapping`, it imports mcap (the only other place that may). The output is
written atomically (:class:`ident.atomic.AtomicFile`): nothing appears under its
name unless the whole copy and every annotation were written.
"""

from __future__ import annotations

import json
import math
import os
import struct
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from ident import __version__
from ident.atomic import AtomicFile
from ident.errors import LogReadError, OutputError, UsageError
from ident.experiment import AXES
from ident.results import EntityResult, FileResult

__all__ = ["TOPICS", "annotation_messages", "mapped_origin_ns", "schemas", "write_annotated"]

FIT_TOPIC = "/ident/fit"
RESIDUAL_TOPIC = "/ident/residual"
SEGMENTS_TOPIC = "/ident/segments"
EVENTS_TOPIC = "/ident/events"
PARAMETERS_TOPIC = "/ident/parameters"
#: The annotation topics, in the order their channels are registered.
TOPICS = (FIT_TOPIC, RESIDUAL_TOPIC, SEGMENTS_TOPIC, EVENTS_TOPIC, PARAMETERS_TOPIC)
_SCHEMA_NAMES = {
    FIT_TOPIC: "ident.Fit",
    RESIDUAL_TOPIC: "ident.Residual",
    SEGMENTS_TOPIC: "ident.Segment",
    EVENTS_TOPIC: "ident.Event",
    PARAMETERS_TOPIC: "ident.Parameters",
}
_DESCRIPTIONS = {
    FIT_TOPIC: "ident: the fitted first-order response at each fitted sample (data units)",
    RESIDUAL_TOPIC: "ident: measured minus fitted at each fitted sample (data units)",
    SEGMENTS_TOPIC: "ident: one segment of constant command and module state, at its start",
    EVENTS_TOPIC: "ident: an event the model does not describe (warp, collision, gap, ...)",
    PARAMETERS_TOPIC: "ident: estimates with standard errors of one configuration",
}
_NUMBER = {"type": ["number", "null"]}
_STRING = {"type": "string"}

# fields of /ident/segments and /ident/events besides entity (type per field)
_SEGMENT_FIELDS = {
    "index": {"type": "integer"},
    "t_start_s": _NUMBER,
    "t_end_s": _NUMBER,
    "duration_s": _NUMBER,
    "n_samples": {"type": "integer"},
    "rms_residual": _NUMBER,
    "status": _STRING,
    "detail": _STRING,
    "speed_fraction": _NUMBER,
    "direction_x": _NUMBER,
    "direction_y": _NUMBER,
    "direction_z": _NUMBER,
    "mode": _STRING,
    "modules": _STRING,
    "t_issued_s": _NUMBER,
}
_EVENT_FIELDS = {
    "index": {"type": "integer"},
    "kind": _STRING,
    "t_start_s": _NUMBER,
    "t_end_s": _NUMBER,
    "duration_s": _NUMBER,
    "size": _NUMBER,
    "unit": _STRING,
    "detail": _STRING,
}


def _num(value: object) -> float | None:
    """A finite float, else None (JSON null)."""
    if value is None or isinstance(value, bool):
        return None
    try:
        f = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _schema(topic: str, fields: dict[str, dict]) -> dict:
    props = {"entity": {"type": "string", "description": "ship id, or robot/axis"}}
    props.update(fields)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": _SCHEMA_NAMES[topic],
        "description": _DESCRIPTIONS[topic],
        "type": "object",
        "properties": props,
        "required": ["entity"],
        "additionalProperties": False,
    }


def axis_fields(result: EntityResult) -> tuple[str, ...]:
    """Field name of each output column of ``result``'s fit.

    ``vx, vy, vz`` for a velocity fit of a ship, ``x, y, z`` for a position fit,
    ``output`` for a single-output process (or the experiment's axis names).
    """
    ex = result.experiment
    if ex is None:
        return ()
    k = ex.k
    if len(ex.axis_names) == k and not (k == 1 and result.kind == "table"):
        names = tuple(str(a) for a in ex.axis_names)
    elif k == 3:
        names = AXES
    elif k == 1:
        return ("output",)
    else:
        names = tuple(str(i) for i in range(k))
    prefix = "v" if result.measured == "velocity" else ""
    return tuple(f"{prefix}{a}" for a in names)


def _ns(t0_ns: int, t_s: float | None) -> int:
    """A time in s from the origin as a log time on the recording's clock, ns (>= 0)."""
    if t_s is None or not math.isfinite(t_s):
        return int(t0_ns)
    return max(int(t0_ns) + int(round(t_s * 1e9)), 0)


def _dumps(msg: dict) -> bytes:
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()


def _sample_messages(result: EntityResult, t0_ns: int) -> Iterable[tuple[int, str, dict]]:
    fit = result.fit
    if fit is None:
        return
    fields = axis_fields(result)
    t = np.asarray(fit.experiment.t, dtype=float)
    for topic, values in ((FIT_TOPIC, fit.fittedvalues), (RESIDUAL_TOPIC, fit.resid)):
        v = np.asarray(values, dtype=float)
        for i in range(t.size):
            msg: dict = {"entity": result.entity, "t_s": float(t[i])}
            for j, name in enumerate(fields):
                msg[name] = _num(v[i, j])
            yield _ns(t0_ns, float(t[i])), topic, msg


def _segment_messages(result: EntityResult, t0_ns: int) -> Iterable[tuple[int, str, dict]]:
    for n, s in enumerate(result.segments):
        direction = list(s.direction) + [None] * (3 - len(s.direction))
        start, end = _num(s.t_start_s), _num(s.t_end_s)
        yield (
            _ns(t0_ns, start),
            SEGMENTS_TOPIC,
            {
                "entity": result.entity,
                "index": n,
                "t_start_s": start,
                "t_end_s": end,
                "duration_s": end - start if start is not None and end is not None else None,
                "n_samples": int(s.n_samples),
                "rms_residual": _num(s.rms_residual),
                "status": s.status,
                "detail": s.detail,
                "speed_fraction": _num(s.speed_fraction),
                "direction_x": _num(direction[0]),
                "direction_y": _num(direction[1]),
                "direction_z": _num(direction[2]),
                "mode": s.mode,
                "modules": "+".join(s.modules),
                "t_issued_s": _num(s.t_issued_s),
            },
        )


def _event_messages(result: EntityResult, t0_ns: int) -> Iterable[tuple[int, str, dict]]:
    for n, e in enumerate(getattr(result, "events", None) or ()):
        start, end = _num(e.t_start_s), _num(e.t_end_s)
        yield (
            _ns(t0_ns, start),
            EVENTS_TOPIC,
            {
                "entity": result.entity,
                "index": n,
                "kind": e.kind,
                "t_start_s": start,
                "t_end_s": end,
                "duration_s": end - start if start is not None and end is not None else None,
                "size": _num(e.size),
                "unit": e.unit,
                "detail": e.detail,
            },
        )


def _parameter_row(row: dict) -> dict:
    out: dict = {}
    for key, value in row.items():
        if key == "file":
            continue
        if isinstance(value, str):
            out[key] = value
        elif key in ("n_segments", "n_samples"):
            out[key] = int(value)
        else:
            out[key] = _num(value)
    return out


def _parameter_messages(result: EntityResult, t0_ns: int) -> Iterable[tuple[int, str, dict]]:
    times: list[float | None] = [None]
    if result.fit is not None and result.fit.experiment.t.size:
        t = np.asarray(result.fit.experiment.t, dtype=float)
        times = [float(t.min()), float(t.max())]
    for row in result.rows():
        msg = _parameter_row(row)
        for ts in dict.fromkeys(times):  # once when the fit has one sample time
            yield _ns(t0_ns, ts), PARAMETERS_TOPIC, msg


def annotation_messages(file_result: FileResult, t0_ns: int) -> list[tuple[int, str, dict]]:
    """Every annotation of ``file_result`` as ``(log_time_ns, topic, message)``.

    Parameters
    ----------
    file_result : FileResult
        One recording's identification.
    t0_ns : int
        Origin of the results' times on the recording's clock, ns.

    Returns
    -------
    list of (int, str, dict)
        In log-time order (stable: within one time, by entity and topic as made).
    """
    out: list[tuple[int, str, dict]] = []
    for r in file_result.entities:
        out += _sample_messages(r, t0_ns)
        out += _segment_messages(r, t0_ns)
        out += _event_messages(r, t0_ns)
        out += _parameter_messages(r, t0_ns)
    out.sort(key=lambda m: m[0])
    return out


def schemas(messages: Sequence[tuple[int, str, dict]]) -> dict[str, dict]:
    """The JSON Schema of each annotation topic, holding the fields ``messages`` use.

    Sample topics list the axis fields that occur; the parameters topic every column
    of :meth:`~ident.results.EntityResult.rows`. All five topics are always present.
    """
    axis: dict[str, None] = {}
    params: dict[str, dict] = {}
    for _t, topic, msg in messages:
        if topic == FIT_TOPIC:
            axis.update(dict.fromkeys(k for k in msg if k not in ("entity", "t_s")))
        elif topic == PARAMETERS_TOPIC:
            for k, v in msg.items():
                if k != "entity" and k not in params:
                    params[k] = (
                        _STRING
                        if isinstance(v, str)
                        else {"type": "integer"}
                        if k in ("n_segments", "n_samples")
                        else _NUMBER
                    )
    sample = {"t_s": {"type": "number"}}
    sample.update({a: _NUMBER for a in axis})
    return {
        FIT_TOPIC: _schema(FIT_TOPIC, sample),
        RESIDUAL_TOPIC: _schema(RESIDUAL_TOPIC, sample),
        SEGMENTS_TOPIC: _schema(SEGMENTS_TOPIC, _SEGMENT_FIELDS),
        EVENTS_TOPIC: _schema(EVENTS_TOPIC, _EVENT_FIELDS),
        PARAMETERS_TOPIC: _schema(PARAMETERS_TOPIC, params),
    }


def mapped_origin_ns(
    path: str | os.PathLike,
    *,
    command: Sequence[str] | None = None,
    state: Sequence[str] | None = None,
    entity: Sequence[str] | str | None = None,
    time: str | None = None,
    preset: str | None = None,
) -> int:
    """The time origin of a mapped recording's results, ns (its first mapped message).

    Takes the arguments of :func:`ident.mapped.identify_mapped` (reads the recording
    the same way).
    """
    from ident.mapping import read_mapped, resolve_preset

    commands, states, t = resolve_preset(preset, command, state, time)
    return int(read_mapped(path, command=commands, state=states, entity=entity, time=t).t0_ns)


def _read(source: str, records: Iterable) -> Iterable:
    """The records of the reader; anything the reader raises becomes a LogReadError.

    Decompression libraries raise their own types (``zstandard.ZstdError``, lz4's
    ``RuntimeError``); a bad CRC is a ``ValueError``; a cut file ``EndOfFile``.
    """
    it = iter(records)
    while True:
        try:
            record = next(it)
        except StopIteration:
            return
        except Exception as exc:  # noqa: BLE001 - any reader failure is bad input here
            raise LogReadError(
                f"{source}: cannot copy the recording ({type(exc).__name__}: {exc})"
            ) from exc
        yield record


def _copy(source: str, records: Iterable, writer, *, reserved: Iterable[str]) -> int | None:
    """Copy every record of ``records`` to ``writer``; the earliest message log time."""
    from mcap.records import Attachment, Channel, Message, Metadata, Schema

    reserved = set(reserved)
    schema_ids: dict[int, int] = {0: 0}
    channel_ids: dict[int, int] = {}
    t0: int | None = None
    for record in _read(source, records):
        if isinstance(record, Schema):
            if record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(
                    name=record.name, encoding=record.encoding, data=bytes(record.data)
                )
        elif isinstance(record, Channel):
            if record.id in channel_ids:
                continue
            if record.topic in reserved:
                raise UsageError(
                    f"{source}: already holds topic {record.topic!r} (an annotated copy?): "
                    "annotate the original recording"
                )
            if record.schema_id not in schema_ids:
                raise LogReadError(
                    f"{source}: channel {record.id} ({record.topic}) names schema "
                    f"{record.schema_id}, which is not defined before it"
                )
            channel_ids[record.id] = writer.register_channel(
                topic=record.topic,
                message_encoding=record.message_encoding,
                schema_id=schema_ids[record.schema_id],
                metadata=dict(record.metadata),
            )
        elif isinstance(record, Message):
            if record.channel_id not in channel_ids:
                raise LogReadError(
                    f"{source}: message on channel {record.channel_id}, which is not defined "
                    "before it"
                )
            writer.add_message(
                channel_id=channel_ids[record.channel_id],
                log_time=record.log_time,
                data=bytes(record.data),
                publish_time=record.publish_time,
                sequence=record.sequence,
            )
            t0 = record.log_time if t0 is None else min(t0, record.log_time)
        elif isinstance(record, Attachment):
            writer.add_attachment(
                create_time=record.create_time,
                log_time=record.log_time,
                name=record.name,
                media_type=record.media_type,
                data=bytes(record.data),
            )
        elif isinstance(record, Metadata):
            writer.add_metadata(name=record.name, data=dict(record.metadata))
    return t0


def write_annotated(
    source: str | os.PathLike,
    out: str | os.PathLike,
    file_result: FileResult,
    *,
    t0_ns: int | None = None,
) -> int:
    """Copy the MCAP recording ``source`` to ``out``, adding ``file_result`` as channels.

    Parameters
    ----------
    source : str or PathLike
        The recording that was identified (any MCAP file).
    out : str or PathLike
        The annotated copy (written atomically; must not be ``source``).
    file_result : FileResult
        Its identification (:func:`ident.identify` or
        :func:`ident.mapped.identify_mapped`).
    t0_ns : int, optional
        Origin of the results' times on the recording's clock, ns. Default: the
        earliest message log time, which is the origin :func:`ident.read.read_log`
        uses; a mapped recording passes :func:`mapped_origin_ns`.

    Returns
    -------
    int
        The number of annotation messages written.

    Raises
    ------
    LogReadError
        ``source`` cannot be read or copied (not MCAP, cut short, a bad CRC).
    UsageError
        ``out`` is ``source``, or ``source`` already holds an ``/ident/...`` topic.
    OutputError
        ``out`` cannot be written; nothing is left under its name.
    """
    from mcap.exceptions import McapError
    from mcap.records import Header
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    source, out = str(source), str(out)
    if os.path.exists(out) and os.path.exists(source) and os.path.samefile(source, out):
        raise UsageError(f"{out}: --annotate must name a new file, not the recording itself")
    target = AtomicFile(out, "wb")
    try:
        fh = open(source, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        target.discard()
        raise LogReadError(f"{source}: cannot read ({exc.strerror or exc})") from exc
    try:
        with fh:
            reader = StreamReader(fh, validate_crcs=True)
            records = iter(reader.records)
            try:
                header = next(records)
            except (McapError, StopIteration, struct.error, ValueError) as exc:
                raise LogReadError(f"{source}: not an MCAP file ({exc or 'empty'})") from exc
            if not isinstance(header, Header):
                raise LogReadError(f"{source}: not an MCAP file (no header record)")
            writer = Writer(target.stream, compression=CompressionType.ZSTD)
            writer.start(profile=header.profile, library=f"ident/{__version__} (annotate)")
            first = _copy(source, records, writer, reserved=TOPICS)
        origin = t0_ns if t0_ns is not None else (first if first is not None else 0)
        messages = annotation_messages(file_result, int(origin))
        ids = {}
        for topic, schema in schemas(messages).items():
            sid = writer.register_schema(
                name=_SCHEMA_NAMES[topic], encoding="jsonschema", data=_dumps(schema)
            )
            ids[topic] = writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        sequence = {topic: 0 for topic in TOPICS}
        for log_time, topic, msg in messages:
            sequence[topic] += 1
            writer.add_message(
                channel_id=ids[topic],
                log_time=log_time,
                data=_dumps(msg),
                publish_time=log_time,
                sequence=sequence[topic],
            )
        writer.finish()
    except OSError as exc:
        target.discard()
        if isinstance(exc, (LogReadError, OutputError)):
            raise
        raise OutputError(f"{Path(out)}: cannot write output ({exc.strerror or exc})") from exc
    except BaseException:
        target.discard()
        raise
    target.commit()
    return len(messages)
