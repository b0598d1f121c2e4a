"""``ident check`` of a generated fleet on a Dask LocalCluster of 1 and 2 workers, and locally.

The fleet: ``--files`` recordings of ``--ships`` ships each (benchmarks/_gen.py,
1 Hz server ticks over ``--duration`` s, zstd chunks). Each round runs, interleaved:

- **local**: ``ident check FILES --jobs 1`` in a child process (wall time, and its
  peak RSS from the OS);
- **1 worker**, **2 workers**: ``ident check FILES --scheduler ADDRESS`` in this
  process against a fresh ``distributed.LocalCluster(processes=True,
  threads_per_worker=1)``; each worker's peak RSS from its own
  ``resource.getrusage`` after the run.

It prints the medians, the speed-up of 2 workers over 1 (target >= 1.7x on 2
cores), each worker's peak RSS against one file's decoded (decompressed) size
(target: at most that plus 300 MB), whether the JSON is the local run's, and the
per-message read cost and per-entity fit-and-check cost that docs/scaling.md
builds on. The machine's load (``os.getloadavg``) is printed with every figure.

Usage::

    python benchmarks/bench_dask.py                     # 4 files x 50 ships, 600 s
    python benchmarks/bench_dask.py --files 4 --ships 250 --duration 1800 --rounds 3

Not a timed test. BLAS is pinned to one thread in every process.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _gen import fleet_log  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MB = 1 << 20


def _load() -> str:
    return "load {:.1f} {:.1f} {:.1f}".format(*os.getloadavg())


def decoded_size(path: Path) -> int:
    """The file's chunks' decompressed size, bytes (from its chunk index)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sum(c.uncompressed_size for c in summary.chunk_indexes)


def run_local(paths: list[str], out: Path) -> tuple[float, float]:
    """``ident check --jobs 1`` in a child: (wall s without start-up, its peak RSS MB)."""
    code = (
        "import resource, sys, time\n"
        "t0 = time.perf_counter()\n"
        "from ident.cli import main\n"
        f"main(['check', *sys.argv[1:], '--jobs', '1', '-q', '--format', 'json', '-o', {str(out)!r}])\n"
        "print(time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run(
        [sys.executable, "-c", code, *paths], stdout=subprocess.PIPE, env=env, check=False
    )
    seconds, kb = done.stdout.decode().split()[-2:]
    return float(seconds), int(kb) / 1024


def _warm() -> None:
    """On a worker: fit and check a sample log once (every lazy import done)."""
    import ident

    ident.check(str(ROOT / "logs" / "rifter_ab.mcap"))


def _peak_rss_kb() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def run_cluster(paths: list[str], workers: int) -> tuple[float, list[float], str, dict]:
    """``ident check --scheduler`` on a fresh LocalCluster: (wall s, peak RSS MB per
    worker, JSON, CPU s of each worker, the scheduler and this client during the run)."""
    from distributed import Client, LocalCluster

    from ident.cli import main

    with LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with Client(cluster) as client:
            client.wait_for_workers(workers)
            client.run(_warm)  # imports and first-call costs are not the run
            out = io.StringIO()
            w0 = client.run(time.process_time)
            s0 = client.run_on_scheduler(time.process_time)
            c0 = time.process_time()
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(out):
                main(
                    [
                        "check",
                        *paths,
                        "-q",
                        "--format",
                        "json",
                        "--scheduler",
                        cluster.scheduler_address,
                    ]
                )
            seconds = time.perf_counter() - t0
            # a LocalCluster's scheduler runs in this process: its CPU is the client's
            here = client.run_on_scheduler(os.getpid) == os.getpid()
            cpu = {
                "client": time.process_time() - c0,
                "scheduler": 0.0 if here else client.run_on_scheduler(time.process_time) - s0,
                "workers": [v - w0[k] for k, v in client.run(time.process_time).items()],
            }
            rss = [kb / 1024 for kb in client.run(_peak_rss_kb).values()]
    return seconds, rss, out.getvalue(), cpu


