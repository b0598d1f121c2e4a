"""Tests of ident.smooth: noise estimates, velocity from positions, glitches, fast path."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from ident.errors import IdentError, InsufficientDataError, InvalidDataError
from ident.model import piecewise_response, step_position, step_velocity
from ident.smooth import Glitch, Smoothed, estimate_noise, smooth

TAU = 2.29  # Rifter, s
VMAX = 441.0  # m/s
DIRECTION = np.array([0.6, 0.64, 0.48])  # unit vector


def rifter_step(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and position of a full-speed step from rest along DIRECTION."""
    u = VMAX * DIRECTION
    return step_velocity(t, 0.0, np.zeros(3), u, TAU), step_position(
        t, 0.0, np.zeros(3), np.zeros(3), u, TAU
    )


def manoeuvres(t: np.ndarray, seed: int, period: float = 15.0):
    """Velocity and position under a new random command every ``period`` s."""
    rng = np.random.default_rng(seed)
    change = np.arange(0.0, t[-1], period)
    d = rng.standard_normal((change.size, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    u = d * VMAX * rng.uniform(0.2, 1.0, (change.size, 1))
    r = piecewise_response(t, change, u, np.full(change.size, TAU), np.zeros(3), np.zeros(3))
    return r["v"], r["x"]


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


T10 = np.arange(0.0, 60.0, 0.1)  # 10 Hz, 600 samples


# --------------------------------------------------------------------------- noise


def test_estimate_noise_within_ten_percent_velocity_and_position():
    # 600 samples: the estimate's relative standard error is about 4 %, so 10 % is
    # 2.5 standard errors on each of six independent axes
    rng = np.random.default_rng(1)
    v, x = rifter_step(T10)
    sv = estimate_noise(T10, v + 5.0 * rng.standard_normal(v.shape))
    sx = estimate_noise(T10, x + 3.0 * rng.standard_normal(x.shape), order=4)
    assert sv.shape == (3,) and sx.shape == (3,)
    np.testing.assert_allclose(sv, 5.0, rtol=0.10)
    np.testing.assert_allclose(sx, 3.0, rtol=0.10)


def test_estimate_noise_is_robust_to_outliers_and_irregular_steps():
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.05, 0.15, 800))
    v = step_velocity(t, 0.0, 0.0, VMAX, TAU) + 5.0 * rng.standard_normal(t.size)
    v[::50] += 300.0  # 2 % wild samples
    s = estimate_noise(t, v)
    assert isinstance(s, float)
    assert s == pytest.approx(5.0, rel=0.10)


def test_smooth_reports_measurement_noise_within_ten_percent():
    rng = np.random.default_rng(3)
    v, _ = rifter_step(T10)
    sm = smooth(T10, velocity=v + 5.0 * rng.standard_normal(v.shape))
    assert sm.position is None and sm.position_noise_std is None
    np.testing.assert_allclose(sm.velocity_noise_std, 5.0, rtol=0.10)
    np.testing.assert_array_equal(sm.measurement_std, sm.velocity_noise_std)
    assert np.all(sm.process_noise > 0) and np.isfinite(sm.log_likelihood)
    assert sm.glitches == ()
    # smoothing: well inside the measurement noise
    assert rms(sm.velocity - v) < 2.0


# --------------------------------------------------------------------------- velocity


def test_velocity_from_noisy_positions_beats_finite_differences():
    rng = np.random.default_rng(4)
    v, x = manoeuvres(T10, seed=40)
    z = x + 3.0 * rng.standard_normal(x.shape)
    sm = smooth(T10, position=z)
    naive = np.gradient(z, T10, axis=0)
    err, err_naive = rms(sm.velocity - v), rms(naive - v)
    assert err_naive > 20.0  # 3 m noise at 10 Hz: ~21 m/s
    assert err < 0.2 * err_naive
    np.testing.assert_allclose(sm.measurement_std, 3.0, rtol=0.10)
    assert sm.measured == "position" and sm.position is not None
    assert sm.speed.shape == (T10.size,)
    np.testing.assert_allclose(sm.speed, np.linalg.norm(sm.velocity, axis=1))
    # the reported uncertainty is honest: errors mostly within 3 standard deviations
    inside = np.abs(sm.velocity - v) < 3.0 * sm.velocity_std
    assert inside.mean() > 0.9


