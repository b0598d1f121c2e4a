"""The MCAP reader against the mcap library: speed, memory, conformance, damaged files.

Usage (from the repository root)::

    python benchmarks/bench_read.py                       # 200 k messages, 3 repetitions
    python benchmarks/bench_read.py --messages 2000000    # the 2 M-message log
    python benchmarks/bench_read.py --conformance DIR     # conformance files elsewhere

Four measurements, printed as Markdown:

1. speed and peak RSS on a generated fleet log (seeded; ident.write.LogWriter; 1000
   entities, zstd), each reader in a fresh subprocess, interleaved over the
   repetitions, medians: ident's ``read_log`` (streaming columnar path), the same with
   the JSON decoding in two worker processes (``ident.parallel.read_log(jobs=2)``,
   as ``--jobs 2`` reads; the pool started before the clock, peak RSS of the
   reading process only), its general
   path (``read_messages`` + one ``json.loads`` per topic), ident's record walk alone
   (``read_messages``), mcap's ``NonSeekingReader.iter_messages`` and
   ``make_reader().iter_messages()`` without decoding, and the naive user's path
   (``make_reader().iter_messages()`` + ``json.loads`` per message + one DataFrame
   per entity);
2. the conformance files (``tests/data/mcap-conformance/*/*.mcap``, each with its
   expected ``.json``): how many files each reader reads with exactly the expected
   messages;
3. cut files (a recorder that crashed): a 60 k-message fleet log in 1 MiB chunks
   (several zstd blocks each, so a cut chunk still holds complete messages) cut at
   10 points; messages each reader returns before it stops, and whether it says where;
4. corrupt chunks (one flipped byte in 10 chunks of the same log): what each reader
   does, and whether its error names an offset.

Not a timed test: figures on a loaded machine are rough; ratios within one run hold.
"""

from __future__ import annotations

import argparse
import json
import re
import resource
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
METHODS = (
    "ident.read_log",
    "ident.read_log.jobs2",
    "ident.general",
    "ident.read_messages",
    "mcap.NonSeekingReader",
    "mcap.make_reader",
    "naive",
)


# --------------------------------------------------------------------------- inputs
def fleet_log(
    path: Path, n_messages: int, n_entities: int = 1000, seed: int = 0, chunk_size: int = 64 << 10
) -> int:
    """A seeded fleet: first-order ships, a command every 30 ticks, 1 Hz states."""
    from ident.write import LogWriter

    rng = np.random.default_rng(seed)
    tau = rng.uniform(2.0, 10.0, n_entities)
    vmax = rng.uniform(100.0, 450.0, n_entities)
    names = [f"ship-{i}" for i in range(n_entities)]
    v = np.zeros((n_entities, 3))
    x = rng.normal(0.0, 1e4, (n_entities, 3))
    u = np.zeros((n_entities, 3))
    t0 = 1_700_000_000_000_000_000
    n = 0
    with LogWriter(path, compression="zstd", chunk_size=chunk_size) as log:
        for i, e in enumerate(names):
            log.attributes(t0, e, type_name="Rifter", max_velocity_mps=float(vmax[i]))
            n += 1
        k = 0
        while n < n_messages:
            t = t0 + k * 1_000_000_000
            if k % 30 == 0:
                d = rng.normal(size=(n_entities, 3))
                d /= np.linalg.norm(d, axis=1)[:, None]
                f = rng.uniform(0.0, 1.0, n_entities)
                u = d * (f * vmax)[:, None]
                for i, e in enumerate(names):
                    log.command(t, e, direction=d[i], speed_fraction=float(f[i]), mode="goto")
                    n += 1
            decay = np.exp(-1.0 / tau)[:, None]
            x = x + u - (u - v) * (1.0 - decay) * tau[:, None]
            v = u - (u - v) * decay
            measured = v + rng.normal(0.0, 0.5, v.shape)
            for i, e in enumerate(names):
                log.state(t, e, velocity=measured[i], position=x[i])
                n += 1
            k += 1
    return n


