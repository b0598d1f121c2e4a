"""ident against a naive baseline, stage by stage and end to end: the record of speed.

Usage (from the repository root)::

    python benchmarks/run.py            # full sizes (tens of minutes), writes benchmarks/RESULTS.md
    python benchmarks/run.py --quick    # small sizes, a minute or less
    python benchmarks/run.py --quick --out /tmp/RESULTS.md --workdir /tmp/bench-logs

Not a test (``tests/test_benchmarks.py`` runs ``--quick`` once, to see it works).
Every input is generated here, seeded: fleet recordings by :mod:`_gen` (1 Hz server
ticks, noisy velocity and position, random commands, declared attributes) and a
seed-fleet log by :func:`ident.simulate.simulate` (each of the seed's hulls through
the default scenario, with its propulsion module, noisy).

Every measured command runs in its own process (``sys.executable``); its wall time
and its peak RSS (``ru_maxrss`` from ``os.wait4``, read from the OS per process) are
recorded, and in-process timings (which exclude start-up and imports) where the step
prints them. ident and the baseline (:mod:`naive`) run interleaved in one run, on the
same files, the same number of times each (the order alternates between
repetitions); the tables give medians, and the largest peak RSS.

Stages
------
- ``read_log``: :func:`ident.read.read_log` against ``naive.read_tables``
  (``iter_messages`` + ``json.loads`` + pandas), messages per second.
- fit per ship: :func:`ident.identify` minus ``read_log`` (same process, its modules
  imported before the clock starts, as the baseline's are), against ``curve_fit`` per
  segment and axis (``naive.fit_all``), seconds per ship.
- check per ship: wall time of ``ident check`` minus ``ident fit`` on the same log,
  per ship (no baseline; shown as a multiple of the fit).
- report figures per ship: ``ident report`` minus ``ident check``, per ship.
- smoother: its core (the filter and smoother as :func:`ident.smooth.smooth` runs
  them, the targets' measure) and :func:`ident.smooth.smooth` itself (noise given),
  each timed after one untimed call, against filterpy's ``batch_filter`` +
  ``rts_smoother`` per axis, 3-axis samples per second.
- end to end: ``ident check`` on a 1000-ship, 1-hour, 1 Hz recording (3.6 M state
  messages) against ``python benchmarks/naive.py`` (read and fit, no checks; once),
  and at 0.5x and 2x the ships (ident only: linearity in messages), wall time, state
  messages per second, peak RSS. ident runs twice per size, the sizes in one order
  and then the reverse, and the table gives medians: the machine's speed can drift
  by tens of per cent over a run, and this spreads a drift over every size.
- ``--jobs`` scaling: ``ident check --jobs 1`` against ``--jobs 2`` on the 1x
  recording, each twice (1, 2, 2, 1), where ``ident check --help`` offers ``--jobs``.

The exit code is 0 when every measured command succeeded (``ident check`` may exit
1, a failed check, without failing the benchmark), 1 otherwise (the table is still
written, with the failure in its cell).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import _gen  # noqa: E402

sys.path.insert(0, str(ROOT))
from ident._dist import DISTRIBUTION  # noqa: E402 - the name pip knows ident by

LIBRARIES = ("ident", "numpy", "scipy", "pandas", "filterpy", "mcap", "zstandard", "matplotlib")

#: sizes: full run, --quick
SIZES = {
    "full": {
        "read": (1000, 1999),  # ships, duration s: 2 M messages (the log)
        "fleet_copies": 2,  # the seed fleet x 2: 40 ships
        "smooth": 20_000,
        "e2e": (1000, 3599),  # 3.6 M state messages at 1x
        "repeat": 3,
    },
    "quick": {
        "read": (20, 49),
        "fleet_copies": 0,  # 2 ships only
        "smooth": 1_000,
        "e2e": (4, 59),
        "repeat": 1,
    },
}
E2E_FACTORS = (0.5, 1.0, 2.0)


# --------------------------------------------------------------------------- running


@dataclass
class Run:
    """One measured process."""

    argv: list[str]
    wall_s: float
    maxrss_mb: float
    returncode: int
    out: dict = field(default_factory=dict)
    error: str = ""

    def ok(self, allowed: tuple[int, ...] = (0,)) -> bool:
        return self.returncode in allowed and not self.error


def measure(argv: list[str], timeout_s: float, allowed: tuple[int, ...] = (0,)) -> Run:
    """Run ``argv`` in a child process; wall time and the child's own peak RSS."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=err, env=env, cwd=ROOT)
        status = rusage = None
        while True:
            pid, status, rusage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() - t0 > timeout_s:
                proc.kill()
                _, status, rusage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.02)
        wall = time.perf_counter() - t0
        proc.returncode = code = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout = out.read().decode(errors="replace")
        stderr = err.read().decode(errors="replace")
    run = Run(argv, wall, rusage.ru_maxrss / 1024.0, code)  # ru_maxrss: KiB on Linux
    if wall > timeout_s:
        run.error = f"timed out after {timeout_s:.0f} s"
    elif code not in allowed:
        last = (stderr.strip().splitlines() or ["(no output)"])[-1]
        run.error = f"exit {code}: {last[:120]}"
    lines = stdout.strip().splitlines()
    if lines and lines[-1].startswith("{"):
        try:
            run.out = json.loads(lines[-1])
        except json.JSONDecodeError:
            pass
    return run