def test_command_changes_are_not_glitches():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 90.0, 0.1)
    v, x = manoeuvres(t, seed=50, period=10.0)
    for kw in (
        {"velocity": v + 5.0 * rng.standard_normal(v.shape)},
        {"position": x + 3.0 * rng.standard_normal(x.shape)},
    ):
        assert smooth(t, **kw).glitches == ()


def test_irregular_time_steps():
    rng = np.random.default_rng(6)
    t = np.cumsum(rng.uniform(0.05, 0.15, 600))
    v, x = manoeuvres(t, seed=60)
    z = x + 3.0 * rng.standard_normal(x.shape)
    sm = smooth(t, position=z)
    assert sm.method == "exact"  # irregular throughout: no steady-state stretch
    assert sm.glitches == ()
    assert rms(sm.velocity - v) < 0.2 * rms(np.gradient(z, t, axis=0) - v)


def test_position_and_velocity_together():
    rng = np.random.default_rng(7)
    v, x = manoeuvres(T10, seed=70)
    sm = smooth(
        T10,
        position=x + 3.0 * rng.standard_normal(x.shape),
        velocity=v + 5.0 * rng.standard_normal(v.shape),
    )
    assert sm.measured == "position+velocity"
    np.testing.assert_allclose(sm.position_noise_std, 3.0, rtol=0.10)
    np.testing.assert_allclose(sm.velocity_noise_std, 5.0, rtol=0.10)
    assert rms(sm.velocity - v) < 2.0


# --------------------------------------------------------------------------- glitches


def test_dropped_samples_flagged_at_the_sample_after_the_gap():
    rng = np.random.default_rng(8)
    v, _ = rifter_step(T10)
    z = v + 5.0 * rng.standard_normal(v.shape)
    keep = np.r_[0:300, 320 : T10.size]  # 20 samples lost
    sm = smooth(T10[keep], velocity=z[keep])
    assert [(g.kind, g.index) for g in sm.glitches] == [("dropped_samples", 300)]
    assert sm.glitches[0].t_s == pytest.approx(32.0)
    assert "about 20 samples missing" in sm.glitches[0].detail
    assert rms(sm.velocity - v[keep]) < 2.0


def test_teleport_flagged_and_velocity_kept():
    rng = np.random.default_rng(9)
    v, x = manoeuvres(T10, seed=90)
    z = x + 3.0 * rng.standard_normal(x.shape)
    z[350:] += np.array([5000.0, -2000.0, 100.0])
    sm = smooth(T10, position=z)
    assert [(g.kind, g.index) for g in sm.glitches] == [("jump", 350)]
    assert "position jumped" in sm.glitches[0].detail
    # a teleport moves the ship, not its velocity: the smoothed velocity stays good
    assert rms(sm.velocity - v) < 5.0
    assert np.max(np.abs(sm.velocity - v)) < 25.0


def test_outlier_flagged_and_skipped():
    rng = np.random.default_rng(10)
    v, _ = manoeuvres(T10, seed=100)
    z = v + 5.0 * rng.standard_normal(v.shape)
    z[200, 1] += 100.0
    sm = smooth(T10, velocity=z)
    assert [(g.kind, g.index) for g in sm.glitches] == [("outlier", 200)]
    assert abs(sm.velocity[200, 1] - v[200, 1]) < 10.0


def test_nan_samples_predicted_over_and_reported():
    rng = np.random.default_rng(11)
    v, _ = rifter_step(T10)
    z = v + 5.0 * rng.standard_normal(v.shape)
    z[100:103] = np.nan
    sm = smooth(T10, velocity=z)
    assert [(g.kind, g.index) for g in sm.glitches] == [("missing", 100)]
    assert "3 samples" in sm.glitches[0].detail
    assert np.all(np.isfinite(sm.velocity)) and np.all(np.isfinite(sm.velocity_std))
    assert np.all(sm.velocity_std[101] > sm.velocity_std[90])
    assert np.max(np.abs(sm.velocity[100:103] - v[100:103])) < 10.0


def test_noise_free_trace_smooths_without_glitches_or_warnings():
    v, x = manoeuvres(T10, seed=110)
    sm = smooth(T10, velocity=v)
    assert sm.glitches == ()
    assert np.max(np.abs(sm.velocity - v)) < 1e-3 * VMAX
    assert np.all(sm.velocity_noise_std > 0)


# --------------------------------------------------------------------------- fast path


