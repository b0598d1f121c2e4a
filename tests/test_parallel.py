"""``jobs=N`` / ``--jobs N``: entities in a process pool, the same results as one process."""

from __future__ import annotations

import json
import operator
import os
import pickle
import warnings
from pathlib import Path

import pytest

from ident import parallel
from ident.cli import main
from ident.errors import ConfigError, InvalidDataError
from ident.numeric import require_positive_finite
from ident.pipeline import identify
from ident.results import Identification
from ident.validate import validate_identification

ROOT = Path(__file__).resolve().parent.parent
SEED_FLEET_LOG = ROOT / "logs" / "seed_fleet.mcap"


def _dumps(obj) -> str:
    return json.dumps(obj, sort_keys=True, allow_nan=True)


@pytest.fixture(scope="module")
def disturbed(tmp_path_factory):
    """A noisy fleet of 8 ships, 6 of them disturbed, recorded in rotated files."""
    from ident.simulate import simulate_disturbed_fleet

    d = tmp_path_factory.mktemp("jobs")
    simulate_disturbed_fleet(d / "fleet.mcap", n_ships=8, seed=3, rotate_s=150)
    files = sorted(str(p) for p in d.glob("fleet_*.mcap"))
    assert len(files) >= 2
    return files


def test_seed_fleet_same_json_with_two_jobs():
    one = identify(SEED_FLEET_LOG, jobs=1)
    two = identify(SEED_FLEET_LOG, jobs=2)
    assert len(one.files[0].entities) == 20
    assert _dumps(two.to_dict()) == _dumps(one.to_dict())
    assert [e.entity for e in two.files[0].entities] == [e.entity for e in one.files[0].entities]


def test_disturbed_rotated_fleet_same_json_with_two_jobs(disturbed, monkeypatch):
    one = identify(disturbed, jobs=1)
    two = identify(disturbed, jobs=2)
    assert len(one.files) == 1 and len(one.files[0].entities) == 8
    assert len(one.files[0].files) == len(disturbed)  # joined across the rotated files
    assert _dumps(two.to_dict()) == _dumps(one.to_dict())
    c1 = validate_identification(one, jobs=1)
    c2 = validate_identification(two, jobs=2)
    assert _dumps(c2.to_dict()) == _dumps(c1.to_dict())
    assert c2.to_junit() == c1.to_junit()
    sep1 = identify(disturbed, jobs=1, separate=True)
    import tqdm

    bars = []

    class Bar(tqdm.tqdm):
        def close(self):  # (tqdm calls it again when the bar is collected)
            if not getattr(self, "_counted", False):
                self._counted = True
                bars.append((self.desc, self.n, self.total))
            super().close()

    monkeypatch.setattr(tqdm, "tqdm", Bar)
    sep2 = identify(disturbed, jobs=2, separate=True, progress=True)
    assert _dumps(sep2.to_dict()) == _dumps(sep1.to_dict())
    # one bar per file, counting its entities as they complete in the workers
    assert bars == [(Path(f.path).name, len(f.entities), len(f.entities)) for f in sep2.files]


def test_cli_check_same_output_and_exit_code_with_jobs(disturbed, capsys):
    codes, outs = [], []
    for jobs in ("1", "2"):
        codes.append(main(["check", *disturbed, "--format", "json", "-q", "--jobs", jobs]))
        outs.append(capsys.readouterr().out)
    assert codes[0] == codes[1] and codes[0] in (0, 1)
    assert outs[1] == outs[0]
    assert len(json.loads(outs[0])["files"][0]["entities"]) == 8


