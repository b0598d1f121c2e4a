"""Benchmark: filterpy's batch_filter + rts_smoother against the steady-state smoother.

Not a test. Run ``python benchmarks/bench_smooth.py [--samples N] [--repeat R]``. It
smooths synthetic position traces (3 axes, 10 Hz, 3 m noise, a new command every
20 s; a sample is one 3-axis measurement) and prints, from one run:

- core: the forward filter and backward smoother as :func:`ident.smooth.smooth` runs
  them (trace preparation, filter, smoother; noise given), filterpy's
  ``batch_filter`` + ``rts_smoother`` over every sample against the steady-state path
  (Riccati equation solved once, the filter and smoother as blocked state-space
  recursions forward and backward, :mod:`ident.smooth_blocks`);
- ``smooth()``: the public function with the noise given (input checks and the
  result object added), method ``"filterpy"`` against ``"steady_state"``;
- the steady-state path alone at other sizes, and ``smooth()`` end to end with the
  noise estimated and the glitch search on (method ``"auto"``): throughput only, no
  filterpy counterpart (the noise search alone would run filterpy ~20 times).

Both sides of every ratio run on the same trace (same size), the same number of
times, interleaved (filterpy, steady, filterpy, steady, ... with the order swapped on
every repetition), so a machine loaded by other work slows both alike. Reported: the
median time of each side, its samples/s, and the median of the per-repetition
ratios. CPU time of this process (:func:`time.process_time`) is the primary clock,
because it is what contention disturbs least; wall-clock medians are printed beside
it. BLAS is pinned to one thread on both sides.

Equal output: the two sides must agree away from the ends (the steady-state path
starts from a polynomial fit and uses the converged gains from the first sample; the
filterpy run starts from a diffuse prior): over samples ``[300, n - 300)`` every
smoothed quantity (position, velocity, acceleration and their standard deviations)
must agree within ``1e-6`` times that quantity's largest absolute value. The check's
worst relative difference is printed and the run fails (exit 1) if it is exceeded.

Targets (issue 10 item 6): core ratio >= 300 and steady-state core >= 5 M samples/s.
The ratios hold under load (both sides slowed alike); the absolute samples/s do not,
so the load average (1, 5, 15 min) is printed at the start and at the end of the run.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from ident.model import piecewise_response  # noqa: E402
from ident.smooth import _backward, _Data, _forward, smooth  # noqa: E402
from ident.smooth_steady import _GAINS_CACHE  # noqa: E402

#: Relative tolerance of the equal-output check (times each quantity's largest value).
EQUAL_RTOL = 1e-6
#: Samples left out at each end of the equal-output check.
EDGE = 300
NOISE_M = 3.0
Q = 400.0  # jerk PSD given to both sides, m^2/s^5
TARGET_RATIO = 300.0
TARGET_RATE = 5e6


def trace(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Regularly sampled noisy positions of a ship under random commands."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    change = np.arange(0.0, t[-1] + 1e-9, 20.0)
    d = rng.standard_normal((change.size, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u = d * 441.0 * rng.uniform(0.2, 1.0, (change.size, 1))
    x = piecewise_response(t, change, u, np.full(change.size, 2.29), np.zeros(3), np.zeros(3))["x"]
    return t, x + NOISE_M * rng.standard_normal(x.shape)


def cold(fn):
    """``fn`` with the steady-state gains solved afresh in every call.

    Repeated calls at the same noise levels reuse the gains (a cache in
    :mod:`ident.smooth_steady`); a fleet's entities each have their own noise levels,
    so every timed call here starts from an empty cache, as an entity does."""

    def run(*args, **kwargs):
        _GAINS_CACHE.clear()
        return fn(*args, **kwargs)

    return run


@cold
def core(t: np.ndarray, z: np.ndarray, method: str):
    """Trace preparation, filter and smoother, as :func:`smooth` runs them (noise given)."""
    # (k, m, n), centred, built as smooth() builds it (one array, written once)
    zt = np.empty((z.shape[1], 1, z.shape[0]))
    np.subtract(z.T, z[0, :, None], out=zt[:, 0])
    zc = zt.transpose(2, 0, 1)
    data = _Data(t, zc, 3, np.eye(1, 3), np.full((3, 1), NOISE_M**2), zc[0, :, :])
    q = np.full(3, Q)
    fw = _forward(data, q, method)
    _backward(data, q, fw)
    return fw


def timed(fn) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one call."""
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - w0


def interleaved(slow, fast, repeat: int) -> dict:
    """Run ``slow`` and ``fast`` alternately ``repeat`` times each, order swapped each time."""
    out = {"slow": [], "fast": []}
    for r in range(repeat):
        order = (("slow", slow), ("fast", fast)) if r % 2 == 0 else (("fast", fast), ("slow", slow))
        for name, fn in order:
            out[name].append(timed(fn))
    return out


def med(runs: list, which: int) -> float:
    return statistics.median(r[which] for r in runs)


def rate(n: int, seconds: float) -> str:
    return f"{n / seconds:13,.0f} samples/s  (median {seconds * 1e3:9.2f} ms)"


