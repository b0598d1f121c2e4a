"""Fuzzing: hostile input gets an IdentError, never anything else (docs/exit-codes.md).

Property-based (hypothesis) mutations of the sample logs of ``tests/fuzz/seeds.py``
(byte flips, truncations, insertions, corrupted length fields) and hostile JSON
payloads written through the mcap library's ``Writer`` (NaN, huge numbers, wrong types,
missing fields, integer entity ids, non-monotonic times, non-JSON bytes), run through
``ident.read.read_log``, ``ident.read.inspect``, ``ident.pipeline.identify`` and the
CLI. The only exceptions allowed out are :class:`ident.errors.IdentError` subclasses;
the only warnings, :class:`ident.errors.DataLossWarning` (any other warning is an
error, as everywhere in the suite). The CLI exits 0, 1 or 2, never 3 (internal error).

Then a bounded coverage-guided run of ``tests/fuzz/fuzz_ident.py`` (atheris), the
regression inputs of what fuzzing found, and the memory bound on lying length fields.

``IDENT_FUZZ_EXAMPLES=10`` multiplies the number of examples (and randomises them) for
a longer local run; the default is derandomised, so the suite is reproducible.
"""

from __future__ import annotations

import contextlib
import faulthandler
import importlib.util
import io
import json
import math
import os
import struct
import subprocess
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

import pytest
from conftest import require
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ident.cli import main
from ident.errors import DataLossWarning, IdentError
from ident.logformat import (
    ATTRIBUTES_TOPIC,
    COMMAND_TOPIC,
    MODULE_TOPIC,
    STATE_TOPIC,
)
from ident.pipeline import identify
from ident.read import inspect, read_log, read_messages

FUZZ_DIR = Path(__file__).resolve().parent / "fuzz"
HARNESS = FUZZ_DIR / "fuzz_ident.py"
CRASHES = FUZZ_DIR / "crashes"


def _import_seeds():
    spec = importlib.util.spec_from_file_location("ident_fuzz_seeds", FUZZ_DIR / "seeds.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


seeds = _import_seeds()
SEED_NAMES = sorted(seeds.SEEDS)

_SCALE = max(1, int(os.environ.get("IDENT_FUZZ_EXAMPLES", "1")))


def fuzz_settings(n: int) -> settings:
    return settings(
        max_examples=n * _SCALE,
        deadline=None,
        derandomize=_SCALE == 1,
        database=None if _SCALE == 1 else settings.default.database,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
        report_multiple_bugs=False,  # shrink one failure, not all (keeps a red run short)
    )


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _write(workdir: Path, data: bytes) -> Path:
    path = workdir / "input.mcap"
    path.write_bytes(data)
    return path


@contextlib.contextmanager
def _watchdog(seconds: float = 120.0):
    """A hang inside a C call (LAPACK) cannot be interrupted: rather than let the suite
    hang, dump every thread's traceback and exit after ``seconds``."""
    faulthandler.dump_traceback_later(seconds, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


def run_everything(path: Path, *, fit: bool = True) -> list[str]:
    """read_log and inspect, plain and with skip_corrupt, then identify (with
    skip_corrupt: without it, it only stops earlier) and the result's summary and
    JSON; returns the IdentErrors raised.

    Anything but an IdentError (or a warning other than DataLossWarning) propagates
    and fails the test.
    """
    calls = [(f, skip) for skip in (False, True) for f in (read_log, inspect)]
    if fit:
        calls.append((identify, True))
    refused = []
    with _watchdog(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DataLossWarning)
        for func, skip in calls:
            try:
                result = func(path, skip_corrupt=skip)
            except IdentError as exc:
                msg = str(exc)
                assert msg and "\n" not in msg.strip(), f"not one line: {msg!r}"
                refused.append(f"{func.__name__}: {type(exc).__name__}: {exc}")
            else:
                if func is identify:
                    result.summary()
                    json.dumps(result.to_dict(), allow_nan=False)
    return refused


def run_cli(path: Path, command: str = "fit") -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with _watchdog(), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([command, "-q", str(path)] if command != "info" else [command, str(path)])
    return code, err.getvalue()


def assert_cli_ok(path: Path, command: str = "fit") -> None:
    code, err = run_cli(path, command)
    assert code in (0, 1, 2), f"ident {command} exited {code}: {err.strip()}"
    assert "Traceback" not in err
    if code == 2:
        errors = [line for line in err.splitlines() if line.startswith("ident: error:")]
        assert len(errors) == 1, err


#: the seeds the mutation tests draw from; the one without commands goes through the
#: smoother's noise search (~0.2 s a fit), so it has a test of its own
BLIND = "no_commands_none"
seed_names = st.sampled_from([n for n in SEED_NAMES if n != BLIND])


# --------------------------------------------------------------------------- the seeds
@pytest.mark.parametrize("name", SEED_NAMES)
def test_every_seed_is_a_good_log(workdir, name):
    """Seeds are sound: a mutation that leaves one readable runs the whole pipeline."""
    path = _write(workdir, seeds.seed_bytes(name))
    assert run_everything(path) == []
    result = identify(path)
    (file,) = result.files
    taus = [c.tau_s.value for e in file.entities for c in e.configurations]
    assert taus and all(t is not None for t in taus)


# --------------------------------------------------------------------------- mutations
@fuzz_settings(60)
@given(
    name=seed_names,
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), min_size=1, max_size=8),
)
def test_byte_flips(workdir, name, flips):
    data = bytearray(seeds.seed_bytes(name))
    for where, mask in flips:
        data[min(int(where * len(data)), len(data) - 1)] ^= mask
    run_everything(_write(workdir, bytes(data)))


