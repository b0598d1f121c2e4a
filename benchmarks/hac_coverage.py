"""Coverage of the 95 % tau intervals under AR(1) residuals: plain, Newey-West, jackknife.

Simulates first-order step traces (a Rifter-like tau 2.29 s, VMAX 441 m/s, 10 Hz,
six steps) with AR(1) noise of known truth, fits each with every ``stderr`` method of
:func:`ident.fit.fit_experiment` and prints how often ``tau +- 1.96 se`` holds the
truth. Run: ``python benchmarks/hac_coverage.py [reps] [rho]`` (defaults 200, 0.8).
Not a timed test.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from ident.fit import Experiment, fit_experiment
from ident.model import piecewise_response

TAU, VMAX = 2.29, 441.0


def experiment(y, t, T, W):
    m = len(T)
    return Experiment(
        t=t,
        y=y,
        measured="velocity",
        sample_stretch=np.zeros(t.size, dtype=int),
        change_times=T,
        interval_stretch=np.zeros(m, dtype=int),
        w=W,
        tau_group=np.zeros(m, dtype=int),
        gain_group=np.zeros(m, dtype=int),
        shift_group=np.full(m, -1),
        shift_bounds=np.zeros((0, 2)),
    )


def main(reps: int = 200, rho: float = 0.8) -> None:
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 60.0, 0.1)
    T = np.arange(0.0, 60.0, 10.0)
    W = np.zeros((T.size, 1))
    W[1::2, 0] = 1.0
    W[2::2, 0] = 0.3
    clean = piecewise_response(t, T, W * VMAX, np.full(T.size, TAU), np.zeros(1))["v"]
    hits = {m: 0 for m in ("jacobian", "newey_west", "segment_jackknife")}
    for _ in range(reps):
        z = rng.normal(0, 2.0, t.size)
        e = np.empty(t.size)
        e[0] = z[0] / math.sqrt(1 - rho**2)
        for i in range(1, t.size):
            e[i] = rho * e[i - 1] + z[i]
        ex = experiment(clean + e[:, None], t, T, W)
        for m in hits:
            r = fit_experiment(ex, stderr=m)
            hits[m] += abs(r.tau_s[0] - TAU) < 1.96 * r.tau_stderr[0]
    for m, h in hits.items():
        print(f"{m:18s} coverage {h / reps:.3f} over {reps} traces (rho {rho})")


if __name__ == "__main__":
    main(
        *(int(sys.argv[1]),) if len(sys.argv) > 1 else (),
        *((float(sys.argv[2]),) if len(sys.argv) > 2 else ()),
    )
