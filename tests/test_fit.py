"""fit: recovery of known parameters, calibrated errors, efficiency, bounds."""

from __future__ import annotations

import numpy as np
import pytest

from ident.fit import Experiment, fit_experiment, tau_profile_bounds
from ident.model import piecewise_response


def step_experiment(t, y, change_times, w, *, measured="velocity", shift=None, groups=None):
    m = len(change_times)
    groups = np.zeros(m, dtype=int) if groups is None else np.asarray(groups)
    return Experiment(
        t=t,
        y=y,
        measured=measured,
        sample_stretch=np.zeros(t.size, dtype=int),
        change_times=np.asarray(change_times, dtype=float),
        interval_stretch=np.zeros(m, dtype=int),
        w=np.asarray(w, dtype=float),
        tau_group=groups,
        gain_group=groups,
        shift_group=np.r_[-1, np.zeros(m - 1, dtype=int)] if shift else np.full(m, -1),
        shift_bounds=np.array([shift]) if shift else np.zeros((0, 2)),
    )


T3 = [0.0, 3.0, 15.0]
W3 = [[0, 0, 0], [1, 0, 0], [0, 0.5, 0]]


def truth_velocity(t, tau=2.29, vmax=441.0, delay=0.0):
    T = np.asarray(T3) + np.r_[0.0, delay, delay]
    return piecewise_response(t, T, np.asarray(W3) * vmax, np.full(3, tau), np.zeros(3))["v"]


def test_noise_free_recovery_is_exact():
    t = np.arange(0.0, 30.0, 0.1)
    r = fit_experiment(step_experiment(t, truth_velocity(t), T3, W3))
    assert r.success
    assert r.tau_s[0] == pytest.approx(2.29, rel=1e-9)
    assert r.gain[0] == pytest.approx(441.0, rel=1e-9)
    assert r.sigma < 1e-9


def test_dead_time_is_recovered():
    t = np.arange(0.0, 30.0, 0.1)
    y = truth_velocity(t, delay=0.37)
    r = fit_experiment(step_experiment(t, y, T3, W3, shift=(0.0, 1.0)))
    assert r.shift_s[0] == pytest.approx(0.37, abs=1e-8)
    assert r.tau_s[0] == pytest.approx(2.29, rel=1e-8)


def test_two_configurations_share_nothing_but_the_fit():
    t = np.arange(0.0, 60.0, 0.5)
    T = [0.0, 2.0, 20.0, 40.0]
    W = [[0, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, 0]]
    taus = np.array([2.0, 2.0, 5.0, 5.0])
    gains = np.array([300.0, 300.0, 900.0, 900.0])
    v = piecewise_response(t, T, np.asarray(W) * gains[:, None], taus, np.zeros(3))["v"]
    r = fit_experiment(step_experiment(t, v, T, W, groups=[0, 0, 1, 1]))
    np.testing.assert_allclose(r.tau_s, [2.0, 5.0], rtol=1e-9)
    np.testing.assert_allclose(r.gain, [300.0, 900.0], rtol=1e-9)


def test_position_only_fit():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 30.0, 0.1)
    T = np.asarray(T3)
    x = piecewise_response(t, T, np.asarray(W3) * 441.0, np.full(3, 2.29), np.zeros(3), np.zeros(3))
    y = x["x"] + 3.0 * rng.standard_normal(x["x"].shape)
    r = fit_experiment(step_experiment(t, y, T3, W3, measured="position"))
    assert abs(r.tau_s[0] - 2.29) < 4 * r.tau_stderr[0]
    assert r.tau_stderr[0] < 0.01


def test_analytic_jacobian_matches_finite_differences():
    from ident.response import Layout as _Layout
    from ident.response import simulate_experiment as _simulate

    t = np.arange(0.0, 30.0, 0.1)
    ex = step_experiment(t, truth_velocity(t), T3, W3, shift=(0.0, 1.0))
    lay = _Layout(ex)
    theta = np.array([2.1, 430.0, 0.21, 5.0, -3.0, 1.0])
    _, J = _simulate(ex, lay, theta, want_jac=True)
    for i in range(theta.size):
        h = 1e-6 * max(1.0, abs(theta[i]))
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        fd = (_simulate(ex, lay, tp, False)[0] - _simulate(ex, lay, tm, False)[0]) / (2 * h)
        np.testing.assert_allclose(J[..., i], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())