@fuzz_settings(120)
@given(name=seed_names, where=st.floats(0, 1))
def test_truncation_only_warns(workdir, name, where):
    """A cut file (a crashed recorder) reads with a warning, not an error (issue 5, item 2)."""
    data = seeds.seed_bytes(name)
    cut = max(1, int(where * len(data)))
    path = _write(workdir, data[:cut])
    run_everything(path, fit=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataLossWarning)
        read_messages(path)  # must not raise


@fuzz_settings(12)
@given(where=st.floats(0, 1), flips=st.lists(st.integers(0, 2**20), min_size=1, max_size=4))
def test_blind_seed_mutations(workdir, where, flips):
    """The log without a command topic: its chunks have CRCs, so flips mostly hit the
    framing; a cut keeps a prefix of the states for the blind segmentation."""
    data = bytearray(seeds.seed_bytes(BLIND))
    for f in flips:
        data[f % len(data)] ^= 1 + f % 255
    run_everything(_write(workdir, bytes(data)))
    run_everything(_write(workdir, seeds.seed_bytes(BLIND)[: max(1, int(where * len(data)))]))


@fuzz_settings(30)
@given(name=seed_names, where=st.floats(0, 1), junk=st.binary(min_size=1, max_size=64))
def test_insertions(workdir, name, where, junk):
    data = seeds.seed_bytes(name)
    at = int(where * len(data))
    run_everything(_write(workdir, data[:at] + junk + data[at:]))


@st.composite
def length_corruptions(draw):
    name = draw(seed_names)
    data = seeds.seed_bytes(name)
    fields = seeds.length_fields(data)
    offset, width, what = draw(st.sampled_from(fields))
    (old,) = struct.unpack_from("<Q" if width == 8 else "<I", data, offset)
    value = draw(
        st.one_of(
            st.sampled_from(seeds.HOSTILE_U64),
            st.integers(0, 2**64 - 1),
            st.integers(-64, 64).map(lambda d: old + d),
        )
    )
    return name, offset, width, value, what


@fuzz_settings(60)
@given(case=length_corruptions())
def test_length_field_corruption(workdir, case):
    name, offset, width, value, what = case
    data = seeds.set_field(seeds.seed_bytes(name), offset, width, value)
    run_everything(_write(workdir, data))


# --------------------------------------------------------------------------- hostile JSON
_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
    st.sampled_from([0, -0.0, 1e308, -1e308, 5e-324, 2**63, 2**64]),
)
_scalars = st.one_of(
    _numbers, st.booleans(), st.none(), st.text(max_size=6), st.sampled_from(["1.0", "NaN", ""])
)
_anything = st.recursive(
    _scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=8,
)
_vectors = st.one_of(
    st.lists(_numbers, min_size=3, max_size=3),
    st.lists(st.floats(-500, 500), min_size=3, max_size=3),
    st.lists(_anything, max_size=5),
    _scalars,
)
_entities = st.one_of(
    st.sampled_from(["rifter-1", "merlin-2", "7", ""]),
    st.integers(-(2**70), 2**70),
    st.just(7),
    _scalars,
    st.lists(st.integers(), max_size=2),
)


