"""distributed: ``--scheduler`` on a real Dask cluster, logs on a real S3 server.

A :class:`distributed.LocalCluster` of two worker processes and moto's S3 server
(``ThreadedMotoServer``, a real HTTP endpoint the workers reach on their own) are
started once for the module. A small fleet, rotated into two files, with
disturbances, plus one bad file, is uploaded to a bucket; ``ident fit`` and ``ident
check`` through the scheduler on ``s3://`` paths must print the local run's JSON
(the paths aside), a killed worker must cost a retry, not the run, and the errors
(an unreachable scheduler, a missing extra) are one line and exit 2.

Needs the ``dask`` and ``s3`` extras and moto's server (the ``test`` extra); without
them the tests skip saying so (fail under ``IDENT_REQUIRE_ALL=1``).
"""

from __future__ import annotations

import collections
import contextlib
import importlib.util
import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from conftest import ROOT, require

from ident.cli import main
from ident.read import read_log

ENABLE = "pip install -e '.[test,dask,s3]'"


def _have(*modules: str) -> bool:
    return all(importlib.util.find_spec(m) is not None for m in modules)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Four ships, two of them disturbed, rotated into two files; and a bad file."""
    from ident.simulate import simulate_disturbed_fleet

    d = tmp_path_factory.mktemp("fleet")
    truth = simulate_disturbed_fleet(
        d / "day.mcap", 4, 0.5, ("collision", "gap"), 1.0, 7, rotate_s=150
    )
    names = [f["path"] for f in truth.files]
    assert len(names) == 2
    (d / "bad.mcap").write_bytes(b"not an mcap file")
    names.append("bad.mcap")
    return d, sorted(names)  # the order a glob lists them in


@pytest.fixture(scope="module")
def local(fleet):
    """The local run's JSON of fit and check (exit codes too)."""
    d, names = fleet
    paths = [str(d / n) for n in names]
    fit = run(["fit", *paths, "--format", "json", "-q", "--jobs", "1"])
    check = run(["check", *paths, "--format", "json", "-q", "--jobs", "1"])
    assert fit[0] == 2 and check[0] == 2, (fit[2], check[2])  # the bad file
    return {"fit": fit, "check": check}


@pytest.fixture(scope="module")
def cluster():
    require(_have("distributed"), f"needs dask.distributed: {ENABLE}")
    from distributed import Client, LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as c:
        with Client(c) as client:  # the test's own client (the CLI connects its own)
            yield c, client


@pytest.fixture(scope="module")
def s3(fleet):
    """moto's S3 server on a free port with the fleet in ``s3://ident-fleet/day/``."""
    require(_have("s3fs", "moto", "flask", "boto3"), f"needs s3fs and moto[server]: {ENABLE}")
    from moto.server import ThreadedMotoServer

    port = _free_port()
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port)
    server.start()
    env = {
        "AWS_ACCESS_KEY_ID": "testing",
        "AWS_SECRET_ACCESS_KEY": "testing",
        "AWS_DEFAULT_REGION": "us-east-1",
        "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}",
    }
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # before the cluster starts: its workers inherit it
    try:
        import boto3

        s3 = boto3.client("s3", endpoint_url=env["AWS_ENDPOINT_URL"])
        s3.create_bucket(Bucket="ident-fleet")
        d, names = fleet
        for name in names:
            s3.upload_file(str(d / name), "ident-fleet", f"day/{name}")
        yield "s3://ident-fleet/day"
    finally:
        server.stop()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _as_remote(text: str, d, prefix: str) -> dict:
    """The local JSON with the fleet's directory written as the remote prefix."""
    return json.loads(text.replace(str(d), prefix))


@pytest.fixture(scope="module")
def s3_cluster(s3, cluster):
    return s3, cluster  # s3 first: the workers inherit its endpoint


def test_fit_and_check_on_the_cluster_from_s3_give_the_local_json(s3_cluster, fleet, local):
    prefix, (c, _client) = s3_cluster
    d, _ = fleet
    address = c.scheduler_address
    code, out, err = run(["fit", f"{prefix}/*.mcap", "--format", "json", "--scheduler", address])
    assert code == 2, err
    assert json.loads(out) == _as_remote(local["fit"][1], d, prefix)
    d_out = json.loads(out)
    assert d_out["files"][0]["error"]["type"] == "LogReadError"  # bad.mcap: an entry
    assert len(d_out["files"][1]["files"]) == 2  # the rotated files, joined
    assert f"ident: error: {prefix}/bad.mcap: not an MCAP file" in err
    assert "ident: Dask dashboard: http" in err
    # check, the scheduler from the environment, -q: no dashboard line
    env = os.environ.copy()
    os.environ["DASK_SCHEDULER_ADDRESS"] = address
    try:
        code, out, err = run(["check", f"{prefix}/*.mcap", "--format", "json", "-q"])
    finally:
        os.environ.clear()
        os.environ.update(env)
    assert code == 2, err
    assert json.loads(out) == _as_remote(local["check"][1], d, prefix)
    assert "dashboard" not in err


