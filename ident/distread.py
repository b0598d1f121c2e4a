"""Reading on the workers of a Dask cluster: one task per file, or per chunk range.

The read half of :mod:`ident.distributed`'s task graph. Each file is planned on a
worker first (:func:`ident.chunkranges.plan_ranges`: its first bytes and summary
only). A file too small to split, or one whose ranges could differ from the whole
(see :mod:`ident.chunkranges`), is read by one task: :func:`ident.read.read_log`,
kept in the worker's memory. A large file is read by one task per chunk range of
about :data:`~ident.chunkranges.RANGE_BYTES`, each holding only its range's tables.

Only metadata comes back to the client (:class:`_Meta`: no table). The per-entity
tables are then cut out on the worker that holds them: one **pick** per entity and
file, or per entity and range, and for a file read in ranges one **join** per entity
that puts its range pieces together in file order (a few small tables moved between
workers, never through the client). So no task holds more than one file's decoded
tables, or one range's for a large file. At most one read per worker thread waits
for its picks (flow control here).

If the ranges of a file turn out not to add up to it (a corrupt chunk, a message the
fast decoder refuses, a count or CRC that does not match), their results are dropped
and the file is read again by one task, which reports the problem exactly as a local
run does.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

from ident.distributed import _caught, _distributed, _result, _threads
from ident.errors import IdentError, InternalError

__all__ = ["read_all"]


# --------------------------------------------------------------------------- worker side
def _read(path: str, strict: bool, skip_corrupt: bool):
    """Worker: one file read, ``(Log or the IdentError that stopped it, warnings)``."""
    from ident.logformat import STATE_TOPIC
    from ident.read import read_log, require_topic

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            log = read_log(path, strict=strict, skip_corrupt=skip_corrupt)
            require_topic(log, STATE_TOPIC)
        except InternalError:
            raise
        except IdentError as exc:
            log = exc
    return log, _caught(caught)


@dataclass(frozen=True, slots=True)
class _Meta:
    """What the client learns of one file: no table."""

    path: str
    error: IdentError | None = None
    t0_ns: int = 0
    names: tuple[str, ...] = ()
    spans: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    caught: tuple = ()


def _meta(read) -> _Meta:
    """Worker: the metadata of a read file."""
    from ident.join import _span_ns

    log, caught = read
    if isinstance(log, Exception):
        return _Meta(path="", error=log, caught=tuple(caught))
    spans = {name: _span_ns(log, e) for name, e in log.entities.items()}
    return _Meta(
        path=log.path,
        t0_ns=int(log.t0_ns),
        names=tuple(log.entities),
        spans=spans,
        warnings=tuple(log.warnings),
        caught=tuple(caught),
    )


def _copy(e):
    from ident.logdata import EntityLog

    return EntityLog(
        e.entity,
        states=e.states.copy(),
        commands=e.commands.copy(),
        modules=e.modules.copy(),
        attributes=dict(e.attributes),
    )


def _pick(read, name: str):
    """Worker: one entity's tables of a read file, copied (the file's can go)."""
    return _copy(read[0].entities[name])


def _pick_range(got, name: str):
    """Worker: one entity's tables of a read chunk range, copied."""
    return _copy(got.log.entities[name])


def _read_range(plan, k: int):
    """Worker: range ``k`` of a planned file; any warning makes it not clean."""
    from dataclasses import replace

    from ident.chunkranges import read_range

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = read_range(plan, k)
    return replace(got, log=None, clean=False) if caught else got


def _range_meta(got):
    """Worker: a range's read without its tables."""
    from dataclasses import replace

    return replace(got, log=None)


def _join(name: str, *pieces):
    """Worker: one entity of a file read in ranges, from its pieces in file order."""
    from ident.chunkranges import join_pieces

    return join_pieces(name, list(pieces))


def _span(e, t0_ns: int):
    """Worker: an entity's time span (:func:`ident.join._span_ns`) in its file."""
    from ident.join import _span_ns
    from ident.logdata import Log

    return _span_ns(Log(path="", t0_ns=t0_ns, topics=(), entities={}), e)


