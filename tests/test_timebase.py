"""timebase: time dilation found from the tick field or the tick spacing, fitted in
simulation time, named as an event."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import ident
from ident.simulate import simulate
from ident.timebase import simulation_time


def _states(t, tick=None):
    d = {"t_s": np.asarray(t, float)}
    if tick is not None:
        d["tick"] = np.asarray(tick, float)
    return pd.DataFrame(d)


def test_no_dilation_is_none():
    t = np.arange(100.0)
    assert simulation_time(_states(t)) is None
    assert simulation_time(_states(t, t + 7)) is None
    drops = np.delete(t, [10, 11, 12, 40, 41, 42, 43])  # dropped samples are whole ticks
    assert simulation_time(_states(drops)) is None


@pytest.mark.parametrize("with_tick", [True, False])
def test_a_dilated_stretch_is_mapped_exactly(with_tick):
    ticks = np.arange(90.0)
    wall = np.where(ticks <= 30, ticks, 30 + (ticks - 30) / 0.3)
    wall = np.where(ticks <= 60, wall, wall[60] + (ticks - 60))
    base = simulation_time(_states(wall, ticks + 1000 if with_tick else None))
    assert base is not None and base.tick_s == 1.0
    assert base.source == ("tick" if with_tick else "spacing")
    (s,) = base.stretches
    assert (s.t_start_s, s.sim_start_s, s.sim_end_s) == (30.0, 30.0, 60.0)
    assert s.t_end_s == pytest.approx(130.0)
    assert s.factor == pytest.approx(0.3)
    np.testing.assert_allclose(base.to_sim(wall), ticks, atol=1e-9)
    # a command logged inside a dilated tick maps linearly; outside the samples slope 1
    np.testing.assert_allclose(base.to_sim([35.0, -1.0, wall[-1] + 2.5]), [31.5, -1.0, 91.5])
    (event,) = base.events()
    assert event.kind == "time_dilation" and event.size == pytest.approx(0.3)


@pytest.mark.parametrize("tick_field", [True, False])
def test_dilated_log_is_fitted_in_simulation_time(tmp_path, tick_field):
    path = tmp_path / "tidi.mcap"
    truth = simulate(
        path, ships=["Rifter", "Catalyst"], noise_v=1.0, noise_x=1.0, tidi="0.3:20:60",
        seed=4, tick_field=tick_field, drop=0.05,
    )  # fmt: skip
    for e in ident.identify(path).files[0].entities:
        tau_true = truth.entities[e.entity].configurations[()][0]
        tau = e.hull.tau_s
        assert abs(tau.value - tau_true) < 4 * tau.stderr, (e.entity, tau, tau_true)
        # the dropped samples are named too (gaps); one dilation
        (event,) = [ev for ev in e.events if ev.kind == "time_dilation"]
        assert event.t_start_s == pytest.approx(20.0)
        assert event.t_end_s == pytest.approx(20 + 40 / 0.3, abs=1e-6)
        assert event.size == pytest.approx(0.3, abs=1e-6)
        assert any("fitted in simulation seconds" in n for n in e.notes)
        assert "time_dilation" in [ev["kind"] for ev in e.to_dict()["events"]]


def test_without_dilation_the_fit_is_unchanged(tmp_path):
    path = tmp_path / "plain.mcap"
    simulate(path, ships=["Rifter"], noise_v=1.0, noise_x=1.0, seed=4)
    (e,) = ident.identify(path).files[0].entities
    assert e.events == () and not any("dilation" in n for n in e.notes)


def test_a_log_ending_two_ticks_into_the_dilation_names_it_from_the_spacing():
    # tidi_coverage's coercer-1: its samples end at simulation 171 s, the dilation
    # (0.3) starts at 169 s: two dilated intervals, which the running median (3) missed
    ticks = np.arange(172.0)
    wall = np.where(ticks <= 169, ticks, 169 + (ticks - 169) / 0.3)
    base = simulation_time(_states(wall))
    assert base is not None and base.source == "spacing"
    (s,) = base.stretches
    assert (s.t_start_s, s.sim_start_s, s.sim_end_s) == (169.0, 169.0, 171.0)
    assert s.factor == pytest.approx(0.3)
    np.testing.assert_allclose(base.to_sim(wall), ticks, atol=1e-9)
    # the same two ticks in the middle of the log (the samples after them on 1 s again)
    mid = np.where(ticks <= 80, ticks, 80 + (ticks - 80) / 0.3)
    mid = np.where(ticks <= 82, mid, mid[82] + (ticks - 82))
    (s,) = simulation_time(_states(mid)).stretches
    assert (s.t_start_s, s.sim_end_s, s.factor) == (80.0, 82.0, pytest.approx(0.3))


def test_late_samples_are_not_a_short_dilation():
    wall = np.arange(100.0)
    wall[[40, 41]] += [0.4, 0.8]  # two late writes, then the recorder catches up
    wall[60] += 0.3  # one late sample
    wall[-1] += 0.5  # the last sample late: one interval says nothing
    assert simulation_time(_states(wall)) is None


@pytest.mark.parametrize("factor", [0.5, 1 / 3])
def test_a_factor_of_one_over_whole_ticks_is_told_from_dropped_samples_by_the_motion(
    tmp_path, factor
):
    # 2 s (3 s) between ticks over 20-60 s of simulation: whole ticks, like every other
    # sample dropped; the moves between samples say one tick each (the spacing alone
    # called it dropped samples before)
    from ident.read import read_log

    path = tmp_path / "tidi.mcap"
    simulate(
        path, ships=["Rifter", "Rokh"], noise_v=1.0, noise_x=1.0, tidi=f"{factor}:20:60",
        seed=2, tick_field=False,
    )  # fmt: skip
    for e in read_log(path).entities.values():
        base = simulation_time(e.states)
        assert base is not None and base.source == "spacing", e.entity
        (s,) = base.stretches
        assert (s.t_start_s, s.sim_start_s, s.sim_end_s) == (20.0, 20.0, 60.0)
        assert s.factor == pytest.approx(factor)
        sim = base.to_sim(e.states["t_s"].to_numpy())
        np.testing.assert_allclose(sim, np.arange(sim.size), atol=1e-6)
    # every other sample dropped over the same stretch: the moves say two ticks each
    plain = tmp_path / "plain.mcap"
    simulate(plain, ships=["Rifter", "Rokh"], noise_v=1.0, noise_x=1.0, seed=2, tick_field=False)
    for e in read_log(plain).entities.values():
        t = e.states["t_s"].to_numpy()
        drop = (t > 20) & (t < 60) & (t % 2 == 1)
        assert simulation_time(e.states[~drop]) is None, e.entity


def test_whole_tick_spacing_of_a_ship_at_rest_is_left_as_dropped_samples():
    # at rest the moves cannot tell one tick from two: no dilation claimed
    t = np.r_[np.arange(20.0), np.arange(20.0, 60.0, 2.0), np.arange(60.0, 90.0)]
    rng = np.random.default_rng(0)
    st = _states(t)
    for c in ("x", "y", "z", "vx", "vy", "vz"):
        st[c] = rng.standard_normal(t.size)
    assert simulation_time(st) is None


def test_running_median_is_pandas_centred_rolling_median():
    from ident.timebase import running_median

    rng = np.random.default_rng(3)
    for window in (3, 5, 7):
        for n in [*range(0, 13), 3600]:
            for x in (rng.random(n) + 1.0, np.round(rng.random(n) * 3.0) + 1.0):  # ties too
                want = pd.Series(x).rolling(window, center=True, min_periods=1).median()
                np.testing.assert_array_equal(running_median(x, window), want.to_numpy())


def test_the_five_value_network_sorts_every_zero_one_input():
    import itertools

    from ident.timebase import _SORT5

    for bits in itertools.product([0, 1], repeat=5):
        v = list(bits)
        for a, b in _SORT5:
            v[a], v[b] = min(v[a], v[b]), max(v[a], v[b])
        assert v == sorted(bits)
