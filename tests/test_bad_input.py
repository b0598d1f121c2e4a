"""Bad input through the CLI (docs/exit-codes.md): exit 2, one line naming the file
and the problem, no traceback, nothing half-written; data faults reported, never dropped."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from ident.cli import main
from ident.simulate import simulate
from ident.write import LogWriter


@pytest.fixture()
def good_log(tmp_path):
    path = tmp_path / "good.mcap"
    with LogWriter(path, chunk_size=8192) as log:
        simulate(log, ["Rifter", "Merlin"], noise_v=1.0, seed=3, states="velocity")
    return path


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(err, *needles):
    assert err.count("\n") == 1, err
    assert err.startswith("ident: error: ")
    assert "Traceback" not in err
    for n in needles:
        assert str(n) in err, (n, err)


def test_cut_log_warns_and_strict_fails(tmp_path, good_log, capsys):
    data = good_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    code, out, err = run(["fit", cut, "--format", "json"], capsys)
    assert code == 0
    assert "ident: warning:" in err and "cut.mcap" in err and "bytes" in err
    assert json.loads(out)["files"][0]["entities"]
    code, out, err = run(["fit", cut, "--strict"], capsys)
    assert code == 2 and out == ""
    one_line_error(err, cut)


def test_corrupt_chunk_is_an_error_unless_skipped(tmp_path, good_log, capsys):
    with open(good_log, "rb") as fh:
        chunks = list(make_reader(fh).get_summary().chunk_indexes)
    chunk = chunks[1]
    data = bytearray(good_log.read_bytes())
    mid = chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size // 2
    data[mid : mid + 4] = bytes(b ^ 0xFF for b in data[mid : mid + 4])
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    out_file = tmp_path / "fit.json"
    code, out, err = run(["fit", bad, "-o", out_file], capsys)
    assert code == 2
    one_line_error(err, bad, f"offset {chunk.chunk_start_offset}", "/ship/state")
    assert not out_file.exists() and not list(tmp_path.glob("*.partial"))
    code, out, err = run(["fit", bad, "--skip-corrupt", "--format", "json"], capsys)
    assert code == 0
    assert "skipped corrupt chunk" in err


def test_schema_mismatch_names_file_topic_and_message(tmp_path, capsys):
    path = tmp_path / "schema.mcap"
    with LogWriter(path) as log:
        log.command(0, "a", direction=(1, 0, 0), speed_fraction=1.0)
        log.write("/ship/state", 1_000_000_000, {"entity": "a", "velocity": [1.0, 2.0]})
    code, _, err = run(["fit", path], capsys)
    assert code == 2
    one_line_error(err, path, "/ship/state")


def test_missing_entity_and_topic(tmp_path, good_log, capsys):
    code, _, err = run(["fit", good_log, "--entity", "thorax-9"], capsys)
    assert code == 2
    one_line_error(err, good_log, "thorax-9", "rifter-1")
    only_cmd = tmp_path / "cmd.mcap"
    with LogWriter(only_cmd) as log:
        log.command(0, "a", direction=(1, 0, 0), speed_fraction=1.0)
    code, _, err = run(["check", only_cmd], capsys)
    assert code == 2
    one_line_error(err, only_cmd, "/ship/state")


def test_table_faults(tmp_path, capsys):
    missing = tmp_path / "nope.csv"
    code, _, err = run(
        ["fit", missing, "--time-col", "t", "--input-col", "u", "--output-col", "y"], capsys
    )
    assert code == 2
    one_line_error(err, missing)
    cols = tmp_path / "cols.csv"
    cols.write_text("t,u,temp\n0,0,1\n1,1,2\n")
    code, _, err = run(
        ["fit", cols, "--time-col", "t", "--input-col", "u", "--output-col", "y"], capsys
    )
    assert code == 2
    one_line_error(err, cols, "'y'", "temp")
    code, _, err = run(["fit", cols, "--time-col", "t"], capsys)
    assert code == 2
    one_line_error(err, cols, "--input")


def write_trace(path, times, velocities):
    with LogWriter(path) as log:
        log.command(0, "s", direction=(1, 0, 0), speed_fraction=1.0)
        log.command(20_000_000_000, "s", direction=(0, 0, 0), speed_fraction=0.0)
        for t, v in zip(times, velocities, strict=True):
            log.state(int(round(t * 1e9)), "s", velocity=(v, 0.0, 0.0))


def test_data_faults_are_reported_and_the_rest_is_fitted(tmp_path, capsys):
    import math

    tau, vmax = 2.0, 300.0

    def v(t):
        if t <= 20:
            return vmax * (1 - math.exp(-t / tau))
        return vmax * (1 - math.exp(-20 / tau)) * math.exp(-(t - 20) / tau)

    times = [float(n) for n in range(41)]
    vel = [v(t) for t in times]
    # a duplicate timestamp (with a different value) and an infinite sample
    times.insert(11, 10.0)
    vel.insert(11, 999.0)
    vel[30] = float("inf")
    path = tmp_path / "faults.mcap"
    write_trace(path, times, vel)
    code, out, err = run(["fit", path, "--format", "json"], capsys)
    assert code == 0, err
    (e,) = json.loads(out)["files"][0]["entities"]
    notes = " ".join(e["notes"])
    assert "duplicate timestamps excluded (sample 11" in notes
    assert "NaN or infinite values excluded (sample 30" in notes
    assert e["configurations"][0]["tau_s"]["value"] == pytest.approx(tau, rel=1e-6)
    assert [s["status"] for s in e["segments"]] == ["bad_samples", "bad_samples"]


def test_a_segment_without_excitation_is_reported(tmp_path, capsys):
    path = tmp_path / "hold.mcap"
    with LogWriter(path) as log:
        log.command(0, "s", direction=(1, 0, 0), speed_fraction=1.0)
        log.command(30_000_000_000, "s", direction=(1, 0, 0), speed_fraction=1.0)  # same again
        for n in range(60):
            import math

            log.state(n * 1_000_000_000, "s", velocity=(300 * (1 - math.exp(-n / 2.0)), 0, 0))
    code, out, err = run(["fit", path, "--format", "json"], capsys)
    assert code == 0, err
    (e,) = json.loads(out)["files"][0]["entities"]
    assert [s["status"] for s in e["segments"]] == ["ok", "no_excitation"]
    assert e["configurations"][0]["tau_s"]["value"] == pytest.approx(2.0, rel=1e-6)


def test_too_few_samples(tmp_path, capsys):
    path = tmp_path / "short.mcap"
    with LogWriter(path) as log:
        log.command(0, "s", direction=(1, 0, 0), speed_fraction=1.0)
        log.state(0, "s", velocity=(0, 0, 0))
        log.state(1_000_000_000, "s", velocity=(100, 0, 0))
    code, _, err = run(["fit", path], capsys)
    assert code == 2
    one_line_error(err, path, "'s'", "sample")


def test_commands_at_the_same_instant_are_ambiguous_and_reported(tmp_path, capsys):
    import math

    path = tmp_path / "same_time.mcap"
    with LogWriter(path) as log:
        log.command(0, "s", direction=(1, 0, 0), speed_fraction=1.0)
        log.command(30_000_000_000, "s", direction=(0, 0, 0), speed_fraction=0.0)
        log.command(30_000_000_000, "s", direction=(0, 1, 1), speed_fraction=1.0)
        for n in range(60):
            v = 300 * (1 - math.exp(-n / 2.0)) if n <= 30 else 50.0 * (n % 3)
            log.state(n * 1_000_000_000, "s", velocity=(v, 0, 0))
    code, out, err = run(["fit", path, "--format", "json"], capsys)
    assert code == 0, err
    (e,) = json.loads(out)["files"][0]["entities"]
    assert any("same time with different content (t=30 s)" in n for n in e["notes"])
    assert [s["status"] for s in e["segments"]] == ["ok", "bad_command"]
    (c,) = e["configurations"]
    assert c["tau_s"]["value"] == pytest.approx(2.0, rel=1e-6)
    assert c["vmax_mps"]["value"] == pytest.approx(300.0, rel=1e-6)


def test_absurd_declared_speed_fails_the_declared_check(logs_dir):
    import dataclasses

    from ident.pipeline import identify_entity
    from ident.read import read_log
    from ident.validate import validate_entity

    e = read_log(logs_dir / "rifter_ab.mcap").entities["rifter-1"]
    attributes = {**e.attributes, "max_velocity_mps": 1e308}
    r = identify_entity("r", e.states, e.commands, e.modules, attributes)
    check = validate_entity(dataclasses.replace(r)).check("declared_attributes")
    assert check.passed is False


def test_log_writer_errors_are_ident_errors(tmp_path):
    from ident.errors import OutputError, SchemaMismatchError, UsageError

    with pytest.raises(OutputError, match="no-such-dir.*cannot write output"):
        LogWriter(tmp_path / "no-such-dir" / "x.mcap")
    path = tmp_path / "x.mcap"
    with (
        pytest.raises(SchemaMismatchError, match="unknown topic '/ship/nope'"),
        LogWriter(path) as log,
    ):
        log.write("/ship/nope", 0, {"entity": "a"})
    with (
        pytest.raises(SchemaMismatchError, match="velocity: expected a 3-vector"),
        LogWriter(path) as log,
    ):
        log.state(0, "a", velocity=(1.0, 2.0))
    with (
        pytest.raises(SchemaMismatchError, match="speed_fraction: expected a number"),
        LogWriter(path) as log,
    ):
        log.command(0, "a", direction=(1, 0, 0), speed_fraction="fast")
    with pytest.raises(UsageError, match="unknown compression"):
        LogWriter(path, compression="gzip")
    # nothing half-written is left behind
    assert list(tmp_path.iterdir()) == []


def test_predict_table_wants_a_table_result(logs_dir):
    from ident.errors import UsageError
    from ident.pipeline import predict_table

    ship = identify_entity_result(logs_dir)
    with pytest.raises(UsageError, match="needs the result of identify_table"):
        predict_table(ship, "unused.csv", time="t", input="u", output="y")
    with pytest.raises(TypeError, match="EntityResult"):
        predict_table("not a result", "unused.csv", time="t", input="u", output="y")


def identify_entity_result(logs_dir):
    import ident

    return ident.identify(logs_dir / "rifter_ab.mcap").files[0].entities[0]
