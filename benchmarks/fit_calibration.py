"""Monte Carlo validation of the fitter: calibrated intervals and efficiency.

Two studies, each measured in one run (not a timed test):

1. The efficiency case -- a 2.3 s tau step from rest, 10 Hz, 5 m/s noise -- fitted
   with :func:`ident.fit.fit_experiment`. The Cramér–Rao bound is
   ``sigma^2 [(J^T J)^-1]_tau`` with J the model's Jacobian at the truth for the
   parameters the fit estimates (tau, VMAX, initial velocity): white Gaussian noise
   of known sigma makes the Fisher information ``J^T J / sigma^2``. Reported: RMSE of
   tau over sqrt(CRLB), and 95 % interval coverage.
2. Whole-pipeline traces from ``ident simulate`` (a Rifter, default scenario with its
   afterburner, 1 s ticks, velocity noise 5 m/s): coverage of the 95 % intervals of
   tau and VMAX of both configurations.

Usage::

    .venv/bin/python benchmarks/fit_calibration.py [--runs 400] [--pipeline-runs 200]
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
from pathlib import Path

import numpy as np

from ident.fit import Experiment, fit_experiment
from ident.pipeline import identify
from ident.simulate import simulate


def spec_case(runs: int, seed: int) -> dict:
    tau, vmax, sigma = 2.3, 441.0, 5.0
    t = np.arange(0.0, 15.0, 0.1)
    clean = vmax * (1.0 - np.exp(-t / tau))
    rng = np.random.default_rng(seed)
    est, se = np.empty(runs), np.empty(runs)
    for i in range(runs):
        y = clean + sigma * rng.standard_normal(t.size)
        ex = Experiment(
            t=t,
            y=y[:, None],
            measured="velocity",
            sample_stretch=np.zeros(t.size, dtype=int),
            change_times=np.array([0.0]),
            interval_stretch=np.zeros(1, dtype=int),
            w=np.ones((1, 1)),
            tau_group=np.zeros(1, dtype=int),
            gain_group=np.zeros(1, dtype=int),
            shift_group=np.full(1, -1),
        )
        r = fit_experiment(ex)
        est[i], se[i] = r.tau_s[0], r.tau_stderr[0]
    e = np.exp(-t / tau)
    J = np.column_stack([-vmax * e * t / tau**2, 1.0 - e, e])
    crlb = sigma**2 * np.linalg.inv(J.T @ J)[0, 0]
    rmse = float(np.sqrt(np.mean((est - tau) ** 2)))
    return {
        "runs": runs,
        "sqrt_crlb_s": float(np.sqrt(crlb)),
        "rmse_s": rmse,
        "rmse_over_sqrt_crlb": rmse / float(np.sqrt(crlb)),
        "coverage_95": float(np.mean(np.abs(est - tau) <= 1.96 * se)),
        "mean_bias_s": float(np.mean(est) - tau),
    }


def pipeline_case(runs: int, seed0: int) -> dict:
    hits: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            path = Path(tmp) / f"run{i}.mcap"
            truth = simulate(path, "Rifter", noise_v=5.0, seed=seed0 + i, states="velocity")
            (f,) = identify(path).files
            (e,) = f.entities
            for c in e.configurations:
                tau, vmax = truth["rifter-1"].configurations[c.modules]
                label = ", ".join(c.modules) or "hull"
                for name, est, true in (
                    (f"tau {label}", c.tau_s, tau),
                    (f"vmax {label}", c.vmax_mps, vmax),
                ):
                    ok = abs(est.value - true) <= 1.96 * est.stderr
                    hits[name] = hits.get(name, 0) + int(ok)
            path.unlink()
    return {"runs": runs, **{k: v / runs for k, v in hits.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--pipeline-runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args(argv)
    out = io.StringIO()
    a = spec_case(args.runs, args.seed)
    print("Efficiency case (2.3 s tau step, 10 Hz, 5 m/s noise):", file=out)
    for k, v in a.items():
        print(f"  {k:22s} {v:.4g}", file=out)
    b = pipeline_case(args.pipeline_runs, args.seed)
    print("ident simulate Rifter traces (1 s ticks, 5 m/s noise), 95 % coverage:", file=out)
    for k, v in b.items():
        print(f"  {k:34s} {v:.4g}", file=out)
    sys.stdout.write(out.getvalue())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
