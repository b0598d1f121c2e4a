"""segment: sample cleaning, tick detection, command timelines."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from ident import segment as seg


def commands(rows):
    return pd.DataFrame(rows, columns=["t_s", "dx", "dy", "dz", "speed_fraction", "mode"])


def modules(rows):
    cols = ["t_s", "module", "active", "mass_addition_kg", "thrust_n", "speed_factor"]
    return pd.DataFrame(rows, columns=cols)


NO_MODULES = modules([])


def test_clean_samples_reports_every_fault_by_index():
    t = np.array([0.0, 1.0, 2.0, 2.0, 1.5, 4.0, 5.0])
    y = np.zeros((7, 3))
    y[5, 1] = np.nan
    keep, notes = seg.clean_samples(t, y)
    assert keep.tolist() == [True, True, True, False, False, False, True]
    text = " | ".join(notes)
    assert "1 sample(s) with NaN or infinite values excluded (sample 5 (t=4 s))" in text
    assert "1 sample(s) with time going backwards excluded (sample 4" in text
    assert "1 sample(s) with duplicate timestamps excluded (sample 3" in text


def test_float_columns_are_each_columns_floats_in_the_order_asked():
    n = np.array([1.5, np.nan, -2.0])
    numeric = pd.DataFrame(
        {
            "a": n,
            "b": np.array([1, 2, 3], np.int64),
            "c": n.astype(np.float32),
            "d": [True, False, True],
        }
    )
    mixed = numeric.assign(name=["x", "y", "z"])
    for frame in (numeric, mixed):
        got = seg.float_columns(frame, ("d", "a", "c", "b"))
        want = np.column_stack([frame[k].to_numpy(dtype=float) for k in ("d", "a", "c", "b")])
        assert got.shape == (3, 4) and got.flags.writeable
        np.testing.assert_array_equal(got, want)
    with pytest.raises(KeyError):
        seg.float_columns(numeric, ("a", "missing"))


def test_state_arrays_fit_velocity_where_any_sample_has_it():
    t = np.array([0.0, 1.0, 2.0])
    states = pd.DataFrame({"t_s": t, "vx": [np.nan, 2.0, 3.0], "vy": 0.0, "vz": 1.0})
    states = states.assign(x=[4.0, 5.0, 6.0], y=7.0, z=8.0, tick=[0.0, 1.0, 2.0])
    tt, y, measured, units = seg.state_arrays(states)
    assert (measured, units) == ("velocity", "m/s")
    np.testing.assert_array_equal(tt, t)
    np.testing.assert_array_equal(y, [[np.nan, 0.0, 1.0], [2.0, 0.0, 1.0], [3.0, 0.0, 1.0]])
    tt, y, measured, units = seg.state_arrays(states.assign(vx=np.nan, vy=np.nan, vz=np.nan))
    assert (measured, units) == ("position", "m")
    np.testing.assert_array_equal(y, [[4.0, 7.0, 8.0], [5.0, 7.0, 8.0], [6.0, 7.0, 8.0]])


def test_usable_commands_mark_only_the_bad_ones():
    cmds = commands(
        [
            [0.0, 1.0, 0.0, 0.0, 0.5, "goto"],
            [5.0, 0.0, 1.0, 0.0, 1.5, "goto"],  # fraction outside [0, 1]
            [9.0, np.inf, 0.0, 0.0, 1.0, "goto"],  # non-finite direction
            [12.0, 0.0, 0.0, 1.0, 1.0, "goto"],
        ]
    )
    good = cmds.iloc[[0, 3]]
    out, notes = seg.usable_commands(good)
    assert out is good and notes == []
    out, notes = seg.usable_commands(cmds)
    assert len(notes) == 2 and "1.5 at t=5 s" in notes[0] and "t=9 s" in notes[1]
    want = cmds[["dx", "dy", "dz"]].to_numpy(dtype=float, copy=True)
    want[[1, 2]] = np.nan
    np.testing.assert_array_equal(out[["dx", "dy", "dz"]].to_numpy(), want)
    pd.testing.assert_frame_equal(
        out.drop(columns=["dx", "dy", "dz"]), cmds.drop(columns=["dx", "dy", "dz"])
    )
    assert np.isinf(cmds["dx"].iloc[2])  # the caller's table is left as it was


def test_detect_tick_on_tick_data_with_gaps():
    t = np.array([0.0, 1.0, 2.0, 4.0, 5.0, 6.0, 9.0]) + 0.25
    tick, phase = seg.detect_tick(t)
    assert tick == 1.0
    assert phase == pytest.approx(0.25)


def test_detect_tick_rejects_irregular_data():
    t = np.cumsum(np.random.default_rng(0).uniform(0.9, 1.1, 50))
    assert seg.detect_tick(t) == (None, 0.0)


def test_quantise_to_tick():
    q = seg.quantise_to_tick(np.array([2.3, 3.0, 3.0000000001, 0.0]), 1.0)
    np.testing.assert_allclose(q, [3.0, 3.0, 3.0, 0.0])


def test_timeline_tick_quantises_and_last_command_in_a_tick_wins():
    c = commands(
        [
            (0.2, 1, 0, 0, 1.0, "goto"),
            (5.3, 0, 1, 0, 0.5, "goto"),
            (5.6, 0, 0, 1, 1.0, "goto"),  # same tick as the one before: it wins
            (9.0, 0, 0, 0, 0.0, "stop"),
        ]
    )
    tl = seg.command_timeline(c, NO_MODULES, timing="tick", tick_s=1.0)
    np.testing.assert_allclose(tl.t_effective_s, [1.0, 6.0, 9.0])
    np.testing.assert_allclose(tl.w, [[1, 0, 0], [0, 0, 1], [0, 0, 0]])
    assert tl.modes == ("goto", "goto", "stop")


def test_timeline_configurations_from_module_events():
    c = commands([(0.0, 1, 0, 0, 1.0, ""), (30.0, 0, 0, 0, 0.0, "")])
    m = modules(
        [
            (10.0, "1MN Afterburner II", True, 5e5, 1.5e6, 1.35),
            (20.0, "1MN Afterburner II", False, 5e5, 1.5e6, 1.35),
        ]
    )
    tl = seg.command_timeline(c, m, timing="immediate")
    assert [cfg.modules for cfg in tl.configurations] == [(), ("1MN Afterburner II",)]
    assert tl.configuration.tolist() == [0, 1, 0, 0]
    assert tl.configurations[1].mass_addition_kg == 5e5
    np.testing.assert_allclose(tl.t_effective_s, [0.0, 10.0, 20.0, 30.0])


def test_module_event_before_any_command_is_not_a_segment():
    c = commands([(5.0, 1, 0, 0, 1.0, "")])
    m = modules([(1.0, "AB", True, 5e5, 1.5e6, 1.35)])
    tl = seg.command_timeline(c, m, timing="immediate")
    assert tl.t_effective_s.tolist() == [5.0]
    assert tl.configuration.tolist() == [1]


def test_build_experiment_leaves_samples_before_the_first_command_out():
    c = commands([(2.5, 1, 0, 0, 1.0, ""), (10.0, 0, 0, 0, 0.0, "")])
    tl = seg.command_timeline(c, NO_MODULES, timing="tick", tick_s=1.0)
    t = np.arange(0.0, 20.0, 1.0)
    ex, used, segments = seg.build_experiment(t, np.zeros((20, 3)), "velocity", tl)
    assert used.sum() == 17  # samples from t = 3 on
    assert [s.t_start_s for s in segments] == [3.0, 10.0]
    assert segments[0].t_issued_s == 2.5
    assert ex.change_times.tolist() == [3.0, 10.0]
