"""Tests of ident.simulate: server ticks, command timing, modules, client samples, plans.

Logs are read back with the plain mcap library, independent of ident.read.
"""

from __future__ import annotations

import importlib.util
import io
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from ident import model
from ident.errors import CatalogueError, ConfigError, IdentError
from ident.ships import SEED_FLEET, Ship, get_ship, module_for
from ident.simulate import START_NS, default_plan, load_plan, parse_plan, simulate
from ident.write import LogWriter

RIFTER = get_ship("Rifter")
LOGS = Path(__file__).resolve().parents[1] / "logs"


# --------------------------------------------------------------------------- helpers


def read_log(path_or_bytes, start_ns=START_NS):
    """{topic: [(t_s, payload), ...]} in file order, t from start_ns."""
    stream = (
        io.BytesIO(path_or_bytes) if isinstance(path_or_bytes, bytes) else open(path_or_bytes, "rb")
    )  # noqa: SIM115
    out = defaultdict(list)
    with stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            out[channel.topic].append(
                ((message.log_time - start_ns) / 1e9, json.loads(message.data))
            )
    return out


def raw_messages(path):
    with open(path, "rb") as fh:
        return [
            (channel.topic, schema.name, message.log_time, message.data)
            for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False)
        ]


def run(tmp_path, *args, name="log.mcap", **kwargs):
    path = tmp_path / name
    truth = simulate(path, *args, **kwargs)
    return truth, read_log(path)


def states_of(log, entity, key="velocity"):
    rows = [(t, p[key]) for t, p in log["/ship/state"] if p["entity"] == entity and key in p]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def reconstruct(log, entity, ship, plates_kg=0.0, tick_s=1.0, update=model.exact_update):
    """Independent replay: logged commands and module events -> exact_update chain.

    A command or module event issued at t acts from tick ceil(t / tick_s).
    """
    t_end = max(t for t, p in log["/ship/state"] if p["entity"] == entity)
    n = round(t_end / tick_s)
    cmd_at = {}
    for t, p in log["/ship/command"]:
        if p["entity"] == entity:
            cmd_at.setdefault(math.ceil(round(t / tick_s, 9)), []).append(p)
    mod_at = {}
    for t, p in log["/ship/module"]:
        if p["entity"] == entity:
            mod_at.setdefault(math.ceil(round(t / tick_s, 9)), []).append(p)
    mass = ship.mass_kg + plates_kg
    v = np.zeros(3)
    x = np.zeros(3)
    first = [p for t, p in log["/ship/state"] if p["entity"] == entity][0]
    if "position" in first:
        x = np.array(first["position"], float)
    d, f, module = np.zeros(3), 0.0, None
    vs, xs = [v], [x]
    for k in range(n):
        for p in mod_at.get(k, []):
            module = p if p["active"] else None
        for p in cmd_at.get(k, []):
            d = np.array(p["direction"], float)
            norm = np.linalg.norm(d)
            d = d / norm if norm > 0 else np.zeros(3)
            f = p["speed_fraction"]
        if module is None:
            tau, vmax = model.tau_from_inertia(ship.inertia_modifier, mass), ship.max_velocity_mps
        else:
            m, F, g = module["mass_addition_kg"], module["thrust_n"], module["speed_factor"]
            tau = model.propulsion_tau(ship.inertia_modifier, mass, m)
            vmax = model.propulsion_vmax(ship.max_velocity_mps, g, F, mass, m)
        v, x = update(v, x, f * vmax * d, tick_s, tau)
        vs.append(v)
        xs.append(x)
    return np.arange(n + 1) * tick_s, np.array(vs), np.array(xs)


def plan_one(actions, **entity):
    return {"entities": [{"entity": "e", "ship": "Rifter", "actions": actions, **entity}]}


# --------------------------------------------------------------------------- the default scenario


def test_default_scenario_timeline():
    (pe,) = default_plan("Rifter").entities
    assert pe.entity == "rifter-1"
    kinds = [a.kind for a in pe.actions]
    assert kinds == ["command", "stop", "command", "module_on", "module_off", "stop"]
    hold = math.ceil(8 * RIFTER.tau_s)
    hold_mod = math.ceil(8 * RIFTER.configuration(module_for(RIFTER.mass_kg))[0])
    times = [a.t_s for a in pe.actions]
    assert times[0] == pytest.approx(1.3)
    assert times[1] == 2 + hold  # on a boundary
    assert times[2] == pytest.approx(2 + 2 * hold - 0.7)  # mid-tick
    assert times[3] == 2 + 3 * hold
    assert times[4] == pytest.approx(2 + 3 * hold + hold_mod - 0.4)
    assert pe.duration_s == 2 + 5 * hold + hold_mod
    assert pe.actions[3].module.name == "1MN Afterburner II"
    assert pe.actions[2].fraction == 0.5


def test_default_scenario_replays_as_exact_update_chain(tmp_path):
    truth, log = run(tmp_path, "Rifter")
    t, v = states_of(log, "rifter-1")
    _, x = states_of(log, "rifter-1", "position")
    t_ref, v_ref, x_ref = reconstruct(log, "rifter-1", RIFTER)
    np.testing.assert_array_equal(t, t_ref)
    np.testing.assert_allclose(v, v_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-7)
    assert truth["rifter-1"].end_s == t[-1]
    # every segment settles: the speed at each segment end is within 1e-3 of its command
    for seg in truth["rifter-1"].segments[1:]:
        k = round(seg.end_s)
        np.testing.assert_allclose(v[k], seg.command_mps, atol=1e-3 * 1011)


def test_default_scenario_attributes_and_modules(tmp_path):
    truth, log = run(tmp_path, "Rifter")
    ((t, attrs),) = log["/ship/attributes"]
    assert t == 0.0
    assert attrs == {
        "entity": "rifter-1",
        "type_name": "Rifter",
        "mass_kg": 1067000.0,
        "inertia_modifier": 2.15,
        "max_velocity_mps": 441.0,
    }
    on, off = (p for _, p in log["/ship/module"])
    assert on["active"] and not off["active"]
    assert on["module"] == "1MN Afterburner II"
    assert (on["mass_addition_kg"], on["thrust_n"], on["speed_factor"]) == (5e5, 1.5e6, 1.35)
    tau_ab, vmax_ab = truth["rifter-1"].configurations[("1MN Afterburner II",)]
    assert tau_ab == pytest.approx(model.propulsion_tau(2.15, 1_067_000, 5e5))
    assert vmax_ab == pytest.approx(model.propulsion_vmax(441, 1.35, 1.5e6, 1_067_000, 5e5))
    assert truth["rifter-1"].configurations[()] == (RIFTER.tau_s, 441.0)
    assert truth["rifter-1"].tau_s == RIFTER.tau_s