def child(*args: str) -> list[str]:
    return [sys.executable, str(HERE / "_child.py"), *args]


def ident_cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "ident", *args]


def has_jobs() -> bool:
    """True if ``ident check --help`` offers ``--jobs``."""
    r = subprocess.run(
        ident_cli("check", "--help"),
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")},
        cwd=ROOT,
        check=False,
    )
    return "--jobs" in r.stdout


# --------------------------------------------------------------------------- results


class Results:
    """The measured runs by key, and the failures."""

    def __init__(self) -> None:
        self.runs: dict[str, list[Run]] = {}
        self.failures: list[str] = []

    def add(self, key: str, run: Run, allowed: tuple[int, ...] = (0,)) -> None:
        self.runs.setdefault(key, []).append(run)
        status = "ok" if run.ok(allowed) else run.error
        print(f"  {key:<28} {run.wall_s:8.2f} s  {run.maxrss_mb:8.0f} MB  {status}", flush=True)
        if not run.ok(allowed):
            self.failures.append(f"{key}: {run.error}")

    def good(self, key: str) -> list[Run]:
        return [r for r in self.runs.get(key, []) if not r.error]

    def error(self, key: str) -> str | None:
        bad = [r.error for r in self.runs.get(key, []) if r.error]
        return bad[0] if bad else (None if key in self.runs else "not run")

    def median(self, key: str, what: str = "wall_s") -> float | None:
        vals = [r.wall_s if what == "wall_s" else r.out.get(what) for r in self.good(key)]
        vals = [v for v in vals if v is not None]
        return statistics.median(vals) if vals else None

    def rss(self, key: str) -> float | None:
        vals = [r.maxrss_mb for r in self.runs.get(key, [])]
        return max(vals) if vals else None


def _n(x: float | None, fmt: str) -> str:
    return "—" if x is None else format(x, fmt)


def _mb(x: float | None) -> str:
    return "—" if x is None else f"{x:,.0f} MB"