def _message(fields: dict) -> st.SearchStrategy[dict]:
    """A JSON object with each field present or not, plus unknown fields."""
    return st.fixed_dictionaries(
        {},
        optional={"entity": _entities, **fields, "extra": _anything},
    )


_PAYLOADS = {
    STATE_TOPIC: _message({"velocity": _vectors, "position": _vectors}),
    COMMAND_TOPIC: _message(
        {
            "direction": _vectors,
            "speed_fraction": st.one_of(_numbers, _scalars, st.floats(0, 1)),
            "mode": st.one_of(st.sampled_from(["goto", "stop", "orbit", "warp"]), _anything),
        }
    ),
    MODULE_TOPIC: _message(
        {
            "module": st.one_of(st.just("1MN Afterburner II"), _anything),
            "active": st.one_of(st.booleans(), _anything),
            "mass_addition_kg": st.one_of(_numbers, _scalars),
            "thrust_n": st.one_of(_numbers, _scalars),
            "speed_factor": st.one_of(_numbers, _scalars),
        }
    ),
    ATTRIBUTES_TOPIC: _message(
        {
            "type_name": st.one_of(st.just("Rifter"), _anything),
            "mass_kg": st.one_of(_numbers, _scalars),
            "inertia_modifier": st.one_of(_numbers, _scalars),
            "max_velocity_mps": st.one_of(_numbers, _scalars),
        }
    ),
}
_BIG = b"1" + b"0" * 400  # an integer literal beyond any float
_RAW = st.sampled_from(
    [
        b"",
        b"not json",
        b"null",
        b"[1, 2, 3]",
        b'"entity"',
        b"\xff\xfe{}",
        b'{"entity": "rifter-1", "velocity": [1e400, -1e400, 0]}',
        b'{"entity": "rifter-1", "velocity": [NaN, Infinity, -Infinity]}',
        b'{"entity": "rifter-1", "velocity": [' + _BIG + b", 0, 0]}",
        b'{"entity": "rifter-1", "direction": [1, 0, 0], "speed_fraction": ' + _BIG + b"}",
        b'{"entity": ' + _BIG + b', "velocity": [1, 0, 0]}',
        b'{"entity": "rifter-1", "velocity": ' + b"[" * 50_000 + b"]" * 50_000 + b"}",
        b'{"entity": "rifter-1", "velocity": [1, 0, 0]} trailing',
        b'{"entity": "rifter-1", "velocity": [1, 0, 0], "entity": 5}',
    ]
)


@st.composite
def hostile_logs(draw):
    """A sound flight with hostile messages mixed in, and hostile writer options."""
    base = (
        []
        if draw(st.integers(0, 9)) == 0
        else seeds.flight(rate_hz=draw(st.sampled_from([1.0, 2.0])))
    )
    extra = []
    for _ in range(draw(st.integers(1, 8))):
        topic = draw(st.sampled_from([*_PAYLOADS, "/other/topic"]))
        if draw(st.integers(0, 5)) == 0:
            payload = draw(_RAW)
        else:
            payload = draw(_PAYLOADS.get(topic, _message({})))
        time_ns = draw(
            st.one_of(
                st.integers(1_000_000_000, 26_000_000_000),  # inside the flight, any order
                st.sampled_from([0, 1_000_000_000, 2**63, 2**64 - 1]),
                st.integers(0, 2**64 - 1),
            )
        )
        extra.append((topic, time_ns, payload))
    messages = list(base)
    for m in extra:
        messages.insert(draw(st.integers(0, len(messages))), m)
    options = draw(
        st.fixed_dictionaries(
            {
                "compression": st.sampled_from(["zstd", "lz4", "none"]),
                "chunked": st.booleans(),
                "indexes": st.booleans(),
            },
            optional={
                "schema_names": st.sampled_from([{STATE_TOPIC: "ShipState"}, {COMMAND_TOPIC: ""}]),
                "message_encoding": st.sampled_from(["cdr", "protobuf", ""]),
            },
        )
    )
    return seeds.write_raw(messages, **options)