def test_first_message_is_at_start_ns(tmp_path):
    path = tmp_path / "log.mcap"
    simulate(path, "Rifter", start_ns=5_000_000_000)
    times = [m[2] for m in raw_messages(path)]
    assert min(times) == 5_000_000_000
    assert times == sorted(times)  # written in time order


# --------------------------------------------------------------------------- command timing


@pytest.mark.parametrize(("t_issue", "t_acts"), [(2.3, 3), (2.0, 2), (2.999, 3), (0.0, 0)])
def test_command_acts_from_the_next_tick_boundary(tmp_path, t_issue, t_acts):
    plan = plan_one([{"t": t_issue, "do": "command", "direction": [0, 2, 0], "fraction": 1.0}])
    truth, log = run(tmp_path, plan=plan, duration=10)
    ((t_logged, cmd),) = log["/ship/command"]
    assert t_logged == pytest.approx(t_issue, abs=1e-9)  # logged at issue time
    assert cmd["direction"] == [0, 2, 0]  # as given; the reader normalises
    t, v = states_of(log, "e")
    assert np.all(v[t <= t_acts] == 0.0)
    # one tick after it acts: the exact update from rest
    k = t_acts + 1
    expected = 441.0 * (1 - math.exp(-1 / RIFTER.tau_s))
    assert v[k, 1] == pytest.approx(expected, rel=1e-12)
    moving = next(s for s in truth["e"].segments if any(s.command_mps))
    assert moving.start_s == t_acts


def test_module_acts_from_the_next_tick_boundary(tmp_path):
    plan = plan_one(
        [
            {"t": 0, "do": "command", "direction": [1, 0, 0], "fraction": 1.0},
            {"t": 20.4, "do": "module_on", "module": "afterburner"},
        ],
        duration_s=30,
    )
    truth, log = run(tmp_path, plan=plan)
    _, v = states_of(log, "e")
    tau_ab, vmax_ab = truth["e"].configurations[("1MN Afterburner II",)]
    # before tick 21 the base configuration holds, from 21 the module's
    v_base = model.step_velocity([21.0], 0.0, 0.0, 441.0, RIFTER.tau_s)[0]
    assert v[21, 0] == pytest.approx(v_base, rel=1e-12)
    assert v[22, 0] == pytest.approx(
        vmax_ab - (vmax_ab - v[21, 0]) * math.exp(-1 / tau_ab), rel=1e-12
    )
    t_mod = [t for t, _ in log["/ship/module"]]
    assert t_mod == [pytest.approx(20.4)]


def test_half_speed_and_stop(tmp_path):
    plan = plan_one(
        [
            {"t": 0, "do": "command", "direction": [3, 4, 0], "fraction": 0.5, "mode": "align"},
            {"t": 30, "do": "stop"},
        ],
        duration_s=60,
    )
    _, log = run(tmp_path, plan=plan)
    t, v = states_of(log, "e")
    np.testing.assert_allclose(v[30], 0.5 * 441 * np.array([0.6, 0.8, 0.0]), rtol=1e-5)
    assert np.linalg.norm(v[-1]) < 1e-3
    modes = [p.get("mode") for _, p in log["/ship/command"]]
    assert modes == ["align", "stop"]
    assert log["/ship/command"][1][1]["speed_fraction"] == 0.0


# --------------------------------------------------------------------------- schemes and rates


def test_euler_scheme_differs_and_follows_euler_chain(tmp_path):
    _, exact = run(tmp_path, "Rifter", name="exact.mcap")
    _, euler = run(tmp_path, "Rifter", scheme="euler", name="euler.mcap")
    _, v_exact = states_of(exact, "rifter-1")
    _, v_euler = states_of(euler, "rifter-1")
    assert np.max(np.abs(v_exact - v_euler)) > 20.0
    _, v_ref, x_ref = reconstruct(euler, "rifter-1", RIFTER, update=model.euler_update)
    _, x_euler = states_of(euler, "rifter-1", "position")
    np.testing.assert_allclose(v_euler, v_ref, atol=1e-9)
    np.testing.assert_allclose(x_euler, x_ref, atol=1e-7)
    # per-tick decay factor of the first step: 1 - 1/tau (0.564), not exp(-1/tau) (0.647)
    assert (441 - v_euler[3, 0]) / (441 - v_euler[2, 0]) == pytest.approx(0.564, abs=5e-4)
    assert (441 - v_exact[3, 0]) / (441 - v_exact[2, 0]) == pytest.approx(0.647, abs=5e-4)


def test_client_rate_samples_lie_on_the_continuous_curve(tmp_path):
    truth, ticks = run(tmp_path, "Rifter", name="ticks.mcap")
    _, client = run(tmp_path, "Rifter", rate_hz=10.0, name="client.mcap")
    t_k, v_k = states_of(ticks, "rifter-1")
    _, x_k = states_of(ticks, "rifter-1", "position")
    t, v = states_of(client, "rifter-1")
    _, x = states_of(client, "rifter-1", "position")
    assert t.size == 10 * round(t_k[-1]) + 1
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-9)
    # on ticks: identical to the tick trace
    on_tick = np.isclose(t, np.round(t), atol=1e-9)
    np.testing.assert_array_equal(v[on_tick], v_k)
    np.testing.assert_array_equal(x[on_tick], x_k)
    # between ticks: the exact solution from the tick state with that tick's command
    segments = truth["rifter-1"].segments
    for i in np.flatnonzero(~on_tick):
        k = int(math.floor(t[i]))
        seg = next(s for s in segments if s.start_s <= k < s.end_s)
        v_ref = model.step_velocity([t[i]], k, v_k[k], seg.command_mps, seg.tau_s)[0]
        x_ref = model.step_position([t[i]], k, x_k[k], v_k[k], seg.command_mps, seg.tau_s)[0]
        np.testing.assert_allclose(v[i], v_ref, atol=1e-9)
        np.testing.assert_allclose(x[i], x_ref, atol=1e-7)
    # and the whole client trace is one continuous piecewise response
    starts = np.array([s.start_s for s in segments])
    response = model.piecewise_response(
        t, starts, np.array([s.command_mps for s in segments]), np.array([s.tau_s for s in segments]),
        np.zeros(3), np.zeros(3),
    )  # fmt: skip
    np.testing.assert_allclose(v, response["v"], atol=1e-8)
    np.testing.assert_allclose(x, response["x"], atol=1e-6)


def test_euler_client_rate_interpolates_linearly(tmp_path):
    _, ticks = run(tmp_path, "Rifter", scheme="euler", name="ticks.mcap")
    _, client = run(tmp_path, "Rifter", scheme="euler", rate_hz=4.0, name="client.mcap")
    t_k, v_k = states_of(ticks, "rifter-1")
    t, v = states_of(client, "rifter-1")
    np.testing.assert_allclose(v[:, 0], np.interp(t, t_k, v_k[:, 0]), atol=1e-9)