# --------------------------------------------------------------------------- the run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (seconds, not minutes)")
    parser.add_argument(
        "--out", type=Path, default=HERE / "RESULTS.md", help="the table (Markdown)"
    )
    parser.add_argument("--workdir", type=Path, help="keep (and reuse) the generated logs here")
    parser.add_argument("--repeat", type=int, help="repetitions of each stage per side")
    parser.add_argument(
        "--timeout", type=float, default=3600.0, help="limit per measured command, s"
    )
    parser.add_argument(
        "--e2e-scale",
        type=float,
        default=1.0,
        help="scale the end-to-end ship counts (e.g. 0.25 on a busy machine); default 1",
    )
    parser.add_argument("--note", default="", help="a line for the header (e.g. machine load)")
    args = parser.parse_args(argv)
    mode = "quick" if args.quick else "full"
    size = SIZES[mode]
    repeat = args.repeat or size["repeat"]
    started = _dt.datetime.now(_dt.timezone.utc)
    load_start = os.getloadavg()

    tmp = None
    if args.workdir:
        work = args.workdir
        work.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="ident-bench-")
        work = Path(tmp.name)
    try:
        res = Results()
        text = _run_all(args, size, repeat, work, res)
    finally:
        if tmp is not None:
            tmp.cleanup()
    load_end = os.getloadavg()
    header = _header(mode, repeat, started, load_start, load_end, args)
    doc = header + text
    if res.failures:
        doc += "\n## Failures\n\n" + "".join(f"- {f}\n" for f in res.failures)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(doc, encoding="utf-8")
    print()
    print(doc)
    print(f"written: {args.out}")
    return 1 if res.failures else 0


def _run_all(args, size: dict, repeat: int, work: Path, res: Results) -> str:
    timeout = args.timeout
    print("generating logs ...", flush=True)
    t0 = time.perf_counter()
    read_path, read_info = _gen.cached_fleet_log(work, *size["read"])
    fleet_path = _seed_fleet(work, size["fleet_copies"])
    n_fleet = _count_entities(fleet_path)
    n_e2e, dur_e2e = size["e2e"]
    e2e = []
    for factor in E2E_FACTORS:
        n = max(1, round(n_e2e * factor * args.e2e_scale))
        path, info = _gen.cached_fleet_log(work, n, dur_e2e, seed=1)
        e2e.append((factor, path, info))
    print(f"  {time.perf_counter() - t0:.1f} s", flush=True)

    out_dir = work / "out"
    out_dir.mkdir(exist_ok=True)
    print(f"stages, {repeat} repetition(s) per side, interleaved ...", flush=True)
    for r in range(repeat):
        sides = ("ident", "naive") if r % 2 == 0 else ("naive", "ident")
        for side in (*sides, "ident-jobs2") if r % 2 == 0 else ("ident-jobs2", *sides):
            res.add(f"read/{side}", measure(child("read", side, str(read_path)), timeout))
        for side in sides:
            res.add(f"fit/{side}", measure(child("fit", side, str(fleet_path)), timeout))
        fleet = str(fleet_path)
        js = str(out_dir / "out.json")
        res.add(
            "cli/fit", measure(ident_cli("fit", fleet, "-q", "--format", "json", "-o", js), timeout)
        )
        res.add(
            "cli/check",
            measure(ident_cli("check", fleet, "-q", "--format", "json", "-o", js), timeout, (0, 1)),
            (0, 1),
        )
        html = str(out_dir / "report.html")
        res.add("cli/report", measure(ident_cli("report", fleet, "-q", "-o", html), timeout))
        smooth_sides = ("ident-core", "ident-auto", "ident-steady_state", "naive")
        for side in smooth_sides if r % 2 == 0 else smooth_sides[::-1]:
            res.add(f"smooth/{side}", measure(child("smooth", side, str(size["smooth"])), timeout))

    print("end to end (ident check against naive.py) ...", flush=True)
    # ident twice per size, the second pass in the reverse order (0.5, 1, 2, then
    # 2, 1, 0.5), so that a drift of the machine's speed during the run falls on
    # every size alike; medians. The baseline once, at 1x.
    order = list(enumerate(e2e))
    for pass_, (i, (factor, path, _info)) in enumerate(order + order[::-1]):
        runs = {
            "ident": lambda p=path: measure(
                ident_cli("check", str(p), "-q", "-o", js), timeout, (0, 1)
            ),
            "naive": lambda p=path: measure(
                [sys.executable, str(HERE / "naive.py"), str(p)], timeout
            ),
        }
        # the baseline at the 1x size only (about 11 minutes there): the other sizes
        # measure ident's linearity, not a ratio
        sides = ("ident", "naive") if i % 2 == 0 else ("naive", "ident")
        for side in sides if factor == 1 and pass_ < len(order) else ("ident",):
            res.add(f"e2e{factor}/{side}", runs[side](), (0, 1) if side == "ident" else (0,))

    jobs = has_jobs()
    if jobs:
        print("--jobs scaling on the 1x recording ...", flush=True)
        path = e2e[1][1]
        for j in (1, 2, 2, 1):  # each twice, ABBA (a drift falls on both alike); medians
            res.add(
                f"jobs{j}",
                measure(
                    ident_cli("check", str(path), "-q", "--jobs", str(j), "-o", js),
                    timeout,
                    (0, 1),
                ),
                (0, 1),
            )
    return _tables(res, size, read_info, n_fleet, e2e, jobs)