# --------------------------------------------------------------------------- readers
def run_one(method: str, path: str) -> tuple[int, float]:
    """Read ``path`` with ``method``; (messages or rows, seconds; imports not timed)."""
    import pandas as pd
    from mcap.reader import NonSeekingReader, make_reader

    from ident.read import _log_from_messages, read_log, read_messages

    if method == "ident.read_log.jobs2":  # the pool's start is paid once per process
        import os

        from ident import parallel

        parallel.run_each(os.getpid, [()] * 2, jobs=2)
    start = time.perf_counter()
    if method == "ident.read_log":
        log = read_log(path)
        n = sum(t.messages for t in log.topics)
    elif method == "ident.read_log.jobs2":
        log = parallel.read_log(path, jobs=2)
        n = sum(t.messages for t in log.topics)
    elif method == "ident.general":
        log = _log_from_messages(read_messages(path))
        n = sum(t.messages for t in log.topics)
    elif method == "ident.read_messages":
        n = len(read_messages(path))
    elif method == "mcap.NonSeekingReader":
        with open(path, "rb") as f:
            n = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages())
    elif method == "mcap.make_reader":
        with open(path, "rb") as f:
            n = sum(1 for _ in make_reader(f).iter_messages())
    elif method == "naive":
        rows: dict[tuple[str, str], list] = {}
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages():
                obj = json.loads(message.data)
                obj["t_s"] = message.log_time / 1e9
                rows.setdefault((channel.topic, str(obj["entity"])), []).append(obj)
        tables = {key: pd.DataFrame(r) for key, r in rows.items()}
        n = sum(len(t) for t in tables.values())
    else:
        raise SystemExit(f"unknown method {method}")
    return n, time.perf_counter() - start