def test_tick_length(tmp_path):
    plan = plan_one(
        [{"t": 0.7, "do": "command", "direction": [1, 0, 0], "fraction": 1.0}], duration_s=6
    )
    truth, log = run(tmp_path, plan=plan, tick_s=0.5)
    t, v = states_of(log, "e")
    np.testing.assert_allclose(t, np.arange(13) * 0.5)
    assert np.all(v[:3] == 0) and v[3, 0] > 0  # acts from t = 1.0
    assert truth.tick_s == 0.5
    _, v_ref, _ = reconstruct(log, "e", RIFTER, tick_s=0.5)
    np.testing.assert_allclose(v, v_ref, atol=1e-9)


# --------------------------------------------------------------------------- noise and options


def test_determinism_for_a_seed(tmp_path):
    kwargs = {
        "ships": ["Rifter", "Thorax"],
        "noise_v": 2.0,
        "noise_x": 5.0,
        "drop": 0.1,
        "rate_hz": 5.0,
    }
    simulate(tmp_path / "a.mcap", seed=7, **kwargs)
    simulate(tmp_path / "b.mcap", seed=7, **kwargs)
    simulate(tmp_path / "c.mcap", seed=8, **kwargs)
    a, b, c = (raw_messages(tmp_path / f"{n}.mcap") for n in "abc")
    assert a == b
    assert a != c
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_noise_quantisation_and_drop(tmp_path):
    _, clean = run(tmp_path, "Rifter", rate_hz=10.0, name="clean.mcap")
    _, noisy = run(
        tmp_path, "Rifter", rate_hz=10.0, noise_v=5.0, noise_x=3.0, seed=2, name="noisy.mcap"
    )
    _, v0 = states_of(clean, "rifter-1")
    _, v1 = states_of(noisy, "rifter-1")
    _, x0 = states_of(clean, "rifter-1", "position")
    _, x1 = states_of(noisy, "rifter-1", "position")
    n = v0.size * 3
    assert np.std(v1 - v0) == pytest.approx(5.0, rel=4 / math.sqrt(n))
    assert np.std(x1 - x0) == pytest.approx(3.0, rel=4 / math.sqrt(n))
    assert abs(np.mean(v1 - v0)) < 4 * 5.0 / math.sqrt(n)

    _, quant = run(tmp_path, "Rifter", quantize_v=0.5, quantize_x=10.0, name="q.mcap")
    _, vq = states_of(quant, "rifter-1")
    _, xq = states_of(quant, "rifter-1", "position")
    np.testing.assert_allclose(vq / 0.5, np.round(vq / 0.5), atol=1e-9)
    np.testing.assert_allclose(xq / 10.0, np.round(xq / 10.0), atol=1e-9)

    _, dropped = run(tmp_path, "Rifter", rate_hz=10.0, drop=0.2, seed=3, name="drop.mcap")
    t_d, _ = states_of(dropped, "rifter-1")
    frac = 1 - t_d.size / len(v0)
    assert frac == pytest.approx(0.2, abs=4 * math.sqrt(0.2 * 0.8 / len(v0)))
    assert len(dropped["/ship/command"]) == len(clean["/ship/command"])  # only states drop


@pytest.mark.parametrize("states", ["velocity", "position"])
def test_states_option(tmp_path, states):
    _, log = run(tmp_path, "Rifter", states=states)
    keys = {tuple(sorted(k for k in p if k != "entity")) for _, p in log["/ship/state"]}
    assert keys == {tuple(sorted((states, "tick")))}


def test_plates_add_flown_mass_but_not_declared_mass(tmp_path):
    truth, log = run(tmp_path, "Rifter", plates_kg=500_000.0)
    e = truth["rifter-1"]
    assert e.mass_kg == 1_567_000 and e.hull_mass_kg == 1_067_000 and e.plates_kg == 500_000
    assert log["/ship/attributes"][0][1]["mass_kg"] == 1_067_000
    tau_flown = model.tau_from_inertia(2.15, 1_567_000)
    assert e.tau_s == pytest.approx(tau_flown)
    _, v = states_of(log, "rifter-1")
    # base VMAX unchanged; the step from rest follows the flown tau
    assert v[3, 0] == pytest.approx(441 * (1 - math.exp(-1 / tau_flown)), rel=1e-12)
    # the module's speed depends on the flown mass
    ab = module_for(RIFTER.mass_kg)
    assert e.configurations[(ab.name,)] == pytest.approx(RIFTER.configuration(ab, 500_000.0))
    _, v_ref, _ = reconstruct(log, "rifter-1", RIFTER, plates_kg=500_000.0)
    np.testing.assert_allclose(v, v_ref, atol=1e-9)


def test_microwarpdrive_scenario(tmp_path):
    truth, log = run(tmp_path, "Rupture", module_kind="mwd")
    (mods,) = [k for k in truth["rupture-1"].configurations if k]
    assert mods == ("50MN Microwarpdrive II",)
    assert log["/ship/module"][0][1]["speed_factor"] == 5.1


def test_several_ships_interleave(tmp_path):
    truth, log = run(tmp_path, ["Rifter", "Megathron", "Rifter"])
    assert list(truth.entities) == ["rifter-1", "megathron-1", "rifter-2"]
    entities = [p["entity"] for _, p in log["/ship/state"]]
    assert set(entities) == {"rifter-1", "megathron-1", "rifter-2"}
    # interleaved in time, each entity in its own time order
    times = [t for t, _ in log["/ship/state"]]
    assert times == sorted(times)
    assert entities[:3] == ["rifter-1", "megathron-1", "rifter-2"]
    # each entity runs its own scenario length
    assert truth["megathron-1"].end_s > truth["rifter-1"].end_s
    mega = get_ship("Megathron")
    _, v = states_of(log, "megathron-1")
    _, v_ref, _ = reconstruct(log, "megathron-1", mega)
    np.testing.assert_allclose(v, v_ref, atol=1e-9)
    assert truth.n_messages["state"] == len(log["/ship/state"])


def test_seed_fleet_simulates(tmp_path):
    truth = simulate(None, SEED_FLEET)
    assert len(truth.entities) == 20
    assert truth["armageddon-1"].tau_s == pytest.approx(get_ship("Armageddon").tau_s)
    classes = {e.entity: next(iter(e.modules)) for e in truth.entities.values()}
    assert classes["rifter-1"] == "1MN Afterburner II"
    assert classes["thorax-1"] == "10MN Afterburner II"
    assert classes["rokh-1"] == "100MN Afterburner II"


def test_custom_ship_and_catalogue(tmp_path):
    drake = Ship("Drake", 13_000_000, 0.5, 170.0)
    truth, log = run(tmp_path, drake)
    assert truth["drake-1"].tau_s == pytest.approx(6.5)
    truth2 = simulate(None, "drake", catalogue=[drake])
    assert truth2["drake-1"].ship_name == "Drake"
    with pytest.raises(CatalogueError, match="unknown ship 'drake'"):
        simulate(None, "drake")