# --------------------------------------------------------------------------- client side
def _plans(client, paths, range_bytes: int | None) -> list:
    """Each file's chunk-range plan (None: read it whole), planned on the workers."""
    if range_bytes is None:
        from ident.chunkranges import RANGE_BYTES

        range_bytes = RANGE_BYTES
    if range_bytes <= 0:
        return [None] * len(paths)
    from ident.chunkranges import plan_ranges

    futures = [client.submit(plan_ranges, p, range_bytes, pure=False) for p in paths]
    return [_result(f) for f in futures]


def read_all(
    client, paths, strict: bool, skip_corrupt: bool, *, range_bytes=None, spans: bool = True
) -> tuple[list[_Meta], dict]:
    """Read every file on the workers.

    Returns each file's :class:`_Meta` and the pick futures per (file position,
    entity). ``range_bytes``: split files of twice this or more into chunk ranges
    (None: :data:`~ident.chunkranges.RANGE_BYTES`; 0: never). ``spans``: whether the
    entities' time spans are needed (to group rotated files into recordings).
    """
    from ident.chunkranges import entity_order, ranges_agree

    distributed = _distributed()
    plans = _plans(client, [str(p) for p in paths], range_bytes)
    metas: list[_Meta | None] = [None] * len(paths)
    picks: dict[tuple[int, str], Any] = {}
    # units of reading, in file order: (file, None) whole, (file, k) a range
    pending: list[tuple[int, int | None]] = []
    for n, plan in enumerate(plans):
        pending += [(n, None)] if plan is None else [(n, k) for k in range(len(plan.spans))]
    pending.reverse()
    flight = distributed.as_completed(loop=client.loop)
    where: dict[Any, tuple[int, int | None, Any]] = {}
    ranges: dict[int, dict[int, tuple[Any, Any]]] = {}  # file -> k -> (read, meta)

    def submit_next() -> None:
        n, k = pending.pop()
        if k is None:
            read = client.submit(_read, str(paths[n]), strict, skip_corrupt, pure=False, priority=0)
            meta = client.submit(_meta, read, pure=False, priority=20)
        else:
            read = client.submit(_read_range, plans[n], k, pure=False, priority=0)
            meta = client.submit(_range_meta, read, pure=False, priority=20)
        where[meta] = (n, k, read)
        flight.add(meta)

    def finish_ranges(n: int) -> None:
        plan, got = plans[n], ranges.pop(n)
        reads = [got[k][1] for k in range(len(plan.spans))]
        if not ranges_agree(plan, reads) or not any(r.states for r in reads):
            pending.append((n, None))
            return
        names = entity_order(reads)
        futures = {}
        for name in names:
            parts = [
                client.submit(_pick_range, got[k][0], name, pure=False, priority=10)
                for k, r in enumerate(reads)
                if name in r.names
            ]
            futures[name] = client.submit(_join, name, *parts, pure=False, priority=10)
            picks[(n, name)] = futures[name]
        spans_of = {}
        if spans:
            span_futures = {
                name: client.submit(_span, f, plan.t0_ns, pure=False, priority=15)
                for name, f in futures.items()
            }
            spans_of = {name: _result(f) for name, f in span_futures.items()}
        metas[n] = _Meta(path=plan.path, t0_ns=plan.t0_ns, names=tuple(names), spans=spans_of)

    for _ in range(min(_threads(client), len(pending))):
        submit_next()
    for meta_future in flight:
        n, k, read = where.pop(meta_future)
        meta = _result(meta_future)
        if k is None:
            if meta.error is None:
                for name in meta.names:
                    picks[(n, name)] = client.submit(_pick, read, name, pure=False, priority=10)
            metas[n] = meta
        else:
            ranges.setdefault(n, {})[k] = (read, meta)
            if len(ranges[n]) == len(plans[n].spans):
                finish_ranges(n)
        del read, meta_future
        if pending:
            submit_next()
    return metas, picks  # type: ignore[return-value]