def measure(method: str, path: Path) -> tuple[int, float, float]:
    """(messages, seconds, peak RSS MiB) of one read in a fresh interpreter."""
    code = (
        "import resource, sys, warnings; sys.path.insert(0, sys.argv[3]);"
        "from bench_read import run_one; warnings.simplefilter('ignore');"
        "n, s = run_one(sys.argv[1], sys.argv[2]);"
        "print(n, s, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, method, str(path), str(Path(__file__).parent)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    return int(out[0]), float(out[1]), float(out[2])


# --------------------------------------------------------------------------- damage
def _expected(json_path: Path) -> int:
    with open(json_path) as f:
        return sum(1 for r in json.load(f)["records"] if r["type"] == "Message")


def _try(method: str, path: Path, file_order: bool = False) -> tuple[int | None, str]:
    """(messages returned or yielded before the reader stopped, what it said)."""
    said = ""
    n = 0
    try:
        if method == "ident":
            from ident.read import read_messages

            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                n = len(read_messages(path))
            said = "; ".join(str(w.message) for w in caught)
        else:
            from mcap.reader import NonSeekingReader, make_reader

            with open(path, "rb") as f:
                reader = (
                    NonSeekingReader(f, validate_crcs=True)
                    if method == "NonSeekingReader"
                    else make_reader(f, validate_crcs=True)
                )
                for _ in reader.iter_messages(log_time_order=not file_order):
                    n += 1
    except Exception as exc:  # what each library raises is the measurement
        said = f"{type(exc).__name__}: {exc}"
        if method == "ident":
            return None, said
    return n, said


_OFFSET = re.compile(r"offset \d+|at \d+|byte \d+|position \d+", re.I)


def conformance(folder: Path) -> list[str]:
    files = sorted(folder.glob("*/*.mcap"))
    if not files:
        return [f"(no conformance files under {folder})"]
    ok = {m: 0 for m in ("ident", "NonSeekingReader", "make_reader")}
    failed: dict[str, list[str]] = {m: [] for m in ok}
    for path in files:
        expected = _expected(path.with_suffix(".json"))
        for method in ok:
            n, said = _try(method, path)
            if n == expected and not said:
                ok[method] += 1
            else:
                failed[method].append(f"{path.parent.name}/{path.name}: {n} of {expected}; {said}")
    lines = [f"| reader | files read exactly (of {len(files)}) | first failures |", "|---|---|---|"]
    for method, count in ok.items():
        first = "; ".join(failed[method][:2]).replace("|", "/")[:300]
        lines.append(f"| {method} | {count} | {first} |")
    return lines


def damaged(path: Path, tmp: Path) -> list[str]:
    from mcap.reader import make_reader

    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = [c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes]
    total = len(__import__("ident.read", fromlist=["read_messages"]).read_messages(path))
    lines = [
        "| damage | reader | messages returned | stops with | names an offset |",
        "|---|---|---|---|---|",
    ]
    cases = []
    for frac in np.linspace(0.1, 0.95, 10):
        cut = tmp / f"cut-{frac:.2f}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        cases.append((f"cut at {frac:.0%}", cut))
    for k in sorted(set(np.linspace(1, len(chunks) - 2, 10).astype(int).tolist())):
        bad = bytearray(data)
        bad[chunks[k] + 200] ^= 0xFF
        p = tmp / f"corrupt-{k}.mcap"
        p.write_bytes(bytes(bad))
        cases.append((f"byte flipped in chunk {k}", p))
    summary: dict[tuple[str, str], list] = {}
    for label, p in cases:
        for method in (
            "ident",
            "ident skip_corrupt",
            "NonSeekingReader",
            "NonSeekingReader file order",
            "make_reader",
            "make_reader file order",
        ):
            if method == "ident skip_corrupt":
                from ident.read import read_messages

                try:
                    with warnings.catch_warnings(record=True) as caught:
                        warnings.simplefilter("always")
                        n = len(read_messages(p, skip_corrupt=True))
                    said = "; ".join(str(w.message) for w in caught)
                except Exception as exc:
                    n, said = None, f"{type(exc).__name__}: {exc}"
            else:
                n, said = _try(method.split(" ")[0], p, method.endswith("file order"))
            kind = "cut" if label.startswith("cut") else "corrupt"
            summary.setdefault((kind, method), []).append((n, said))
            if label in (cases[0][0], cases[10][0]):
                stop = (said or "(nothing)").replace("|", "/")[:140]
                named = "yes" if _OFFSET.search(said) else "no"
                lines.append(f"| {label} | {method} | {n} of {total} | {stop} | {named} |")
    lines += [
        "",
        "| damage (10 files each) | reader | messages returned, total | errors naming an offset |",
    ]
    lines.append("|---|---|---|---|")
    for (kind, method), results in summary.items():
        got = sum(n or 0 for n, _ in results)
        named = sum(1 for _, s in results if _OFFSET.search(s))
        lines.append(f"| {kind} | {method} | {got} | {named}/{len(results)} |")
    return lines


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=200_000, help="fleet log size")
    parser.add_argument("--entities", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3, help="repetitions per reader")
    parser.add_argument(
        "--conformance",
        type=Path,
        default=ROOT / "tests" / "data" / "mcap-conformance",
        help="folder of conformance files (default tests/data/mcap-conformance)",
    )
    parser.add_argument("--work", type=Path, default=None, help="where to write the logs")
    parser.add_argument("--methods", default=",".join(METHODS), help="readers to time")
    args = parser.parse_args(argv)
    import tempfile

    with tempfile.TemporaryDirectory() as tmpdir:
        work = args.work or Path(tmpdir)
        work.mkdir(parents=True, exist_ok=True)
        log = work / f"fleet-{args.messages}-{args.entities}.mcap"
        if not log.exists():
            start = time.perf_counter()
            n = fleet_log(log, args.messages, args.entities)
            print(f"wrote {log.name}: {n} messages in {time.perf_counter() - start:.0f} s")
        size = log.stat().st_size / 2**20
        methods = args.methods.split(",")
        runs: dict[str, list] = {m: [] for m in methods}
        for _ in range(args.repeat):  # interleaved
            for method in methods:
                runs[method].append(measure(method, log))
        print(f"\n## Speed: {log.name} ({size:.0f} MiB), medians of {args.repeat}\n")
        naive = statistics.median(s for _, s, _ in runs["naive"]) if "naive" in runs else None
        print("| reader | messages | s | msg/s | x naive | peak RSS MiB |")
        print("|---|---|---|---|---|---|")
        for method, results in runs.items():
            n = results[0][0]
            s = statistics.median(r[1] for r in results)
            rss = statistics.median(r[2] for r in results)
            ratio = f"{naive / s:.1f}" if naive else "-"
            print(f"| {method} | {n} | {s:.2f} | {n / s:,.0f} | {ratio} | {rss:.0f} |")
        print(f"\n## Conformance: {args.conformance}\n")
        print("\n".join(conformance(args.conformance)))
        damage = work / "damage.mcap"
        if not damage.exists():
            fleet_log(damage, 60_000, 200, seed=1, chunk_size=1 << 20)
        print("\n## Cut and corrupt files (60 k messages, 1 MiB zstd chunks)\n")
        print("\n".join(damaged(damage, work)))
    print(
        f"\n(peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024} MiB)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
