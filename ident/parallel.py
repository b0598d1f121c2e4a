"""Per-entity work across processes: ``jobs=N`` / ``--jobs N``.

Fitting and checking are per entity and independent, so :func:`run_each` runs one
call per entity in a process pool and returns the results in the entities' order,
exactly as a loop in this process would (``jobs=1`` *is* that loop).

Design
------
- **Unit of work**: one entity after reading and joining (its tables, an
  :class:`~ident.read.EntityLog`), or one :class:`~ident.results.EntityResult` to
  check. Workers return the frozen result; results and inputs pickle (numpy arrays,
  pandas objects, frozen dataclasses). A log is read once, by the parent, but
  :func:`read_log` hands its JSON decoding (two thirds of a read) to the pool: the
  parent walks, decompresses and checks the file while the workers decode batches of
  payloads into per-entity rows.
- **Start method**: ``forkserver`` where the platform has it (Linux, macOS), else
  ``spawn`` (Windows). Not ``fork``: the parent may hold threads (BLAS pools, tqdm's
  monitor) and forking a threaded process can deadlock. The fork server imports
  :mod:`ident.pipeline` and :mod:`ident.validate` once (``set_forkserver_preload``),
  and for ``ident report`` the drawing modules (matplotlib) too, so each worker
  starts by a cheap fork of an already-imported interpreter.
- **BLAS**: each worker is pinned to one BLAS/OpenMP thread (threadpoolctl) in its
  initializer, so N workers use N cores instead of fighting over them. ``jobs=1``
  pins this process too while it runs the items (restored after): a threaded BLAS
  sums in another order (fits differing in the 11th digit from the workers'), and on
  a loaded machine its threads fight the other processes (a 3600-sample ship's fit
  and check took 4.4 s of CPU with OpenBLAS's two threads, 1.0 s with one).
- **Pools**: one pool per ``jobs`` value, started on first use and kept for the
  process's lifetime (``fit`` then ``check`` reuse it; its processes start as work
  arrives, at most ``jobs``); none is started for a single item or ``jobs=1``.
- **Scripts**: as with any forkserver/spawn pool, a script that calls
  ``ident.identify(..., jobs=2)`` at import time needs the
  ``if __name__ == "__main__":`` guard (the CLI and notebooks need nothing).
- **Pickling**: results and inputs hold read-only mappings
  (:class:`types.MappingProxyType`, e.g. a check's ``data``, a ship's attributes),
  which plain pickle refuses; the pool's pickler sends them as the dict they wrap
  and rebuilds the read-only view (registered with multiprocessing's pickler only,
  not with :mod:`pickle` or :mod:`copyreg` globally).
- **Errors** propagate as in this process: the exception of the first item (in
  order) that raised is re-raised, with its type (an
  :class:`~ident.errors.IdentError` stays one; anything else is an ident bug, exit
  3). A worker that dies (killed, out of memory) is an
  :class:`~ident.errors.InternalError`. Warnings a worker raises are re-issued here,
  in item order.
- **Progress**: a tqdm bar passed in is advanced as each item completes, whichever
  worker ran it.
"""

from __future__ import annotations

import atexit
import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import os
import warnings
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.reduction import ForkingPickler
from types import MappingProxyType
from typing import Any

from ident.errors import ConfigError, InternalError

__all__ = ["default_jobs", "prestart", "read_log", "resolve_jobs", "run_each"]

_PRELOAD = ["ident.pipeline", "ident.validate", "ident.jsonbatch"]
#: What :func:`prestart` adds for ``figures``: the report's drawing modules (matplotlib,
#: about 0.6 s of CPU per worker otherwise) and its PNG writer (a missing optional
#: module is skipped by the fork server).
_PRELOAD_FIGURES = [
    "ident.report_figures",
    "ident.report_fleet",
    "ident.report_text",
    "imagecodecs",
]
_POOLS: dict[int, cf.ProcessPoolExecutor] = {}
_PINNED: Any = None  # the worker's threadpoolctl limits, kept alive


def _mappingproxy(d: dict) -> MappingProxyType:
    return MappingProxyType(d)


def _reduce_mappingproxy(m: MappingProxyType):
    return _mappingproxy, (dict(m),)


ForkingPickler.register(MappingProxyType, _reduce_mappingproxy)


def default_jobs() -> int:
    """The machine's cores (:func:`os.cpu_count`), at least 1."""
    return os.cpu_count() or 1


def resolve_jobs(jobs: int | None) -> int:
    """``jobs`` as a worker count: ``None`` is :func:`default_jobs`.

    Raises
    ------
    ConfigError
        ``jobs`` is not a positive integer.
    """
    if jobs is None:
        return default_jobs()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs must be a positive integer, got {jobs!r}")
    return jobs


def _init_worker() -> None:
    """Pin BLAS/OpenMP to one thread in this worker."""
    global _PINNED
    from threadpoolctl import threadpool_limits

    _PINNED = threadpool_limits(limits=1)


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """BLAS/OpenMP pinned to one thread inside (restored after), as in a worker."""
    if _PINNED is not None:  # in a worker already
        yield
        return
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        yield