def report_pair(title: str, n: int, runs: dict, labels: tuple[str, str]) -> float:
    ratios = [s[0] / f[0] for s, f in zip(runs["slow"], runs["fast"], strict=True)]
    wall = [s[1] / f[1] for s, f in zip(runs["slow"], runs["fast"], strict=True)]
    ratio = statistics.median(ratios)
    print(f"{title} ({n:,} samples, {len(ratios)} repetitions each, interleaved):")
    print(f"  {labels[0]:<38}{rate(n, med(runs['slow'], 0))} CPU")
    print(f"  {labels[1]:<38}{rate(n, med(runs['fast'], 0))} CPU")
    print(f"  {'median ratio':<38}{ratio:13,.0f} x CPU   ({statistics.median(wall):,.0f} x wall)")
    print(
        f"  {'':<38}per-repetition CPU ratios {min(ratios):,.0f} .. {max(ratios):,.0f}; "
        f"wall {rate(n, med(runs['fast'], 1))} for the fast side"
    )
    return ratio


def equal_output(t: np.ndarray, z: np.ndarray) -> float:
    """Worst relative difference of every smoothed quantity over the interior."""
    kw = {"position_noise_std": NOISE_M, "process_noise": Q, "detect_glitches": False}
    fp = smooth(t, position=z, method="filterpy", **kw)
    ss = smooth(t, position=z, method="steady_state", **kw)
    inner = slice(EDGE, -EDGE)
    worst = 0.0
    for name in (
        "position",
        "velocity",
        "acceleration",
        "position_std",
        "velocity_std",
        "acceleration_std",
    ):
        a, b = getattr(fp, name), getattr(ss, name)
        worst = max(worst, float(np.max(np.abs(a[inner] - b[inner])) / np.max(np.abs(a))))
    return worst


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=20_000, help="trace length for the ratios")
    p.add_argument("--repeat", type=int, default=5, help="repetitions of each side")
    p.add_argument(
        "--steady-sizes",
        default="2000,200000",
        help="further trace lengths for the steady-state path alone (comma-separated)",
    )
    args = p.parse_args()
    n, repeat = args.samples, args.repeat
    print(
        f"bench_smooth: 3 axes, position measured, 10 Hz, {NOISE_M:g} m noise; numpy "
        f"{np.__version__}; {os.cpu_count()} cores; load average {_load()} at the start"
    )

    t, z = trace(n)
    worst = equal_output(t, z)
    ok = worst <= EQUAL_RTOL
    print(
        f"equal output over samples [{EDGE}, n - {EDGE}): worst relative difference "
        f"{worst:.2e} (tolerance {EQUAL_RTOL:g}) -> {'ok' if ok else 'FAILED'}"
    )

    core(t, z, "steady_state")  # warm caches and imports on both sides
    core(t[:500], z[:500], "filterpy")
    runs = interleaved(lambda: core(t, z, "filterpy"), lambda: core(t, z, "steady_state"), repeat)
    ratio = report_pair(
        "core: filter + smoother",
        n,
        runs,
        ("filterpy batch_filter + rts_smoother", "steady state (Riccati once, blocked)"),
    )
    core_rate = n / med(runs["fast"], 0)

    kw = {"position_noise_std": NOISE_M, "process_noise": Q, "detect_glitches": False}
    runs = interleaved(
        lambda: cold(smooth)(t, position=z, method="filterpy", **kw),
        lambda: cold(smooth)(t, position=z, method="steady_state", **kw),
        repeat,
    )
    report_pair(
        "smooth(), noise given, no glitch search",
        n,
        runs,
        ("method='filterpy'", "method='steady_state'"),
    )

    print("steady-state path alone (core), other sizes:")
    for size in [int(s) for s in args.steady_sizes.split(",") if s]:
        ts, zs = trace(size, seed=1)
        cpu = statistics.median(
            timed(lambda ts=ts, zs=zs: core(ts, zs, "steady_state"))[0] for _ in range(repeat)
        )
        print(f"  {size:>9,} samples                       {rate(size, cpu)} CPU")

    cpu = statistics.median(timed(lambda: cold(smooth)(t, position=z))[0] for _ in range(repeat))
    print("smooth() end to end (noise estimated, glitch search, method='auto'):")
    print(f"  {n:>9,} samples                       {rate(n, cpu)} CPU")

    print(
        f"targets: core ratio >= {TARGET_RATIO:.0f} x: {ratio:,.0f} x "
        f"({'met' if ratio >= TARGET_RATIO else 'not met'}); steady-state core >= "
        f"{TARGET_RATE / 1e6:g} M samples/s: {core_rate / 1e6:.2f} M "
        f"({'met' if core_rate >= TARGET_RATE else 'not met'})"
    )
    print(f"load average {_load()} at the end (absolute samples/s depend on it)")
    return 0 if ok else 1


def _load() -> str:
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # not available on this platform
        return "unknown"


if __name__ == "__main__":
    sys.exit(main())