_HOSTILE_NUMBERS = st.one_of(
    st.sampled_from(
        [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0.0, -0.0, -1.0, 1e20, 2**63]
    ),
    st.floats(allow_nan=True, allow_infinity=True),
)


@st.composite
def well_typed_hostile_logs(draw):
    """Logs every message of which has the right types, so they pass the reader and
    reach the fit: NaN / infinite / huge / zero / negative values, duplicate and
    backwards times, integer entity ids, missing optional fields, odd commands."""
    messages = [
        (t, n, dict(m, velocity=list(m["velocity"])) if "velocity" in m else dict(m))
        for t, n, m in seeds.flight(rate_hz=draw(st.sampled_from([1.0, 2.0])), position=True)
    ]
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(messages) - 1))
        topic, t_ns, msg = messages[i]
        action = draw(
            st.sampled_from(
                ["value", "time", "entity", "drop_field", "command", "module", "sample"]
            )
        )
        if action == "value":
            keys = [k for k, v in msg.items() if k != "entity" and not isinstance(v, str)]
            if keys:
                key = draw(st.sampled_from(keys))
                if isinstance(msg[key], list):
                    msg[key][draw(st.integers(0, 2))] = draw(_HOSTILE_NUMBERS)
                elif not isinstance(msg[key], bool):
                    msg[key] = draw(_HOSTILE_NUMBERS)
        elif action == "time":
            j = draw(st.integers(0, len(messages) - 1))
            t_ns = draw(st.sampled_from([messages[j][1], 0, 2**64 - 1, max(0, t_ns - 10**9)]))
        elif action == "entity":
            msg["entity"] = draw(st.sampled_from([7, -1, 2**63, "", "rifter-1 ", "merlin-2"]))
        elif action == "drop_field":
            optional = [k for k in ("mode", "type_name", "mass_kg", "velocity") if k in msg]
            if optional and (msg.keys() - {"velocity"} or "position" in msg):
                del msg[draw(st.sampled_from(optional))]
        elif action == "command":
            vec = draw(st.lists(_HOSTILE_NUMBERS | st.just(0.0), min_size=3, max_size=3))
            frac = draw(_HOSTILE_NUMBERS | st.floats(-1, 2))
            messages.append(
                (
                    COMMAND_TOPIC,
                    t_ns,
                    {"entity": msg["entity"], "direction": vec, "speed_fraction": frac},
                )
            )
        elif action == "module":
            messages.append(
                (
                    MODULE_TOPIC,
                    t_ns,
                    {
                        "entity": msg["entity"],
                        "module": "1MN Afterburner II",
                        "active": draw(st.booleans()),
                        "mass_addition_kg": draw(_HOSTILE_NUMBERS | st.just(5e5)),
                        "thrust_n": draw(_HOSTILE_NUMBERS | st.just(1.5e6)),
                        "speed_factor": draw(_HOSTILE_NUMBERS | st.just(1.35)),
                    },
                )
            )
        else:  # a second entity with a few samples
            messages.append((STATE_TOPIC, t_ns, {"entity": "loner", "velocity": [1.0, 2.0, 3.0]}))
        messages[i] = (topic, t_ns, msg)
    if draw(st.booleans()):
        messages = draw(st.permutations(messages))
    return messages


@fuzz_settings(60)
@given(messages=well_typed_hostile_logs())
def test_hostile_values_through_the_fit(workdir, messages):
    run_everything(_write(workdir, seeds.write_raw(messages, compression="none")))


@fuzz_settings(15)
@given(messages=well_typed_hostile_logs())
def test_cli_check_never_fails_internally_on_hostile_values(workdir, messages):
    assert_cli_ok(_write(workdir, seeds.write_raw(messages)), "check")


@fuzz_settings(60)
@given(data=hostile_logs())
def test_hostile_json_payloads(workdir, data):
    run_everything(_write(workdir, data))


@fuzz_settings(20)
@given(data=hostile_logs())
def test_cli_fit_never_fails_internally_on_hostile_json(workdir, data):
    assert_cli_ok(_write(workdir, data))


