"""The audit of every reported number (issue 9 item 5; what can be
recovered from what: docs/model.md).

Edge-case logs (noise-free and noisy flights, a single segment, a ramp that never
settles, a cut recording, the parts of a rotated recording -- one blind, one starting
mid-command) go through ``ident fit --format json`` and ``Identification.to_dict()``;
the JSON is walked recursively and every estimate must be supportable: a value only
with a finite, non-zero (for noisy data) standard error, otherwise explicitly a bound
or not identified; bounds consistent with the data; no NaN or infinity anywhere; no
value from a fit that did not converge.
"""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from ident.cli import main
from ident.errors import IdentError
from ident.pipeline import identify
from ident.simulate import simulate
from ident.stats import is_noise_free


def _plan(ship, actions, duration):
    return {"entities": [{"entity": "e", "ship": ship, "actions": actions}]}, duration


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("audit")
    out: dict[str, Path] = {}
    simulate(d / "clean.mcap", "Rifter", seed=1)
    out["noise_free"] = d / "clean.mcap"
    simulate(d / "noisy.mcap", "Rifter", noise_v=1.0, seed=2)
    out["noisy"] = d / "noisy.mcap"
    plan, dur = _plan("Rifter", [{"t": 2.0, "do": "command", "direction": [1, 0, 0]}], 30)
    simulate(d / "single.mcap", plan=plan, noise_v=1.0, seed=3, duration=dur)
    out["single_segment"] = d / "single.mcap"
    # a slow ship commanded for 4 s: the response never approaches VMAX
    plan, dur = _plan("Rokh", [{"t": 1.0, "do": "command", "direction": [1, 0, 0]}], 5)
    simulate(d / "ramp.mcap", plan=plan, noise_v=1.0, seed=4, duration=dur)
    out["ramp"] = d / "ramp.mcap"
    raw = (d / "noisy.mcap").read_bytes()
    (d / "cut.mcap").write_bytes(raw[: int(0.7 * len(raw))])
    out["cut"] = d / "cut.mcap"
    simulate(d / "rot.mcap", "Rifter", noise_v=1.0, seed=5, rotate_s=40)
    for i in range(3):  # 0: starts the flight, 1: blind (no command), 2: mid-command
        out[f"rotated_{i}"] = d / f"rot_{i}.mcap"
    return out


def _estimates(node, path=""):
    """Every estimate dict (one with a ``value`` key) in a JSON tree, with its path."""
    if isinstance(node, dict):
        if "value" in node:
            yield path, node
        for k, v in node.items():
            yield from _estimates(v, f"{path}/{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _estimates(v, f"{path}[{i}]")


def _audit(ident_json: dict, result) -> int:
    json.dumps(ident_json, allow_nan=False)  # no NaN or infinity anywhere
    n = 0
    entities = [e for _, e in result.entities()]
    for fj in ident_json["files"]:
        for ej in fj["entities"]:
            er = next(e for e in entities if e.entity == ej["entity"])
            fit = er.fit
            noisy = fit is not None and not is_noise_free(fit.sigma, fit.experiment.y)
            ex = fit.experiment if fit is not None else None
            vmax_data = (
                float(np.nanmax(np.linalg.norm(ex.y, axis=1)))
                if ex is not None and ex.measured == "velocity"
                else math.inf
            )
            frac = np.linalg.norm(np.atleast_2d(ex.w), axis=1) if ex is not None else np.ones(1)
            f_min = float(frac[frac > 0].min()) if np.any(frac > 0) else 1.0
            for path, est in _estimates(ej, ej["entity"]):
                n += 1
                keys = set(est)
                assert keys in (
                    {"value", "stderr"},
                    {"value", "upper_bound"},
                    {
                        "value",
                        "lower_bound",
                    },
                ), (path, est)
                if fit is not None and not fit.success:
                    assert est["value"] is None, f"{path}: a value from a non-converged fit"
                if "upper_bound" in est:
                    assert est["value"] is None and est["upper_bound"] > 0, (path, est)
                    continue
                if "lower_bound" in est:
                    assert est["value"] is None, (path, est)
                    if path.endswith("vmax_mps"):
                        assert 0 < est["lower_bound"] <= vmax_data / f_min * (1 + 1e-9), (
                            path,
                            est,
                            vmax_data,
                        )
                    continue
                if est["value"] is None:
                    assert est["stderr"] is None, (path, est)
                    continue
                if path.endswith("/dead_time_s") and er.timing == "tick":
                    # the mean command-to-tick delay is read off the log, not fitted
                    continue
                assert est["stderr"] is not None, f"{path}: a value without a standard error"
                assert math.isfinite(est["stderr"])
                if noisy and not _declared(path, est, er):
                    assert est["stderr"] > 0, f"{path}: standard error 0 on noisy data"
    return n


def _declared(path: str, est: dict, er) -> bool:
    """A derived quantity that is a declared attribute taken as given (exact)."""
    decl = [v for v in er.attributes.values() if isinstance(v, (int, float))]
    return est["stderr"] == 0 and any(est["value"] == pytest.approx(v, rel=1e-12) for v in decl)


CASES = [
    "noise_free",
    "noisy",
    "single_segment",
    "ramp",
    "cut",
    "rotated_0",
    "rotated_1",
    "rotated_2",
]


@pytest.mark.filterwarnings("ignore")  # the cut file warns that data were lost
@pytest.mark.parametrize("case", CASES)
def test_every_reported_number_is_supported(logs, case):
    try:
        result = identify(str(logs[case]))
    except IdentError as exc:  # pragma: no cover - a case must be fittable
        pytest.fail(f"{case}: {exc}")
    n = _audit(result.to_dict(), result)
    assert n >= 3  # tau, VMAX and the derived estimates were all audited


def test_the_cli_json_passes_the_audit(logs, capsys):
    paths = [str(logs[c]) for c in ("ramp", "rotated_2", "single_segment")]
    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["fit", *paths, "--format", "json"])
    assert code in (0, 1)
    doc = json.loads(buf.getvalue())
    result = identify(paths[0])
    assert len(doc["files"]) == 3
    ramp = doc["files"][0]["entities"][0]
    _audit({"files": [doc["files"][0]]}, result)
    # the ramp never approached VMAX: only a lower bound, below the truth (Rokh 111 m/s)
    vmax = ramp["configurations"][0]["vmax_mps"]
    assert vmax["value"] is None and 0 < vmax["lower_bound"] < 111.0
    # the rotated part that starts mid-command (a stop): VMAX is not identified
    rot = doc["files"][1]["entities"][0]["configurations"][0]["vmax_mps"]
    assert rot == {"value": None, "stderr": None}
    # the single-segment flight keeps its values with positive errors
    single = doc["files"][2]["entities"][0]["configurations"][0]
    assert single["tau_s"]["value"] == pytest.approx(2.294, abs=5 * single["tau_s"]["stderr"])
