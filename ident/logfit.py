"""Identification over logs: every entity of a file or of a rotated recording.

:func:`identify_log` and :func:`identify_logs` read the logs (:mod:`ident.read`, the
decoding spread over the pool), join rotated files per entity (:mod:`ident.join`)
and run one job per entity (:func:`ident.pipeline.identify_entity` in simulation
time) over ``jobs`` processes (:mod:`ident.parallel`).

With ``check`` (the thresholds and the expected catalogue), each entity's checks
(:func:`ident.validate.validate_entity`) run in its fit's job, as on a Dask cluster
(:mod:`ident.distributed`): the entity's result is not sent back to a worker for a
second pass. What the caller sees is what fitting everything and then checking
everything gives: the fits' warnings in entity order, then the checks' warnings in
entity order, and an error of a fit before any error of a check.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Sequence

from ident import assemble as asm
from ident.errors import EntityNotFoundError, IdentError, InsufficientDataError
from ident.logformat import STATE_TOPIC
from ident.results import EntityResult, FileResult

__all__ = ["check_logs", "identify_entity_log", "identify_log", "identify_logs"]


def identify_log(
    path: str | os.PathLike,
    *,
    entity: str | None = None,
    timing: str = "auto",
    tick_s: float | None = None,
    robust: bool = False,
    strict: bool = False,
    skip_corrupt: bool = False,
    progress: bool = False,
    jobs: int | None = 1,
) -> FileResult:
    """Identify every entity (or one) of an ident log.

    Parameters
    ----------
    path : str or PathLike
        An ident log (MCAP).
    entity : str, optional
        Only this entity.
    timing, tick_s, robust
        As :func:`identify_entity`.
    strict, skip_corrupt : bool
        As :func:`ident.read.read_log`.
    progress : bool
        A progress bar over the entities (tqdm).
    jobs : int or None
        Worker processes over the entities (:mod:`ident.parallel`); ``None``: the
        machine's cores; ``1``: in this process. The result is the same.

    Returns
    -------
    FileResult
        An entity that cannot be fitted is an entry with ``not fitted: <why>``.

    Raises
    ------
    InsufficientDataError
        When none of the selected entities can be fitted.
    EntityNotFoundError, TopicNotFoundError, LogReadError
        Bad input.
    """
    return _identify_log(
        path,
        entity=entity,
        timing=timing,
        tick_s=tick_s,
        robust=robust,
        strict=strict,
        skip_corrupt=skip_corrupt,
        progress=progress,
        jobs=jobs,
    )[0]


def _identify_log(
    path, *, entity, strict, skip_corrupt, check=None, **kw
) -> tuple[FileResult, tuple | None]:
    """:func:`identify_log`, with ``check``: ``(result, the entities' checks)``
    (:func:`_identify_entities`)."""
    from ident.parallel import read_log
    from ident.read import require_topic

    log = read_log(path, strict=strict, skip_corrupt=skip_corrupt, jobs=kw["jobs"])
    require_topic(log, STATE_TOPIC)
    names = list(log.entities)
    if entity is not None:
        if entity not in log.entities:
            shown = ", ".join(names[:10]) + (" ..." if len(names) > 10 else "")
            raise EntityNotFoundError(f"{path}: no entity {entity!r} (entities: {shown})")
        names = [entity]
    return _identify_entities(
        str(path), [log.entities[name] for name in names], log.warnings, check=check, **kw
    )


def identify_entity_log(
    e,
    *,
    timing: str = "auto",
    tick_s: float | None = None,
    robust: bool = False,
    notes: Sequence[str] = (),
) -> EntityResult:
    """Identify one :class:`~ident.read.EntityLog`: in simulation time where its
    server was under time dilation (:mod:`ident.timebase`), the dilation named as a
    ``time_dilation`` event and a note. ``notes`` (e.g. from joining files) lead the
    result's notes. InsufficientDataError as :func:`identify_entity`."""
    from ident.pipeline import identify_entity
    from ident.timebase import simulation_time

    states, commands, modules = e.states, e.commands, e.modules
    base = simulation_time(states, tick_s=tick_s) if len(states) else None
    events: list[dict] = []
    notes = list(notes)
    if base is not None:
        states, commands, modules = base.to_simulation(states, commands, modules)
        events = base.events()
        notes.append(base.note())
    r = identify_entity(
        e.entity,
        states,
        commands,
        modules,
        e.attributes,
        timing=timing,
        tick_s=tick_s,
        robust=robust,
        prior_events=events,
    )
    if notes:
        r = dataclasses.replace(r, notes=tuple(notes) + r.notes)
    return r


def _entity_job(
    e, timing: str, tick_s: float | None, robust: bool, extra: tuple[str, ...]
) -> tuple[EntityResult, str | None]:
    """One entity's work (in this process or a worker of :mod:`ident.parallel`): its
    result, and why it could not be fitted (None when it was)."""
    try:
        return identify_entity_log(
            e, timing=timing, tick_s=tick_s, robust=robust, notes=extra
        ), None
    except InsufficientDataError as exc:
        r = asm.empty_result(e.entity, str(exc), e.attributes)
        if extra:
            r = dataclasses.replace(r, notes=tuple(extra) + r.notes)
        return r, str(exc)


@dataclasses.dataclass(frozen=True)
class _Checked:
    """An entity's checks, run in its fit's job: the validation (None when a check
    crashed), the warnings the checks raised, and the crash (an InternalError)."""

    validation: object
    caught: tuple
    crash: BaseException | None


def _checked_job(e, timing, tick_s, robust, extra, check) -> tuple:
    """:func:`_entity_job`, then the entity's checks (``check``: the thresholds, the
    expected catalogue by name, :func:`ident.validate.catalogue_index`, and whether
    the result keeps its fit and samples). The checks' warnings and a crash are
    kept, not raised: the caller issues them after every fit's, as two passes
    would."""
    from ident.validate import _validate_job, expected_ship

    out = _entity_job(e, timing, tick_s, robust, extra)
    th, catalogue, keep_fits = check
    ship, miss = expected_ship(out[0], catalogue)
    validation, crash = None, None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            validation = _validate_job(out[0], th, ship, None, miss)
        except Exception as exc:  # an InternalError (a bug): raised after the fits
            crash = exc
    if not keep_fits:
        out = (_without_fits(out[0]), out[1])
    return out, _Checked(validation, tuple((w.category, str(w.message)) for w in caught), crash)


def _without_fits(r: EntityResult) -> EntityResult:
    """``r`` without its fits (so without its estimates), fitted-sample segments and
    raw states: a stub for a caller that reads only the checks."""
    configurations = tuple(dataclasses.replace(c, fit=None) for c in r.configurations)
    return dataclasses.replace(
        r, configurations=configurations, fit=None, sample_segment=None, states=None
    )


def _identify_entities(
    label: str,
    entities: Sequence,
    read_warnings: Sequence[str],
    *,
    timing: str,
    tick_s: float | None,
    robust: bool,
    notes: dict[str, Sequence[str]] | None = None,
    files: Sequence[str] = (),
    progress: bool = False,
    jobs: int | None = 1,
    check=None,
) -> tuple[FileResult, tuple | None]:
    """Identify entity logs into one FileResult named ``label``, ``jobs`` processes
    over the entities (:mod:`ident.parallel`); InsufficientDataError when none can be
    fitted. With ``check`` (:func:`_checked_job`), also each entity's
    :class:`_Checked`, else None."""
    from ident.parallel import run_each

    notes = notes or {}
    items = [(e, timing, tick_s, robust, tuple(notes.get(e.entity, ()))) for e in entities]
    if check is not None:
        items = [(*item, check) for item in items]
    bar = None
    if progress:
        from tqdm import tqdm

        name = os.path.basename(label) if len(label) <= 60 else label[:57] + "..."
        bar = tqdm(total=len(items), desc=name, unit="entity", leave=False)
    try:
        job = _entity_job if check is None else _checked_job
        done = run_each(job, items, jobs=jobs, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    checked = None
    if check is not None:
        done, checked = [out for out, _ in done], tuple(c for _, c in done)
    results = [r for r, _ in done]
    failures = [why for _, why in done if why is not None]
    if entities and len(failures) == len(entities):
        more = f" (and {len(failures) - 1} more entities)" if len(failures) > 1 else ""
        raise InsufficientDataError(f"{label}: {failures[0]}{more}")
    result = FileResult(
        path=label, entities=tuple(results), warnings=tuple(read_warnings), files=tuple(files)
    )
    return result, checked


def identify_logs(
    paths: Sequence[str | os.PathLike],
    *,
    separate: bool = False,
    entity: str | None = None,
    timing: str = "auto",
    tick_s: float | None = None,
    robust: bool = False,
    strict: bool = False,
    skip_corrupt: bool = False,
    progress: bool = False,
    jobs: int | None = 1,
) -> tuple[list[FileResult], list[tuple[int, str, IdentError]]]:
    """Identify logs given together, joining rotated files of one recording.

    Files whose entities continue across them (abutting in time) are one recording
    (:func:`ident.join.join_logs`): each entity is joined across the files before it
    is fitted, and the group is one :class:`FileResult` whose ``path`` is the files'
    names joined by ``+`` and whose ``files`` lists them. ``separate`` identifies
    each file on its own (:func:`identify_log`).

    Returns
    -------
    results : list of FileResult
        One per recording (file or group of files), in order of their first file.
    bad : list of (int, str, IdentError)
        Position in ``paths``, path and error of each file (or group) that could not
        be read or fitted; the others are still identified.
    """
    results, bad, _ = _logs(
        paths,
        separate=separate,
        entity=entity,
        timing=timing,
        tick_s=tick_s,
        robust=robust,
        strict=strict,
        skip_corrupt=skip_corrupt,
        progress=progress,
        jobs=jobs,
    )
    return results, bad


def check_logs(
    paths: Sequence[str | os.PathLike],
    thresholds=None,
    expect=None,
    **kwargs,
):
    """Fit and check logs, each entity's checks in its fit's job.

    The same as :func:`identify_logs` followed by
    :func:`ident.validate.validate_identification` (the same results, report,
    warnings and errors, in the same order), without a second pass over the pool.

    Parameters
    ----------
    paths : sequence of path
    thresholds : Thresholds, optional
    expect : sequence of Ship, optional
        As :func:`ident.validate.validate_identification`.
    **kwargs
        As :func:`identify_logs`.

    Returns
    -------
    results : list of FileResult
    bad : list of (int, str, IdentError)
        As :func:`identify_logs`.
    report : ValidationReport
        The checks of ``results``.

    Raises
    ------
    InternalError
        A check crashed (after every fit: a fit's own crash is raised first).
    """
    return _check_logs(paths, thresholds, expect, keep_fits=True, **kwargs)


def _check_logs(paths, thresholds, expect, *, keep_fits: bool, **kwargs):
    """:func:`check_logs`; with ``keep_fits`` False, for a caller that reads only the
    report and the errors (``ident check``): the workers send back each entity's
    result without its fits, samples and states (:func:`_without_fits`), a small
    part of the bytes, and the results returned are those stubs."""
    from ident.checkreport import FileValidation, ValidationReport
    from ident.validate import Thresholds, catalogue_index

    th = thresholds or Thresholds()
    check = (th, catalogue_index(expect), keep_fits)
    results, bad, checked = _logs(paths, check=check, **kwargs)
    for per_file in checked:  # as the second pass would: in entity order, up to a crash
        for c in per_file:
            for category, message in c.caught:
                warnings.warn(message, category, stacklevel=2)
            if c.crash is not None:
                raise c.crash
    files = tuple(
        FileValidation(f.path, tuple(c.validation for c in per_file))
        for f, per_file in zip(results, checked, strict=True)
    )
    return results, bad, ValidationReport(files, th)


def _logs(
    paths,
    *,
    separate: bool = False,
    entity: str | None = None,
    strict: bool = False,
    skip_corrupt: bool = False,
    check=None,
    timing: str = "auto",
    tick_s: float | None = None,
    robust: bool = False,
    progress: bool = False,
    jobs: int | None = 1,
) -> tuple[list[FileResult], list[tuple[int, str, IdentError]], list]:
    """:func:`identify_logs`, and with ``check`` each result's entities'
    :class:`_Checked` (in the order of the results)."""
    from ident.errors import InternalError
    from ident.join import join_logs
    from ident.parallel import read_log
    from ident.read import require_topic

    kw = dict(timing=timing, tick_s=tick_s, robust=robust, progress=progress, jobs=jobs)
    kw["check"] = check
    results: list[tuple[int, tuple[FileResult, tuple | None]]] = []
    bad: list[tuple[int, str, IdentError]] = []
    if separate or len(paths) == 1:
        for n, p in enumerate(paths):
            try:
                one = _identify_log(
                    p, entity=entity, strict=strict, skip_corrupt=skip_corrupt, **kw
                )
            except InternalError:
                raise
            except IdentError as exc:
                bad.append((n, str(p), exc))
                continue
            results.append((n, one))
        return _split(results, bad)
    logs, where = [], []
    for n, p in enumerate(paths):
        try:
            log = read_log(p, strict=strict, skip_corrupt=skip_corrupt, jobs=jobs)
            require_topic(log, STATE_TOPIC)
        except InternalError:
            raise
        except IdentError as exc:
            bad.append((n, str(p), exc))
            continue
        logs.append(log)
        where.append(n)
    for group in join_logs(logs):
        n = where[group.index[0]]
        entities = group.entities
        try:
            if entity is not None:
                entities = [e for e in entities if e.entity == entity]
                if not entities:
                    names = [e.entity for e in group.entities]
                    shown = ", ".join(names[:10]) + (" ..." if len(names) > 10 else "")
                    raise EntityNotFoundError(
                        f"{group.label}: no entity {entity!r} (entities: {shown})"
                    )
            one = _identify_entities(
                group.label,
                entities,
                group.warnings,
                notes=group.notes,
                files=group.paths if len(group.paths) > 1 else (),
                **kw,
            )
        except InternalError:
            raise
        except IdentError as exc:
            bad.append((n, group.label, exc))
            continue
        results.append((n, one))
    return _split(results, bad)


def _split(results: list, bad: list) -> tuple[list, list, list]:
    """Results and errors in file order: ``(results, bad, checks)``."""
    results.sort(key=lambda r: r[0])
    bad.sort(key=lambda b: b[0])
    return [r for _, (r, _) in results], bad, [c for _, (_, c) in results]
