"""Benchmark: filterpy's batch_filter + rts_smoother against the steady-state smoother.

Not a test. Run ``python benchmarks/bench_smooth.py [--samples N]``. It smooths
synthetic position traces (3 axes, 10 Hz, 3 m noise, a new command every 20 s) and
prints samples per second (a sample: one 3-axis measurement) and the ratios, all
measured in the same run:

- core: the forward filter and backward smoother alone (ident.smooth internals),
  filterpy's ``batch_filter`` + ``rts_smoother`` against the steady-state path
  (Riccati equation solved once, ``scipy.signal.lfilter`` forward and backward);
- ``smooth()``: the public function with the noise given (adds input checks and
  building the result), method ``"filterpy"`` against ``"steady_state"``;
- ``smooth()`` end to end with everything estimated (method ``"auto"``).

The SPEC's figures: about 30 k samples/s for filterpy, the steady-state path about
750 times faster.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import ident.smooth as sm_internals
from ident.model import piecewise_response
from ident.smooth import smooth


def trace(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Regularly sampled noisy positions of a ship under random commands."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    change = np.arange(0.0, t[-1] + 1e-9, 20.0)
    d = rng.standard_normal((change.size, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u = d * 441.0 * rng.uniform(0.2, 1.0, (change.size, 1))
    x = piecewise_response(t, change, u, np.full(change.size, 2.29), np.zeros(3), np.zeros(3))["x"]
    return t, x + 3.0 * rng.standard_normal(x.shape)


def rate(n: int, seconds: float) -> str:
    return f"{n / seconds:12,.0f} samples/s ({seconds:.4f} s for {n:,})"


def best_time(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def core(t: np.ndarray, z: np.ndarray, method: str) -> None:
    """Filter and smoother alone, as :func:`smooth` runs them (noise 3 m, q 400)."""
    zc = (z - z[0])[:, :, None]
    data = sm_internals._Data(t, zc, 3, np.eye(1, 3), np.full((3, 1), 9.0), zc[0, :, :])
    q = np.full(3, 400.0)
    fw = sm_internals._forward(data, q, method)
    sm_internals._backward(data, q, fw)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=20_000, help="samples for filterpy")
    p.add_argument(
        "--steady-samples", type=int, default=200_000, help="samples for the steady path"
    )
    p.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    args = p.parse_args()

    fixed = {"position_noise_std": 3.0, "process_noise": 400.0, "detect_glitches": False}

    t, z = trace(args.samples)
    tl, zl = trace(args.steady_samples, seed=1)

    c_fp = best_time(lambda: core(t, z, "filterpy"), 1)
    c_ss = best_time(lambda: core(tl, zl, "steady_state"), args.repeat)

    s_fp = best_time(lambda: smooth(t, position=z, method="filterpy", **fixed), 1)
    s_ss = best_time(lambda: smooth(tl, position=zl, method="steady_state", **fixed), args.repeat)
    fp = smooth(t, position=z, method="filterpy", **fixed)
    ss = smooth(t, position=z, method="steady_state", **fixed)
    inner = slice(500, -500)
    diff = float(np.max(np.abs(fp.velocity[inner] - ss.velocity[inner])))

    e_auto = best_time(lambda: smooth(tl, position=zl), 1)

    def ratio(fast: float, n_fast: int, slow: float, n_slow: int) -> str:
        return f"{(n_fast / fast) / (n_slow / slow):12,.0f} x"

    n, nl = args.samples, args.steady_samples
    print("core (filter + smoother), 3 axes, position measured:")
    print(f"  filterpy batch_filter + rts_smoother  {rate(n, c_fp)}")
    print(f"  steady state (Riccati once, lfilter)  {rate(nl, c_ss)}")
    print(f"  ratio                                 {ratio(c_ss, nl, c_fp, n)}")
    print("smooth(), noise given, no glitch search:")
    print(f"  method='filterpy'                     {rate(n, s_fp)}")
    print(f"  method='steady_state'                 {rate(nl, s_ss)}")
    print(f"  ratio                                 {ratio(s_ss, nl, s_fp, n)}")
    print(f"  max |velocity difference| in the interior: {diff:.3g} m/s")
    print("smooth() end to end (noise estimated, glitch search, method='auto'):")
    print(f"  auto                                  {rate(nl, e_auto)}")


if __name__ == "__main__":
    main()