def monte_carlo(n_runs, seed):
    """The efficiency case: a 2.3 s tau step from rest at 10 Hz with 5 m/s noise."""
    tau, vmax, sigma = 2.3, 441.0, 5.0
    t = np.arange(0.0, 15.0, 0.1)
    clean = vmax * (1.0 - np.exp(-t / tau))
    ex0 = step_experiment(t, clean[:, None], [0.0], [[1.0]])
    rng = np.random.default_rng(seed)
    est, se = [], []
    for _ in range(n_runs):
        y = clean + sigma * rng.standard_normal(t.size)
        ex = Experiment(
            **{**{f: getattr(ex0, f) for f in ex0.__dataclass_fields__}, "y": y[:, None]}
        )
        r = fit_experiment(ex)
        est.append(r.tau_s[0])
        se.append(r.tau_stderr[0])
    # Cramér–Rao bound: sigma^2 (J^T J)^-1 at the truth, parameters (tau, vmax, v0)
    x = t / tau
    e = np.exp(-x)
    J = np.column_stack([-vmax * e * t / tau**2, 1.0 - e, e])
    crlb = sigma**2 * np.linalg.inv(J.T @ J)[0, 0]
    est, se = np.asarray(est), np.asarray(se)
    return est, se, crlb, tau


def test_errors_are_calibrated_and_efficient():
    est, se, crlb, tau = monte_carlo(200, seed=11)
    covered = np.mean(np.abs(est - tau) <= 1.96 * se)
    assert 0.92 <= covered <= 0.98
    rmse = np.sqrt(np.mean((est - tau) ** 2))
    assert rmse / np.sqrt(crlb) < 1.10
    assert abs(np.mean(est) - tau) < 3 * np.sqrt(crlb / est.size)


def test_tau_below_the_sample_interval_is_only_bounded():
    t = np.arange(0.0, 40.0, 1.0)
    T = [0.0, 5.0, 20.0]
    W = [[0, 0, 0], [1, 0, 0], [0, 0, 0]]
    v = piecewise_response(t, T, np.asarray(W) * 300.0, np.full(3, 0.06), np.zeros(3))["v"]
    ex = step_experiment(t, v, T, W)
    r = fit_experiment(ex)
    assert r.gain[0] == pytest.approx(300.0, rel=1e-9)
    lower, upper = tau_profile_bounds(ex, r, 0, sigma_floor=1e-6 * 300.0)
    assert lower == 0.0
    assert 0.06 <= upper < 0.2


def test_a_well_determined_tau_has_a_two_sided_interval():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 30.0, 0.1)
    y = truth_velocity(t) + 5.0 * rng.standard_normal((t.size, 3))
    ex = step_experiment(t, y, T3, W3)
    r = fit_experiment(ex)
    lower, upper = tau_profile_bounds(ex, r, 0)
    assert lower < r.tau_s[0] < upper
    # the profile interval agrees with the Jacobian's on a well-behaved problem
    assert (upper - lower) / 2 == pytest.approx(1.96 * r.tau_stderr[0], rel=0.1)


def test_parameter_names_follow_the_layout():
    t = np.arange(0.0, 30.0, 0.1)
    ex = step_experiment(t, truth_velocity(t, delay=0.37), T3, W3, shift=(0.0, 1.0))
    r = fit_experiment(ex)
    assert r.names == ("tau_s[0]", "gain[0]", "dead_time_s", "v0[s0,x]", "v0[s0,y]", "v0[s0,z]")
    assert r.params["dead_time_s"] == pytest.approx(0.37, abs=1e-8)
    pos = step_experiment(t, np.zeros((t.size, 3)), T3, W3, measured="position")
    names = pos.parameter_names()
    assert names[2:] == ("v0[s0,x]", "v0[s0,y]", "v0[s0,z]", "x0[s0,x]", "x0[s0,y]", "x0[s0,z]")


