"""The tables of an ident log (docs/log-format.md), as :func:`ident.read.read_log` returns them.

The result types (:class:`EntityLog`, :class:`Log`, :class:`EntityInfo`,
:class:`LogInfo`), the column layout of each table, and the checks both assembly
paths share (channel encodings and schema names, :func:`require_topic`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ident.errors import EntityNotFoundError, SchemaMismatchError, TopicNotFoundError
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    MODULE_TOPIC,
    SCHEMA_NAMES,
    STATE_TOPIC,
)
from ident.mcaprecords import ChannelInfo, TopicInfo

__all__ = ["EntityInfo", "EntityLog", "Log", "LogInfo", "require_topic"]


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
        NaN where a message lacks velocity or position. When any state message of the
        file carries the optional ``tick`` (format 1.1: the server's tick number, a
        non-negative integer), a float column ``tick`` too, NaN where a message has none.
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


# --------------------------------------------------------------------------- shared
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