def _seed_fleet(work: Path, copies: int) -> Path:
    """The seed's hulls through the default scenario, noisy (``copies`` x 20 ships, or 2)."""
    from ident.ships import SEED_FLEET
    from ident.simulate import simulate

    names = [s.name for s in SEED_FLEET] * copies if copies else ["Rifter", "Thorax"]
    path = work / f"seed_fleet_{len(names)}.mcap"
    if not path.exists():
        simulate(path, ships=names, noise_v=1.0, noise_x=5.0, seed=3)
    return path


def _count_entities(path: Path) -> int:
    from ident.read import read_log

    return len(read_log(path).entities)


def _ratio(naive: float | None, ident: float | None) -> str:
    """naive time / ident time: how many times faster ident is (equal work)."""
    if naive is None or ident is None or ident <= 0:
        return "—"
    return f"{naive / ident:.2f}x"


def _tables(res: Results, size: dict, read_info, n_fleet: int, e2e: list, jobs: bool) -> str:
    rows = []

    def row(stage, what, ident, naive, ratio, rss_i, rss_n, note=""):
        rows.append(
            f"| {stage} | {what} | {ident} | {naive} | {ratio} | {rss_i} | {rss_n} | {note} |"
        )

    def cell(key: str, value: str) -> str:
        err = res.error(key)
        return value if err is None else f"failed ({err})"

    # read_log
    ti, tn = res.median("read/ident", "seconds"), res.median("read/naive", "seconds")
    m = read_info.n_messages
    row(
        "read_log",
        f"{m:,} msgs, {read_info.n_ships} ships, {read_info.size_bytes / 2**20:.0f} MiB",
        cell("read/ident", f"{m / ti:,.0f} msg/s" if ti else "—"),
        cell("read/naive", f"{m / tn:,.0f} msg/s" if tn else "—"),
        _ratio(tn, ti),
        _mb(res.rss("read/ident")),
        _mb(res.rss("read/naive")),
        "in-process time, excluding start-up",
    )
    tj = res.median("read/ident-jobs2", "seconds")
    start = res.median("read/ident-jobs2", "pool_start_s")
    workers_mb = res.median("read/ident-jobs2", "workers_peak_mb")
    row(
        "read_log, 2 jobs",
        f"{m:,} msgs, the same log",
        cell("read/ident-jobs2", f"{m / tj:,.0f} msg/s" if tj else "—"),
        cell("read/naive", f"{m / tn:,.0f} msg/s" if tn else "—"),
        _ratio(tn, tj),
        _mb(res.rss("read/ident-jobs2")),
        _mb(res.rss("read/naive")),
        "`ident.parallel.read_log(jobs=2)`, as `ident check` reads on 2 cores: JSON decoded "
        f"in 2 worker processes (each at most {_mb(workers_mb)}); their pool's start "
        f"({_n(start, '.2f')} s) not timed, as imports are not",
    )
    # fit per ship
    fi, fn = res.median("fit/ident", "fit_s"), res.median("fit/naive", "fit_s")
    per_i = fi / n_fleet if fi is not None else None
    per_n = fn / n_fleet if fn is not None else None
    row(
        "fit per ship",
        f"seed fleet, {n_fleet} ships",
        cell("fit/ident", f"{_n(per_i, '.4f')} s"),
        cell("fit/naive", f"{_n(per_n, '.4f')} s"),
        _ratio(per_n, per_i),
        _mb(res.rss("fit/ident")),
        _mb(res.rss("fit/naive")),
        "ident: identify() minus read_log(); naive: curve_fit per segment and axis",
    )
    # check, report per ship (CLI walls)
    wf, wc, wr = res.median("cli/fit"), res.median("cli/check"), res.median("cli/report")
    check = (wc - wf) / n_fleet if wc is not None and wf is not None else None
    row(
        "check per ship",
        f"seed fleet, {n_fleet} ships",
        cell("cli/check", f"{_n(check, '.4f')} s"),
        "—",
        "—",
        _mb(res.rss("cli/check")),
        "—",
        "`ident check` minus `ident fit` wall"
        + (f"; check / fit = {check / per_i:.1f}" if check is not None and per_i else ""),
    )
    figs = (wr - wc) / n_fleet if wr is not None and wc is not None else None
    row(
        "report figures per ship",
        f"seed fleet, {n_fleet} ships",
        cell("cli/report", f"{_n(figs, '.4f')} s"),
        "—",
        "—",
        _mb(res.rss("cli/report")),
        "—",
        "`ident report` minus `ident check` wall",
    )
    # smoother
    n_s = size["smooth"]
    tn = res.median("smooth/naive", "seconds")
    for method in ("core", "auto", "steady_state"):
        key = f"smooth/ident-{method}"
        ti = res.median(key, "seconds")
        row(
            "smoother core (steady state)" if method == "core" else f"smoother ({method})",
            f"{n_s:,} samples x 3 axes, 10 Hz",
            cell(key, f"{n_s / ti:,.0f} samples/s" if ti else "—"),
            cell("smooth/naive", f"{n_s / tn:,.0f} samples/s" if tn else "—"),
            _ratio(tn, ti),
            _mb(res.rss(key)),
            _mb(res.rss("smooth/naive")),
            (
                "filter + smoother as smooth() runs them, gains solved in the call"
                if method == "core"
                else "`smooth(method=...)`"
            )
            + "; noise given, after one untimed call; naive: filterpy batch_filter + "
            "rts_smoother",
        )
    # end to end
    for factor, _path, info in e2e:
        ki, kn = f"e2e{factor}/ident", f"e2e{factor}/naive"
        wi, wn = res.median(ki), res.median(kn)
        per_m = f"{wi / info.n_messages * 1e6:.1f} s per M msgs" if wi else ""
        row(
            f"end to end {factor:g}x",
            f"{info.n_states:,} states, {info.n_ships} ships, {info.duration_s + 1:.0f} s at 1 Hz, "
            f"{info.size_bytes / 2**20:.0f} MiB",
            cell(ki, f"{_n(wi, '.1f')} s ({info.n_states / wi:,.0f} msg/s)" if wi else "—"),
            cell(kn, f"{_n(wn, '.1f')} s ({info.n_states / wn:,.0f} msg/s)" if wn else "—")
            if factor == 1
            else "—",
            _ratio(wn, wi),
            _mb(res.rss(ki)),
            _mb(res.rss(kn)),
            (
                "`ident check` (all checks) vs naive.py (read + fit only); "
                if factor == 1
                else "`ident check` (all checks), for linearity (naive.py at 1x only); "
            )
            + per_m,
        )
    # jobs
    if jobs:
        w1, w2 = res.median("jobs1"), res.median("jobs2")
        row(
            "--jobs 2 vs 1",
            f"end to end 1x ({e2e[1][2].n_ships} ships)",
            cell("jobs2", f"{_n(w2, '.1f')} s"),
            cell("jobs1", f"{_n(w1, '.1f')} s (--jobs 1)"),
            _ratio(w1, w2),
            _mb(res.rss("jobs2")),
            _mb(res.rss("jobs1")),
            "speed-up from 1 to 2 jobs (the naive column holds --jobs 1)",
        )
    else:
        row(
            "--jobs 2 vs 1",
            "—",
            "not available",
            "—",
            "—",
            "—",
            "—",
            "`ident check --help` has no --jobs",
        )

    head = (
        "| stage | size | ident | naive | ident speed-up | ident peak RSS | naive peak RSS | notes |\n"
        "|---|---|---|---|---|---|---|---|\n"
    )
    text = "## Results\n\n" + head + "\n".join(rows) + "\n"
    return text + _targets(res, size, read_info, n_fleet, e2e, jobs)