def test_into_an_open_writer_and_duration(tmp_path):
    buf = io.BytesIO()
    with LogWriter(buf) as log:
        log.attributes(0, "other", type_name="Rifter")
        truth = simulate(log, "Rifter", duration=10.0, start_ns=0)
    data = read_log(buf.getvalue(), start_ns=0)
    t, _ = states_of(data, "rifter-1")
    assert t[-1] == 10.0 and truth["rifter-1"].end_s == 10.0
    assert {p["entity"] for _, p in data["/ship/attributes"]} == {"other", "rifter-1"}


def test_truth_summary_and_dict():
    truth = simulate(None, "Rifter", plates_kg=1000.0)
    text = str(truth)
    assert "rifter-1: Rifter" in text and "1MN Afterburner II" in text and "plates" in text
    d = truth.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert d["entities"][0]["configurations"][1]["modules"] == ["1MN Afterburner II"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"scheme": "rk4"}, "scheme must be one of exact, euler"),
        ({"states": "all"}, "states must be one of"),
        ({"tick_s": 0.0}, "tick_s must be a positive"),
        ({"rate_hz": -1.0}, "rate_hz must be"),
        ({"noise_v": -1.0}, "noise_v must be >= 0"),
        ({"noise_x": math.nan}, "noise_x must be a finite number"),
        ({"drop": 1.0}, "drop must be >= 0 and < 1"),
        ({"duration": 0.0}, "duration must be positive"),
        ({"plates_kg": -5.0}, "plates_kg must be >= 0"),
    ],
)
def test_bad_options(tmp_path, kwargs, match):
    path = tmp_path / "log.mcap"
    with pytest.raises(ConfigError, match=match):
        simulate(path, "Rifter", **kwargs)
    assert not path.exists() and not list(tmp_path.iterdir())


def test_ships_or_plan(tmp_path):
    assert list(simulate(None).entities) == ["rifter-1"]  # the default: a Rifter
    with pytest.raises(ConfigError, match="ships or a plan, not both"):
        simulate(None, "Rifter", plan=plan_one([]))
    with pytest.raises(CatalogueError, match="unknown ship 'Titan'"):
        simulate(tmp_path / "x.mcap", "Titan")
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------- plans: orbit, approach


def test_orbit_commands_each_tick_tangent_to_the_circle(tmp_path):
    plan = plan_one(
        [
            {
                "t": 0.5,
                "do": "orbit",
                "centre": [1000, 0, 0],
                "radius": 3000,
                "duration": 60,
                "fraction": 0.8,
            }
        ],
        position=[4000, 0, 0],
        duration_s=70,
    )
    truth, log = run(tmp_path, plan=plan)
    commands = [(t, p) for t, p in log["/ship/command"]]
    assert [t for t, _ in commands] == list(np.arange(1.0, 61.0))  # one per tick while it runs
    assert {p["mode"] for _, p in commands} == {"orbit"}
    assert {p["speed_fraction"] for _, p in commands} == {0.8}
    t, x = states_of(log, "e", "position")
    centre = np.array([1000.0, 0, 0])
    for tc, p in commands:
        k = round(tc)
        d = np.array(p["direction"])
        assert np.linalg.norm(d) == pytest.approx(1.0)
        r = x[k] - centre
        rho = np.linalg.norm(r)
        # tangent (counter-clockwise about +z) plus a radial correction toward the circle
        tangent = np.cross([0, 0, 1], r / rho)
        assert d @ tangent > 0.5
        assert (d @ r) * (3000 - rho) >= 0  # the radial part points toward the circle
        assert d[2] == pytest.approx(0.0, abs=1e-12)
    # the ship goes round (counter-clockwise): most of a turn in 60 s at ~350 m/s
    angle = np.unwrap(np.arctan2(x[:61, 1], x[:61, 0] - 1000))
    assert angle[-1] - angle[0] > math.pi
    distance = np.linalg.norm(x[20:61] - centre, axis=1)
    assert np.ptp(distance) < 500  # a steady orbit (outside the radius, as in EVE)
    # the per-tick commands are what moved the ship
    _, v = states_of(log, "e")
    _, v_ref, x_ref = reconstruct(log, "e", RIFTER)
    np.testing.assert_allclose(v, v_ref, atol=1e-9)
    np.testing.assert_allclose(x, x_ref, atol=1e-6)
    assert len(truth["e"].segments) > 60


def test_approach_points_at_the_target(tmp_path):
    target = np.array([0.0, 5000.0, 0.0])
    plan = plan_one(
        [
            {
                "t": 0.0,
                "do": "approach",
                "target": target.tolist(),
                "duration": 30,
                "fraction": 1.0,
            },
            {"t": 30.0, "do": "stop"},
        ],
        position=[-2000, -2000, 1000],
        duration_s=40,
    )
    _, log = run(tmp_path, plan=plan)
    t, x = states_of(log, "e", "position")
    for tc, p in log["/ship/command"]:
        if p["mode"] != "approach":
            continue
        k = round(tc)
        to = target - x[k]
        if np.linalg.norm(to) > 1.0:
            np.testing.assert_allclose(p["direction"], to / np.linalg.norm(to), atol=1e-12)
    assert np.linalg.norm(x[-1] - target) < np.linalg.norm(x[0] - target)


def test_module_during_orbit_keeps_orbiting(tmp_path):
    plan = plan_one(
        [
            {"t": 0, "do": "orbit", "centre": [0, 0, 0], "radius": 2000, "duration": 40},
            {"t": 10.5, "do": "module_on", "module": "1MN Afterburner II"},
            {"t": 30, "do": "module_off", "module": "1mn afterburner ii"},
        ],
        position=[2000, 0, 0],
        duration_s=45,
    )
    _, log = run(tmp_path, plan=plan)
    orbit_ticks = [round(t) for t, p in log["/ship/command"] if p["mode"] == "orbit"]
    assert orbit_ticks == list(range(40))


def test_the_sample_orbit_plan_loads():
    plan = load_plan(LOGS / "plans" / "orbit.json")
    (pe,) = plan.entities
    assert pe.entity == "rifter-1"
    assert [a.kind for a in pe.actions] == ["approach", "orbit", "module_on", "module_off", "stop"]
    assert pe.actions[2].module.name == "1MN Afterburner II"
    assert pe.actions[3].module.name == "1MN Afterburner II"  # filled in from the active one