@pytest.fixture(scope="module")
def long_trace():
    rng = np.random.default_rng(12)
    t = np.arange(0.0, 240.0, 0.1)  # 2400 regular samples
    v, x = manoeuvres(t, seed=120, period=20.0)
    return t, v, x + 3.0 * rng.standard_normal(x.shape)


def _fixed(t, z):
    # the same noise for every method, and no glitch search: the filters themselves
    return smooth(
        t,
        position=z,
        method="filterpy",
        position_noise_std=3.0,
        process_noise=400.0,
        detect_glitches=False,
    )


def test_steady_state_equals_filterpy_away_from_the_ends(long_trace):
    t, v, z = long_trace
    ref = _fixed(t, z)
    fast = smooth(
        t,
        position=z,
        method="steady_state",
        position_noise_std=3.0,
        process_noise=400.0,
        detect_glitches=False,
    )
    assert ref.method == "filterpy" and fast.method == "steady_state"
    # the filter's time constant is a few samples; 300 samples is dozens of them
    inner = slice(300, -300)
    for name in ("position", "velocity", "acceleration", "velocity_std", "acceleration_std"):
        a, b = getattr(ref, name), getattr(fast, name)
        scale = np.max(np.abs(a))
        np.testing.assert_allclose(b[inner], a[inner], rtol=0, atol=1e-6 * scale, err_msg=name)
    assert fast.log_likelihood == pytest.approx(ref.log_likelihood, rel=1e-3)


def test_auto_chains_fast_path_to_filterpy_exactly(long_trace):
    t, v, z = long_trace
    ref = _fixed(t, z)
    auto = smooth(
        t,
        position=z,
        method="auto",
        position_noise_std=3.0,
        process_noise=400.0,
        detect_glitches=False,
    )
    assert auto.method == "mixed"
    for name in ("position", "velocity", "acceleration", "position_std", "velocity_std"):
        a, b = getattr(ref, name), getattr(auto, name)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-6 * np.max(np.abs(a)), err_msg=name)
    assert auto.log_likelihood == pytest.approx(ref.log_likelihood, rel=1e-9)


def test_auto_with_a_gap_and_estimated_noise(long_trace):
    t, v, z = long_trace
    keep = np.r_[0:1200, 1210 : t.size]
    sm = smooth(t[keep], position=z[keep])
    assert sm.method == "mixed"
    assert [(g.kind, g.index) for g in sm.glitches] == [("dropped_samples", 1200)]
    np.testing.assert_allclose(sm.position_noise_std, 3.0, rtol=0.10)
    assert rms(sm.velocity - v[keep]) < 3.0


# --------------------------------------------------------------------------- results


def test_result_is_immutable_and_prints_and_serialises():
    rng = np.random.default_rng(13)
    v, _ = rifter_step(T10)
    z = v + 5.0 * rng.standard_normal(v.shape)
    z[:3] = np.nan
    sm = smooth(T10, velocity=z)
    assert isinstance(sm, Smoothed)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sm.method = "x"
    with pytest.raises(ValueError):
        sm.velocity[0, 0] = 1.0
    text = str(sm)
    assert "velocity noise std" in text and "missing" in text
    d = json.loads(json.dumps(sm.to_dict(arrays=True)))
    assert d["glitches"][0] == {
        "index": 0,
        "t_s": 0.0,
        "kind": "missing",
        "detail": sm.glitches[0].detail,
    }
    assert len(d["velocity"]) == T10.size
    assert isinstance(sm.glitches[0], Glitch)


def test_one_dimensional_input():
    rng = np.random.default_rng(14)
    y = step_velocity(T10, 0.0, 0.0, 100.0, TAU) + rng.standard_normal(T10.size)
    sm = smooth(T10, velocity=y)
    assert sm.velocity.shape == (T10.size, 1)
    np.testing.assert_allclose(sm.speed, np.abs(sm.velocity[:, 0]))


# --------------------------------------------------------------------------- bad input


def test_too_few_samples():
    t = np.arange(4.0)
    with pytest.raises(InsufficientDataError, match="at least 5"):
        smooth(t, velocity=np.ones((4, 3)))
    z = np.ones((6, 3))
    z[1:3] = np.nan
    with pytest.raises(InsufficientDataError, match="got 4 of 6"):
        smooth(np.arange(6.0), velocity=z)


