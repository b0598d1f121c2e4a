"""The same fits on a Dask cluster: ``--scheduler ADDRESS`` / ``client=``.

The unit of work is the one of a local run (:mod:`ident.parallel`): one entity of
one recording, after reading and joining. Only the executor changes: the tasks run
on the workers of a ``dask.distributed`` cluster, and the files are read there, not
in this process. Nothing here is imported (and nothing of Dask) without a scheduler.

The task graph
--------------
1. **read** (:mod:`ident.distread`), on the workers: one task per file
   (:func:`ident.read.read_log`; a URL is read through fsspec, :mod:`ident.storage`),
   or for a large file one task per chunk range (:mod:`ident.chunkranges`, from the
   chunk index), each kept in its worker's memory. A file that cannot be read is its
   error, as a value (an ``error`` entry of the output, as locally), not a failed task.
2. **meta**: what the planner needs and no table -- the path, the first message
   time, the warnings, and each entity's first and last state time and sample
   spacing. Only this comes back to the client.
3. **pick** (one per entity and file, or per entity and range, then one **join** per
   entity of a file read in ranges): that entity's tables, copied out, so the file's
   tables are freed as soon as its picks ran. At most one read per worker thread is
   in flight before its picks (flow control), so a worker holds one file's (or
   range's) decoded tables at a time, plus partials.
4. The client groups the files into recordings from the metadata alone
   (:func:`ident.join.plan_groups`, the rule of a local run). This is the shuffle:
   each entity's partials, wherever they were read, become the inputs of one
   **fit** task, which Dask moves to the worker that runs it (worker to worker,
   never through the client). The fit joins the pieces (:mod:`ident.join`) and runs
   the local per-entity job (:func:`ident.logfit._entity_job`).
5. The results are gathered as they complete (progress over entities) and
   assembled into the same :class:`~ident.results.FileResult` objects as locally.

Faults
------
A worker that dies loses its tasks and the data it held; the scheduler reruns
them elsewhere from the graph (re-reading a file if a lost partial needs it). A
task that kills its worker three times (Dask's ``allowed-failures``) is an
:class:`~ident.errors.InternalError`. Warnings raised on a worker are re-issued
here, in file and then entity order.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Sequence
from typing import Any

from ident._dist import install_hint
from ident.errors import (
    ConfigError,
    EntityNotFoundError,
    IdentError,
    InsufficientDataError,
    InternalError,
)

__all__ = [
    "CONNECT_TIMEOUT_S",
    "ENV_ADDRESS",
    "check_logs_on",
    "check_paths_on",
    "connect",
    "identify_logs_on",
    "resolve_client",
    "run_each_on",
    "scheduler_address",
]

#: The environment variable naming the scheduler when ``--scheduler`` is not given.
ENV_ADDRESS = "DASK_SCHEDULER_ADDRESS"
#: How long to try to reach a scheduler before giving up, s.
CONNECT_TIMEOUT_S = 5.0

_DASK_HINT = install_hint("dask")


def _distributed():
    try:
        import distributed
    except ImportError as exc:
        raise ConfigError(f"a Dask scheduler needs dask.distributed: {_DASK_HINT}") from exc
    return distributed


def scheduler_address(value: str | None) -> str | None:
    """``--scheduler``'s value, else :data:`ENV_ADDRESS` from the environment, else None."""
    if value:
        return value
    return os.environ.get(ENV_ADDRESS) or None


def connect(address: str, timeout_s: float | None = None):
    """A :class:`distributed.Client` of the scheduler at ``address``.

    Raises
    ------
    ConfigError
        dask.distributed is not installed (the message names the install command),
        or the scheduler cannot be reached within ``timeout_s`` (default
        :data:`CONNECT_TIMEOUT_S`).
    """
    distributed = _distributed()
    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    try:
        return distributed.Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(
            f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s ({why})"
        ) from exc


def resolve_client(client) -> tuple[Any, bool]:
    """``client=`` as a Client: an address string is connected to (and owned: the
    caller closes it); a Client is used as it is."""
    if isinstance(client, str):
        return connect(client), True
    distributed = _distributed()
    if not isinstance(client, distributed.Client):
        raise TypeError(
            f"client must be a distributed.Client or a scheduler address, not {type(client).__name__}"
        )
    return client, False


