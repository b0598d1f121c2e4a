"""The identification pipeline end to end: simulated logs with known truth, real data."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ident import ships
from ident.cli import main
from ident.errors import InsufficientDataError, TopicNotFoundError
from ident.pipeline import identify, identify_table, predict_table
from ident.simulate import simulate


def fitted(result, entity):
    (e,) = [e for _, e in result.entities() if e.entity == entity]
    return e


def truth_entity(truth_json, entity):
    return next(e for e in truth_json["entities"] if e["entity"] == entity)


def assert_recovers(entity_result, truth, *, rel_param=1e-6, rel_mass=1e-4):
    by_modules = {c.modules: c for c in entity_result.configurations}
    assert set(by_modules) == set(truth.configurations)
    for modules, (tau, vmax) in truth.configurations.items():
        c = by_modules[modules]
        assert c.tau_s.value == pytest.approx(tau, rel=rel_param), modules
        assert c.vmax_mps.value == pytest.approx(vmax, rel=rel_param), modules
    assert entity_result.mass_kg.value == pytest.approx(truth.mass_kg, rel=rel_mass)
    assert entity_result.inertia_modifier.value == pytest.approx(
        truth.inertia_modifier, rel=rel_mass
    )
    assert entity_result.mass_kg_from_speed.value == pytest.approx(truth.mass_kg, rel=rel_mass)


def test_noise_free_tick_trace_with_mid_tick_commands_and_a_module(tmp_path):
    path = tmp_path / "rifter.mcap"
    truth = simulate(path, "Rifter")
    result = identify(path)
    e = fitted(result, "rifter-1")
    assert e.timing == "tick" and e.tick_s == 1.0
    assert_recovers(e, truth["rifter-1"])
    statuses = {s.status for s in e.segments}
    assert statuses <= {"ok", "no_command"}


def test_noise_free_orbit_with_per_tick_commands(logs_dir):
    truth = json.loads((logs_dir / "orbit.truth.json").read_text())
    e = fitted(identify(logs_dir / "orbit.mcap"), "rifter-1")
    t = truth_entity(truth, "rifter-1")
    assert sum(s.mode == "orbit" for s in e.segments) > 20
    by = {c.modules: c for c in e.configurations}
    for cfg in t["configurations"]:
        c = by[tuple(cfg["modules"])]
        assert c.tau_s.value == pytest.approx(cfg["tau_s"], rel=1e-6)
        assert c.vmax_mps.value == pytest.approx(cfg["vmax_mps"], rel=1e-6)
    assert e.mass_kg.value == pytest.approx(t["mass_kg"], rel=1e-4)


def test_microwarpdrive_and_other_size_classes(tmp_path):
    path = tmp_path / "fleet.mcap"
    truth = simulate(path, ["Thorax", "Megathron"], module_kind="microwarpdrive")
    result = identify(path)
    for name in ("thorax-1", "megathron-1"):
        assert_recovers(fitted(result, name), truth[name])


def test_seed_fleet_reproduces_the_seed_table(logs_dir):
    result = identify(logs_dir / "seed_fleet.mcap")
    flagged = {s.name for s in ships.SEED_FLEET if s.flags}
    assert flagged == {"Harbinger", "Incursus", "Armageddon"}
    checked = 0
    for ship in ships.SEED_FLEET:
        e = fitted(result, f"{ship.name.lower()}-1")
        hull = next(c for c in e.configurations if c.modules == ())
        assert hull.vmax_mps.value == pytest.approx(ship.max_velocity_mps, rel=1e-6)
        assert hull.tau_s.value == pytest.approx(ship.tau_s, rel=1e-6)
        if ship.name in flagged:
            continue
        # the printed values agree with the fit to the printed precision
        printed_tau = ship.printed["tau_s"]
        printed_acc = ship.printed["max_accel_mps2"]
        assert hull.tau_s.value == pytest.approx(printed_tau, abs=0.011)
        assert hull.max_accel_mps2.value == pytest.approx(printed_acc, rel=0.012)
        checked += 1
    assert checked == 17


def test_noisy_trace_errors_cover_the_truth(tmp_path):
    """A small version of benchmarks/fit_calibration.py (which runs 400 realisations)."""
    hits_tau = hits_vmax = 0
    n = 40
    for seed in range(n):
        path = tmp_path / f"noisy{seed}.mcap"
        truth = simulate(path, "Rifter", noise_v=5.0, seed=seed, states="velocity")
        e = fitted(identify(path), "rifter-1")
        tau, vmax = truth["rifter-1"].configurations[()]
        hull = next(c for c in e.configurations if c.modules == ())
        hits_tau += abs(hull.tau_s.value - tau) <= 1.96 * hull.tau_s.stderr
        hits_vmax += abs(hull.vmax_mps.value - vmax) <= 1.96 * hull.vmax_mps.stderr
    # 95 % coverage: with 40 runs, fewer than 34 hits has probability < 1 %
    assert hits_tau >= 34 and hits_vmax >= 34


def test_position_only_client_trace(logs_dir):
    truth = json.loads((logs_dir / "client_10hz_position_noisy.truth.json").read_text())
    t = truth_entity(truth, "rifter-1")
    e = fitted(identify(logs_dir / "client_10hz_position_noisy.mcap"), "rifter-1")
    assert e.measured == "position"
    hull = next(c for c in e.configurations if c.modules == ())
    true_tau = next(c["tau_s"] for c in t["configurations"] if c["modules"] == [])
    assert hull.tau_s.value == pytest.approx(true_tau, rel=0.05)
    assert abs(hull.tau_s.value - true_tau) < 4 * hull.tau_s.stderr


def test_shuttle_tau_is_only_bounded(tmp_path):
    plan = {
        "entities": [
            {
                "entity": "shuttle-1",
                "mass_kg": 1600000.0,
                "inertia_modifier": 0.0375,
                "max_velocity_mps": 600.0,
                "type_name": "Shuttle",
                "actions": [
                    {"t": 2.4, "do": "command", "direction": [1, 0, 0], "fraction": 1.0},
                    {"t": 10.5, "do": "stop"},
                    {"t": 20.0, "do": "command", "direction": [0, 1, 0], "fraction": 0.5},
                ],
                "duration_s": 30,
            }
        ]
    }
    path = tmp_path / "shuttle.mcap"
    simulate(path, plan=__import__("ident.simulate").simulate.parse_plan(plan))
    e = fitted(identify(path), "shuttle-1")
    (c,) = e.configurations
    assert c.tau_s.value is None
    assert 0.06 <= c.tau_s.upper_bound < 0.2
    assert c.vmax_mps.value == pytest.approx(600.0, rel=1e-6)
    assert any("far below" in n for n in e.notes)
    d = e.to_dict()["configurations"][0]["tau_s"]
    assert d["value"] is None and d["upper_bound"] == pytest.approx(c.tau_s.upper_bound)
    # the declared mass gives no inertia from an unbounded tau
    assert e.inertia_modifier is None


TCLAB = "tclab/initial_models.csv"


def test_tclab_fopdt_matches_the_published_fit(data_dir):
    result = identify_table(data_dir / TCLAB, time="Time", input="H1", output="T1")
    (e,) = result.entities
    (c,) = e.configurations
    assert c.gain.value == pytest.approx(0.920, rel=0.03)
    assert c.tau_s.value == pytest.approx(175.18, rel=0.05)
    assert abs(c.dead_time_s.value - 15.62) < 2.0


def test_tclab_model_predicts_the_validation_run(data_dir):
    (e,) = identify_table(data_dir / TCLAB, time="Time", input="H1", output="T1").entities
    pred = predict_table(e, data_dir / "tclab/validation.csv", time="Time", input="H1", output="T1")
    y, yhat = pred["y"].to_numpy(), pred["yhat"].to_numpy()
    fp = 100.0 * (1.0 - np.linalg.norm(y - yhat) / np.linalg.norm(y - y.mean()))
    assert len(pred) == 600
    assert 90.0 < fp < 100.0


def test_free_refit_of_the_validation_run(data_dir):
    (e,) = identify_table(
        data_dir / "tclab/validation.csv", time="Time", input="H1", output="T1"
    ).entities
    (c,) = e.configurations
    assert c.gain.value == pytest.approx(0.89, abs=0.02)
    assert c.tau_s.value == pytest.approx(162.0, rel=0.03)
    assert c.dead_time_s.value == pytest.approx(14.6, abs=1.0)


def test_every_segment_has_a_status_and_bad_samples_do_not_stop_the_rest(tmp_path):
    from ident.write import LogWriter

    path = tmp_path / "bad.mcap"
    tau, vmax = 2.0, 300.0
    with LogWriter(path) as log:
        log.command(0, "s", direction=(1, 0, 0), speed_fraction=1.0)
        log.command(20_000_000_000, "s", direction=(0, 0, 0), speed_fraction=0.0)
        for n in range(41):
            t = float(n)
            v = vmax * (1 - math.exp(-t / tau)) if t <= 20 else None
            if v is None:
                v20 = vmax * (1 - math.exp(-20 / tau))
                v = v20 * math.exp(-(t - 20) / tau)
            vel = (v, 0.0, 0.0) if n != 7 else (float("nan"), 0.0, 0.0)
            log.state(n * 1_000_000_000, "s", velocity=vel)
    e = fitted(identify(path), "s")
    statuses = [s.status for s in e.segments]
    assert statuses == ["bad_samples", "ok"]
    assert "1 invalid sample(s) excluded" in e.segments[0].detail
    assert any("sample 7" in n for n in e.notes)
    (c,) = e.configurations
    assert c.tau_s.value == pytest.approx(tau, rel=1e-6)


def test_json_output_has_the_documented_shape(tmp_path, capsys):
    path = tmp_path / "r.mcap"
    simulate(path, "Rifter")
    assert main(["fit", str(path), "--format", "json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (f,) = doc["files"]
    assert f["path"] == str(path)
    (e,) = f["entities"]
    assert e["entity"] == "rifter-1"
    cfg = e["configurations"]
    assert cfg[0]["modules"] == [] and cfg[1]["modules"] == ["1MN Afterburner II"]
    for key in ("tau_s", "vmax_mps"):
        assert set(cfg[0][key]) == {"value", "stderr"}
    assert {"n_segments", "n_samples"} <= set(cfg[0])
    for key in ("inertia_modifier", "mass_kg", "mass_kg_from_speed", "dead_time_s"):
        assert set(e[key]) >= {"value"}
    assert isinstance(e["notes"], list)
    seg = e["segments"][1]
    assert {"t_start_s", "t_end_s", "modules", "n_samples", "rms_residual", "status"} <= set(seg)
    assert sum(s["n_samples"] for s in e["segments"]) == sum(c["n_samples"] for c in cfg) + 2


def test_fit_writes_output_file_only_when_complete(tmp_path):
    path = tmp_path / "r.mcap"
    simulate(path, "Rifter")
    out = tmp_path / "fit.json"
    assert main(["fit", str(path), "--format", "json", "-o", str(out)]) == 0
    assert json.loads(out.read_text())["files"][0]["entities"][0]["entity"] == "rifter-1"
    assert not list(tmp_path.glob("*.partial"))


def test_to_frame_has_one_row_per_configuration(logs_dir):
    df = identify(logs_dir / "rifter_ab.mcap").to_frame()
    assert len(df) == 2
    assert df["tau_s"].iloc[0] == pytest.approx(2.29405, rel=1e-5)


def test_missing_state_topic_is_bad_input(data_dir, capsys):
    path = data_dir / "ros2" / "cmd_vel_only.mcap"
    with pytest.raises(TopicNotFoundError, match="/ship/state"):
        identify(path)
    assert main(["fit", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/ship/state" in err and str(path) in err


def test_table_without_excitation_is_bad_input(tmp_path):
    p = tmp_path / "flat.csv"
    p.write_text("t,u,y\n" + "".join(f"{i},1,{20 + 0.01 * i}\n" for i in range(20)))
    with pytest.raises(InsufficientDataError, match="never changes"):
        identify_table(p, time="t", input="u", output="y")
    assert main(["fit", str(p), "--time-col", "t", "--input-col", "u", "--output-col", "y"]) == 2


def test_unknown_entity_is_bad_input(logs_dir, capsys):
    assert main(["fit", str(logs_dir / "rifter_ab.mcap"), "--entity", "nope"]) == 2
    assert "no entity 'nope'" in capsys.readouterr().err


def test_summary_reads_well(logs_dir):
    text = identify(logs_dir / "rifter_ab.mcap").summary()
    assert "tau [s]" in text and "1MN Afterburner II" in text
    assert "[1]" in text
    # summary() is a str that also renders as HTML; printing is the same text
    assert isinstance(text, str) and "<table>" in text._repr_html_()
    assert str(text) == str(identify(logs_dir / "rifter_ab.mcap"))


def test_without_a_command_topic_steps_are_found_in_the_data(tmp_path):
    """An observed ship: no /ship/command, so segments come from the smoothed speed."""
    from ident.pipeline import identify_entity
    from ident.read import read_log
    from ident.simulate import parse_plan

    actions = [
        {"t": 1.3, "do": "command", "direction": [1, 0, 0], "fraction": 1.0},
        {"t": 25, "do": "stop"},
        {"t": 50.4, "do": "command", "direction": [0, 1, 0], "fraction": 0.5},
        {"t": 75.6, "do": "stop"},
    ]
    plan = parse_plan({"entities": [{"entity": "r", "ship": "Rifter", "actions": actions}]})
    path = tmp_path / "observed.mcap"
    simulate(path, plan=plan, noise_v=3.0, seed=2, states="velocity", rate_hz=10.0)
    e = read_log(path).entities["r"]
    r = identify_entity("r", e.states, e.commands.iloc[:0], e.modules.iloc[:0], {})
    assert r.timing == "blind"
    starts = [s.t_start_s for s in r.segments]
    assert len(starts) == 5
    np.testing.assert_allclose(starts[1:], [2.0, 25.0, 51.0, 76.0], atol=0.15)
    (c,) = r.configurations
    assert c.tau_s.value == pytest.approx(2.294, rel=0.05)
    assert c.vmax_mps.value == pytest.approx(441.0, rel=0.02)
    assert any("no /ship/command topic" in n for n in r.notes)


def test_unusable_options_are_config_errors_and_wrong_types_type_errors(logs_dir):
    from ident.errors import ConfigError

    log = logs_dir / "rifter_ab.mcap"
    with pytest.raises(ConfigError, match="timing must be one of .* got 'ticks'"):
        identify(log, timing="ticks")
    with pytest.raises(ConfigError, match="tick_s must be a finite number > 0, got -1"):
        identify(log, tick_s=-1)
    with pytest.raises(TypeError, match="paths"):
        identify(42)


def test_one_policy_for_an_entity_that_cannot_be_fitted(tmp_path):
    """An unfittable entity is an entry 'not fitted' beside fitted ones, whatever the
    number of entities; a file where no entity can be fitted is bad input."""
    from ident.write import LogWriter

    def write(path, entities):
        with LogWriter(path) as log:
            for name, n in entities:
                log.command(0, name, direction=(1, 0, 0), speed_fraction=1.0)
                for k in range(n):
                    v = 300 * (1 - math.exp(-k / 2.0))
                    log.state(k * 1_000_000_000, name, velocity=(v, 0, 0))

    write(tmp_path / "one_bad.mcap", [("bad", 2)])
    with pytest.raises(InsufficientDataError, match="one_bad.mcap: entity 'bad': 2 usable"):
        identify(tmp_path / "one_bad.mcap")
    write(tmp_path / "two_bad.mcap", [("bad", 2), ("worse", 1)])
    with pytest.raises(InsufficientDataError, match=r"entity 'bad'.*\(and 1 more entities\)"):
        identify(tmp_path / "two_bad.mcap")
    write(tmp_path / "mixed.mcap", [("bad", 2), ("good", 30)])
    r = identify(tmp_path / "mixed.mcap")
    by = {e.entity: e for _, e in r.entities()}
    assert by["bad"].notes == (
        "not fitted: entity 'bad': 2 usable sample(s); at least 3 are needed",
    )
    assert by["good"].hull.tau_s.value == pytest.approx(2.0, rel=1e-6)
    with pytest.raises(InsufficientDataError, match="entity 'bad'"):
        identify(tmp_path / "mixed.mcap", entity="bad")