def test_plan_with_explicit_attributes_and_undeclared_entity(tmp_path):
    plan = {
        "duration_s": 20,
        "entities": [
            {
                "entity": 7,
                "mass_kg": 2e6,
                "inertia_modifier": 1.5,
                "max_velocity_mps": 250,
                "type_name": "Prototype",
                "declare": False,
                "velocity": [10, 0, 0],
                "actions": [
                    {"t": 1, "do": "command", "direction": [1, 0, 0], "fraction": 1},
                    {"t": 5, "do": "module_on", "module": {"name": "test AB", "mass_addition_kg": 1e6,
                                                          "thrust_n": 2e6, "speed_factor": 1.0}},
                ],
            }
        ],
    }  # fmt: skip
    truth, log = run(tmp_path, plan=plan)
    e = truth["7"]
    assert e.ship_name == "Prototype" and e.tau_s == pytest.approx(3.0) and not e.declared
    assert e.configurations[("test AB",)] == pytest.approx((4.5, 250 * (1 + 2e6 / 3e6)))
    assert "/ship/attributes" not in log
    _, v = states_of(log, "7")
    assert v[0, 0] == 10.0 and v[1, 0] == pytest.approx(10 * math.exp(-1 / 3.0))


def _bad_plan_cases():
    ok_cmd = {"t": 0, "do": "command", "direction": [1, 0, 0], "fraction": 1}
    return [
        ("[1, 2]", "a plan is a JSON object"),
        ("{", "not valid JSON"),
        ('{"entities": []}', "'entities' must be a non-empty list"),
        ('{"entities": [1]}', r"entities\[0\]: an entity is an object"),
        (
            '{"entities": [{"ship": "Titan"}]}',
            r"entities\[0\]: unknown ship 'Titan'; known: Rifter",
        ),
        ('{"entities": [{"mass_kg": 1e6}]}', "needs 'ship'"),
        (
            '{"entities": [{"ship": "Rifter", "mass_kg": 1e6}]}',
            "give 'ship' or explicit attributes, not both",
        ),
        (
            '{"entities": [{"mass_kg": -1, "inertia_modifier": 2, "max_velocity_mps": 3}]}',
            "'mass_kg' must be positive",
        ),
        ('{"entities": [{"ship": "Rifter", "speed": 3}]}', r"unknown key\(s\) 'speed'"),
        ('{"entitys": []}', r"unknown key\(s\) 'entitys'"),
        (
            '{"entities": [{"ship": "Rifter"}, {"ship": "Rifter", "entity": "rifter-1"}]}',
            "duplicate entity 'rifter-1'",
        ),
        (
            '{"entities": [{"ship": "Rifter", "position": [1, 2]}]}',
            "'position' must be a list of 3",
        ),
        ('{"entities": [{"ship": "Rifter", "plates_kg": -1}]}', "'plates_kg' must be >= 0"),
        ('{"entities": [{"ship": "Rifter", "declare": "yes"}]}', "'declare' must be true or false"),
        (json.dumps(plan_one([{"do": "stop"}])), r"actions\[0\]: missing 't'"),
        (json.dumps(plan_one([{"t": -1, "do": "stop"}])), "'t' must be >= 0"),
        (json.dumps(plan_one([{"t": 1, "do": "jump"}])), "unknown action 'jump'"),
        (json.dumps(plan_one([{"t": 1, "do": "command", "fraction": 1}])), "needs 'direction'"),
        (
            json.dumps(plan_one([{**ok_cmd, "fraction": 1.5}])),
            r"'fraction' must be in \[0, 1\]",
        ),
        (json.dumps(plan_one([{**ok_cmd, "mode": "warp"}])), "unknown mode 'warp'"),
        (
            json.dumps(plan_one([{**ok_cmd, "direction": [1, "a", 0]}])),
            "'direction' must be a list",
        ),
        (
            json.dumps(plan_one([{**ok_cmd, "t": 5}, {**ok_cmd, "t": 2}])),
            "actions must be in time order",
        ),
        (json.dumps(plan_one([{"t": 1, "do": "module_on"}])), "module_on needs 'module'"),
        (
            json.dumps(plan_one([{"t": 1, "do": "module_on", "module": "Warp Core"}])),
            "unknown propulsion module",
        ),
        (json.dumps(plan_one([{"t": 1, "do": "module_off"}])), "module_off with no module active"),
        (
            json.dumps(
                plan_one(
                    [
                        {"t": 1, "do": "module_on", "module": "ab"},
                        {"t": 2, "do": "module_on", "module": "mwd"},
                    ]
                )
            ),
            "already active",
        ),
        (
            json.dumps(
                plan_one(
                    [
                        {"t": 1, "do": "module_on", "module": "ab"},
                        {"t": 2, "do": "module_off", "module": "mwd"},
                    ]
                )
            ),
            "module_off names 5MN Microwarpdrive II",
        ),
        (
            json.dumps(
                plan_one([{"t": 1, "do": "module_on", "module": {"name": "x", "thrust_n": 1}}])
            ),
            "module object misses",
        ),
        (
            json.dumps(plan_one([{"t": 1, "do": "orbit", "centre": [0, 0, 0], "duration": 5}])),
            "orbit needs",
        ),
        (
            json.dumps(
                plan_one([{"t": 1, "do": "orbit", "centre": [0, 0, 0], "radius": 0, "duration": 5}])
            ),
            "'radius' must be positive",
        ),
        (
            json.dumps(plan_one([{"t": 1, "do": "approach", "target": [0, 0, 0]}])),
            "needs 'duration'",
        ),
        (json.dumps(plan_one([{**ok_cmd, "t": 50}], duration_s=20)), "after the entity duration"),
        (
            json.dumps(plan_one([{"t": 1, "do": "stop", "fraction": 1}])),
            r"unknown key\(s\) 'fraction'",
        ),
    ]


@pytest.mark.parametrize(("text", "match"), _bad_plan_cases())
def test_bad_plans(tmp_path, text, match):
    path = tmp_path / "plan.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(CatalogueError, match=match) as info:
        load_plan(path)
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message
    out = tmp_path / "log.mcap"
    with pytest.raises(IdentError):
        simulate(out, plan=path)
    assert not out.exists()


def test_missing_plan_file(tmp_path):
    with pytest.raises(CatalogueError, match="cannot read the plan"):
        load_plan(tmp_path / "nope.json")


def test_parse_plan_names_its_source():
    with pytest.raises(CatalogueError, match=r"^<plan>: 'entities'"):
        parse_plan({})
    with pytest.raises(CatalogueError, match=r"^mine: 'entities'"):
        parse_plan({"entities": 3}, source="mine")


# --------------------------------------------------------------------------- the sample logs


