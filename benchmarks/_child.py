"""One measured step of ``benchmarks/run.py``, run in its own process.

``run.py`` starts each step as ``python benchmarks/_child.py STEP SIDE ARG`` and
reads the peak RSS of that process from the OS; the step prints its own timings
(seconds, excluding interpreter start-up and imports) as one JSON line::

    read  ident|ident-jobs2|naive LOG   {"seconds": ...}
    fit   ident|naive LOG        {"read_s": ..., "fit_s": ..., "n_entities": ...}
    smooth ident-core|ident-auto|ident-steady_state|naive N   {"seconds": ..., "samples": N}

A smoother step times one call on its trace after one untimed call on a shorter one
(imports and first allocations paid on every side alike).

``read ident-jobs2`` is :func:`ident.parallel.read_log` with two worker processes
(what ``ident check`` does on 2 cores); the pool is started before the clock (its
start is printed as ``pool_start_s``) and the workers' peak RSS is read from the OS
(``workers_peak_mb``, the larger of the two workers' VmHWM).

``fit ident`` is :func:`ident.identify` on the log minus :func:`ident.read.read_log`
on it (the read, timed separately in the same process).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: the smoother's trace: 10 Hz positions, 3 m noise per axis, jerk PSD q (m^2/s^5)
SMOOTH_DT_S, SMOOTH_NOISE_M, SMOOTH_Q = 0.1, 3.0, 400.0


#: samples of the untimed call that precedes each timed smoother call (every side)
WARM_SAMPLES = 2000


def _smoother(side: str):
    """The smoother of ``side`` as a function of ``(t, z)``, noise given.

    ``ident-core`` is the filter and smoother as :func:`ident.smooth.smooth` runs them
    (``bench_smooth.core``: the steady-state gains solved afresh in every call, as for
    each entity of a fleet); ``ident-<method>`` the public ``smooth(method=...)``;
    ``naive`` filterpy's ``batch_filter`` + ``rts_smoother``."""
    if side == "ident-core":
        import bench_smooth

        return lambda t, z: bench_smooth.core(t, z, "steady_state")
    if side.startswith("ident-"):
        from ident.smooth import smooth

        method = side.removeprefix("ident-")
        return lambda t, z: smooth(
            t,
            position=z,
            method=method,
            position_noise_std=SMOOTH_NOISE_M,
            process_noise=SMOOTH_Q,
        )
    import naive

    return lambda t, z: naive.smooth(t, z, SMOOTH_NOISE_M**2, SMOOTH_Q)


def smooth_trace(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Noisy 3-axis positions of a ship (tau 2.29 s, VMAX 441 m/s), a new command every 20 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * SMOOTH_DT_S
    decay, tau = np.exp(-SMOOTH_DT_S / 2.29), 2.29
    x, v, u = np.zeros((n, 3)), np.zeros(3), np.zeros(3)
    p = np.zeros(3)
    for i in range(n):
        if i % 200 == 0:
            d = rng.standard_normal(3)
            u = d / np.linalg.norm(d) * 441.0 * rng.uniform(0.2, 1.0)
        x[i] = p
        dv = u - v
        p = p + u * SMOOTH_DT_S - dv * (1 - decay) * tau
        v = u - dv * decay
    return t, x + SMOOTH_NOISE_M * rng.standard_normal(x.shape)


def _peak_mb(pid: int) -> float:
    """Peak RSS of a running process (Linux ``VmHWM``), MB."""
    with open(f"/proc/{pid}/status") as f:
        kib = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
    return kib / 1024.0


def _columns_mb(log) -> float:
    """The output of ``read_log``: every per-entity table's bytes, MB."""
    total = 0
    for e in log.entities.values():
        for table in (e.states, e.commands, e.modules):
            total += int(table.memory_usage(deep=True).sum())
    return total / 2**20


def _largest_chunk_mb(path: str) -> float:
    """The largest decompressed chunk of an MCAP file, from its summary, MB."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    sizes = [c.uncompressed_size for c in summary.chunk_indexes] if summary else []
    return max(sizes, default=0) / 2**20


def main(argv: list[str]) -> int:
    step, side, arg = argv
    out: dict = {}
    if step == "read":
        if side == "ident":
            from ident.read import read_log

            t0 = time.perf_counter()
            log = read_log(arg)
            out["seconds"] = time.perf_counter() - t0
            out["n_entities"] = len(log.entities)
            out["columns_mb"] = _columns_mb(log)
            out["largest_chunk_mb"] = _largest_chunk_mb(arg)
        elif side == "ident-jobs2":
            import os

            from ident import parallel

            t0 = time.perf_counter()
            parallel.run_each(os.getpid, [()] * 2, jobs=2)  # the pool started, untimed
            out["pool_start_s"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            log = parallel.read_log(arg, jobs=2)
            out["seconds"] = time.perf_counter() - t0
            out["n_entities"] = len(log.entities)
            out["workers_peak_mb"] = max(map(_peak_mb, parallel._POOLS[2]._processes))
        else:
            import naive

            t0 = time.perf_counter()
            states, _, _ = naive.read_tables(arg)
            out["n_entities"] = len(states)
        out.setdefault("seconds", time.perf_counter() - t0)
    elif step == "fit":
        if side == "ident":
            import ident
            import ident.pipeline  # noqa: F401  (its stages: imported before the clock, as naive's are)
            from ident.read import read_log

            t0 = time.perf_counter()
            read_log(arg)
            t1 = time.perf_counter()
            result = ident.identify(arg)
            t2 = time.perf_counter()
            out["n_entities"] = sum(len(f.entities) for f in result.files)
            out["read_s"], out["fit_s"] = t1 - t0, (t2 - t1) - (t1 - t0)
        else:
            import naive

            t0 = time.perf_counter()
            tables = naive.read_tables(arg)
            t1 = time.perf_counter()
            taus = naive.fit_all(*tables)
            t2 = time.perf_counter()
            out["n_entities"] = len(taus)
            out["read_s"], out["fit_s"] = t1 - t0, t2 - t1
    elif step == "smooth":
        n = int(arg)
        run = _smoother(side)
        run(*smooth_trace(min(WARM_SAMPLES, n), seed=1))  # first calls' imports and allocations
        t, z = smooth_trace(n)
        t0 = time.perf_counter()
        run(t, z)
        out["seconds"], out["samples"] = time.perf_counter() - t0, n
    else:
        raise SystemExit(f"unknown step {step!r}")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
