"""The fit's starting point: the old grid of full simulations against the new search.

Until issue 10 the starting point of :func:`ident.fit.fit_experiment` was a grid of
40 shared time constants, each a linear solve whose design matrix came from the full
Jacobian (:func:`ident.response.simulate_experiment` with every sensitivity), then
six dead times per dead-time group the same way: about 120 full simulations per
ship, two thirds of the fit. :data:`OLD` below is a verbatim copy of that code (it is
kept here, not in the package). The package now evaluates batches of candidates at
once without sensitivities (:func:`ident.response.linear_design`) and searches the
tau grid coarse to fine.

Two things are measured, in one run:

- **Same estimates.** Every experiment the pipeline fits (both timing candidates of
  every entity) on the seed fleet and on noisy simulated logs is fitted from the old
  and from the new start; the final parameters must agree to ``1e-9`` relative:
  ``|new - old| <= 1e-9 * max(|old|, scale)`` with ``scale`` the record length (s)
  for time constants and dead times and the largest ``|y|`` for gains and initial
  states (parameters that are zero up to rounding, such as a start from rest, are
  compared on the scale of the data). Standard errors to ``1e-6`` relative.
- **Speed.** :func:`ident.identify` minus :func:`ident.read.read_log` on the seed
  fleet, old and new start interleaved (the order alternating), equal repetitions,
  BLAS pinned to one thread (threadpoolctl); the naive baseline
  (``naive.fit_all``: ``curve_fit`` per segment and axis) timed in the same loop.

Usage::

    python benchmarks/bench_fit.py [--reps N] [--quick]
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

# BLAS is loaded by numpy and scipy.linalg: import them before pinning the threads
import scipy.linalg  # noqa: E402,F401
import scipy.optimize  # noqa: E402,F401
from threadpoolctl import threadpool_limits  # noqa: E402

import ident  # noqa: E402
import ident.fit as fit_mod  # noqa: E402
import ident.pipeline as pipeline_mod  # noqa: E402
from ident.read import read_log  # noqa: E402
from ident.response import Layout, simulate_experiment  # noqa: E402

SEED_FLEET = ROOT / "logs" / "seed_fleet.mcap"
EST_RTOL = 1e-9
SE_RTOL = 1e-6


# --- the old starting point, verbatim from ident/fit.py before issue 10 ------------------
def _old_linear_solve(ex, lay, tau, shift, mask):
    theta = np.zeros(lay.p)
    theta[lay.tau] = tau
    theta[lay.shift] = shift
    yhat0, jac = simulate_experiment(ex, lay, theta, want_jac=True)
    cols = np.r_[np.arange(lay.gain.start, lay.gain.stop), np.arange(lay.init.start, lay.init.stop)]
    A = jac[..., cols][mask]
    b = ex.y[mask] - yhat0[mask]
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
        return theta, math.inf
    try:
        beta, *_ = np.linalg.lstsq(A, b, rcond=None)
    except np.linalg.LinAlgError:
        return theta, math.inf
    r = b - A @ beta
    theta[cols] = beta
    return theta, float(r @ r)


def _old_initial_guess(ex, lay, mask, tau_grid):
    shift_grids = [np.linspace(lo, hi, 6) for lo, hi in ex.shift_bounds]
    best = (math.inf, None)
    shift0 = np.array([g[0] for g in shift_grids]) if shift_grids else np.zeros(0)
    for tau in tau_grid:
        theta, sse = _old_linear_solve(ex, lay, np.full(lay.n_tau, tau), shift0, mask)
        if sse < best[0] or best[1] is None:
            best = (sse, theta)
    theta = best[1]
    for i, grid in enumerate(shift_grids):
        for value in grid:
            shift = theta[lay.shift].copy()
            shift[i] = value
            cand, sse = _old_linear_solve(ex, lay, theta[lay.tau], shift, mask)
            if sse < best[0]:
                best = (sse, cand)
                theta = cand
    return best[1]


OLD = _old_initial_guess
NEW = fit_mod._initial_guess


@contextlib.contextmanager
def start(which):
    """Fit with the ``OLD`` or ``NEW`` starting point inside the block."""
    saved = fit_mod._initial_guess
    fit_mod._initial_guess = which
    try:
        yield
    finally:
        fit_mod._initial_guess = saved


def experiments(path):
    """Every experiment :func:`ident.identify` fits on a log (all timing candidates)."""
    seen = []
    original = pipeline_mod.fit_experiment
    original_unless = pipeline_mod.fit_unless_worse

    def capture(ex, **kwargs):
        seen.append((ex, kwargs))
        return original(ex, **kwargs)

    def capture_unless(ex, bic_above, guess=None):
        # a candidate the pipeline may give up early: compared fitted in full
        seen.append((ex, {"stderr": "jacobian"}))
        return original_unless(ex, bic_above, guess)

    pipeline_mod.fit_experiment = capture
    pipeline_mod.fit_unless_worse = capture_unless
    try:
        ident.identify(path)
    finally:
        pipeline_mod.fit_experiment = original
        pipeline_mod.fit_unless_worse = original_unless
    return seen


def noisy_logs(directory, quick=False):
    """Noisy simulated logs: the seed ships at server rate, and a 10 Hz client trace."""
    from ident.ships import SEED_FLEET as SHIPS
    from ident.simulate import simulate

    names = [s.name for s in SHIPS][: 4 if quick else None]
    out = []
    for seed, (noise_v, noise_x) in enumerate([(1.0, 5.0), (5.0, 20.0)][: 1 if quick else 2]):
        p = Path(directory) / f"noisy_{seed}.mcap"
        simulate(p, names, noise_v=noise_v, noise_x=noise_x, seed=seed)
        out.append(p)
    p = Path(directory) / "client_position.mcap"
    simulate(p, names[:3], rate_hz=10.0, states="position", noise_x=2.0, seed=7)
    out.append(p)
    return out


def _perturbed_old(ex, lay, mask, tau_grid):
    """The old start moved by 1e-12 relative: the optimiser's own reproducibility."""
    return OLD(ex, lay, mask, tau_grid) * (1.0 + 1e-12)