def _regenerate_module():
    spec = importlib.util.spec_from_file_location("regenerate", LOGS / "regenerate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_sample_logs_regenerate_identically(tmp_path):
    regenerate = _regenerate_module()
    expected = {"rifter_ab", "seed_fleet", "client_10hz_position_noisy", "euler_server", "orbit"}
    assert expected <= set(regenerate.RECIPES)
    for name in regenerate.RECIPES:
        regenerate.build(name, tmp_path)
        committed = LOGS / f"{name}.mcap"
        assert committed.exists(), f"{committed} missing: run logs/regenerate.py"
        assert raw_messages(tmp_path / f"{name}.mcap") == raw_messages(committed), name
        truth_new = json.loads((tmp_path / f"{name}.truth.json").read_text())
        truth_old = json.loads((LOGS / f"{name}.truth.json").read_text())
        assert truth_new == truth_old, name


def test_sample_logs_are_small():
    total = sum(p.stat().st_size for p in LOGS.glob("*.mcap"))
    assert total < 600_000


def test_sample_client_log_is_noisy_positions_at_10hz():
    log = read_log(LOGS / "client_10hz_position_noisy.mcap")
    t, x = states_of(log, "rifter-1", "position")
    assert not any("velocity" in p for _, p in log["/ship/state"])
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-9)
    truth = json.loads((LOGS / "client_10hz_position_noisy.truth.json").read_text())
    assert truth["noise_x"] == 3.0 and truth["rate_hz"] == 10.0


# --------------------------------------------------------------------------- live-server traces


def entity_states(log, entity):
    """[(t_s, payload)] of one entity's states, in file order."""
    return [(t, p) for t, p in log["/ship/state"] if p["entity"] == entity]


def test_tick_field_is_written_and_read_back_with_plain_mcap(tmp_path):
    truth, log = run(tmp_path, "Rifter")
    assert truth.tick_field and truth.to_dict()["tick_field"] is True
    rows = entity_states(log, "rifter-1")
    ticks = [p["tick"] for _, p in rows]
    assert ticks == list(range(len(rows)))
    assert all(isinstance(p["tick"], int) for _, p in rows)
    np.testing.assert_allclose([t for t, _ in rows], np.array(ticks) * truth.tick_s, atol=1e-9)
    # the schema in the file declares it (format 1.1) and the mode warp
    with open(tmp_path / "log.mcap", "rb") as fh:
        schemas = {
            s.name: json.loads(s.data) for s in make_reader(fh).get_summary().schemas.values()
        }
    assert schemas["ident.ShipState"]["properties"]["tick"]["type"] == "integer"
    assert "warp" in schemas["ident.ShipCommand"]["properties"]["mode"]["enum"]
    # off on request; never on client-rate logs
    _, log = run(tmp_path, "Rifter", name="no.mcap", tick_field=False)
    assert not any("tick" in p for _, p in log["/ship/state"])
    _, log = run(tmp_path, "Rifter", name="client.mcap", rate_hz=5.0)
    assert not any("tick" in p for _, p in log["/ship/state"])
    with pytest.raises(ConfigError, match="tick field"):
        simulate(None, "Rifter", rate_hz=5.0, tick_field=True)


def test_tick_field_counts_simulation_ticks_with_a_longer_tick(tmp_path):
    _, log = run(tmp_path, "Rifter", tick_s=2.0)
    rows = entity_states(log, "rifter-1")
    assert [p["tick"] for _, p in rows] == list(range(len(rows)))
    np.testing.assert_allclose([t for t, _ in rows], 2.0 * np.arange(len(rows)), atol=1e-9)


def test_collision_is_an_unlogged_kick_then_the_same_tau(tmp_path):
    clean, clean_log = run(tmp_path, "Rifter", name="clean.mcap")
    truth, log = run(tmp_path, "Rifter", disturb="collision", seed=5)
    (ev,) = truth["rifter-1"].events
    assert ev.kind == "collision" and ev.t_start_s == ev.t_end_s and ev.unit == "m/s"
    kick = np.array(ev.detail["kick_mps"])
    assert ev.size == pytest.approx(0.4 * 441.0) == pytest.approx(np.linalg.norm(kick))
    assert truth.n_messages == clean.n_messages  # no message added, none logged for it
    assert log["/ship/command"] == clean_log["/ship/command"]
    t, v = states_of(log, "rifter-1")
    _, v0 = states_of(clean_log, "rifter-1")
    k = round(ev.t_start_s)
    np.testing.assert_array_equal(v[: k + 1], v0[: k + 1])  # sampled before the kick
    # after the kick the difference relaxes with the same tau (exact update, same command)
    factor = math.exp(-1.0 / truth["rifter-1"].tau_s)
    seg_end = next(s.end_s for s in truth["rifter-1"].segments if s.start_s <= k < s.end_s)
    for n in range(1, int(seg_end) - k + 1):
        np.testing.assert_allclose(v[k + n] - v0[k + n], kick * factor**n, atol=1e-9)
    d = json.loads(json.dumps(truth.to_dict()))["entities"][0]["events"]
    assert d[0]["kind"] == "collision" and d[0]["size"] == pytest.approx(176.4)


def test_teleport_jumps_the_position_only(tmp_path):
    clean, clean_log = run(tmp_path, "Rifter", name="clean.mcap")
    truth, log = run(tmp_path, "Rifter", disturb="teleport:1:5000")
    (ev,) = truth["rifter-1"].events
    assert ev.kind == "teleport" and ev.size == 5000.0 and ev.unit == "m"
    k = round(ev.t_start_s)
    _, v = states_of(log, "rifter-1")
    _, v0 = states_of(clean_log, "rifter-1")
    np.testing.assert_array_equal(v, v0)
    _, x = states_of(log, "rifter-1", "position")
    _, x0 = states_of(clean_log, "rifter-1", "position")
    np.testing.assert_array_equal(x[: k + 1], x0[: k + 1])
    jump = np.broadcast_to(ev.detail["jump_m"], x0[k + 1 :].shape)
    np.testing.assert_allclose(x[k + 1 :] - x0[k + 1 :], jump, atol=1e-6)
    assert np.linalg.norm(ev.detail["jump_m"]) == pytest.approx(5000.0)


def test_gap_drops_exactly_its_samples(tmp_path):
    clean, clean_log = run(tmp_path, "Rifter", name="clean.mcap")
    truth, log = run(tmp_path, "Rifter", disturb="gap:1:7", seed=2)
    (ev,) = truth["rifter-1"].events
    assert ev.kind == "gap" and ev.detail["missing_ticks"] == 7 and ev.size == 8.0
    t, v = states_of(log, "rifter-1")
    t0, v0 = states_of(clean_log, "rifter-1")
    assert truth.n_messages["state"] == clean.n_messages["state"] - 7 == t.size
    missing = sorted(set(np.round(t0).astype(int)) - set(np.round(t).astype(int)))
    assert missing == list(range(round(ev.t_start_s) + 1, round(ev.t_end_s)))
    keep = ~np.isin(np.round(t0).astype(int), missing)
    np.testing.assert_array_equal(v, v0[keep])  # the motion goes on unchanged