def _targets(res: Results, size: dict, read_info, n_fleet: int, e2e: list, jobs: bool) -> str:
    """Each of the speed issue's targets against what this run measured."""
    rows = []

    def target(what: str, value: float | None, shown: str, ok) -> None:
        if value is None:
            verdict = "not measured"
        else:
            verdict = "met" if ok(value) else "**not met**"
        rows.append(f"| {what} | {shown if value is not None else '—'} | {verdict} |")

    ti, tn = res.median("read/ident", "seconds"), res.median("read/naive", "seconds")
    m = read_info.n_messages
    rate = m / ti if ti else None
    target(
        "read_log >= 600,000 msg/s, one process",
        rate,
        f"{rate or 0:,.0f} msg/s",
        lambda v: v >= 6e5,
    )
    tj = res.median("read/ident-jobs2", "seconds")
    rate2 = m / tj if tj else None
    target(
        "read_log >= 600,000 msg/s, 2 jobs (the default on this machine)",
        rate2,
        f"{rate2 or 0:,.0f} msg/s",
        lambda v: v >= 6e5,
    )
    ratio = tn / ti if ti and tn else None
    target("read_log >= 11x naive", ratio, f"{ratio or 0:.1f}x", lambda v: v >= 11)
    out_mb = res.median("read/ident", "columns_mb")
    chunk_mb = res.median("read/ident", "largest_chunk_mb")
    rss = res.rss("read/ident")
    if out_mb is not None and chunk_mb is not None and rss is not None:
        bound = out_mb + 4 * chunk_mb + 300
        target(
            "read_log peak RSS <= output columns + 4 chunks + 300 MB",
            rss,
            f"{rss:,.0f} MB (bound {bound:,.0f} MB: columns {out_mb:,.0f} MB, "
            f"chunk {chunk_mb:,.1f} MB)",
            lambda v: v <= bound,
        )
    fi, fn = res.median("fit/ident", "fit_s"), res.median("fit/naive", "fit_s")
    per_i = fi / n_fleet if fi is not None else None
    target("fit <= 0.012 s per ship", per_i, f"{per_i or 0:.4f} s", lambda v: v <= 0.012)
    faster = fn / fi if fi and fn else None
    target("fit faster than naive curve_fit", faster, f"{faster or 0:.2f}x", lambda v: v > 1)
    wf, wc, wr = res.median("cli/fit"), res.median("cli/check"), res.median("cli/report")
    check = (wc - wf) / n_fleet if wc is not None and wf is not None else None
    mult = check / per_i if check is not None and per_i else None
    target("check <= 2x fit per ship", mult, f"{mult or 0:.2f}x", lambda v: v <= 2)
    figs = (wr - wc) / n_fleet if wr is not None and wc is not None else None
    target("report figures <= 0.05 s per ship", figs, f"{figs or 0:.4f} s", lambda v: v <= 0.05)
    tn = res.median("smooth/naive", "seconds")
    ts = res.median("smooth/ident-core", "seconds")
    sr = tn / ts if tn and ts else None
    target("smoother core >= 300x filterpy", sr, f"{sr or 0:,.0f}x", lambda v: v >= 300)
    sps = size["smooth"] / ts if ts else None
    target("smoother core >= 5 M samples/s", sps, f"{sps or 0:,.0f} samples/s", lambda v: v >= 5e6)
    one = next(((p, i) for f, p, i in e2e if f == 1.0), None)
    full = one is not None and one[1].n_ships == size["e2e"][0]
    if one is not None:
        wi = res.median("e2e1.0/ident")
        r1 = res.rss("e2e1.0/ident")
        if not full:  # a 60 s target for 1000 ships says nothing about fewer
            scaled = f"not judged: end to end ran {one[1].n_ships} ships, not {size['e2e'][0]}"
            rows.append(f"| end to end 1x <= 60 s | {wi or 0:.1f} s | {scaled} |")
            rows.append(f"| end to end 1x <= 1.5 GB | {r1 or 0:,.0f} MB | {scaled} |")
        else:
            target("end to end 1x <= 60 s", wi, f"{wi or 0:.1f} s", lambda v: v <= 60)
            target("end to end 1x <= 1.5 GB", r1, f"{r1 or 0:,.0f} MB", lambda v: v <= 1536)
    per = [
        (f, res.median(f"e2e{f}/ident") / i.n_messages)
        for f, _p, i in e2e
        if res.median(f"e2e{f}/ident")
    ]
    if len(per) == len(e2e) and len(per) > 1:
        spread = max(v for _f, v in per) / min(v for _f, v in per)
        target(
            "end to end linear (time per message within 1.25x over 0.5x-2x)",
            spread,
            f"{spread:.2f}x",
            lambda v: v <= 1.25,
        )
    if jobs:
        w1, w2 = res.median("jobs1"), res.median("jobs2")
        sp = w1 / w2 if w1 and w2 else None
        target("--jobs 2 >= 1.8x --jobs 1", sp, f"{sp or 0:.2f}x", lambda v: v >= 1.8)
    head = "| target | measured | verdict |\n|---|---|---|\n"
    intro = "The speed issue's targets, at the full sizes, against this run.\n\n"
    if size is SIZES["quick"]:
        intro = (
            "The speed issue's targets hold at the full sizes: at --quick sizes start-up "
            "dominates and these verdicts say nothing.\n\n"
        )
    return "\n## Targets\n\n" + intro + head + "\n".join(rows) + "\n"