def compare(paths, *, floor=True):
    """Fit every experiment of ``paths`` from both starts.

    Returns
    -------
    list of dict
        One per experiment: ``worst`` (largest parameter difference over its
        tolerance), ``worst_se`` (the same for standard errors, over ``SE_RTOL``),
        ``nfev_old``, ``nfev_new``, ``success``.
    """
    rows = []
    for path in paths:
        for ex, kwargs in experiments(path):
            # the plain covariance: the autocorrelation-consistent ones refit subsets,
            # which is not what the starting point is compared on
            kwargs = {**kwargs, "stderr": "jacobian"}
            with start(OLD):
                a = fit_mod.fit_experiment(ex, **kwargs)
            with start(NEW):
                b = fit_mod.fit_experiment(ex, **kwargs)
            if floor:
                with start(_perturbed_old):
                    c = fit_mod.fit_experiment(ex, **kwargs)
            lay = Layout(ex)
            scale = np.empty(lay.p)
            y = ex.y[np.isfinite(ex.y)]
            scale[:] = float(np.max(np.abs(y))) if y.size else 1.0
            duration = float(np.ptp(ex.t)) or 1.0
            scale[lay.tau] = duration
            scale[lay.shift] = duration
            tol = EST_RTOL * np.maximum(np.abs(a.x), scale)
            worst = float(np.max(np.abs(b.x - a.x) / tol)) if a.x.size else 0.0
            moved = math.nan
            if floor and a.x.size:
                moved = float(np.max(np.abs(c.x - a.x) / tol))
            sa, sb = np.sqrt(np.diag(a.cov_array)), np.sqrt(np.diag(b.cov_array))
            ok = np.isfinite(sa) & (sa > 1e-6 * scale)
            worst_se = (
                float(np.max(np.abs(sb[ok] - sa[ok]) / (SE_RTOL * sa[ok]))) if ok.any() else 0.0
            )
            rows.append(
                dict(
                    path=Path(path).name,
                    worst=worst,
                    worst_se=worst_se,
                    floor=moved,
                    nfev_old=a.nfev,
                    nfev_new=b.nfev,
                    success=(a.success, b.success),
                )
            )
    return rows


def time_fleet(path, reps):
    """Seconds per ship of identify() minus read_log(), old and new start, and naive."""
    import naive

    n = len(read_log(path).entities)
    times = {"old": [], "new": [], "naive": []}
    for rep in range(reps):
        order = [("old", OLD), ("new", NEW)]
        if rep % 2:
            order.reverse()
        for name, which in order:
            with start(which):
                t0 = time.perf_counter()
                read_log(path)
                t1 = time.perf_counter()
                ident.identify(path)
                t2 = time.perf_counter()
            times[name].append(((t2 - t1) - (t1 - t0)) / n)
        tables = naive.read_tables(path)
        t0 = time.perf_counter()
        naive.fit_all(*tables)
        times["naive"].append((time.perf_counter() - t0) / n)
    return times


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5, help="timed repetitions per side")
    ap.add_argument("--quick", action="store_true", help="fewer ships and repetitions")
    args = ap.parse_args(argv)
    reps = 1 if args.quick else args.reps
    with threadpool_limits(1), tempfile.TemporaryDirectory() as tmp:
        paths = [SEED_FLEET, *noisy_logs(tmp, quick=args.quick)]
        rows = compare(paths)
        times = time_fleet(SEED_FLEET, reps)
    bad = [r for r in rows if r["worst"] > 1.0 or r["worst_se"] > 1.0]
    print(f"same estimates: {len(rows) - len(bad)}/{len(rows)} experiments within tolerance")
    print(
        f"  worst parameter difference {max(r['worst'] for r in rows):.3g} x tolerance "
        f"({EST_RTOL:g} relative); worst standard error {max(r['worst_se'] for r in rows):.3g}"
        f" x tolerance ({SE_RTOL:g})"
    )
    print(
        "  for scale: the old start moved by 1e-12 relative gives up to "
        f"{max(r['floor'] for r in rows):.3g} x tolerance (termination of least_squares alone)"
    )
    print(f"  nfev old {sum(r['nfev_old'] for r in rows)}, new {sum(r['nfev_new'] for r in rows)}")
    for r in bad:
        print(f"  MISMATCH {r}")
    ratios = [o / n for o, n in zip(times["old"], times["new"], strict=True)]
    med = {k: statistics.median(v) for k, v in times.items()}
    print(
        f"fit per ship (identify - read_log, 1 BLAS thread, {reps} reps interleaved, "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}):"
    )
    print(
        f"  old start {med['old']:.4f} s, new start {med['new']:.4f} s, naive {med['naive']:.4f} s"
    )
    print(
        f"  old/new per rep: {', '.join(f'{x:.2f}' for x in ratios)} "
        f"(median {statistics.median(ratios):.2f}); new/naive {med['new'] / med['naive']:.2f}"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