def test_large_files_are_read_in_chunk_ranges_on_the_workers(s3_cluster, fleet, local, monkeypatch):
    """Split into chunk ranges (one task each, only their bytes fetched from S3), the
    rotated files give the local run's JSON: the first file is read in ranges (one
    per chunk), the second (a single chunk) and the bad file whole."""
    from distributed import get_task_stream

    import ident.chunkranges
    from ident.chunkranges import plan_ranges

    prefix, (c, client) = s3_cluster
    d, names = fleet
    good = [d / n for n in names if n != "bad.mcap"]
    monkeypatch.setattr(ident.chunkranges, "RANGE_BYTES", 1)  # a range per chunk
    plans = [plan_ranges(p, 1) for p in good]
    assert plans[0] is not None and plans[1] is None
    n_ranges = len(plans[0].spans)
    assert n_ranges >= 2
    address = c.scheduler_address
    with get_task_stream(client) as stream:
        code, out, err = run(
            ["fit", f"{prefix}/*.mcap", "--format", "json", "-q", "--scheduler", address]
        )
    assert code == 2, err
    assert json.loads(out) == _as_remote(local["fit"][1], d, prefix)
    ran = collections.Counter(str(t["key"]).split("-")[0] for t in stream.data)
    assert ran["_read_range"] == n_ranges, (len(stream.data), ran)
    assert ran["_read"] == 2, ran  # the small file and bad.mcap
    assert ran["_join"] == len(read_log(good[0]).entities)


def test_api_client_gives_the_local_result(cluster, fleet):
    import ident

    c, client = cluster
    d, names = fleet
    paths = [str(d / n) for n in names if n != "bad.mcap"]
    here = ident.check(paths)
    there = ident.check(paths, client=client)
    assert there.to_dict() == here.to_dict()
    by_address = ident.identify(paths, client=c.scheduler_address)
    assert by_address.to_dict() == ident.identify(paths).to_dict()


def test_memory_urls_read_as_local_files(fleet, local):
    require(_have("fsspec"), f"needs fsspec: {ENABLE}")
    import fsspec

    d, names = fleet
    fs = fsspec.filesystem("memory")
    for name in names:
        fs.pipe(f"/ident-test/{name}", (d / name).read_bytes())
    try:
        code, out, err = run(
            ["fit", "memory://ident-test/*.mcap", "--format", "json", "-q", "--jobs", "1"]
        )
    finally:
        fs.rm("/ident-test", recursive=True)
    assert code == 2, err
    assert json.loads(out) == _as_remote(local["fit"][1], d, "memory://ident-test")
    code, _, err = run(["fit", "memory://ident-test/none-*.mcap"])
    assert code == 2 and err.count("\n") == 1 and "no file matches" in err


def test_a_killed_worker_costs_a_retry_not_the_run(cluster, fleet, local):
    c, client = cluster
    d, names = fleet
    pids = client.run(os.getpid)  # worker address -> process id
    killed: list[str] = []
    stop = threading.Event()

    def killer() -> None:
        while not stop.is_set() and not killed:
            for worker, keys in client.processing().items():
                if any(str(k).startswith("_fit") for k in keys):
                    os.kill(pids[worker], signal.SIGKILL)
                    killed.append(worker)
                    return
            time.sleep(0.01)

    thread = threading.Thread(target=killer, daemon=True)
    thread.start()
    try:
        paths = [str(d / n) for n in names]
        code, out, err = run(
            ["fit", *paths, "--format", "json", "-q", "--scheduler", c.scheduler_address]
        )
    finally:
        stop.set()
        thread.join()
    assert killed, "the run ended before a fit task started"
    assert code == 2, err
    assert json.loads(out) == json.loads(local["fit"][1])
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it


def test_an_unreachable_scheduler_is_one_line_exit_2(fleet, monkeypatch):
    require(_have("distributed"), f"needs dask.distributed: {ENABLE}")
    import ident.distributed

    monkeypatch.setattr(ident.distributed, "CONNECT_TIMEOUT_S", 1.0)
    d, names = fleet
    address = f"tcp://127.0.0.1:{_free_port()}"
    code, out, err = run(["check", str(d / names[0]), "--scheduler", address])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("ident: error: cannot reach the Dask scheduler")
    assert address in err


#: In one interpreter: a fit without a scheduler imports nothing of Dask or fsspec;
#: then, with dask.distributed and s3fs made unimportable, asking for either is one
#: line naming the install command.
_SUBPROCESS = """
import contextlib, io, json, sys
from ident.cli import main
code = main(["fit", "logs/rifter_ab.mcap", "--format", "json", "-q", "-o", sys.argv[1]])
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("dask", "distributed", "fsspec", "s3fs"))
for name in ("distributed", "s3fs"):
    sys.modules[name] = None  # as if not installed
out = []
for argv in (["fit", "logs/rifter_ab.mcap", "--scheduler", "tcp://127.0.0.1:1"],
             ["fit", "s3://bucket/day/a.mcap"]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        out.append([main(argv), err.getvalue()])
print(json.dumps([code, loaded, out]))
"""


def _python(code: str, *args: str) -> list:
    env = {k: v for k, v in os.environ.items() if k != "DASK_SCHEDULER_ADDRESS"}
    env["PYTHONPATH"] = str(ROOT)
    done = subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_no_dask_without_a_scheduler_and_a_missing_extra_is_one_line(tmp_path):
    from ident._dist import install_hint

    code, loaded, missing = _python(_SUBPROCESS, str(tmp_path / "fit.json"))
    assert code == 0 and loaded == []
    assert json.loads((tmp_path / "fit.json").read_text())["files"][0]["entities"]
    (dask_code, dask_err), (s3_code, s3_err) = missing
    assert dask_code == 2 and dask_err.count("\n") == 1
    assert install_hint("dask") in dask_err
    assert s3_code == 2 and s3_err.count("\n") == 1
    assert install_hint("s3") in s3_err and "s3://bucket/day/a.mcap" in s3_err
