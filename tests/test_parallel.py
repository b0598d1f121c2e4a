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