@fuzz_settings(30)
@given(
    name=seed_names,
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), min_size=1, max_size=4),
)
def test_cli_fit_never_fails_internally_on_mutated_logs(workdir, name, flips):
    data = bytearray(seeds.seed_bytes(name))
    for where, mask in flips:
        data[min(int(where * len(data)), len(data) - 1)] ^= mask
    path = _write(workdir, bytes(data))
    assert_cli_ok(path)
    code, err = run_cli(path, "info")
    assert code in (0, 2), f"ident info exited {code}: {err.strip()}"
    assert_cli_ok(path, "check")


# --------------------------------------------------------------------------- found by fuzzing
def _with(topic: str, payload: bytes, **options) -> bytes:
    """The tick seed flight plus one raw message at t = 5 s."""
    return seeds.write_raw(
        [*seeds.flight(), (topic, 6_000_000_000, payload)], compression="none", **options
    )


REGRESSIONS = {
    # integer literals beyond the float range: OverflowError from float() in read.py
    "bigint_velocity": lambda: _with(
        STATE_TOPIC, b'{"entity":"rifter-1","velocity":[' + _BIG + b",0,0]}"
    ),
    "bigint_speed_fraction": lambda: _with(
        COMMAND_TOPIC, b'{"entity":"rifter-1","direction":[1,0,0],"speed_fraction":' + _BIG + b"}"
    ),
    "bigint_module_mass": lambda: _with(
        MODULE_TOPIC,
        b'{"entity":"rifter-1","module":"AB","active":true,"mass_addition_kg":'
        + _BIG
        + b',"thrust_n":1.5e6,"speed_factor":1.35}',
    ),
    "bigint_declared_mass": lambda: _with(
        ATTRIBUTES_TOPIC, b'{"entity":"rifter-1","mass_kg":' + _BIG + b"}"
    ),
    # a direction whose squared norm overflows: RuntimeWarning from read.py's normalisation
    "huge_direction": lambda: _with(
        COMMAND_TOPIC, b'{"entity":"rifter-1","direction":[1e308,1e308,0],"speed_fraction":1}'
    ),
    # a short position-only trace without commands: RuntimeWarning ("invalid value
    # encountered in cast") from scipy's solve_discrete_are in smooth.py's noise search
    "blind_position_only_short": lambda: seeds.write_ident(
        [
            m
            for m in seeds.flight(velocity=False, position=True, commands=False, declare=False)
            if m[0] == STATE_TOPIC
        ][-6:]
    ),
    # NaN in a command: numpy LinAlgError from the fit's linear solve
    "nan_direction": lambda: _with(
        COMMAND_TOPIC, b'{"entity":"rifter-1","direction":[NaN,0,0],"speed_fraction":1}'
    ),
    "nan_speed_fraction": lambda: _with(
        COMMAND_TOPIC, b'{"entity":"rifter-1","direction":[1,0,0],"speed_fraction":NaN}'
    ),
    # found by the well-typed hostile values (test_hostile_values_through_the_fit):
    # a declared attribute or a module field that is NaN or infinite reaches the
    # result, and its JSON (allow_nan=False) fails: `ident fit --format json` exits 3
    "declared_mass_nan": lambda: _replace(
        ATTRIBUTES_TOPIC, lambda m: {**m, "mass_kg": math.nan}, position=True
    ),
    "declared_max_velocity_inf": lambda: _replace(
        ATTRIBUTES_TOPIC, lambda m: {**m, "max_velocity_mps": math.inf}, position=True
    ),
    "module_thrust_inf": lambda: seeds.write_raw(
        [
            *seeds.flight(position=True),
            (
                MODULE_TOPIC,
                6_500_000_000,
                {
                    "entity": "rifter-1",
                    "module": "AB",
                    "active": True,
                    "mass_addition_kg": 5e5,
                    "thrust_n": math.inf,
                    "speed_factor": 1.35,
                },
            ),
        ],
        compression="none",
    ),
    # the only command has speed_fraction 0: fitted VMAX is exactly 0 and the
    # summary's a_max = VMAX / tau divides by it (ZeroDivisionError in results.py)
    "only_a_zero_fraction_command": lambda: seeds.write_raw(
        [m for m in seeds.flight() if m[0] == STATE_TOPIC]
        + [
            (
                COMMAND_TOPIC,
                2_300_000_000,
                {"entity": "rifter-1", "direction": [0.0, 1.0, 1.0], "speed_fraction": 0.0},
            )
        ],
        compression="none",
    ),
    # one velocity sample of 1e308: TypeError from np.clip with None bounds in fit.py
    "one_velocity_of_1e308": lambda: _replace(
        STATE_TOPIC,
        lambda m: {**m, "velocity": [1e308, 0.0, 0.0]},
        when=lambda n: n == 7_000_000_000,
    ),
    # a direction with a NaN and a huge component: the NaN scale leaves the huge
    # one unscaled and its square overflows (RuntimeWarning in read.py _unit_rows)
    "direction_nan_and_huge": lambda: _with(
        COMMAND_TOPIC,
        b'{"entity":"rifter-1","direction":[0,-1e308,NaN],"speed_fraction":-1e308}',
    ),
}