def test_warp_aligns_warps_lands_at_rest_and_resumes(tmp_path):
    truth, log = run(tmp_path, "Rifter", disturb="warp", seed=1)
    e = truth["rifter-1"]
    (ev,) = e.events
    assert ev.kind == "warp" and ev.detail["ticks"] == 20 and ev.t_end_s - ev.t_start_s == 20
    cmds = [(t, p) for t, p in log["/ship/command"] if p["entity"] == "rifter-1"]
    modes = [p.get("mode") for _, p in cmds]
    i = modes.index("align")
    align_t, align = cmds[i]
    warp_t, warp = cmds[i + 1]
    assert (
        warp["mode"] == "warp" and warp_t == ev.t_start_s and align_t == ev.detail["align_start_s"]
    )
    assert warp["direction"] == align["direction"] and warp["speed_fraction"] == 1.0
    resumed_t, resumed = cmds[i + 2]
    assert resumed_t == ev.t_end_s and resumed == cmds[i - 1][1]  # the command before, again
    t, v = states_of(log, "rifter-1")
    by_t = dict(zip(np.round(t).astype(int).tolist(), v, strict=True))
    d = np.array(warp["direction"])
    # aligned: first tick at >= 75 % VMAX along the warp direction
    ticks = range(round(align_t), round(warp_t) + 1)
    along = [by_t[k] @ d for k in ticks]
    vmax = next(s.vmax_mps for s in e.segments if s.start_s <= align_t < s.end_s)
    assert along[-1] >= 0.75 * vmax and all(a < 0.75 * vmax for a in along[:-1])
    speeds = [np.linalg.norm(by_t[k]) for k in range(round(warp_t) + 1, round(ev.t_end_s))]
    assert max(speeds) == pytest.approx(3 * 1.496e11, rel=1e-3) and min(speeds) > 441
    assert np.linalg.norm(by_t[round(ev.t_end_s)]) == 0.0
    assert ev.detail["distance_m"] > 5 * 1.496e11
    # the rest of the plan is shifted by the inserted ticks; the warp is no truth segment
    shift = round(ev.t_end_s) - round(align_t)
    clean = simulate(None, "Rifter")
    assert e.end_s == clean["rifter-1"].end_s + shift
    assert all(s.end_s <= warp_t or s.start_s >= ev.t_end_s for s in e.segments)


def test_session_change_stops_samples_and_resumes_at_rest_elsewhere(tmp_path):
    clean = simulate(None, "Rifter")
    truth, log = run(tmp_path, "Rifter", disturb="session_change:1:30", seed=4)
    e = truth["rifter-1"]
    (ev,) = e.events
    assert ev.kind == "session_change" and ev.t_end_s - ev.t_start_s == 30
    assert ev.detail["missing_ticks"] == 29 and ev.detail["speed_before_mps"] > 1
    t, v = states_of(log, "rifter-1")
    _, x = states_of(log, "rifter-1", "position")
    i = int(np.flatnonzero(np.round(t) == round(ev.t_start_s))[0])
    assert t[i + 1] - t[i] == pytest.approx(30.0)
    np.testing.assert_array_equal(v[i + 1], 0.0)
    np.testing.assert_allclose(x[i + 1] - x[i], ev.detail["jump"], rtol=1e-9)
    assert np.linalg.norm(ev.detail["jump"]) == pytest.approx(1e7)
    assert e.end_s == clean["rifter-1"].end_s + 30
    assert truth.n_messages["state"] == clean.n_messages["state"] + 30 - 29
    resumed = [p for tc, p in log["/ship/command"] if tc == ev.t_end_s]
    assert len(resumed) == 1


def test_several_disturbances_and_counts(tmp_path):
    truth = simulate(
        None, ["Rokh", "Rokh"], disturb="collision:2,teleport,gap:0", seed=3, noise_v=1.0
    )
    for e in truth.entities.values():
        kinds = sorted(ev.kind for ev in e.events)
        assert kinds == ["collision", "collision", "teleport"]
        starts = [ev.t_start_s for ev in e.events]
        assert starts == sorted(starts) and len(set(starts)) == 3
    # a fractional count: one event with that probability
    fleet = simulate(None, [s.name for s in SEED_FLEET] * 5, disturb="collision:0.5", seed=1)
    hit = sum(bool(e.events) for e in fleet.entities.values())
    assert 30 <= hit <= 70
    assert {len(e.events) for e in fleet.entities.values()} == {0, 1}


def test_disturbances_do_not_change_the_noise_draws(tmp_path):
    _, clean = run(tmp_path, "Rifter", name="a.mcap", noise_v=2.0, seed=8)
    _, kicked = run(tmp_path, "Rifter", name="b.mcap", noise_v=2.0, seed=8, disturb="teleport")
    _, v0 = states_of(clean, "rifter-1")
    _, v1 = states_of(kicked, "rifter-1")
    np.testing.assert_array_equal(v0, v1)


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("bump", "unknown disturbance 'bump'"),
        ("collision:x", "COUNT and SIZE must be numbers"),
        ("collision:-1", "count must be >= 0"),
        ("gap:1:0", "size must be positive"),
        ("collision:1:1:1", "expected KIND"),
        ("collision:40", "no room for another collision"),
    ],
)
def test_bad_disturb_specs(spec, match):
    with pytest.raises(ConfigError, match=match):
        simulate(None, "Rifter", disturb=spec)


def test_disturb_by_entity():
    truth = simulate(None, ["Rifter", "Thorax"], disturb={"thorax-1": "warp"})
    assert truth["rifter-1"].events == () and [e.kind for e in truth["thorax-1"].events] == ["warp"]
    assert truth.to_dict()["entities"][0]["events"] == []
    with pytest.raises(ConfigError, match="unknown entities: nobody"):
        simulate(None, "Rifter", disturb={"nobody": "warp"})


def test_time_dilation_stretches_the_ticks_in_log_time(tmp_path):
    truth, log = run(tmp_path, "Rifter", tidi="0.3:40:80")
    rows = entity_states(log, "rifter-1")
    t = np.array([r[0] for r in rows])
    ticks = np.array([r[1]["tick"] for r in rows])
    assert ticks.tolist() == list(range(len(rows)))  # every tick still logged
    dt = np.diff(t)
    dilated = (ticks[:-1] >= 40) & (ticks[:-1] < 80)
    np.testing.assert_allclose(dt[dilated], 1 / 0.3, atol=1e-9)
    np.testing.assert_allclose(dt[~dilated], 1.0, atol=1e-9)
    assert dilated.sum() == 40
    (st,) = truth.tidi
    assert st["factor"] == 0.3 and st["sim_start_s"] == 40 and st["sim_end_s"] == 80
    assert st["t_start_s"] == 40.0 and st["t_end_s"] == pytest.approx(40 + 40 / 0.3, abs=1e-7)
    # the physics is in simulation time: the samples equal the undilated run's
    _, plain = run(tmp_path, "Rifter", name="plain.mcap")
    _, v0 = states_of(plain, "rifter-1")
    np.testing.assert_array_equal(np.array([r[1]["velocity"] for r in rows]), v0)
    # a command issued mid-tick inside the stretch is logged at its wall-clock time
    cmd_t = [tc for tc, p in log["/ship/command"]]
    clean_t = [tc for tc, p in plain["/ship/command"]]
    for tw, ts in zip(cmd_t, clean_t, strict=True):
        expected = ts if ts <= 40 else (40 + (min(ts, 80) - 40) / 0.3 + max(ts - 80, 0))
        assert tw == pytest.approx(expected, abs=1e-7)


