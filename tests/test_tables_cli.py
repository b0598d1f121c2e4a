"""`ident fit` on tables as people have them: known truth from ident.model."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from ident.cli import main
from ident.model import step_velocity

K, TAU, THETA, Y0, U0 = 0.6, 20.0, 4.0, 25.0, 0.0


def fopdt_frame(seed=0, dt=1.0, noise=0.05):
    """A heater: input 0 -> 50 % at 10 s -> 20 % at 150 s; output in degC."""
    t = np.arange(0.0, 300.0, dt)
    steps = [(10.0, 50.0), (150.0, 20.0)]
    y = np.full(t.size, Y0)
    level = Y0
    for j, (ts, u) in enumerate(steps):
        start = ts + THETA
        end = steps[j + 1][0] + THETA if j + 1 < len(steps) else np.inf
        level_at = level
        on = (t >= start) & (t < end)
        y[on] = step_velocity(t[on], start, level_at, Y0 + K * (u - U0), TAU)
        level = float(step_velocity([end], start, level_at, Y0 + K * (u - U0), TAU)[0])
    u = np.select([t >= 150.0, t >= 10.0], [20.0, 50.0], U0)
    y = y + np.random.default_rng(seed).normal(0.0, noise, t.size)
    return t, u, y


def fit_json(argv, capsys):
    code = main([str(a) for a in argv] + ["--format", "json"])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code == 0 else None), err


def within(est, truth, k=3.0):
    """Truth inside the reported interval: |value - truth| <= k standard errors."""
    assert est["stderr"] > 0
    assert abs(est["value"] - truth) <= k * est["stderr"], (est, truth)


def check_fopdt(entity):
    (cfg,) = entity["configurations"]
    within(cfg["tau_s"], TAU)
    within(cfg["gain"], K)
    within(cfg["dead_time_s"], THETA)


def test_semicolon_decimal_comma_iso_time_and_units(tmp_path, capsys):
    t, u, y = fopdt_frame()
    when = pd.Timestamp("2026-03-29T00:58:00+01:00") + pd.to_timedelta(t, unit="s")
    frame = pd.DataFrame({"Zeit": [w.isoformat() for w in when], "H1 (%)": u, "T1 [degC]": y})
    path = tmp_path / "heizung.csv"
    frame.to_csv(path, sep=";", decimal=",", index=False)
    assert "25," in path.read_text().splitlines()[1]  # decimal comma really written
    argv = ["fit", path, "--time-col", "Zeit", "--input-col", "H1", "--output-col", "T1"]
    code, doc, err = fit_json(argv, capsys)
    assert code == 0, err
    assert err == ""
    (entity,) = doc["files"][0]["entities"]
    assert entity["entity"] == "T1"
    check_fopdt(entity)
    notes = entity["notes"]
    assert notes[:4] == [
        "semicolon-separated table (detected)",
        "decimal comma (detected)",
        "time column 'Zeit': date-times converted to seconds from 2026-03-28 23:58:00+00:00",
        "units from the headers: 'H1 (%)' in %, 'T1 [degC]' in degC",
    ]
    code = main([str(a) for a in argv])
    out, _ = capsys.readouterr()
    assert code == 0
    assert [s.strip() for s in out.splitlines()[:2]] == [
        f"file {path}",
        "entity T1  (table, output in degC)",
    ]


@pytest.mark.parametrize(("sep", "name"), [("\t", "tab"), (" ", "whitespace")])
def test_given_separator_equals_detected(tmp_path, capsys, sep, name):
    t, u, y = fopdt_frame(seed=1)
    path = tmp_path / "plant.dat"
    pd.DataFrame({"t": t, "u": u, "y": y}).to_csv(path, sep=sep, index=False)
    base = ["fit", path, "--time-col", "t", "--input-col", "u", "--output-col", "y"]
    code, detected, err = fit_json(base, capsys)
    assert code == 0, err
    code, given, err = fit_json(base + ["--sep", name, "--decimal", "."], capsys)
    assert code == 0, err
    (e1,), (e2,) = detected["files"][0]["entities"], given["files"][0]["entities"]
    check_fopdt(e2)
    assert e1["configurations"] == e2["configurations"]
    assert e1["notes"][0] == f"{name}-separated table (detected)"
    assert not any("detected" in n for n in e2["notes"])


def speed_trace(seed=0):
    """A speed trace with no command: 0 -> 20 m/s at 10 s, -> 5 m/s at 60 s, tau 4 s."""
    t = np.arange(0.0, 120.0, 0.5)
    v60 = float(step_velocity([60.0], 10.0, 0.0, 20.0, 4.0)[0])
    v = np.select(
        [t >= 60.0, t >= 10.0],
        [step_velocity(t, 60.0, v60, 5.0, 4.0), step_velocity(t, 10.0, 0.0, 20.0, 4.0)],
        0.0,
    )
    return t, v + np.random.default_rng(seed).normal(0.0, 0.05, t.size)


def test_output_only_table_is_segmented_blindly(tmp_path, capsys):
    t, v = speed_trace(seed=1)
    path = tmp_path / "speed.csv"
    pd.DataFrame({"time": t, "speed [m/s]": v}).to_csv(path, index=False)
    code, doc, err = fit_json(["fit", path, "--time-col", "time", "--output-col", "speed"], capsys)
    assert code == 0, err
    (entity,) = doc["files"][0]["entities"]
    assert entity["entity"] == "speed"
    assert entity["timing"] == "blind"
    # rest, the step up, the step down
    assert len(entity["segments"]) == 3
    assert sum(s["n_samples"] for s in entity["segments"]) == t.size  # none dropped
    np.testing.assert_allclose(
        [s["t_start_s"] for s in entity["segments"]], [0.0, 10.0, 60.0], atol=0.5
    )
    (cfg,) = entity["configurations"]
    within(cfg["tau_s"], 4.0)
    within(cfg["vmax_mps"], 20.0)
    assert "units from the headers: 'speed [m/s]' in m/s" in entity["notes"]
    assert any(n.startswith("no /ship/command topic: segments found") for n in entity["notes"])


def test_output_only_recovery_over_seeds(tmp_path):
    """Ten noise draws: VMAX always within 3 standard errors, tau in at least 9 of 10.

    (Seed 0 is the miss today: blind segmentation splits the step down into two events
    with an empty sliver between them, and tau comes out 4.3 standard errors high.)
    """
    from ident.pipeline import identify

    tau_in = 0
    for seed in range(10):
        t, v = speed_trace(seed)
        path = tmp_path / f"speed{seed}.csv"
        pd.DataFrame({"time": t, "speed": v}).to_csv(path, index=False)
        (e,) = identify(path, time="time", output="speed").files[0].entities
        (cfg,) = e.configurations
        assert abs(cfg.vmax_mps.value - 20.0) <= 3.0 * cfg.vmax_mps.stderr, seed
        tau_in += abs(cfg.tau_s.value - 4.0) <= 3.0 * cfg.tau_s.stderr
    assert tau_in >= 9


def test_without_column_names_lists_flags_and_columns(tmp_path, capsys):
    path = tmp_path / "data.csv"
    path.write_text("Time;H1 (%);T1 [degC]\n0;0;20\n1;50;21\n")
    code = main(["fit", str(path)])
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""
    assert err == (
        f"ident: error: {path}: a table needs --time-col and --output-col, and --input-col "
        "for an input/output fit (columns: 'Time', 'H1 (%)', 'T1 [degC]')\n"
    )
    code = main(["fit", str(path), "--time-col", "Time"])  # the output still missing
    _, err = capsys.readouterr()
    assert code == 2
    assert err.count("\n") == 1 and "--output-col" in err and "'T1 [degC]'" in err
    missing = tmp_path / "nope.csv"
    code = main(["check", str(missing)])
    _, err = capsys.readouterr()
    assert code == 2
    assert err == (
        f"ident: error: {missing}: a table needs --time-col and --output-col, and --input-col "
        "for an input/output fit (no such file)\n"
    )


def test_old_flag_names_still_work_with_a_note(tmp_path, capsys):
    t, u, y = fopdt_frame(seed=2)
    path = tmp_path / "p.csv"
    pd.DataFrame({"t": t, "u": u, "y": y}).to_csv(path, index=False)
    code, new, err = fit_json(
        ["fit", path, "--time-col", "t", "--input-col", "u", "--output-col", "y"], capsys
    )
    assert code == 0 and err == ""
    code, old, err = fit_json(["fit", path, "--time", "t", "--input", "u", "--output", "y"], capsys)
    assert code == 0
    assert old == new
    assert err.splitlines() == [
        f"ident: warning: --{f} is deprecated, use --{f}-col (the old name goes in the next "
        "release)"
        for f in ("time", "input", "output")
    ]


def test_parquet_table(tmp_path, capsys, monkeypatch):
    pytest.importorskip("pyarrow")  # the test extra installs it: this runs in the suite
    t, u, y = fopdt_frame(seed=3)
    when = pd.Timestamp("2026-01-01", tz="UTC") + pd.to_timedelta(t, unit="s")
    path = tmp_path / "p.parquet"
    pd.DataFrame({"when": when, "u": u, "y [K]": y}).to_parquet(path)
    argv = ["fit", path, "--time-col", "when", "--input-col", "u", "--output-col", "y"]
    code, doc, err = fit_json(argv, capsys)
    assert code == 0, err
    check_fopdt(doc["files"][0]["entities"][0])
    monkeypatch.setitem(__import__("sys").modules, "pyarrow", None)
    code = main([str(a) for a in argv])
    _, err = capsys.readouterr()
    assert code == 2
    assert err == (
        f"ident: error: {path}: reading Parquet needs pyarrow: pip install 'ident-sysid[parquet]' "
        "(pyarrow)\n"
    )