def _replace(topic: str, change, *, when=lambda n: True, position: bool = False) -> bytes:
    """The tick seed flight with the first message on ``topic`` (at a time ``when``
    accepts) changed by ``change``."""
    out, done = [], False
    for t, n, m in seeds.flight(position=position):
        if not done and t == topic and when(n):
            m, done = change(m), True
        out.append((t, n, m))
    return seeds.write_raw(out, compression="none")


def _huge_speed_fraction(value: float) -> bytes:
    return _replace(
        COMMAND_TOPIC,
        lambda m: {**m, "speed_fraction": value},
        when=lambda n: n == 2_300_000_000,
    )


@pytest.mark.parametrize("value", [1e308])
def test_huge_speed_fraction_does_not_hang(tmp_path, value):
    """Found by fuzzing: a command with speed_fraction 1e308 made `ident fit` spin in
    numpy's SVD (np.linalg.pinv in fit_experiment) for minutes. Run in a subprocess
    with a time limit, so a regression fails instead of hanging the suite (-1e308
    hangs the same way)."""
    path = tmp_path / "huge_fraction.mcap"
    path.write_bytes(_huge_speed_fraction(value))
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "ident", "fit", "-q", str(path)],
            capture_output=True,
            text=True,
            timeout=20,
            check=False,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"ident fit on speed_fraction={value} did not finish in 20 s")
    assert proc.returncode in (0, 1, 2), proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("value", [2.0, -0.5, 1e20])
def test_speed_fraction_outside_0_1_is_not_silent(workdir, value):
    """docs/log-format.md: speed_fraction is in [0, 1]. Found by fuzzing: 2.0, -0.5 and
    1e20 were fitted silently (VMAX scaled by 1/f). Either refuse the log naming the
    field, or say so in the result."""
    path = _write(workdir, _huge_speed_fraction(value))
    code, err = run_cli(path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        main(["fit", "-q", str(path)])
    assert code in (0, 1, 2), err
    assert "speed_fraction" in err + out.getvalue(), (
        f"speed_fraction={value} accepted without a word (exit {code})"
    )


def _crash_files() -> list[Path]:
    return sorted(p for p in CRASHES.glob("*") if p.is_file() and p.suffix != ".md")


@pytest.mark.parametrize("name", sorted(REGRESSIONS))
def test_regression_found_by_fuzzing(workdir, name):
    path = _write(workdir, REGRESSIONS[name]())
    run_everything(path)
    assert_cli_ok(path)


def test_saved_crash_inputs(workdir):
    """Inputs the coverage-guided fuzzer crashed on (tests/fuzz/crashes/), if any."""
    for path in _crash_files():
        try:
            run_everything(_write(workdir, path.read_bytes()))
        except Exception as exc:
            raise AssertionError(f"{path.name}: {type(exc).__name__}: {exc}") from exc


# --------------------------------------------------------------------------- memory
def _distinct_fields(data: bytes) -> list[tuple[int, int, str]]:
    """The 8-byte length fields of the first record of each opcode and of two chunks."""
    out, seen = [], {}
    for offset, width, what in seeds.length_fields(data):
        kind = what.split(" at ")[0]
        if width == 8 and seen.get(kind, 0) < (2 if "chunk" in kind or "0x06" in kind else 1):
            seen[kind] = seen.get(kind, 0) + 1
            out.append((offset, width, what))
    return out


@pytest.mark.parametrize("name", ["tick_zstd", "two_entities_lz4", "unchunked"])
def test_lying_length_fields_allocate_nothing(workdir, name):
    """A length field claiming 2^60 bytes must not allocate (each kind of field)."""
    data = seeds.seed_bytes(name)
    path = workdir / "lying.mcap"
    tracemalloc.start()
    try:
        for offset, width, what in _distinct_fields(data):
            path.write_bytes(seeds.set_field(data, offset, width, 2**60))
            tracemalloc.reset_peak()
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DataLossWarning)
                for skip in (False, True):
                    with contextlib.suppress(IdentError):
                        read_log(path, skip_corrupt=skip)
            _, peak = tracemalloc.get_traced_memory()
            assert peak < 32 * 2**20, f"{what} = 2**60: peak {peak / 2**20:.1f} MiB"
            assert time.perf_counter() - t0 < 5.0, f"{what} = 2**60: slow"
    finally:
        tracemalloc.stop()