def test_time_dilation_whole_log_and_events_in_log_time(tmp_path):
    truth, log = run(tmp_path, "Rifter", tidi="0.5", disturb="collision", seed=2)
    (ev,) = truth["rifter-1"].events
    assert ev.t_start_s == pytest.approx(2 * ev.detail["sim_start_s"])
    t, _ = states_of(log, "rifter-1")
    np.testing.assert_allclose(np.diff(t), 2.0, atol=1e-9)
    for bad in ("0", "1.5", "0.3:50:10", "0.3:1", "x"):
        with pytest.raises(ConfigError, match="time dilation"):
            simulate(None, "Rifter", tidi=bad)
    with pytest.raises(ConfigError, match="overlap"):
        simulate(None, "Rifter", tidi=["0.3:0:50", "0.5:40:60"])


def test_client_rate_under_time_dilation_samples_wall_clock(tmp_path):
    truth, log = run(tmp_path, "Rifter", rate_hz=2.0, tidi="0.25:10:20")
    t, v = states_of(log, "rifter-1")
    np.testing.assert_allclose(np.diff(t), 0.5, atol=1e-9)  # the client's clock is the wall's
    # 10 dilated ticks take 40 s of wall time: end at 124 + 30 s
    assert t[-1] == pytest.approx(truth["rifter-1"].end_s + 30, abs=0.5)
    # a sample at wall time 30 s is at simulation 10 + 20 / 4 = 15 s
    _, plain = run(tmp_path, "Rifter", name="plain.mcap", rate_hz=2.0)
    tp, vp = states_of(plain, "rifter-1")
    np.testing.assert_allclose(v[np.isclose(t, 30.0)], vp[np.isclose(tp, 15.0)], atol=1e-9)


def _messages(paths):
    out = []
    for path in paths:
        with open(path, "rb") as fh:
            for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
                out.append((channel.topic, schema.name, message.log_time, message.data))
    return out


def test_rotated_files_split_by_time_and_repeat_the_attributes(tmp_path):
    kwargs = dict(ships=["Rifter", "Thorax"], noise_v=1.0, seed=6, disturb="collision")
    whole = simulate(tmp_path / "whole.mcap", **kwargs)
    truth = simulate(tmp_path / "flight.mcap", rotate_s=50, **kwargs)
    names = [f["path"] for f in truth.files]
    end = max(e.end_s for e in whole.entities.values())
    assert names == [f"flight_{i}.mcap" for i in range(math.ceil((end + 1e-9) / 50))]
    assert not (tmp_path / "flight.mcap").exists()
    assert truth.to_dict()["rotate_s"] == 50.0
    attrs = []
    rest = []
    for i, name in enumerate(names):
        msgs = _messages([tmp_path / name])
        assert len(msgs) == truth.files[i]["n_messages"]
        lo, hi = START_NS + i * 50_000_000_000, START_NS + (i + 1) * 50_000_000_000
        assert all(lo <= m[2] < hi for m in msgs), name
        head = [m for m in msgs if m[0] == "/ship/attributes"]
        entities = {json.loads(m[3])["entity"] for m in msgs if m[0] != "/ship/attributes"}
        assert {json.loads(m[3])["entity"] for m in head} == entities
        assert msgs[: len(head)] == head and all(m[2] == lo for m in head)  # at the top
        attrs.append(head)
        rest.extend(m if i == 0 else m for m in msgs if i == 0 or m[0] != "/ship/attributes")
    # the same attributes in every file
    payload = {json.loads(m[3])["entity"]: m[3] for m in attrs[0]}
    assert all(payload[json.loads(m[3])["entity"]] == m[3] for h in attrs for m in h)
    # concatenated, without the repeats, the files are the unrotated run
    assert rest == _messages([tmp_path / "whole.mcap"])
    assert whole.to_dict()["entities"] == truth.to_dict()["entities"]


def test_rotation_through_the_cli_writes_truth(tmp_path, capsys):
    from ident.cli import main

    out = tmp_path / "f.mcap"
    code = main(["simulate", "-o", str(out), "--disturb", "gap,warp", "--tidi", "0.3:30:60",
                 "--rotate", "60", "--truth", str(tmp_path / "f.truth.json")])  # fmt: skip
    assert code == 0
    truth = json.loads((tmp_path / "f.truth.json").read_text())
    assert [f["path"] for f in truth["files"]] == sorted(p.name for p in tmp_path.glob("f_*.mcap"))
    assert sorted(e["kind"] for e in truth["entities"][0]["events"]) == ["gap", "warp"]
    assert truth["tidi"][0]["factor"] == 0.3 and truth["tick_field"] is True
    assert main(["simulate", "-o", str(out), "--rotate", "-1"]) == 2
    assert "rotate_s must be" in capsys.readouterr().err


def test_disturbed_fleet_for_the_acceptance(tmp_path):
    from ident.simulate import simulate_disturbed_fleet

    truth = simulate_disturbed_fleet(tmp_path / "fleet.mcap", seed=1)
    ents = list(truth.entities.values())
    assert len(ents) == 40 and truth.tick_s == 1.0
    assert truth.noise_v == 1.0 and truth.noise_x == 1.0
    assert sorted({e.ship_name for e in ents}) == sorted(s.name for s in SEED_FLEET)
    hit = [e for e in ents if e.events]
    assert len(hit) == 30 and all(len(e.events) == 1 for e in hit)
    from collections import Counter

    assert Counter(e.events[0].kind for e in hit) == {
        k: 6 for k in ("collision", "warp", "gap", "teleport", "session_change")
    }
    log = read_log(tmp_path / "fleet.mcap")
    assert len({p["entity"] for _, p in log["/ship/state"]}) == 40
    again = simulate_disturbed_fleet(None, seed=1)
    assert again.to_dict() == truth.to_dict()
    other = simulate_disturbed_fleet(None, seed=2)
    assert other.to_dict() != truth.to_dict()
    clean = simulate_disturbed_fleet(None, fraction_disturbed=0.0)
    assert all(e.events == () for e in clean.entities.values())
    with pytest.raises(ConfigError, match="fraction_disturbed"):
        simulate_disturbed_fleet(None, fraction_disturbed=1.5)