def test_cli_jobs_must_be_a_positive_integer(capsys):
    for bad in ("0", "-1", "two"):
        assert main(["fit", str(SEED_FLEET_LOG), "--jobs", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--jobs" in err and "positive integer" in err


def test_check_help_names_the_flag(capsys):
    with pytest.raises(SystemExit):
        main(["check", "--help"])
    assert "--jobs N" in capsys.readouterr().out


def test_api_jobs_must_be_a_positive_integer():
    for bad in (0, -2, 1.5, True, "2"):
        with pytest.raises(ConfigError, match="jobs must be a positive integer"):
            identify(SEED_FLEET_LOG, jobs=bad)
    assert parallel.resolve_jobs(None) == (os.cpu_count() or 1)
    assert parallel.resolve_jobs(3) == 3


def test_results_in_order_and_in_workers():
    items = [(n, 7) for n in range(9)]
    assert parallel.run_each(operator.mul, items, jobs=2) == [7 * n for n in range(9)]
    pids = parallel.run_each(os.getpid, [()] * 4, jobs=2)
    assert os.getpid() not in pids


def test_no_pool_for_one_item_or_one_job():
    before = dict(parallel._POOLS)
    assert parallel.run_each(os.getpid, [()], jobs=4) == [os.getpid()]
    assert parallel.run_each(os.getpid, [()] * 3, jobs=1) == [os.getpid()] * 3
    assert parallel.run_each(os.getpid, [], jobs=4) == []
    assert parallel._POOLS == before


_PROBE = """
import sys

def loaded(name):
    return name in sys.modules
"""

_PRESTART = """
import sys
sys.path.insert(0, sys.argv[1])
import probe
from ident import parallel

if __name__ == "__main__":
    parallel.prestart(2, figures=sys.argv[2] == "figures")
    print(parallel.run_each(probe.loaded, [("matplotlib",)] * 4, jobs=2))
"""


@pytest.mark.parametrize("figures", [True, False])
def test_prestart_preloads_the_drawing_modules_only_for_figures(tmp_path, figures):
    import subprocess
    import sys

    (tmp_path / "probe.py").write_text(_PROBE)
    (tmp_path / "run.py").write_text(_PRESTART)
    arg = "figures" if figures else "fits"
    done = subprocess.run(
        [sys.executable, str(tmp_path / "run.py"), str(tmp_path), arg],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    # the workers, forked from the server, hold matplotlib before any figure is drawn
    assert done.stdout.strip() == str([figures] * 4)


class _Bar:
    def __init__(self) -> None:
        self.n = 0

    def update(self, k: int) -> None:
        self.n += k


@pytest.mark.parametrize("jobs", [1, 2])
def test_progress_counts_every_item(jobs):
    bar = _Bar()
    parallel.run_each(operator.add, [(n, n) for n in range(5)], jobs=jobs, progress=bar)
    assert bar.n == 5


@pytest.mark.parametrize("jobs", [1, 2])
def test_first_error_in_order_propagates_with_its_type(jobs):
    items = [(1.0, "a"), (-1.0, "b of 'x'"), ("nan", "c"), (2.0, "d")]
    with pytest.raises(InvalidDataError) as info:
        parallel.run_each(require_positive_finite, items, jobs=jobs)
    with pytest.raises(InvalidDataError) as local:
        require_positive_finite(-1.0, "b of 'x'")
    assert str(info.value) == str(local.value)
    with pytest.raises(ZeroDivisionError, match="division by zero"):
        parallel.run_each(operator.truediv, [(1, 2), (1, 0), (3, 0)], jobs=jobs)


@pytest.mark.parametrize("jobs", [1, 2])
def test_worker_warnings_are_reissued(jobs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel.run_each(
            warnings.warn, [("first", UserWarning), ("second", DeprecationWarning)], jobs=jobs
        )
    assert [(w.category, str(w.message)) for w in caught] == [
        (UserWarning, "first"),
        (DeprecationWarning, "second"),
    ]


def test_entity_results_pickle():
    one = identify(SEED_FLEET_LOG, entity="rifter-1", jobs=1)
    er = one.files[0].entities[0]
    back = pickle.loads(pickle.dumps(er))
    assert _dumps(back.to_dict()) == _dumps(er.to_dict())
    assert repr(back) == repr(er)


def test_read_only_mappings_cross_the_pool():
    from types import MappingProxyType

    from ident.checkreport import Check

    check = Check("x", 1.0, 2.0, True, "d", data={"a": [1, 2]})
    items = [((check.data,), 0), ((MappingProxyType({"b": 1}),), 0)]
    out = parallel.run_each(operator.getitem, items, jobs=2)
    assert [type(m) for m in out] == [MappingProxyType, MappingProxyType]
    assert [dict(m) for m in out] == [{"a": [1, 2]}, {"b": 1}]


def _blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_one_job_runs_with_one_blas_thread_like_a_worker():
    """jobs=1 pins BLAS as the workers do (a threaded BLAS sums in another order: a
    40-ship check differed in the 11th digit), and restores it after."""
    import numpy  # noqa: F401  (loads the BLAS)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        inside = parallel.run_each(_blas_threads, [(), ()], jobs=1)
        assert _blas_threads() == before
    workers = parallel.run_each(_blas_threads, [(), ()], jobs=2)
    assert inside == workers and all(n == 1 for threads in inside for n in threads)
    assert inside[0]  # numpy's BLAS was seen


def _recorded(func, *args, **kwargs):
    """``func``'s return value and the warnings it raised, in order."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = func(*args, **kwargs)
    return out, [(w.category, str(w.message)) for w in caught]


@pytest.mark.parametrize("jobs", [1, 2])
def test_checks_in_the_fit_jobs_equal_two_passes(disturbed, tmp_path, jobs):
    """``ident check`` runs each entity's checks in its fit's job: the same results,
    report, warnings (the fits' first, then the checks', each in entity order) and bad
    files as fitting everything and then checking everything."""
    from ident.logfit import _check_logs, check_logs, identify_logs
    from ident.validate import Thresholds

    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    paths = [*disturbed, str(bad)]
    th = Thresholds(z_max=2.0)  # strict enough that some checks fail
    for separate in (False, True):

        def two_passes(separate=separate):
            results, errors = identify_logs(paths, separate=separate, jobs=jobs)
            ident = Identification(files=tuple(results))
            return results, errors, validate_identification(ident, th, jobs=jobs)

        (r1, b1, v1), w1 = _recorded(two_passes)
        (r2, b2, v2), w2 = _recorded(check_logs, paths, th, separate=separate, jobs=jobs)
        assert [_dumps(f.to_dict()) for f in r2] == [_dumps(f.to_dict()) for f in r1]
        assert [(n, p, str(e)) for n, p, e in b2] == [(n, p, str(e)) for n, p, e in b1]
        assert len(b2) == 1 and b2[0][0] == len(disturbed)
        assert _dumps(v2.to_dict()) == _dumps(v1.to_dict())
        assert v2.to_junit() == v1.to_junit()
        assert w2 == w1
        n_entities = sum(len(f.entities) for f in r2)
        assert n_entities == (8 if not separate else sum(len(f.entities) for f in r1))
        assert sum(len(f.entities) for f in v2.files) == n_entities
        # without fits (what `ident check` asks for): the same report, and no fit, fitted-sample segment or raw state left in any result
        (r3, b3, v3), w3 = _recorded(
            _check_logs, paths, th, None, separate=separate, jobs=jobs, keep_fits=False
        )
        assert [[e.entity for e in f.entities] for f in r3] == [
            [e.entity for e in f.entities] for f in r1
        ]
        assert _dumps(v3.to_dict()) == _dumps(v1.to_dict()) and w3 == w1
        assert [str(e) for _, _, e in b3] == [str(e) for _, _, e in b1]
        fitted = [e for f in r1 for e in f.entities if e.fit is not None]
        assert len(fitted) >= 8 and all(e.states is not None for e in fitted)
        for e in (e for f in r3 for e in f.entities):
            assert e.fit is None and e.sample_segment is None and e.states is None
            assert all(c.fit is None for c in e.configurations)


def test_a_crashed_check_is_raised_after_every_fit(disturbed, monkeypatch):
    """A check that crashes (a bug) in the fit's job is raised as InternalError once
    every entity is fitted, as the second pass raised it: not before a fit's warnings."""
    from ident import validate
    from ident.errors import InternalError
    from ident.logfit import check_logs

    calls = []

    def crash(er, *args, **kwargs):
        calls.append(er.entity)
        if len(calls) == 3:
            raise ValueError("boom")
        return real(er, *args, **kwargs)

    real = validate._check_symmetry
    monkeypatch.setattr(validate, "_check_symmetry", crash)
    with pytest.raises(InternalError, match=r"check symmetry crashed \(ValueError: boom\)"):
        check_logs(disturbed, jobs=1)
    assert len(calls) == 8  # every entity was fitted and checked before the raise


def test_checks_in_the_fit_jobs_warn_as_two_passes(disturbed, tmp_path, monkeypatch):
    """The warnings of the read, of every fit and then of every check, in that order
    (a cut file's data-loss warning, and a warning injected into each fit and check)."""
    from ident import logfit, validate
    from ident.logfit import check_logs, identify_logs

    cut = tmp_path / "cut.mcap"
    data = Path(disturbed[0]).read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    fit_one, check_one = logfit.identify_entity_log, validate._check_fit_percent

    def fit(e, **kwargs):
        warnings.warn(f"fit {e.entity}", UserWarning, stacklevel=2)
        return fit_one(e, **kwargs)

    def check(er, *args):
        warnings.warn(f"check {er.entity}", RuntimeWarning, stacklevel=2)
        return check_one(er, *args)

    monkeypatch.setattr(logfit, "identify_entity_log", fit)
    monkeypatch.setattr(validate, "_check_fit_percent", check)

    def two_passes():
        results, errors = identify_logs([str(cut)], jobs=1)
        return validate_identification(Identification(files=tuple(results)), jobs=1)

    v1, w1 = _recorded(two_passes)
    (_, _, v2), w2 = _recorded(check_logs, [str(cut)], jobs=1)
    assert w2 == w1
    assert _dumps(v2.to_dict()) == _dumps(v1.to_dict())
    names = [e.entity for e in v2.files[0].entities]
    fits = [m for _, m in w2 if m.startswith("fit ")]
    checks = [m for _, m in w2 if m.startswith("check ")]
    assert len(names) >= 4
    assert fits == [f"fit {e}" for e in names] and checks == [f"check {e}" for e in names]
    assert w2[0][0].__name__ == "DataLossWarning"  # the cut file, as it was read
    last_fit = max(i for i, (_, m) in enumerate(w2) if m.startswith("fit "))
    first_check = min(i for i, (_, m) in enumerate(w2) if m.startswith("check "))
    assert last_fit < first_check  # every check's after every fit's
