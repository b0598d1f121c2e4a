"""Cross-validation from the CLI: ``ident fit TRAIN --validate TEST`` (MATLAB's compare)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ident.cli import main
from ident.pipeline import identify_table, predict_table
from ident.read import read_log
from ident.simulate import simulate

COLS = ["--time-col", "Time", "--input-col", "H1", "--output-col", "T1"]


def _matlab_fit(y, yhat) -> float:
    y, yhat = np.asarray(y, dtype=float), np.asarray(yhat, dtype=float)
    return 100.0 * (1.0 - np.linalg.norm(y - yhat) / np.linalg.norm(y - y.mean(axis=0)))


def test_tclab_model_predicts_the_validation_run_from_the_cli(data_dir, capsys):
    train, test = data_dir / "tclab/initial_models.csv", data_dir / "tclab/validation.csv"
    # the same prediction through the API, fit % computed here
    (e,) = identify_table(train, time="Time", input="H1", output="T1").entities
    pred = predict_table(e, test, time="Time", input="H1", output="T1")
    expected = _matlab_fit(pred["y"], pred["yhat"])
    assert expected == pytest.approx(95.4, abs=0.1)  # notebooks/04_real_data reports 95.4 %

    assert main(["fit", str(train), *COLS, "--validate", str(test), "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (v,) = out["validation"]
    assert v["path"] == str(test) and v["trained_on"] == str(train) and v["entity"] == "T1"
    assert v["n_samples"] == 600
    assert v["fit_percent"] == pytest.approx(expected, abs=1e-9)
    assert out["files"][0]["entities"][0]["entity"] == "T1"  # the fit itself is unchanged

    assert main(["fit", str(train), *COLS, "--validate", str(test)]) == 0
    text = capsys.readouterr().out
    assert f"entity T1: fit {expected:.2f} % over 600 samples" in text


def test_without_validate_the_json_has_no_validation_entry(data_dir, capsys):
    train = data_dir / "tclab/initial_models.csv"
    assert main(["fit", str(train), *COLS, "--format", "json"]) == 0
    assert "validation" not in json.loads(capsys.readouterr().out)


def test_log_model_predicts_a_noisy_flight_per_entity(logs_dir, tmp_path, capsys):
    """Trained on the noise-free Rifter log, validated on a noisy flight of the same ship.

    The trained model is the truth (to float precision), so its fit % on the noisy
    flight is that of the noise-free velocities themselves: 100 (1 - ||v - v_true|| /
    ||v - mean v||) over the samples after the first command. Only the initial state
    comes from the noisy data (estimated, as compare does), which moves the number by
    far less than the tolerance.
    """
    sigma = 20.0
    noisy, clean = tmp_path / "noisy.mcap", tmp_path / "clean.mcap"
    simulate(noisy, "Rifter", noise_v=sigma, seed=7)
    simulate(clean, "Rifter", noise_v=0.0, seed=7)
    # a second, untrained ship in the validation log is reported, not dropped
    simulate(tmp_path / "two.mcap", ["Rifter", "Merlin"], noise_v=sigma, seed=7)

    states = {p.stem: read_log(p).entities["rifter-1"].states for p in (noisy, clean)}
    t = states["noisy"]["t_s"].to_numpy()
    assert np.array_equal(t, states["clean"]["t_s"].to_numpy())
    cmd_t0 = float(read_log(noisy).entities["rifter-1"].commands["t_s"].iloc[0])
    after = t > cmd_t0
    v = states["noisy"][["vx", "vy", "vz"]].to_numpy()[after]
    v_true = states["clean"][["vx", "vy", "vz"]].to_numpy()[after]
    expected = _matlab_fit(v, v_true)
    assert 80.0 < expected < 99.0  # the noise is visible

    train = logs_dir / "rifter_ab.mcap"
    args = ["fit", str(train), "--validate", str(noisy), "--validate", str(tmp_path / "two.mcap")]
    assert main([*args, "--format", "json"]) == 0
    val = json.loads(capsys.readouterr().out)["validation"]
    assert [(v["path"], v["entity"]) for v in val] == [
        (str(noisy), "rifter-1"),
        (str(tmp_path / "two.mcap"), "rifter-1"),
        (str(tmp_path / "two.mcap"), "merlin-1"),
    ]
    assert val[0]["fit_percent"] == pytest.approx(expected, abs=0.15)
    assert val[0]["n_samples"] == int(after.sum())
    assert val[0]["trained_on"] == str(train)
    assert val[2]["fit_percent"] is None and val[2]["note"] == "not in the training data"


def test_a_wrong_model_predicts_worse_and_a_missing_configuration_is_named(
    logs_dir, tmp_path, capsys
):
    # trained on the Euler server (tau biased to 1.7466 s), validated on the exact one
    exact = logs_dir / "rifter_ab.mcap"
    assert main(["fit", str(logs_dir / "euler_server.mcap"), "--validate", str(exact)]) == 0
    text = capsys.readouterr().out
    line = next(s for s in text.splitlines() if "entity rifter-1: fit" in s)
    fp = float(line.split("fit ")[1].split(" %")[0])
    assert 80.0 < fp < 99.0
    # a flight with the microwarpdrive cannot predict the afterburner's configuration
    mwd = tmp_path / "mwd.mcap"
    simulate(mwd, "Rifter", module_kind="microwarpdrive")
    assert main(["fit", str(mwd), "--validate", str(exact), "--format", "json"]) == 0
    (v,) = json.loads(capsys.readouterr().out)["validation"]
    assert v["fit_percent"] is None
    assert v["note"] == "configuration 1MN Afterburner II is not in the training data"


def test_a_bad_validation_file_is_exit_2_and_nothing_is_written(data_dir, tmp_path, capsys):
    out = tmp_path / "fit.json"
    bad = tmp_path / "bad.csv"
    bad.write_text("Time,H1\n0,1\n1,2\n")
    code = main(
        ["fit", str(data_dir / "tclab/initial_models.csv"), *COLS, "--validate", str(bad),
         "-o", str(out)]
    )  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and "T1" in err
    assert not out.exists()