def dashboard_link(client) -> str | None:
    """The cluster's dashboard URL, or None when it has none."""
    try:
        info = client.scheduler_info()
        if "dashboard" not in info.get("services", {}):
            return None
        return client.dashboard_link
    except Exception:  # no dashboard service: nothing to show
        return None


# --------------------------------------------------------------------------- worker side
def _caught(caught) -> list[tuple[type, str]]:
    return [(w.category, str(w.message)) for w in caught]


def _reissue(caught: Sequence[tuple[type, str]]) -> None:
    for category, message in caught:
        warnings.warn(message, category, stacklevel=3)


def _then_check(out, check):
    """Worker: the entity's checks right after its fit (``check``: thresholds and the
    expected catalogue, or None), and the warnings they raised."""
    if check is None:
        return None, []
    from ident.validate import _validate_job, expected_ship

    th, catalogue = check
    er = out[0]
    ship, miss = expected_ship(er, catalogue)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        v = _validate_job(er, th, ship, None, miss)
    return v, _caught(caught)


def _fit(e, timing: str, tick_s: float | None, robust: bool, check=None):
    """Worker: the local per-entity job of an entity of one file (and its checks)."""
    from ident.logfit import _entity_job

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = _entity_job(e, timing, tick_s, robust, ())
    return (out, _caught(caught), *_then_check(out, check))


def _fit_joined(
    name: str,
    files: tuple,
    links: list,
    pieces: dict,
    timing: str,
    tick_s: float | None,
    robust: bool,
    check=None,
):
    """Worker: join an entity's pieces across the files of its recording
    (:mod:`ident.join`, as locally), then the local per-entity job (and its checks).

    ``files`` is ``(position, path, t0_ns)`` of each file of the recording in time
    order; ``pieces`` maps a position to the entity's tables in that file."""
    from ident.join import _join
    from ident.logdata import Log
    from ident.logfit import _entity_job

    logs = {
        i: Log(path=path, t0_ns=t0, topics=(), entities={name: pieces[i]} if i in pieces else {})
        for i, path, t0 in files
    }
    group = _join(logs, [i for i, _, _ in files], {name: links})  # type: ignore[arg-type]
    (e,) = group.entities
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = _entity_job(e, timing, tick_s, robust, tuple(group.notes.get(name, ())))
    return (out, _caught(caught), *_then_check(out, check))


def _call(func: Callable, args: tuple):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = func(*args)
    return out, _caught(caught)


# --------------------------------------------------------------------------- client side
def _threads(client) -> int:
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:
        return 1


def _result(future):
    """A finished future's value; a worker that kept dying is an InternalError."""
    try:
        return future.result()
    except (InternalError, IdentError):
        raise
    except Exception as exc:
        if type(exc).__name__ == "KilledWorker":
            raise InternalError(f"a task kept killing its Dask worker ({exc})") from exc
        raise


def identify_logs_on(
    client,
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
    range_bytes: int | None = None,
) -> tuple[list, list[tuple[int, str, IdentError]]]:
    """:func:`ident.pipeline.identify_logs` on a Dask cluster: the same results.

    Parameters
    ----------
    client : distributed.Client
    paths, separate, entity, timing, tick_s, robust, strict, skip_corrupt
        As :func:`ident.pipeline.identify_logs`.
    progress : bool
        A progress bar over the entities (tqdm, on stderr).
    range_bytes : int, optional
        Read a file of twice this size or more in chunk ranges of about this many
        bytes, one task each (:mod:`ident.distread`); None:
        :data:`ident.chunkranges.RANGE_BYTES` (64 MiB); 0: every file by one task.

    Returns
    -------
    results : list of FileResult
    bad : list of (int, str, IdentError)
        As :func:`ident.pipeline.identify_logs`.
    """
    kw = dict(timing=timing, tick_s=tick_s, robust=robust, strict=strict, range_bytes=range_bytes)
    kw.update(skip_corrupt=skip_corrupt, progress=progress, separate=separate, entity=entity)
    results, bad, _ = _run_logs(client, paths, check=None, **kw)
    return results, bad