@pytest.mark.parametrize(
    ("t", "match"),
    [
        ([0.0, 0.1, 0.2, 0.15, 0.4, 0.5], "backwards at sample 3"),
        ([0.0, 0.1, 0.2, 0.2, 0.4, 0.5], "repeats at sample 3"),
        ([0.0, 0.1, np.nan, 0.3, 0.4, 0.5], "sample 2 is not finite"),
    ],
)
def test_bad_time(t, match):
    with pytest.raises(InvalidDataError, match=match):
        smooth(np.array(t), velocity=np.zeros((6, 3)))
    with pytest.raises(InvalidDataError, match=match):
        estimate_noise(np.array(t), np.zeros(6))


def test_bad_measurements():
    t = np.arange(10.0)
    with pytest.raises(InvalidDataError, match="needs velocity, position or both"):
        smooth(t)
    with pytest.raises(InvalidDataError, match="shape"):
        smooth(t, velocity=np.zeros((9, 3)))
    z = np.zeros((10, 3))
    z[4, 2] = np.inf
    with pytest.raises(InvalidDataError, match="sample 4, axis 2 is infinite"):
        smooth(t, position=z)
    with pytest.raises(InvalidDataError, match="must match"):
        smooth(t, position=np.zeros((10, 3)), velocity=np.zeros((10, 2)))
    with pytest.raises(ValueError, match="method"):
        smooth(t, velocity=np.zeros((10, 3)), method="fast")


def test_steady_state_refuses_irregular_sampling():
    t = np.r_[np.arange(0.0, 5.0, 0.1), np.arange(5.5, 10.0, 0.1)]
    z = np.random.default_rng(15).standard_normal((t.size, 3))
    with pytest.raises(InvalidDataError, match="before sample 50"):
        smooth(t, velocity=z, method="steady_state")
    with pytest.raises(IdentError):
        smooth(t, velocity=z, method="steady_state")


def test_riccati_solution_matches_scipy():
    from scipy.linalg import solve_discrete_are

    from ident.smooth import _riccati, _transition

    for d, dt in ((3, 0.1), (3, 1.0), (2, 0.1), (2, 1.0)):
        F, Q1 = _transition(np.array([dt]), d)
        H = np.eye(1, d)
        q = np.array([1e-10, 1.0, 1e4])
        R = np.array([[[9.0]], [[25.0]], [[0.01]]])
        P = _riccati(F[0], H, q[:, None, None] * Q1[0], R)
        for a in range(3):
            ref = solve_discrete_are(F[0].T, H.T, q[a] * Q1[0], R[a])
            np.testing.assert_allclose(P[a], ref, rtol=1e-8, atol=1e-12 * np.abs(ref).max())


def test_steady_state_with_missing_samples_and_a_short_trace():
    rng = np.random.default_rng(16)
    v, x = rifter_step(T10)
    z = x + 3.0 * rng.standard_normal(x.shape)
    z[:2] = np.nan
    z[100] = np.nan
    sm = smooth(T10, position=z, method="steady_state")
    assert sm.method == "steady_state"
    assert np.all(np.isfinite(sm.velocity))
    assert rms(sm.velocity[50:-50] - v[50:-50]) < 3.0
    # five samples: enough to run, with what little noise estimate they allow
    short = smooth(T10[:5], position=z[2:7])
    assert short.velocity.shape == (5, 3)


def test_a_full_unit_filter_cache_keeps_working(monkeypatch):
    """The cache of unit steady filters is bounded: once full, the oldest entries
    go and every trace is still smoothed as with an empty cache (the run of a whole
    test suite or a long fleet fills it)."""
    from ident import smooth_steady

    rng = np.random.default_rng(18)
    v, x = rifter_step(T10)
    z = x + 3.0 * rng.standard_normal(x.shape)
    monkeypatch.setattr(smooth_steady, "_UNIT_CACHE", {})
    fresh = smooth(T10, position=z, method="steady_state")
    monkeypatch.setattr(smooth_steady, "_UNIT_CACHE_SIZE", 3)
    junk = {(2 + k % 2, -5.0 - k): smooth_steady._UNIT_CACHE.get((2, 0.0)) for k in range(3)}
    monkeypatch.setattr(smooth_steady, "_UNIT_CACHE", junk)  # full of other entries
    full = smooth(T10, position=z, method="steady_state")
    assert len(smooth_steady._UNIT_CACHE) <= 3
    np.testing.assert_allclose(full.velocity, fresh.velocity, rtol=0, atol=1e-9)