def _call(func: Callable, args: tuple) -> tuple[Any, list[tuple[type, str]]]:
    """Run ``func(*args)`` in a worker; the result and the warnings it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = func(*args)
    return out, [(w.category, str(w.message)) for w in caught]


def _context():
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        return ctx
    return mp.get_context("spawn")


def _pool(workers: int) -> cf.ProcessPoolExecutor:
    pool = _POOLS.get(workers)
    if pool is None:
        pool = cf.ProcessPoolExecutor(workers, mp_context=_context(), initializer=_init_worker)
        _POOLS[workers] = pool
    return pool


def prestart(jobs: int | None, figures: bool = False) -> None:
    """Start the pool's fork server now, where there will be one for ``jobs``.

    The server imports :data:`_PRELOAD` (about 1.5 s of CPU) before it can fork a
    worker; started while this process is still importing and reading, the two run
    side by side instead of one after the other. ``figures``: the workers will draw a
    report, and the server imports its drawing modules too (once, instead of once
    per worker). Nothing is started for one job, a bad ``jobs`` (the caller reports
    it) or a platform without ``forkserver``."""
    try:
        workers = resolve_jobs(jobs)
    except ConfigError:
        return
    if workers > 1 and "forkserver" in mp.get_all_start_methods():
        from multiprocessing import forkserver

        ctx = _context()
        if figures:
            ctx.set_forkserver_preload(_PRELOAD + _PRELOAD_FIGURES)
        forkserver.ensure_running()


def _drop(workers: int) -> None:
    pool = _POOLS.pop(workers, None)
    if pool is not None:
        pool.shutdown(wait=False, cancel_futures=True)


@atexit.register
def _shutdown() -> None:
    for workers in list(_POOLS):
        pool = _POOLS.pop(workers)
        pool.shutdown(wait=True, cancel_futures=True)


#: Files smaller than this are decoded in this process: starting the pool's workers
#: costs more than decoding a few MB of JSON.
POOL_READ_MIN_BYTES = 16 * 2**20


def _file_bytes(path) -> int:
    try:
        return os.path.getsize(path)
    except (OSError, TypeError, ValueError):
        return 0  # not a local file (or not there): read_log reports it


def read_log(path: str | os.PathLike, *, strict: bool = False, skip_corrupt: bool = False, jobs=1):
    """:func:`ident.read.read_log`, its JSON decoding spread over ``jobs`` processes.

    This process walks the file (framing, decompression, CRCs, every check and
    report exactly as :func:`ident.read.read_log`) and hands each batch of payloads
    to the pool of :func:`run_each`; the decoded columns come back as arrays and are
    absorbed in file order, so the Log is the same as one process reads. Decoding
    is two thirds of reading, so with two jobs a read takes about half the time.

    Parameters
    ----------
    path, strict, skip_corrupt
        As :func:`ident.read.read_log`.
    jobs : int or None
        Worker processes; ``1``: :func:`ident.read.read_log` itself.

    Returns
    -------
    Log

    Raises
    ------
    InternalError
        A worker process died.
    """
    from ident.read import _read_log

    workers = resolve_jobs(jobs)
    if workers <= 1 or _file_bytes(path) < POOL_READ_MIN_BYTES:
        return _read_log(path, strict=strict, skip_corrupt=skip_corrupt)
    pool = _pool(workers)
    try:
        return _read_log(path, strict=strict, skip_corrupt=skip_corrupt, pool=pool)
    except cf.process.BrokenProcessPool as exc:
        _drop(workers)
        raise InternalError(
            f"a worker process died ({exc}); rerun with --jobs 1 (jobs=1) to see why"
        ) from exc


def run_each(
    func: Callable[..., Any],
    items: Sequence[tuple],
    *,
    jobs: int | None = 1,
    progress: Any = None,
) -> list:
    """``[func(*item) for item in items]``, over ``jobs`` processes.

    Parameters
    ----------
    func : callable
        A module-level function (it is pickled by name).
    items : sequence of tuple
        The positional arguments of each call; each must pickle.
    jobs : int or None
        Worker processes; ``None``: the machine's cores; ``1`` (or a single item):
        in this process, no pool.
    progress : tqdm, optional
        Advanced by one as each call completes.

    Returns
    -------
    list
        The results, in the order of ``items``.

    Raises
    ------
    Exception
        The first item's (in order) exception, re-raised as it was raised.
    InternalError
        A worker process died.
    """
    workers = resolve_jobs(jobs)
    if workers <= 1 or len(items) <= 1:
        out = []
        with _one_blas_thread():  # as in a worker: the same arithmetic, the same results
            for item in items:
                out.append(func(*item))
                if progress is not None:
                    progress.update(1)
        return out
    pool = _pool(workers)
    try:
        futures = [pool.submit(_call, func, tuple(item)) for item in items]
        index = {f: n for n, f in enumerate(futures)}
        first_bad = len(futures)
        for f in cf.as_completed(futures):
            if progress is not None:
                progress.update(1)
            if not f.cancelled() and f.exception() is not None and index[f] < first_bad:
                first_bad = index[f]
                for later in futures[first_bad + 1 :]:  # as a loop would: stop after it
                    later.cancel()
    except BaseException:
        _drop(workers)
        raise
    results = []
    try:
        for f in futures[: first_bad + 1]:
            out, caught = f.result()
            for category, message in caught:
                warnings.warn(message, category, stacklevel=2)
            results.append(out)
    except cf.process.BrokenProcessPool as exc:
        _drop(workers)
        raise InternalError(
            f"a worker process died ({exc}); rerun with --jobs 1 (jobs=1) to see why"
        ) from exc
    return results
