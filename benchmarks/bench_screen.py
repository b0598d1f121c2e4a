"""The timing-model screen: a losing candidate given up before its full fit, or not.

:func:`ident.pipeline._fit_candidates` fits the tick model, then the dead-time model
through :func:`ident.fit.fit_unless_worse`; with a ``guess`` (the tick fit's time
constants and mean command delay) a few Gauss--Newton steps from it may show the
dead-time model cannot win before its grid start and trust-region fit are paid for
(:func:`ident.fit._screen`). Measured here, in one process: :func:`ident.identify`
minus :func:`ident.read.read_log` per ship (CPU time), with the screen and without
it (``_guess`` returning None), interleaved, the order alternating, BLAS pinned to
one thread; and whether both give the same timing model and estimates.

Usage::

    python benchmarks/bench_screen.py LOG.mcap [--reps N]
"""

from __future__ import annotations

import argparse
import statistics
import time

# BLAS is loaded by numpy and scipy.linalg: import them before pinning the threads
import scipy.linalg  # noqa: F401
import scipy.optimize  # noqa: F401
from threadpoolctl import threadpool_limits

import ident
import ident.pipeline as pipeline_mod
from ident.read import read_log


def _fit_per_ship(path, n_ships: int) -> tuple[float, object]:
    t0 = time.process_time()
    read_log(path)
    t1 = time.process_time()
    result = ident.identify(path, jobs=1)
    t2 = time.process_time()
    return ((t2 - t1) - (t1 - t0)) / n_ships, result


def _estimates(result) -> dict:
    return {e.entity: (e.timing, tuple(e.fit.x)) for _, e in result.entities()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args()
    n_ships = len(read_log(args.log).entities)
    guess = pipeline_mod._guess
    times: dict[str, list[float]] = {"screen": [], "no screen": []}
    seen: dict[str, dict] = {}
    with threadpool_limits(limits=1):
        for rep in range(args.reps + 1):  # the first round warms up
            order = ["screen", "no screen"] if rep % 2 else ["no screen", "screen"]
            for which in order:
                pipeline_mod._guess = guess if which == "screen" else (lambda ex, best: None)
                try:
                    per_ship, result = _fit_per_ship(args.log, n_ships)
                finally:
                    pipeline_mod._guess = guess
                if rep:
                    times[which].append(per_ship)
                seen[which] = _estimates(result)
    same = seen["screen"] == seen["no screen"]
    print(f"{args.log}: {n_ships} ships, {args.reps} reps")
    for which, ts in times.items():
        print(f"  {which:9s} median {1e3 * statistics.median(ts):.2f} ms/ship (CPU)")
    ratio = statistics.median(times["screen"]) / statistics.median(times["no screen"])
    print(f"  ratio {ratio:.3f}; same timing models and estimates: {same}")


if __name__ == "__main__":
    main()
