"""Disturbed recordings (issue 9, SPEC section 2.1): events named, fits around them.

Each kind of disturbance the simulator makes (collision, warp, gap, teleport,
session change) is found by :func:`ident.events.detect_events` inside
:func:`ident.pipeline.identify_entity`, named in the result, and the fit goes around
it: on noise-free data tau and VMAX are exact, on a noisy fleet their intervals cover
the truth (``benchmarks/disturbed_coverage.py`` measures it on 400 ships).
"""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from ident.eventplan import plan_around
from ident.events import Event
from ident.pipeline import identify_entity
from ident.read import read_log
from ident.segment import build_experiment, command_timeline
from ident.simulate import simulate, simulate_disturbed_fleet

Z95 = 1.959963984540054


def _identify(path, name, **kw):
    e = read_log(path).entities[name]
    return identify_entity(name, e.states, e.commands, e.modules, e.attributes, **kw)


@pytest.mark.parametrize(
    ("kind", "stretches"),
    [("collision:2", 3), ("warp", 2), ("gap", 1), ("teleport", 1), ("session_change", 2)],
)
def test_noise_free_disturbance_is_named_and_the_fit_is_exact(tmp_path, kind, stretches):
    path = tmp_path / "r.mcap"
    truth = simulate(path, "Rifter", disturb=kind, seed=3)
    r = _identify(path, "rifter-1")
    tr = truth["rifter-1"]
    assert [e.kind for e in r.events] == [e.kind for e in tr.events]
    for found, made in zip(r.events, tr.events, strict=True):
        # the first sample that shows it (a kick or a jump shows at the next tick)
        assert made.t_start_s <= found.t_start_s <= made.t_start_s + 1.0
    for modules, (tau, vmax) in tr.configurations.items():
        c = next(c for c in r.configurations if c.modules == modules)
        assert c.tau_s.value == pytest.approx(tau, rel=1e-9)
        assert c.vmax_mps.value == pytest.approx(vmax, rel=1e-9)
    # a collision, a warp's landing and a session change start a free state; a gap
    # is bridged and a teleport does not touch a velocity fit
    assert r.experiment.n_stretch == stretches
    d = r.to_dict()
    assert [e["kind"] for e in d["events"]] == [e.kind for e in tr.events]
    assert set(d["events"][0]) == {"kind", "t_start_s", "t_end_s", "detail", "size", "unit"}
    json.dumps(d, allow_nan=False)
    text = str(r.summary())
    assert sum(line.strip().startswith("event: ") for line in text.splitlines()) == len(tr.events)
    assert tr.events[0].kind in text
    assert any(tr.events[0].kind.replace("_", " ") in n for n in r.notes)


def test_warp_samples_are_excluded_and_said_so(tmp_path):
    path = tmp_path / "r.mcap"
    simulate(path, "Rifter", disturb="warp", noise_v=1.0, noise_x=1.0, seed=3)
    r = _identify(path, "rifter-1")
    (warp,) = r.events
    assert warp.kind == "warp" and warp.size > 1e10
    inside = (r.experiment.t >= warp.t_start_s) & (r.experiment.t < warp.t_end_s)
    assert not inside.any()
    n = int(warp.detail.split(",")[1].split()[0])
    assert any(f"{n} sample(s) excluded" in x for x in r.notes)
    # the residuals stay at the noise: nothing of the warp is fitted
    assert r.fit.sigma == pytest.approx(1.0, rel=0.15)


def test_prior_events_are_merged_in_time_order(tmp_path):
    path = tmp_path / "r.mcap"
    simulate(path, "Rifter", disturb="collision", seed=3)
    tidi = Event("time_dilation", 5.0, 20.0, 0.3, "", "ticks stretched to 3.33 s")
    late = Event("time_dilation", 200.0, 210.0, 0.5, "", "ticks stretched to 2 s")
    r = _identify(path, "rifter-1", prior_events=(late, tidi))
    assert [e.kind for e in r.events] == ["time_dilation", "collision", "time_dilation"]
    assert r.events[0] is tidi and r.events[2] is late
    assert r.to_dict()["events"][0]["size"] == 0.3


def test_break_splits_an_interval_and_keeps_its_command():
    t = np.arange(0.0, 40.0)
    cmds = {"t_s": [0.5, 20.5], "dx": [1.0, 0.0], "dy": [0.0, 0.0], "dz": [0.0, 0.0],
            "speed_fraction": [1.0, 0.0]}  # fmt: skip
    import pandas as pd

    tl = command_timeline(
        pd.DataFrame(cmds), pd.DataFrame(columns=["t_s", "module", "active",
        "mass_addition_kg", "thrust_n", "speed_factor"]), timing="tick", tick_s=1.0,
    )  # fmt: skip
    y = np.zeros((t.size, 3))
    ex, used, segments = build_experiment(t, y, "velocity", tl, breaks=[10.0, 30.0])
    assert len(segments) == 2  # the breaks are not commands
    assert ex.n_stretch == 3
    assert ex.change_times.tolist() == [1.0, 10.0, 21.0, 30.0]
    assert ex.interval_stretch.tolist() == [0, 1, 1, 2]
    assert ex.w[:, 0].tolist() == [1.0, 1.0, 0.0, 0.0]
    assert ex.t[ex.sample_stretch == 1][0] == 10.0
    assert int(used.sum()) == 39  # the sample at 0 s is before the first command
    # a break on a command's own start only opens a new stretch there
    ex2, _, _ = build_experiment(t, y, "velocity", tl, breaks=[21.0])
    assert ex2.change_times.tolist() == [1.0, 21.0] and ex2.n_stretch == 2


