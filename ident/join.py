"""One recording in several files: rotated logs joined per entity (docs/simulate.md).

Recorders split a long recording into files by size or time; a flight may start in
one file and end in the next, with the attributes repeated at the top of each. Files
given together whose entities continue across them are one recording:
:func:`join_logs` groups the logs read from them and joins each entity's tables.

Rule: an entity present in two logs continues from one into the other when its state
samples abut in time -- the later piece starts at most :data:`MAX_GAP_S` (or ten
sample spacings, if longer) after the earlier one ends, and overlaps it by at most
:data:`MAX_OVERLAP_S`. Logs linked by any continuing entity form one group (one
recording); a log that shares no continuing entity stays on its own, exactly as
before. Times of a group count from its earliest message. Attributes repeated across
the files are merged (the later file's value wins); a conflicting value is noted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ident.logdata import EntityLog, Log

__all__ = ["JoinedGroup", "join_logs", "plan_groups"]

#: largest gap between an entity's pieces in two files that still joins them, s
MAX_GAP_S = 5.0
#: largest overlap of two pieces that still joins them (slightly overlapping files), s
MAX_OVERLAP_S = 1.0


@dataclass(frozen=True, slots=True, eq=False)
class JoinedGroup:
    """Logs of one recording, their entities joined.

    Attributes
    ----------
    index : tuple of int
        Positions of the logs (in the list given), in time order.
    paths : tuple of str
    label : str
        ``path`` of one file, or the paths joined by ``+``.
    entities : list of EntityLog
        Times in s from the group's first message.
    notes : dict of str to list of str
        Per entity: which files were joined, conflicting attributes.
    warnings : tuple of str
    """

    index: tuple[int, ...]
    paths: tuple[str, ...]
    label: str
    entities: list[EntityLog]
    notes: dict[str, list[str]] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()


def _span_ns(log: Log, e: EntityLog) -> tuple[float, float, float] | None:
    """(first, last state time in absolute s, median spacing s) or None."""
    t = e.states["t_s"].to_numpy(dtype=float)
    t = t[np.isfinite(t)]
    if t.size == 0:
        return None
    spacing = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    t0 = log.t0_ns / 1e9
    return t0 + float(t.min()), t0 + float(t.max()), spacing


def _abut(a: tuple, b: tuple) -> bool:
    """Piece ``b`` (starting later) continues piece ``a``."""
    gap = b[0] - a[1]
    return -MAX_OVERLAP_S <= gap <= max(MAX_GAP_S, 10 * max(a[2], b[2]))


def join_logs(logs: list[Log]) -> list[JoinedGroup]:
    """Group logs into recordings and join each entity across its files.

    Parameters
    ----------
    logs : list of Log
        Logs read from the files given together.

    Returns
    -------
    list of JoinedGroup
        In order of each group's first log in ``logs``.
    """
    pieces: dict[str, list[tuple[tuple, int]]] = {}
    for i, log in enumerate(logs):
        for name, e in log.entities.items():
            span = _span_ns(log, e)
            if span is not None:
                pieces.setdefault(name, []).append((span, i))
    groups, links = plan_groups([log.t0_ns for log in logs], pieces)
    return [_join(logs, index, links) for index in groups]


def plan_groups(
    t0_ns: list[int], pieces: dict[str, list[tuple[tuple, int]]]
) -> tuple[list[list[int]], dict[str, list[tuple[int, int]]]]:
    """Which logs form one recording, from the entities' time spans alone.

    Parameters
    ----------
    t0_ns : list of int
        Each log's first message time, ns.
    pieces : dict of str to list of ((float, float, float), int)
        Per entity: (first and last state time in absolute s, median spacing s) and
        the log's position, for each log it has states in.

    Returns
    -------
    groups : list of list of int
        The logs' positions of each recording, in time order; recordings in order
        of their first position.
    links : dict of str to list of (int, int)
        Per entity: the pairs of logs its samples continue across.
    """
    n = len(t0_ns)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    links: dict[str, list[tuple[int, int]]] = {}
    for name, ps in pieces.items():
        ps = sorted(ps, key=lambda p: p[0][0])
        for (a, i), (b, j) in zip(ps, ps[1:], strict=False):
            if i != j and _abut(a, b):
                parent[find(j)] = find(i)
                links.setdefault(name, []).append((i, j))
    members: dict[int, list[int]] = {}
    for i in range(n):
        members.setdefault(find(i), []).append(i)
    groups = []
    for root in sorted(members, key=lambda r: min(members[r])):
        groups.append(sorted(members[root], key=lambda i: (t0_ns[i], i)))
    return groups, links


def _join(logs: list[Log], index: list[int], links: dict) -> JoinedGroup:
    paths = tuple(logs[i].path for i in index)
    if len(index) == 1:
        log = logs[index[0]]
        return JoinedGroup(
            (index[0],), paths, log.path, list(log.entities.values()), {}, log.warnings
        )
    t0 = min(logs[i].t0_ns for i in index)
    label = "+".join(paths)
    names: list[str] = []
    for i in index:
        names += [m for m in logs[i].entities if m not in names]
    entities, notes = [], {}
    for name in names:
        parts = [(i, logs[i].entities[name]) for i in index if name in logs[i].entities]
        shift = {i: (logs[i].t0_ns - t0) / 1e9 for i, _ in parts}
        tables = {}
        for table in ("states", "commands", "modules"):
            frames = []
            for i, e in parts:
                f = getattr(e, table)
                if len(f):
                    f = f.copy()
                    f["t_s"] = f["t_s"] + shift[i]
                    frames.append(f)
            if frames:
                joined = pd.concat(frames, ignore_index=True)
                tables[table] = joined.sort_values("t_s", kind="stable", ignore_index=True)
            else:
                tables[table] = getattr(parts[0][1], table)
        attributes: dict = {}
        said = []
        for i, e in parts:
            for key, value in e.attributes.items():
                if key in attributes and attributes[key] != value:
                    said.append(
                        f"declared {key} {attributes[key]!r} before {logs[i].path}, "
                        f"{value!r} in it: the later value is used"
                    )
                attributes[key] = value
        entities.append(EntityLog(name, attributes=attributes, **tables))
        files = [logs[i].path for i, e in parts if len(e.states)]
        ent_notes = []
        if len(files) > 1:
            ent_notes.append(f"one recording in {len(files)} files, joined: {', '.join(files)}")
            joined_pairs = {(i, j) for i, j in links.get(name, [])}
            with_states = [i for i, e in parts if len(e.states)]
            for a, b in zip(with_states, with_states[1:], strict=False):
                if (a, b) not in joined_pairs:
                    ent_notes.append(
                        f"its samples in {logs[a].path} and {logs[b].path} do not abut "
                        "in time: fitted together as one entity across the gap"
                    )
        notes[name] = ent_notes + said
    warnings = tuple(w for i in index for w in logs[i].warnings)
    return JoinedGroup(tuple(index), paths, label, entities, notes, warnings)