def _zstd_chunk_file(records: bytes, pad: int = 0) -> bytes:
    """An MCAP file (header, one zstd chunk, no footer) whose chunk inflates to
    ``records``; ``pad`` bytes of a skippable zstd frame make the chunk bigger."""
    import zlib

    import zstandard

    raw = zstandard.ZstdCompressor(level=19).compress(records)
    if pad:
        raw += struct.pack("<II", 0x184D2A50, pad) + bytes(pad)  # a skippable frame
    body = (
        struct.pack("<QQQI", 0, 0, len(records), zlib.crc32(records))
        + struct.pack("<I", 4)
        + b"zstd"
        + struct.pack("<Q", len(raw))
        + raw
    )
    header = b"\x01" + struct.pack("<QII", 8, 0, 0)
    return seeds.MAGIC + header + b"\x06" + struct.pack("<Q", len(body)) + body


def test_chunk_claiming_beyond_the_ratio_is_refused_without_inflating(workdir):
    """64 MiB from a 2 kB chunk: refused before decompressing."""
    data = _zstd_chunk_file(bytes(64 * 2**20))
    assert len(data) < 8 * 1024
    path = _write(workdir, data)
    tracemalloc.start()
    try:
        run_everything(path, fit=False)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20, f"peak {peak / 2**20:.0f} MiB for a {len(data)}-byte file"


def test_small_zstd_bomb_is_refused_with_bounded_memory(workdir):
    """A 600-byte file whose chunk truly inflates to 16 MiB of zero bytes (1.9 M
    records of the reserved opcode 0x00) is refused as corrupt without holding more
    than a few times its inflated size (found by fuzzing: ~230 MiB RSS for this file;
    a 148 kB one inflating to 256 MiB took 655 MiB). Memory, not time, is asserted:
    speed belongs in benchmarks/."""
    data = _zstd_chunk_file(bytes(16 * 2**20))
    assert len(data) < 1024
    path = _write(workdir, data)
    tracemalloc.start()
    try:
        with pytest.raises(IdentError):
            read_messages(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20, f"peak {peak / 2**20:.0f} MiB for a {len(data)}-byte file"


# --------------------------------------------------------------------------- atheris
def _atheris_available() -> bool:
    return importlib.util.find_spec("atheris") is not None


@pytest.mark.parametrize(("target", "runs"), [("read", 1500), ("fit", 60)])
def test_coverage_guided_fuzzing_bounded_run(tmp_path, target, runs):
    """A short atheris run of tests/fuzz/fuzz_ident.py finds no crash."""
    require(
        _atheris_available(),
        "atheris is not installed: pip install -e '.[fuzz]' to enable the bounded "
        "coverage-guided run (Linux/macOS x86-64, CPython <= 3.12)",
    )
    corpus = tmp_path / "corpus"
    proc = subprocess.run(
        [
            sys.executable,
            str(HARNESS),
            f"--target={target}",
            f"-runs={runs}",
            "-seed=1",
            "-max_len=65536",
            "-rss_limit_mb=2048",
            "-timeout=30",
            f"-artifact_prefix={tmp_path}/",
            str(corpus),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=tmp_path,
    )
    crashes = sorted(
        p.name
        for p in tmp_path.iterdir()
        if p.name.startswith(("crash-", "oom-", "timeout-", "leak-"))
    )
    tail = "\n".join(proc.stderr.splitlines()[-40:])
    assert proc.returncode == 0 and not crashes, (
        f"fuzz_ident.py --target={target} exit {proc.returncode}, artifacts {crashes}:\n{tail}"
    )
    assert f"Done {runs} runs" in proc.stderr, tail