def test_plan_around_events():
    t = np.arange(10.0)
    ev = [
        Event("outlier", 2.0, 2.0, 30.0, "m/s", ""),
        Event("warp", 4.0, 7.0, 1e11, "m/s", ""),
        Event("gap", 7.0, 9.0, 2.0, "s", ""),
        Event("teleport", 8.0, 8.0, 1e5, "m", ""),
    ]
    p = plan_around(ev, t, "velocity")
    assert np.flatnonzero(p.exclude).tolist() == [2, 4, 5, 6]
    assert p.breaks.tolist() == [7.0]
    assert len(p.notes) == 4
    assert plan_around(ev, t, "position").breaks.tolist() == [7.0, 8.0]


def test_log_starting_mid_flight_has_a_no_command_stretch(tmp_path):
    """No /ship/command before the first samples: not fitted as if the command were 0."""
    path = tmp_path / "r.mcap"
    truth = simulate(path, "Rifter", seed=3)
    e = read_log(path).entities["rifter-1"]
    # cut the log mid-flight: the first command and its first 10 s are gone
    t0 = float(e.commands["t_s"].iloc[0]) + 10.0
    states = e.states[e.states["t_s"] >= t0].reset_index(drop=True)
    commands = e.commands[e.commands["t_s"] > t0].reset_index(drop=True)
    modules = e.modules[e.modules["t_s"] > t0].reset_index(drop=True)
    assert np.linalg.norm(states[["vx", "vy", "vz"]].iloc[0]) > 100.0  # in flight
    r = identify_entity("rifter-1", states, commands, modules, e.attributes)
    first = r.segments[0]
    assert first.status == "no_command"
    assert first.t_start_s == states["t_s"].iloc[0]
    assert first.t_end_s > first.t_start_s and first.n_samples > 5
    assert r.to_dict()["segments"][0]["status"] == "no_command"
    # those samples are not in the fit, and the fit is still exact
    assert r.experiment.t.min() >= first.t_end_s
    for modules_, (tau, vmax) in truth["rifter-1"].configurations.items():
        c = next(c for c in r.configurations if c.modules == modules_)
        assert c.tau_s.value == pytest.approx(tau, rel=1e-9)
        assert c.vmax_mps.value == pytest.approx(vmax, rel=1e-9)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """A disturbed fleet of 20 noisy ships (15 disturbed, 3 of each kind), identified."""
    path = tmp_path_factory.mktemp("fleet") / "fleet.mcap"
    truth = simulate_disturbed_fleet(path, n_ships=20, seed=0)
    log = read_log(path)
    results = {
        name: identify_entity(name, e.states, e.commands, e.modules, e.attributes)
        for name, e in log.entities.items()
    }
    return truth, log, results


def test_disturbed_fleet_events_named_exactly(fleet):
    truth, _, results = fleet
    made = Counter(ev.kind for name in results for ev in truth[name].events)
    found = Counter(ev.kind for r in results.values() for ev in r.events)
    assert made == {"collision": 3, "warp": 3, "gap": 3, "teleport": 3, "session_change": 3}
    assert found == made
    for name, r in results.items():
        assert sorted(e.kind for e in r.events) == sorted(e.kind for e in truth[name].events)


def test_disturbed_fleet_tau_and_vmax_calibrated(fleet):
    truth, _, results = fleet
    covered = Counter()
    for name, r in results.items():
        tr = truth[name]
        h = r.hull
        assert h.tau_s.value is not None and h.vmax_mps.value is not None, name
        for p, est, true in (("tau", h.tau_s, tr.tau_s), ("vmax", h.vmax_mps, tr.vmax_mps)):
            covered[p] += abs(est.value - true) <= Z95 * est.stderr
    # 20 ships: at 95 % coverage, 17 or more covered has probability 0.98 per parameter
    assert covered["tau"] >= 17 and covered["vmax"] >= 17, covered


def test_disturbed_fleet_check_passes(fleet):
    """A named, excluded event is not a model failure."""
    from ident.validate import validate_entity

    _, log, results = fleet
    failed = [
        name
        for name, r in results.items()
        if not validate_entity(r, states=log.entities[name].states).passed
    ]
    assert len(failed) <= 1, failed


def test_clean_fleet_claims_no_events(tmp_path):
    path = tmp_path / "clean.mcap"
    simulate_disturbed_fleet(path, n_ships=20, fraction_disturbed=0.0, seed=1)
    log = read_log(path)
    claimed = {
        name: r.events
        for name, e in log.entities.items()
        if (r := identify_entity(name, e.states, e.commands, e.modules, e.attributes)).events
    }
    assert claimed == {}


@pytest.mark.parametrize("kind", ["collision", "warp", "teleport", "session_change"])
def test_position_only_trace_goes_around_each_event(tmp_path, kind):
    """Position fits: a teleport needs a free position too; far-apart stretches too."""
    path = tmp_path / "r.mcap"
    truth = simulate(
        path, "Rifter", disturb=kind, states="position", noise_v=1.0, noise_x=1.0, seed=3
    )
    r = _identify(path, "rifter-1")
    tr = truth["rifter-1"]
    assert r.measured == "position"
    assert [e.kind for e in r.events] == [kind]
    assert r.experiment.n_stretch == 2
    h = r.hull
    assert abs(h.tau_s.value - tr.tau_s) <= 3.0 * h.tau_s.stderr
    assert abs(h.vmax_mps.value - tr.vmax_mps) <= 3.0 * h.vmax_mps.stderr