@pytest.mark.parametrize("reverse", [False, True])
@pytest.mark.parametrize(("d", "m", "p"), [(3, 1, 3), (3, 2, 3), (2, 1, 2), (3, 1, 1)])
def test_block_recursion_equals_the_plain_recursion(d, m, p, reverse):
    # s[j+1] = M s[j] + B u[j], y[j] = C s[j] + D u[j], sample by sample (reverse: from
    # the last sample back), against the blocked run, at lengths below, at and around
    # multiples of the block, from a given state, written and added
    from ident.smooth_blocks import (
        _block_operators,
        _horizon,
        _power_stack,
        _run_blocks,
        _scratch_size,
    )

    rng = np.random.default_rng(17 + d + m + p + reverse)
    M = rng.standard_normal((d, d))
    M *= 0.97 / np.max(np.abs(np.linalg.eigvals(M)))  # slow decay: the scan runs long
    B, C, D = (
        rng.standard_normal((d, m)),
        rng.standard_normal((p, d)),
        rng.standard_normal((p, m)),
    )
    rho = float(np.max(np.abs(np.linalg.eigvals(M))))
    for L in (4, 16):
        ops = _block_operators(M, B, C, D, L, reverse, _horizon(d, rho))
        for n in (1, 3, L, L + 1, 5 * L - 1, 40 * L + 3):
            u = rng.standard_normal((2, m, n))
            s0 = rng.standard_normal((2, d))
            ref = np.empty((2, p, n))
            for a in range(2):
                s = s0[a]
                for j in range(n)[::-1] if reverse else range(n):
                    ref[a, :, j] = C @ s + D @ u[a, :, j]
                    s = M @ s + B @ u[a, :, j]
            got = np.full((2, p, n), np.nan)
            _run_blocks(ops, u, s0, got, reverse=reverse)
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
            base = rng.standard_normal((2, p, n))
            added = base.copy()
            scratch = np.full(_scratch_size(2, d, m, p, n, L), np.nan)
            _run_blocks(ops, u, s0, added, reverse=reverse, add=True, scratch=scratch)
            np.testing.assert_allclose(added, base + ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    A = 0.5 * rng.standard_normal((3, 3))
    P = _power_stack(A, 70)
    for j in (0, 1, 2, 33, 69):
        np.testing.assert_allclose(P[j], np.linalg.matrix_power(A, j), atol=1e-12)


def test_median_by_partition_equals_numpy():
    from ident.smooth_kalman import _median

    rng = np.random.default_rng(19)
    for n in (1, 2, 3, 10, 11, 1000, 1001):
        x = rng.standard_normal(n)
        assert _median(x) == float(np.median(x))
    steps = np.diff(np.arange(20_001) * 0.1)
    assert _median(steps) == float(np.median(steps))


@pytest.mark.parametrize("d", [2, 3])
def test_batched_search_likelihood_equals_filterpy_runs(d):
    # the process-noise search of a short trace evaluates its grid in one batched
    # pass; each row must equal the filterpy run at that process noise
    from ident.smooth_kalman import _Data
    from ident.smooth_noise import _SEARCH_CAP, _batch_loglik, _loglik
    from ident.smooth_steady import _forward

    rng = np.random.default_rng(20 + d)
    t = np.arange(90.0)
    z = np.cumsum(np.cumsum(rng.standard_normal((90, 3)), axis=0), axis=0)
    z += rng.standard_normal((90, 3))
    z[30] = np.nan  # a missing sample: prediction only
    zc = (z - z[0])[:, :, None]
    data = _Data(t, zc, d, np.eye(1, d), np.array([[1.0], [4.0], [0.25]]), zc[0])
    data.skip[40] = True  # an outlier: update skipped
    data.inflate[60] = np.full((3, d), 50.0)  # a jump: inflated process noise
    qs = np.array([[0.01, 1.0, 100.0], [1.0, 1e-4, 1e4], [30.0, 30.0, 30.0]])
    got = _batch_loglik(data, qs, _SEARCH_CAP)
    for row, q in zip(got, qs, strict=True):
        ref = _loglik(data, _forward(data, q, "filterpy"), _SEARCH_CAP)
        np.testing.assert_allclose(row, ref, rtol=1e-12)


@pytest.mark.parametrize("chained", [False, True])
@pytest.mark.parametrize(("d", "m"), [(2, 1), (3, 1), (3, 2)])
def test_exact_path_equals_filterpy(d, m, chained):
    # method auto's exact stretches (burn-ins, irregular steps, glitches) apply the gains
    # filterpy computes (its filter and RTS smoother on the covariances alone) to the
    # data: means and covariances must be filterpy's batch_filter + rts_smoother
    from ident import smooth_kalman
    from ident.smooth_kalman import _Data
    from ident.smooth_noise import _loglik
    from ident.smooth_steady import _backward, _forward

    rng = np.random.default_rng(30 + d + m)
    if chained:  # regular, with an irregular stretch: exact, steady, exact, steady
        n = 500
        t = np.arange(n) * 1.0
        t[250:300] += rng.uniform(0.0, 0.3, 50)
    else:  # irregular throughout: one exact piece
        n = 160
        t = np.cumsum(rng.uniform(0.7, 1.3, n))
    z = np.cumsum(np.cumsum(rng.standard_normal((n, 3)), axis=0), axis=0)
    z = z[:, :, None] + rng.standard_normal((n, 3, 1))
    if m == 2:
        z = np.concatenate([z, np.gradient(z, t, axis=0) + rng.standard_normal(z.shape)], axis=2)
    z[30] = np.nan  # missing: prediction only
    r = rng.uniform(0.5, 2.0, (3, m))
    data = _Data(t, z - z[0], d, np.eye(m, d), r, z[0])
    data.skip[40] = True  # an outlier: update skipped
    data.inflate[60] = np.full((3, d), 50.0)  # a jump: process noise inflated
    q = np.array([0.01, 1.0, 100.0])
    out = {}
    for method in ("filterpy", "auto", "again"):  # again: the gains from the cache
        if method == "auto":
            smooth_kalman._RECURSIONS.clear()
        fw = _forward(data, q, "auto" if method == "again" else method)
        _backward(data, q, fw)
        out[method] = fw
    ref, got = out["filterpy"], out["auto"]
    kinds = [p.kind for p in got.pieces]
    assert kinds == (["exact", "steady", "exact", "steady"] if chained else ["exact"])
    scale = np.abs(ref.xs).max()
    np.testing.assert_allclose(got.xs, ref.xs, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(got.var_s, ref.var_s, rtol=1e-10)
    np.testing.assert_allclose(got.zn, ref.zn, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(_loglik(data, got, None), _loglik(data, ref, None), rtol=1e-12)
    for name in ("xs", "var_s", "zn"):  # the cached gains give the same numbers
        np.testing.assert_array_equal(getattr(out["again"], name), getattr(got, name))


def test_steady_search_likelihood_approaches_the_exact_filter():
    # the process-noise search scores each bandwidth by the steady filter's innovations
    # (the all-pole filter of the d-th differences); on a long regular trace that is the
    # exact filter's likelihood up to its short start
    from ident.smooth_kalman import _Data
    from ident.smooth_noise import (
        _SEARCH_CAP,
        _bandwidth_to_q,
        _loglik,
        _steady_runs,
        _steady_scores,
    )
    from ident.smooth_steady import _forward

    rng = np.random.default_rng(7)
    t = np.arange(3000.0)
    v = np.cumsum(rng.standard_normal((t.size, 3)), axis=0)
    z = (v + 2.0 * rng.standard_normal(v.shape))[:, :, None]
    data = _Data(t, z - z[0], 2, np.eye(1, 2), np.full((3, 1), 4.0), z[0])
    rows = [np.full(3, b) for b in (-0.5, 0.0, 0.5)]
    got = np.array(_steady_scores(data, _steady_runs(data), rows, _SEARCH_CAP))
    ref = np.array(
        [
            _loglik(data, _forward(data, _bandwidth_to_q(data, row), "filterpy"), _SEARCH_CAP)
            for row in rows
        ]
    )
    np.testing.assert_allclose(got, ref, rtol=2e-3)
    # and it ranks the bandwidths as the exact filter does, on every axis
    np.testing.assert_array_equal(np.argsort(got, axis=0), np.argsort(ref, axis=0))


def test_quantile_by_partition_equals_numpy():
    from ident.smooth_kalman import _quantile99

    rng = np.random.default_rng(8)
    for n in (1, 2, 3, 7, 100, 101, 2001):
        x = np.abs(rng.standard_normal((n, 3)))
        np.testing.assert_array_equal(_quantile99(x), np.quantile(x, 0.99, axis=0))


def test_glitch_screen_bounds_hold_the_exact_solves():
    # the command changes' residual bounds (smooth_glitches._screen) must contain what
    # the solves give, on the regular designs and off-grid ones, at any scale
    from ident import smooth_glitches as sg

    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(3000):
        d = int(rng.choice([2, 3]))
        tau = np.arange(-5.0, 5.0)[int(rng.integers(0, 3)) :][: int(rng.integers(7, 11))]
        if trial % 4 == 0:
            tau = tau + np.where(tau == 0.0, 0.0, rng.uniform(-0.3, 0.3, tau.size))
        names, glitch, changes, spike, terms = sg._designs(d, tau)
        if terms is None:
            continue
        y = 10.0 ** rng.uniform(-2, 6) * rng.standard_normal(tau.size)
        y += 10.0 ** rng.uniform(0, 6) * np.where(tau >= 0.0, 1.0 - np.exp(-tau / 3.0), 0.0)
        Qb = changes[0]
        bounds = sg._screen(terms, changes[1], spike[3], y - Qb @ (Qb.T @ y))
        kink = float(np.min(sg._solve(changes, y)[0]))
        ko = float(np.min(sg._solve(spike, y)[0]))
        assert bounds[0] <= kink <= bounds[1] and ko >= bounds[2]
        assert bounds[1] - bounds[0] <= 1e-7 * float(y @ y) + 1e-300
        checked += 1
    assert checked > 2500


def test_shared_noise_estimates_return_what_the_estimate_gives():
    from ident.smooth_noise import shared_estimates

    t = np.arange(0.0, 60.0, 0.1)
    v, _ = rifter_step(t)
    vn = v + np.random.default_rng(5).standard_normal(v.shape)
    alone = estimate_noise(t, vn), estimate_noise(t, vn[:, 0]), estimate_noise(t, vn, order=4)
    with shared_estimates():
        first = estimate_noise(t, vn)
        first[:] = 0.0  # a caller's copy: the kept result is not touched
        again = estimate_noise(t, vn), estimate_noise(t, vn[:, 0]), estimate_noise(t, vn, order=4)
        other = estimate_noise(t, 2.0 * vn)  # other samples: estimated afresh
    assert np.array_equal(again[0], alone[0]) and again[1] == alone[1]
    assert np.array_equal(again[2], alone[2]) and isinstance(again[1], float)
    assert np.allclose(other, 2.0 * alone[0], rtol=1e-12)


def test_batched_command_change_screen_claims_only_command_changes(monkeypatch):
    # smooth_glitches._command_changes decides most candidates at once: every one it
    # claims is one _classify finds a command change, and smooth gives the same result
    # bit for bit without it (glitches near the claimed ones included)
    from ident import smooth_glitches as sg

    real = sg._command_changes
    claimed = []

    def checked(data, cand, axes):
        out = real(data, cand, axes)
        for j in np.flatnonzero(out).tolist():
            assert sg._classify(data, int(cand[j]), int(axes[j]), 7.0) is None
        claimed.append(int(out.sum()))
        return out

    t = np.arange(0.0, 600.0, 1.0)
    rng = np.random.default_rng(11)
    kinds = set()
    for seed in range(3):
        v, x = manoeuvres(t, seed, period=7.0)
        v, x = v + rng.standard_normal(v.shape), x + rng.standard_normal(x.shape)
        v[200] += 300.0  # an outlier
        v[401:] += 80.0 * np.exp(-(t[401:] - 400.5) / TAU)[:, None]  # a kick
        x[300:] += 500.0  # a teleport
        x[150] -= 300.0
        for kw in ({"velocity": v}, {"position": x}):
            monkeypatch.setattr(sg, "_command_changes", checked)
            a = smooth(t, **kw)
            monkeypatch.setattr(sg, "_command_changes", lambda d, c, ax: np.zeros(c.size, bool))
            b = smooth(t, **kw)
            assert repr(a.glitches) == repr(b.glitches)
            for name in ("velocity", "velocity_std", "acceleration", "process_noise"):
                assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
            kinds |= {g.kind for g in a.glitches}
    assert {"outlier", "jump"} <= kinds
    assert sum(claimed) > 20


def test_pass_arrays_carved_from_one_block_give_the_same_smoothing(long_trace, monkeypatch):
    """Large passes take their arrays from one huge-page-aligned block: separate,
    of the right shapes, and smoothing with them is the same as with plain arrays."""
    from ident import smooth_steady

    shapes = [(3, 3, 50_000), (3, 1, 50_000), None, (3, 50_000)]
    arrays = smooth_steady._carved(shapes)
    assert [None if a is None else a.shape for a in arrays] == shapes
    assert arrays[0].ctypes.data % smooth_steady._HUGE_PAGE == 0
    a, b, _, c = arrays
    assert not (np.shares_memory(a, b) or np.shares_memory(a, c) or np.shares_memory(b, c))
    a.fill(1.0), b.fill(2.0), c.fill(3.0)
    assert np.all(a == 1.0) and np.all(b == 2.0) and np.all(c == 3.0)
    small = smooth_steady._carved([(2, 2)])[0]
    assert small.shape == (2, 2) and small.base is None  # below the size: plain arrays

    t, v, z = long_trace
    kw = {"position_noise_std": 3.0, "process_noise": 400.0}
    plain = smooth(t, position=z, method="steady_state", **kw)
    monkeypatch.setattr(smooth_steady, "_HUGE_MIN", 0)  # every pass carved
    carved = smooth(t, position=z, method="steady_state", **kw)
    for name in ("position", "velocity", "acceleration", "velocity_std", "acceleration_std"):
        np.testing.assert_array_equal(getattr(carved, name), getattr(plain, name), err_msg=name)
    assert carved.log_likelihood == plain.log_likelihood


def test_median_rows_equals_numpy_to_the_bit():
    # the per-sample medians taken one partition at a time are numpy's, NaN included
    # (the row masks and norms: tests/test_numeric.py)
    from ident.smooth_noise import _median_rows

    rng = np.random.default_rng(11)
    for m in (1, 2, 3, 4, 121, 122):
        a = np.abs(rng.standard_normal((3, m)))
        a[1, m // 2] = np.nan
        np.testing.assert_array_equal(_median_rows(a), np.median(a, axis=1))


def test_divided_differences_match_their_definition():
    # each residual is sum_j w_j z_j over a window, w_j = 1 / prod_{i != j} (t_j - t_i)
    # scaled to unit norm: it cancels polynomials of lower degree
    from ident.smooth_noise import _difference_residuals, _robust_std, _robust_std_rows

    rng = np.random.default_rng(12)
    t = np.cumsum(rng.uniform(0.5, 1.5, 60))
    z = rng.standard_normal((60, 2))
    for order in (1, 3, 4, 8):
        r = _difference_residuals(t, z, order)
        assert r.shape == (2, 60 - order)
        for s in (0, 17, 60 - order - 1):
            tw = t[s : s + order + 1]
            w = np.array(
                [
                    1.0 / np.prod([tw[j] - tw[i] for i in range(order + 1) if i != j])
                    for j in range(order + 1)
                ]
            )
            w /= np.linalg.norm(w)
            np.testing.assert_allclose(r[:, s], w @ z[s : s + order + 1], rtol=1e-9)
        poly = np.polyval(rng.standard_normal(order), t - t[0])  # degree order - 1
        cancelled = _difference_residuals(t, poly[:, None], order)
        assert np.max(np.abs(cancelled)) < 1e-6 * np.max(np.abs(poly))
        rows = _robust_std_rows(r)
        np.testing.assert_allclose(rows, [_robust_std(row) for row in r], rtol=1e-12)


def test_parabola_step_finds_the_vertex_and_stays_at_bounds():
    from ident.smooth_noise import _parabola_step

    x = [-1.0, 0.5, 0.0, 1.0, -0.5]  # in any order
    y = [-((v - 0.3) ** 2) for v in x]
    assert abs(_parabola_step(x, y) - 0.3) < 1e-12
    # the vertex clipped to the neighbours of the best point
    y = [-((v - 0.3) ** 2) + (5.0 if v == 0.5 else 0.0) for v in x]
    assert 0.0 <= _parabola_step(x, y) <= 1.0
    # best at a bound of the search: the bound; -inf (not finite) never best
    assert _parabola_step(x, [-abs(v - 2.0) for v in x]) == 1.0
    assert _parabola_step([0.0, 1.0, 2.0], [-np.inf, -np.inf, 0.0]) == 2.0
    assert _parabola_step([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 1.0, 0.0]) == 1.5
    # a degenerate parabola (a point evaluated twice next to the best): the best point
    assert _parabola_step([0.0, 1.0, 1.0, 2.0], [0.0, 1.0, 1.0, 0.0]) == 1.0