def _run_logs(
    client,
    paths,
    *,
    separate: bool,
    entity: str | None,
    timing: str,
    tick_s: float | None,
    robust: bool,
    strict: bool,
    skip_corrupt: bool,
    progress: bool,
    check,
    range_bytes: int | None = None,
):
    """The fits (and with ``check``, the checks) of logs: results, bad, validations."""
    from ident.join import plan_groups
    from ident.results import FileResult

    paths = [os.fspath(p) for p in paths]
    from ident.distread import read_all

    need_spans = not separate and len(paths) > 1
    metas, picks = read_all(
        client, paths, strict, skip_corrupt, range_bytes=range_bytes, spans=need_spans
    )
    bad: list[tuple[int, str, IdentError]] = []
    good: list[int] = []
    for n, meta in enumerate(metas):
        _reissue(meta.caught)
        if meta.error is not None:
            bad.append((n, paths[n], meta.error))
        else:
            good.append(n)
    if separate or len(paths) == 1:
        groups, links = [[n] for n in good], {}
    else:
        pieces: dict[str, list] = {}
        for k, n in enumerate(good):
            for name in metas[n].names:
                span = metas[n].spans[name]
                if span is not None:
                    pieces.setdefault(name, []).append((span, k))
        local, links_k = plan_groups([metas[n].t0_ns for n in good], pieces)
        groups = [[good[k] for k in g] for g in local]
        links = {name: [(good[i], good[j]) for i, j in ij] for name, ij in links_k.items()}

    # the plan of each recording: its label, entities and one fit task each
    plans = []
    kw = dict(timing=timing, tick_s=tick_s, robust=robust, check=check)
    for index in groups:
        ms = [metas[n] for n in index]
        label = "+".join(m.path for m in ms)
        names: list[str] = []
        for m in ms:
            names += [x for x in m.names if x not in names]
        chosen = names
        error = None
        if entity is not None:
            chosen = [x for x in names if x == entity]
            if not chosen:
                shown = ", ".join(names[:10]) + (" ..." if len(names) > 10 else "")
                error = EntityNotFoundError(f"{label}: no entity {entity!r} (entities: {shown})")
        tasks = []
        for name in chosen if error is None else ():
            if len(index) == 1:
                tasks.append(
                    client.submit(_fit, picks[(index[0], name)], **kw, pure=False, priority=5)
                )
            else:
                files = tuple((n, metas[n].path, metas[n].t0_ns) for n in index)
                have = {n: picks[(n, name)] for n in index if (n, name) in picks}
                tasks.append(
                    client.submit(
                        _fit_joined,
                        name,
                        files,
                        links.get(name, []),
                        have,
                        **kw,
                        pure=False,
                        priority=5,
                    )
                )
        plans.append((index, label, ms, tasks, error))
    del picks  # the fit tasks hold what they need; the rest is released

    bar = None
    total = sum(len(p[3]) for p in plans)
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="entities", unit="entity", leave=False)
    done: dict[Any, Any] = {}
    try:
        distributed = _distributed()
        for f in distributed.as_completed([t for p in plans for t in p[3]], loop=client.loop):
            done[f.key] = _result(f)
            f.release()
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()

    results = []
    outs_of = [[done[t.key] for t in p[3]] for p in plans]
    for outs in outs_of:  # as locally: the fits' warnings, then the checks'
        for _, caught, _, _ in outs:
            _reissue(caught)
    for outs in outs_of:
        for _, _, _, caught in outs:
            _reissue(caught)
    for (index, label, ms, _tasks, error), outs in zip(plans, outs_of, strict=True):
        n = index[0]
        if error is not None:
            bad.append((n, label, error))
            continue
        entities = [r for (r, _), _, _, _ in outs]
        failures = [why for (_, why), _, _, _ in outs if why is not None]
        if entities and len(failures) == len(entities):
            more = f" (and {len(failures) - 1} more entities)" if len(failures) > 1 else ""
            bad.append((n, label, InsufficientDataError(f"{label}: {failures[0]}{more}")))
            continue
        result = FileResult(
            path=label,
            entities=tuple(entities),
            warnings=tuple(w for m in ms for w in m.warnings),
            files=tuple(m.path for m in ms) if len(ms) > 1 else (),
        )
        results.append((n, result, tuple(v for _, _, v, _ in outs)))
    results.sort(key=lambda r: r[0])
    bad.sort(key=lambda b: b[0])
    return [r for _, r, _ in results], bad, [v for _, _, v in results]