def test_second_order_weights_have_their_own_field():
    from ident.fit import fit_second_order

    rng = np.random.default_rng(11)
    t = np.arange(0.0, 30.0, 0.1)
    y = truth_velocity(t) + 2.0 * rng.standard_normal((t.size, 3))
    ex = step_experiment(t, y, T3, W3)
    first = fit_experiment(ex)
    second = fit_second_order(ex, first)
    assert second.order == 2
    assert second.gain.size == first.gain.size == 1  # gains only
    assert second.mix.size == 1 and second.mix_stderr.size == 1
    assert "tau2_s[0]" in second.names and "mix[0]" in second.names
    assert second.tau_s.size == 2
    assert second.x[second.names.index("mix[0]")] == second.mix[0]
    assert second.n_params == second.x.size == len(second.names)


def _experiment_variants():
    """Velocity with a dead time, position, and an offset process with a free start."""
    t = np.linspace(0.0, 20.0, 81)
    w = [[0.0, 0.0], [1.0, -0.5], [0.3, 0.8], [-1.0, 0.2]]
    T = [0.0, 2.0, 7.5, 13.0]
    ex_v = step_experiment(t, np.zeros((t.size, 2)), T, w, shift=(0.0, 1.5), groups=[0, 0, 1, 1])
    ex_x = step_experiment(t, np.zeros((t.size, 2)), T, w, measured="position")
    base = step_experiment(t, np.zeros((t.size, 2)), T, w, groups=[0, 1, 1, 0])
    fields = {f: getattr(base, f) for f in base.__dataclass_fields__}
    ex_o = Experiment(**{**fields, "offset": True, "free_initial": True})
    return ex_v, ex_x, ex_o


@pytest.mark.parametrize("which", [0, 1, 2])
def test_linear_design_is_the_jacobian_of_the_linear_parameters(which):
    # the cheap design matrix of the starting point must equal the columns of the full
    # forward-sensitivity Jacobian, and A @ beta the simulated output
    from ident.fit import _linear_columns
    from ident.response import Layout, linear_design, simulate_experiment

    ex = _experiment_variants()[which]
    lay = Layout(ex)
    rng = np.random.default_rng(which)
    cols = _linear_columns(lay)
    taus = rng.uniform(0.5, 4.0, size=(3, lay.n_tau))
    shifts = rng.uniform(0.0, 1.5, size=(3, lay.n_shift))
    A = linear_design(ex, lay, taus, shifts)
    for g in range(3):
        theta = np.zeros(lay.p)
        theta[lay.tau], theta[lay.shift] = taus[g], shifts[g]
        theta[cols] = rng.normal(0.0, 100.0, size=cols.size)
        yhat, J = simulate_experiment(ex, lay, theta, want_jac=True)
        np.testing.assert_allclose(A[g], J[..., cols], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(A[g] @ theta[cols], yhat, rtol=1e-11, atol=1e-9)


def test_coarse_to_fine_search_finds_the_grid_minimum():
    from ident.fit import _grid_argmin

    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 17, 40, 41):
        for _ in range(20):
            centre = rng.uniform(-0.2, 1.2) * (n - 1)
            values = np.abs(np.arange(n) - centre) ** rng.uniform(0.5, 3.0) + 1.0
            calls = []

            def f(idx, values=values, calls=calls):
                calls.append(idx)
                return values[idx]

            i, v = _grid_argmin(f, n)
            assert i == int(np.argmin(values)) and v == values.min()
            evaluated = np.concatenate(calls)
            assert evaluated.size == np.unique(evaluated).size  # no point twice
            assert evaluated.size <= max(n, 1) and (n < 40 or evaluated.size <= 20)
    # ties go to the lowest index, as the exhaustive search did
    assert _grid_argmin(lambda idx: np.ones(idx.size), 40)[0] == 0


def test_new_start_gives_the_old_estimates(tmp_path):
    # benchmarks/bench_fit.py keeps the old starting point (a grid of full
    # simulations); every experiment of the seed fleet and of noisy simulated ships
    # must end at the same estimates from both starts (1e-9 relative)
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_fit.py"
    spec = importlib.util.spec_from_file_location("bench_fit", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    rows = bench.compare([bench.SEED_FLEET, *bench.noisy_logs(tmp_path, quick=True)], floor=False)
    assert len(rows) >= 40 + 8
    assert all(r["success"] == (True, True) for r in rows)
    bad = [r for r in rows if r["worst"] > 1.0 or r["worst_se"] > 1.0]
    assert not bad, bad