def _header(mode, repeat, started, load_start, load_end, args) -> str:
    cores = os.cpu_count()
    versions = []
    for lib in LIBRARIES:
        try:
            dist = DISTRIBUTION if lib == "ident" else lib  # ident's is ident-sysid
            versions.append(f"{lib} {metadata.version(dist)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{lib} (not installed)")
    # the load at the end includes the run's own last command (on every core): only the
    # load before the run says whether other work shared the machine
    loaded = load_start[0] > 0.5 * (cores or 1)
    lines = [
        "# ident benchmarks",
        "",
        f"Written by `python benchmarks/run.py{' --quick' if mode == 'quick' else ''}` "
        f"({mode} sizes, {repeat} repetition(s) per side of every stage; end to end, ident "
        "twice per size (the sizes in one order, then the reverse) and naive.py once, --jobs 1 "
        "and 2 twice each (1, 2, 2, 1); medians; peak RSS is the largest over the runs, from "
        "the OS per process).",
        "",
        f"- started {started:%Y-%m-%d %H:%M} UTC; machine: {cores} cores, "
        f"{platform.machine()}, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}",
        f"- load average (1 min) {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end "
        "(which includes the run's own last command)"
        + (
            ": the machine was loaded by other work during the run, so the figures are rough"
            if loaded
            else ""
        ),
        "- " + ", ".join(versions),
    ]
    if args.e2e_scale != 1.0:
        lines.append(f"- end-to-end ship counts scaled by {args.e2e_scale:g} (`--e2e-scale`)")
    if args.note:
        lines.append(f"- {args.note}")
    lines += [
        "",
        "ident speed-up = naive time / ident time on the same input (above 1: ident is faster).",
        "",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
