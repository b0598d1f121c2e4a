"""Tests of the whole-array interval recursions behind ident.model.piecewise_response.

The states at the command changes are no longer stepped one interval at a time; these
tests hold the whole-array forms (transfer-matrix blocks, the parallel-prefix scan) to
the one-interval step response chained by hand, on command sequences longer than one
block.
"""

from __future__ import annotations

import numpy as np

from ident import model


def _chained(t, times, u, tau, v0, x0):
    """Reference: the one-interval step response, interval after interval."""
    v, x = np.asarray(v0, float), np.asarray(x0, float)
    out_v = np.empty((t.size, u.shape[1]))
    out_x = np.empty_like(out_v)
    ends = np.r_[times[1:], np.inf]
    for j, (t0, t1) in enumerate(zip(times, ends, strict=True)):
        sel = (t >= t0) & (t < t1) if j else t < t1
        out_v[sel] = model.step_velocity(t[sel], t0, v, u[j], tau[j])
        out_x[sel] = model.step_position(t[sel], t0, x, v, u[j], tau[j])
        if np.isfinite(t1):
            x = model.step_position([t1], t0, x, v, u[j], tau[j])[0]
            v = model.step_velocity([t1], t0, v, u[j], tau[j])[0]
    return out_v, out_x


def _long_command(m: int, seed: int):
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.2, 3.0, m))
    times -= times[0]
    u = rng.uniform(-400.0, 400.0, (m, 2))
    tau = rng.uniform(0.5, 6.0, m)
    t = np.sort(rng.uniform(0.0, times[-1] + 5.0, 4 * m))
    return t, times, u, tau


def test_long_piecewise_command_matches_the_chained_step_responses():
    # 300 intervals: more than two blocks of the transfer matrices
    m = 300
    assert m > 2 * model._BLOCK
    t, times, u, tau = _long_command(m, 1)
    v0, x0 = np.array([50.0, -20.0]), np.array([1e3, -2e3])
    out = model.piecewise_response(t, times, u, tau, v0, x0)
    ref_v, ref_x = _chained(t, times, u, tau, v0, x0)
    np.testing.assert_allclose(out["v"], ref_v, rtol=0, atol=1e-9 * np.abs(ref_v).max())
    np.testing.assert_allclose(out["x"], ref_x, rtol=0, atol=1e-11 * np.abs(ref_x).max())
    # velocity only (the other evaluation path) gives the same velocities
    v_only = model.piecewise_response(t, times, u, tau, v0)["v"]
    np.testing.assert_allclose(v_only, ref_v, rtol=0, atol=1e-9 * np.abs(ref_v).max())


def test_long_piecewise_sensitivities_match_finite_differences():
    # theta = (tau scale a, command scale g, v0 scale c): dtau = tau, du = u, dv0 = v0
    m = 270
    t, times, u, tau = _long_command(m, 2)
    v0 = np.array([30.0, 10.0])

    def run(a, g, c, sens=None):
        return model.piecewise_response(t, times, g * u, a * tau, c * v0, sensitivities=sens)

    sens = {
        "tau": np.column_stack([tau, np.zeros(m), np.zeros(m)]),
        "u": np.stack([np.zeros_like(u), u, np.zeros_like(u)], axis=-1),
        "v0": np.column_stack([np.zeros(2), np.zeros(2), v0]),
    }
    dv = run(1.0, 1.0, 1.0, sens)["dv"]
    step = 1e-6
    for i in range(3):
        hi = [1.0, 1.0, 1.0]
        lo = [1.0, 1.0, 1.0]
        hi[i] += step
        lo[i] -= step
        fd = (run(*hi)["v"] - run(*lo)["v"]) / (2 * step)
        scale = np.abs(fd).max()
        assert scale > 1.0  # the parameter moves the response
        np.testing.assert_allclose(dv[:, :, i], fd, rtol=0, atol=1e-6 * scale)


def test_scan_and_transfer_blocks_agree_with_the_plain_recursion():
    # factors in [0, 1] including exact 0 (a command fully reached) and 1 (no time)
    rng = np.random.default_rng(3)
    G, m, w = 3, 2 * model._BLOCK + 7, 4
    E = rng.uniform(0.0, 1.0, (G, m - 1))
    E[:, ::17] = 0.0
    E[:, 5::23] = 1.0
    b = rng.normal(size=(G, m - 1, w))
    S0 = rng.normal(size=(G, w))
    ref = np.empty((G, m, w))
    ref[:, 0] = S0
    for j in range(m - 1):
        ref[:, j + 1] = E[:, j, None] * ref[:, j] + b[:, j]
    scan = np.empty((G, m, w))
    scan[:, 0] = S0
    model._affine_scan(E, scan, b)
    np.testing.assert_allclose(scan, ref, rtol=0, atol=1e-13)
    for g in range(G):
        blk = np.empty((m, w))
        blk[0] = S0[g]
        model._propagate(model._transfer_blocks(E[g]), blk, b[g])
        np.testing.assert_allclose(blk, ref[g], rtol=0, atol=1e-13)


def test_a_non_finite_command_leaves_the_earlier_samples_alone():
    # as stepping interval by interval: a NaN command spoils only what follows it
    m = 40
    t, times, u, tau = _long_command(m, 4)
    v0, x0 = np.array([5.0, 0.0]), np.zeros(2)
    ref = model.piecewise_response(t, times, u, tau, v0)["v"]
    bad = u.copy()
    bad[30] = np.nan
    out = model.piecewise_response(t, times, bad, tau, v0)["v"]
    before = t < times[30]
    assert before.sum() > 10 and np.all(np.isnan(out[~before]))
    np.testing.assert_allclose(out[before], ref[before], rtol=1e-13, atol=0)
    with_x = model.piecewise_response(t, times, bad, tau, v0, x0)
    assert np.all(np.isfinite(with_x["v"][before])) and np.all(np.isfinite(with_x["x"][before]))