def read_cost(path: str, n_messages: int) -> float:
    """CPU seconds per message of ``read_log`` on one file (in this process, warm)."""
    from ident.read import read_log

    read_log(path)
    t0 = time.process_time()
    read_log(path)
    return (time.process_time() - t0) / n_messages


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--files", type=int, default=4)
    ap.add_argument("--ships", type=int, default=50, help="ships per file")
    ap.add_argument("--duration", type=int, default=600, help="s of recording per file")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument(
        "--range-mib",
        type=float,
        default=None,
        help="read files of twice this size or more in chunk ranges of about it "
        "(ident.chunkranges.RANGE_BYTES; default 64 MiB)",
    )
    args = ap.parse_args(argv)
    if args.range_mib is not None:
        import ident.chunkranges

        ident.chunkranges.RANGE_BYTES = max(1, int(args.range_mib * MB))

    with tempfile.TemporaryDirectory(prefix="bench-dask-") as tmp:
        d = Path(tmp)
        infos, paths = [], []
        for k in range(args.files):
            p = d / f"fleet_{k}.mcap"
            infos.append(fleet_log(p, args.ships, args.duration, seed=100 + k))
            paths.append(str(p))
        sizes = [decoded_size(Path(p)) for p in paths]
        n_msg = sum(i.n_messages for i in infos)
        n_ent = args.files * args.ships
        print(
            f"fleet: {args.files} files x {args.ships} ships x {args.duration} s, "
            f"{n_msg} messages, {sum(i.size_bytes for i in infos) / MB:.1f} MiB on disk, "
            f"largest decoded {max(sizes) / MB:.1f} MiB; cores {os.cpu_count()}; {_load()}"
        )
        from ident.chunkranges import RANGE_BYTES, plan_ranges

        ranges = [plan_ranges(p, RANGE_BYTES) for p in paths]
        print(
            f"chunk ranges of {RANGE_BYTES / MB:g} MiB: "
            + ", ".join(str(len(r.spans)) if r else "whole" for r in ranges)
            + " (per file)"
        )
        per_msg = read_cost(paths[0], infos[0].n_messages)
        print(
            f"read_log: {per_msg * 1e6:.2f} CPU us/message ({1 / per_msg / 1e3:.0f} k msg/s); {_load()}"
        )

        times: dict[str, list[float]] = {"local": [], "1 worker": [], "2 workers": []}
        rss: dict[str, list[float]] = {k: [] for k in times}
        same = True
        cpus: dict[int, list[dict]] = {1: [], 2: []}
        local_json = d / "local.json"
        for r in range(args.rounds):
            t, m = run_local(paths, local_json)
            times["local"].append(t)
            rss["local"].append(m)
            for w in (1, 2):
                t, ms, text, cpu = run_cluster(paths, w)
                cpus[w].append(cpu)
                key = f"{w} worker" + ("s" if w > 1 else "")
                times[key].append(t)
                rss[key].extend(ms)
                same &= json.loads(text) == json.loads(local_json.read_text())
            print(
                f"round {r + 1}: "
                + ", ".join(f"{k} {v[-1]:.1f} s" for k, v in times.items())
                + f"; {_load()}"
            )

        med = {k: statistics.median(v) for k, v in times.items()}
        limit = max(sizes) / MB + 300
        print("\n| run | wall s (median) | per entity s | peak RSS MB (max) |")
        print("|---|---|---|---|")
        for k in times:
            print(f"| {k} | {med[k]:.1f} | {med[k] / n_ent:.3f} | {max(rss[k]):.0f} |")
        speedup = med["1 worker"] / med["2 workers"]
        print(
            f"\nspeed-up 2 workers / 1 worker: {speedup:.2f}x (target >= 1.7x); "
            f"2 workers / local: {med['local'] / med['2 workers']:.2f}x"
        )
        print(
            f"largest worker peak RSS {max(rss['1 worker'] + rss['2 workers']):.0f} MB; "
            f"limit (one file decoded + 300 MB) {limit:.0f} MB"
        )
        print(
            f"per entity (fit + check, one worker): {med['1 worker'] / n_ent:.3f} s; "
            f"per message (read): {per_msg * 1e6:.2f} CPU us"
        )
        # CPU accounting, which the machine's load does not distort: on C free cores a
        # run takes at least max(busiest worker, all its processes' CPU / C)
        cores = os.cpu_count() or 1
        bound = {}
        for w in (1, 2):
            c = cpus[w][-1]
            total = sum(c["workers"]) + c["client"] + c["scheduler"]
            bound[w] = max(max(c["workers"]), total / cores)
            print(
                f"{w} worker(s) CPU s: workers {', '.join(f'{x:.1f}' for x in c['workers'])}, "
                f"scheduler and client {c['scheduler'] + c['client']:.1f}; "
                f"on {cores} free cores at least {bound[w]:.1f} s"
            )
        print(
            f"CPU-bound speed-up 2 workers / 1 worker on {cores} free cores: "
            f"{bound[1] / bound[2]:.2f}x"
        )
        per_entity_cpu = sum(cpus[1][-1]["workers"]) / n_ent
        samples = sum(i.n_states for i in infos) / n_ent
        print(
            f"worker CPU per entity (read, fit, check; {samples:.0f} samples each): "
            f"{per_entity_cpu:.3f} s, {per_entity_cpu / samples * 1e3:.3f} ms per sample"
        )
        print(f"JSON identical to the local run: {same}; {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