def check_logs_on(
    client,
    paths: Sequence[str | os.PathLike],
    thresholds=None,
    expect=None,
    **kwargs: Any,
):
    """Fit and check logs on a Dask cluster, each entity's checks in its fit's task.

    Parameters
    ----------
    client : distributed.Client
    paths : sequence of path
    thresholds : Thresholds, optional
    expect : sequence of Ship, optional
        As :func:`ident.validate.validate_identification`.
    **kwargs
        ``separate``, ``entity``, ``timing``, ``tick_s``, ``robust``, ``strict``,
        ``skip_corrupt``, ``progress``, ``range_bytes``, as :func:`identify_logs_on`.

    Returns
    -------
    results : list of FileResult
    bad : list of (int, str, IdentError)
    report : ValidationReport
        The checks of ``results``, as :func:`ident.validate.validate_identification`
        gives them.
    """
    from ident.checkreport import FileValidation, ValidationReport
    from ident.validate import Thresholds, catalogue_index

    th = thresholds or Thresholds()
    opts = dict(separate=False, entity=None, timing="auto", tick_s=None, robust=False)
    opts.update(strict=False, skip_corrupt=False, progress=False, range_bytes=None)
    unknown = set(kwargs) - set(opts)
    if unknown:
        raise TypeError(f"unexpected arguments: {', '.join(sorted(unknown))}")
    opts.update(kwargs)
    results, bad, checks = _run_logs(
        client, [os.fspath(p) for p in paths], check=(th, catalogue_index(expect)), **opts
    )
    files = tuple(FileValidation(f.path, v) for f, v in zip(results, checks, strict=True))
    return results, bad, ValidationReport(files, th)


def check_paths_on(client, paths, thresholds, expect, **identify_kwargs):
    """:func:`ident.check` of paths on a cluster: ``(Identification, ValidationReport)``;
    the first bad file raises, as :func:`ident.identify` does."""
    from ident.pipeline import _check_options
    from ident.results import Identification

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    for key in ("time", "input", "output"):
        if identify_kwargs.pop(key, None) is not None:
            raise ConfigError("client= (--scheduler) runs logs (MCAP), not tables")
    for key in ("jobs", "sep", "decimal"):
        identify_kwargs.pop(key, None)
    _check_options(identify_kwargs.get("timing", "auto"), identify_kwargs.get("tick_s"))
    results, bad, report = check_logs_on(client, paths, thresholds, expect, **identify_kwargs)
    if bad:
        raise bad[0][2]
    return Identification(files=tuple(results)), report


def run_each_on(client, func: Callable[..., Any], items: Sequence[tuple], progress=None) -> list:
    """:func:`ident.parallel.run_each` on a Dask cluster: ``[func(*item) ...]`` in order.

    The first item's (in order) exception is re-raised as it was raised; warnings
    raised on the workers are re-issued here, in item order.
    """
    if not items:
        return []
    distributed = _distributed()
    scattered = client.scatter([tuple(item) for item in items])
    futures = [client.submit(_call, func, item, pure=False) for item in scattered]
    index = {f.key: n for n, f in enumerate(futures)}
    outs: list[Any] = [None] * len(futures)
    errors: dict[int, BaseException] = {}
    for f in distributed.as_completed(futures, loop=client.loop):
        n = index[f.key]
        try:
            outs[n] = _result(f)
        except BaseException as exc:  # re-raised below, the first in order
            errors[n] = exc
        if progress is not None:
            progress.update(1)
    if errors:
        raise errors[min(errors)]
    results = []
    for out, caught in outs:
        _reissue(caught)
        results.append(out)
    return results
