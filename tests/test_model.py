"""Tests of ident.model: the seed's numbers, the tick updates, the Jacobians."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ident import model

# the seed's example frigate
M_KG = 1e6
INERTIA = 2.32
VMAX = 300.0
RIFTER_TAU = 2.15 * 1_067_000 / 1e6  # 2.29405 s


# --------------------------------------------------------------------------- seed numbers


def test_seed_worked_example_10mn_afterburner():
    # 10MN-class AB on a 1e6 kg frigate: 5e6 kg, 15e6 N, g = 1.26
    assert model.propulsion_vmax(VMAX, 1.26, 15e6, M_KG, 5e6) == pytest.approx(1245.0, abs=1e-9)
    assert model.propulsion_tau(INERTIA, M_KG, 5e6) == pytest.approx(13.92, abs=1e-12)


def test_seed_1mn_cases():
    # 1MN class: 0.5e6 kg, 1.5e6 N; Afterburner II g = 1.35, 2011 MWD g = 5.0
    assert model.propulsion_vmax(VMAX, 1.35, 1.5e6, M_KG, 0.5e6) == pytest.approx(705.0, abs=1e-9)
    assert model.propulsion_tau(INERTIA, M_KG, 0.5e6) == pytest.approx(3.48, abs=1e-12)
    assert model.propulsion_vmax(VMAX, 5.0, 1.5e6, M_KG, 0.5e6) == pytest.approx(1800.0, abs=1e-9)
    # the base time constant of the example
    assert model.tau_from_inertia(INERTIA, M_KG) == pytest.approx(2.32)


def test_eve_formulas():
    tau = model.tau_from_inertia(2.15, 1_067_000)
    assert tau == pytest.approx(2.29405)
    assert model.inertia_from_tau(tau, 1_067_000) == pytest.approx(2.15)
    assert model.max_acceleration(441.0, tau) == pytest.approx(441.0 / 2.29405)
    assert model.drag_coefficient(2.15) == pytest.approx(1e6 / 2.15)
    assert model.thrust_at_full_speed(441.0, 2.15) == pytest.approx(441e6 / 2.15)
    # tau = M / drag
    assert 1_067_000 / model.drag_coefficient(2.15) == pytest.approx(tau)


def test_module_mass_and_inertia_inversions():
    tau_b = model.tau_from_inertia(INERTIA, M_KG)
    tau_m = model.propulsion_tau(INERTIA, M_KG, 5e6)
    v_m = model.propulsion_vmax(VMAX, 1.26, 15e6, M_KG, 5e6)
    assert model.mass_from_module_taus(tau_b, tau_m, 5e6) == pytest.approx(M_KG)
    assert model.inertia_from_module_taus(tau_b, tau_m, 5e6) == pytest.approx(INERTIA)
    assert model.mass_from_module_speeds(VMAX, v_m, 1.26, 15e6, 5e6) == pytest.approx(M_KG)


def test_rifter_align_time_and_ticks():
    assert model.align_time(RIFTER_TAU) == pytest.approx(3.18, abs=0.005)
    assert model.align_time(RIFTER_TAU) == pytest.approx(RIFTER_TAU * math.log(4))
    assert model.align_time_ticks(RIFTER_TAU) == 4
    # the exact update crosses 75 % on tick 4, not on tick 3
    v = np.zeros(1)
    x = np.zeros(1)
    speeds = []
    for _ in range(5):
        v, x = model.exact_update(v, x, np.array([1.0]), 1.0, RIFTER_TAU)
        speeds.append(float(v[0]))
    assert speeds[2] < model.ALIGN_FRACTION <= speeds[3]


def test_align_ticks_on_a_boundary_and_other_ticks():
    # ln4 * tau exactly 3 ticks: warp on tick 3 (k**3 == 1/4)
    assert model.align_time_ticks(3.0 / model.LN4) == 3
    assert model.align_time_ticks(RIFTER_TAU, tick_s=0.5) == 7
    assert model.align_time_ticks(1e-3) == 1


def test_rifter_per_tick_factor_exact_vs_euler():
    v0 = np.array([100.0, 0.0, 0.0])
    u = np.zeros(3)
    v_exact, _ = model.exact_update(v0, np.zeros(3), u, 1.0, RIFTER_TAU)
    v_euler, _ = model.euler_update(v0, np.zeros(3), u, 1.0, RIFTER_TAU)
    assert v_exact[0] / 100.0 == pytest.approx(0.647, abs=5e-4)
    assert v_exact[0] / 100.0 == pytest.approx(math.exp(-1.0 / RIFTER_TAU))
    assert v_euler[0] / 100.0 == pytest.approx(0.564, abs=5e-4)
    assert v_euler[0] / 100.0 == pytest.approx(1.0 - 1.0 / RIFTER_TAU)


# --------------------------------------------------------------------------- ticks vs the curve


def _chain(update, n, v0, x0, u, dt, tau):
    v, x = np.asarray(v0, float), np.asarray(x0, float)
    vs, xs = [v], [x]
    for _ in range(n):
        v, x = update(v, x, u, dt, tau)
        vs.append(v)
        xs.append(x)
    return np.array(vs), np.array(xs)


def test_exact_ticks_lie_on_the_continuous_curve():
    v0 = np.array([10.0, -5.0, 2.0])
    x0 = np.array([100.0, 0.0, -50.0])
    u = np.array([441.0, 0.0, -20.0])
    vs, xs = _chain(model.exact_update, 20, v0, x0, u, 1.0, RIFTER_TAU)
    t = np.arange(21.0)
    np.testing.assert_allclose(
        vs, model.step_velocity(t, 0.0, v0, u, RIFTER_TAU), rtol=1e-12, atol=1e-9
    )
    np.testing.assert_allclose(
        xs, model.step_position(t, 0.0, x0, v0, u, RIFTER_TAU), rtol=1e-12, atol=1e-8
    )


def test_euler_ticks_do_not_lie_on_the_curve():
    v0 = np.zeros(3)
    u = np.array([441.0, 0.0, 0.0])
    vs, xs = _chain(model.euler_update, 10, v0, np.zeros(3), u, 1.0, RIFTER_TAU)
    t = np.arange(11.0)
    curve = model.step_velocity(t, 0.0, v0, u, RIFTER_TAU)
    assert np.max(np.abs(vs - curve)) > 20.0  # m/s: the Euler server is a different system
    # but the Euler chain is geometric with factor 1 - dt/tau
    np.testing.assert_allclose(441.0 - vs[:, 0], 441.0 * (1 - 1 / RIFTER_TAU) ** t, rtol=1e-12)
    # and its position advances with the old velocity
    np.testing.assert_allclose(np.diff(xs[:, 0]), vs[:-1, 0])


def test_step_response_scalar_and_vector():
    assert float(model.step_velocity([2.0], 0.0, 0.0, 100.0, 2.0)[0]) == pytest.approx(
        100 * (1 - math.exp(-1))
    )
    v = model.step_velocity([0.0, 1.0], 0.0, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0], 1.0)
    assert v.shape == (2, 3)
    np.testing.assert_allclose(v[1], np.array([1.0, 2.0, 3.0]) * math.exp(-1))
    x = model.step_position([5.0], 5.0, 7.0, 3.0, 1.0, 2.0)
    assert float(x[0]) == pytest.approx(7.0)


# --------------------------------------------------------------------------- Jacobians


def test_step_velocity_jacobian_matches_finite_differences():
    t = np.linspace(0.0, 12.0, 25)
    t0, v0, u, tau = 0.5, 30.0, 441.0, RIFTER_TAU
    jac = model.step_velocity_jacobian(t, t0, v0, u, tau)
    assert jac.shape == (25, 3)

    def f(tau_, u_, v0_):
        return model.step_velocity(t, t0, v0_, u_, tau_)

    h = 1e-6
    numeric = np.column_stack(
        [
            (f(tau + h, u, v0) - f(tau - h, u, v0)) / (2 * h),
            (f(tau, u + h, v0) - f(tau, u - h, v0)) / (2 * h),
            (f(tau, u, v0 + h) - f(tau, u, v0 - h)) / (2 * h),
        ]
    )
    np.testing.assert_allclose(jac, numeric, rtol=1e-6, atol=1e-6)


# piecewise fixture: 4 intervals, 2 axes, p = 3 parameters (a, b, c)
T_CHANGE = np.array([0.0, 2.5, 6.0, 9.2])
T_SAMPLES = np.linspace(0.0, 14.0, 57)  # includes the first change time


def _params_to_inputs(p):
    """Map parameters to (u, tau, v0, x0, change_times) smoothly, with known derivatives."""
    a, b, c = p
    u = np.array([[a, -2.0], [0.0, b], [3.0 * a, 1.0], [b, a - b]])
    tau = np.array([2.0 + c, 2.0 + c, 3.0 + 0.5 * c, 2.0 + c])
    v0 = np.array([0.5 * b, 1.0])
    x0 = np.array([10.0, c])
    times = T_CHANGE + np.array([0.0, c, c, c])  # a dead time c on the later changes
    return u, tau, v0, x0, times


def _sensitivities():
    # d/d(a, b, c) of the quantities above
    du = np.zeros((4, 2, 3))
    du[0, 0, 0] = 1.0
    du[1, 1, 1] = 1.0
    du[2, 0, 0] = 3.0
    du[3, 0, 1] = 1.0
    du[3, 1, 0] = 1.0
    du[3, 1, 1] = -1.0
    dtau = np.zeros((4, 3))
    dtau[:, 2] = [1.0, 1.0, 0.5, 1.0]
    dv0 = np.zeros((2, 3))
    dv0[0, 1] = 0.5
    dx0 = np.zeros((2, 3))
    dx0[1, 2] = 1.0
    dshift = np.zeros((4, 3))
    dshift[1:, 2] = 1.0
    return {"u": du, "tau": dtau, "v0": dv0, "x0": dx0, "shift": dshift}


P0 = np.array([40.0, -15.0, 0.3])


def _response(p, t=T_SAMPLES):
    u, tau, v0, x0, times = _params_to_inputs(p)
    return model.piecewise_response(t, times, u, tau, v0, x0)


def test_piecewise_response_matches_chained_step_responses():
    u, tau, v0, x0, times = _params_to_inputs(P0)
    out = _response(P0)
    v_expected = np.empty((T_SAMPLES.size, 2))
    x_expected = np.empty((T_SAMPLES.size, 2))
    v, x = v0, x0
    edges = list(times) + [np.inf]
    for j in range(len(times)):
        inside = (T_SAMPLES >= edges[j]) & (T_SAMPLES < edges[j + 1])
        v_expected[inside] = model.step_velocity(T_SAMPLES[inside], times[j], v, u[j], tau[j])
        x_expected[inside] = model.step_position(T_SAMPLES[inside], times[j], x, v, u[j], tau[j])
        if j + 1 < len(times):
            end = [edges[j + 1]]
            v, x = (
                model.step_velocity(end, times[j], v, u[j], tau[j])[0],
                model.step_position(end, times[j], x, v, u[j], tau[j])[0],
            )
    np.testing.assert_allclose(out["v"], v_expected, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(out["x"], x_expected, rtol=1e-12, atol=1e-9)


def test_piecewise_response_on_tick_grid_equals_exact_update_chain():
    # a per-tick command series (like an orbit) on 1 s ticks
    rng = np.random.default_rng(3)
    u = rng.normal(0, 300, (12, 3))
    times = np.arange(12.0)
    out = model.piecewise_response(
        np.arange(13.0), times, u, np.full(12, RIFTER_TAU), np.zeros(3), np.zeros(3)
    )
    v, x = np.zeros(3), np.zeros(3)
    vs, xs = [v], [x]
    for k in range(12):
        v, x = model.exact_update(v, x, u[k], 1.0, RIFTER_TAU)
        vs.append(v)
        xs.append(x)
    np.testing.assert_allclose(out["v"], np.array(vs), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(out["x"], np.array(xs), rtol=1e-10, atol=1e-8)


def test_piecewise_velocity_only():
    u, tau, v0, _, times = _params_to_inputs(P0)
    out = model.piecewise_response(T_SAMPLES, times, u, tau, v0)
    assert set(out) == {"v"}
    np.testing.assert_allclose(out["v"], _response(P0)["v"])


def test_piecewise_sensitivities_match_finite_differences():
    u, tau, v0, x0, times = _params_to_inputs(P0)
    # samples off the change times, where the response is differentiable in the shift
    t = T_SAMPLES + 0.01
    out = model.piecewise_response(t, times, u, tau, v0, x0, sensitivities=_sensitivities())
    assert out["dv"].shape == (t.size, 2, 3)
    assert out["dx"].shape == (t.size, 2, 3)
    h = 1e-6
    for i in range(3):
        dp = np.zeros(3)
        dp[i] = h
        hi, lo = _response(P0 + dp, t), _response(P0 - dp, t)
        np.testing.assert_allclose(
            out["dv"][:, :, i], (hi["v"] - lo["v"]) / (2 * h), rtol=1e-5, atol=1e-5,
            err_msg=f"dv/dp{i}",
        )  # fmt: skip
        np.testing.assert_allclose(
            out["dx"][:, :, i], (hi["x"] - lo["x"]) / (2 * h), rtol=1e-5, atol=1e-5,
            err_msg=f"dx/dp{i}",
        )  # fmt: skip


def test_piecewise_shift_sensitivity_alone():
    # a single dead-time parameter moving every change but the first
    u = np.array([[0.0], [441.0], [0.0]])
    tau = np.full(3, RIFTER_TAU)
    times = np.array([0.0, 2.0, 12.0])
    t = np.linspace(0.05, 25.05, 101)
    shift = np.array([[0.0], [1.0], [1.0]])
    out = model.piecewise_response(
        t, times, u, tau, np.zeros(1), np.zeros(1), sensitivities={"shift": shift}
    )
    h = 1e-6

    def f(theta):
        return model.piecewise_response(
            t, times + shift[:, 0] * theta, u, tau, np.zeros(1), np.zeros(1)
        )

    hi, lo = f(h), f(-h)
    mask = np.all(np.abs(t[:, None] - times[None, 1:]) > 2 * h, axis=1)
    np.testing.assert_allclose(
        out["dv"][mask, 0, 0], ((hi["v"] - lo["v"]) / (2 * h))[mask, 0], rtol=1e-5, atol=1e-4
    )
    np.testing.assert_allclose(
        out["dx"][mask, 0, 0], ((hi["x"] - lo["x"]) / (2 * h))[mask, 0], rtol=1e-5, atol=1e-4
    )
    # a later response moves later: dv/dtheta = -dv/dt inside the step
    inside = (t > 2.0) & (t < 12.0)
    dvdt = (441.0 - out["v"][inside, 0]) / RIFTER_TAU
    np.testing.assert_allclose(out["dv"][inside, 0, 0], -dvdt, rtol=1e-9)


def test_piecewise_shift_of_the_first_change_time():
    # (v0, x0) are held at change_times[0]; moving it moves the whole response
    u = np.array([[441.0], [0.0]])
    tau = np.full(2, RIFTER_TAU)
    times = np.array([1.0, 8.0])
    v0, x0 = np.array([30.0]), np.array([5.0])
    t = np.linspace(1.55, 15.05, 28)
    shift = np.array([[1.0], [0.0]])
    out = model.piecewise_response(t, times, u, tau, v0, x0, sensitivities={"shift": shift})
    h = 1e-6

    def f(theta):
        return model.piecewise_response(t, times + shift[:, 0] * theta, u, tau, v0, x0)

    hi, lo = f(h), f(-h)
    np.testing.assert_allclose(
        out["dv"][:, 0, 0], ((hi["v"] - lo["v"]) / (2 * h))[:, 0], rtol=1e-5, atol=1e-4
    )
    np.testing.assert_allclose(
        out["dx"][:, 0, 0], ((hi["x"] - lo["x"]) / (2 * h))[:, 0], rtol=1e-5, atol=1e-4
    )


def test_per_tick_factors_of_the_rifter():
    # docs/model.md (k = exp(-dt/tau)): for the Rifter the per-tick factor is 0.647,
    # a forward-Euler server's 0.564
    assert model.exact_factor(1.0, 2.294) == pytest.approx(0.647, abs=5e-4)
    assert model.euler_factor(1.0, 2.294) == pytest.approx(0.564, abs=5e-4)
    assert model.tau_from_factor(model.exact_factor(1.0, 2.294), 1.0) == pytest.approx(2.294)


def test_module_mass_ratios_agree_when_the_model_holds():
    m, m_mod, inertia, g, f, vb = 1e6, 5e6, 2.32, 1.26, 15e6, 300.0
    tb = model.tau_from_inertia(inertia, m)
    tm = model.propulsion_tau(inertia, m, m_mod)
    vm = model.propulsion_vmax(vb, g, f, m, m_mod)
    assert model.module_mass_ratio_from_taus(tb, tm) == pytest.approx(m_mod / m, rel=1e-12)
    assert model.module_mass_ratio_from_speeds(vb, vm, g, f, m_mod) == pytest.approx(
        m_mod / m, rel=1e-12
    )
