"""benchmarks/run.py --quick runs to completion and writes a well-formed table.

Not a timed test: it checks that the benchmark works (every measured command
succeeds, every row is there with figures in it), not how fast anything is.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

ROWS = [
    "read_log",
    "read_log, 2 jobs",
    "fit per ship",
    "check per ship",
    "report figures per ship",
    "smoother core (steady state)",
    "smoother (auto)",
    "smoother (steady_state)",
    "end to end 0.5x",
    "end to end 1x",
    "end to end 2x",
    "--jobs 2 vs 1",
]
COLUMNS = 8
#: the speed issue's targets, one row each, judged by the run
TARGETS = [
    "read_log >= 600,000 msg/s, one process",
    "read_log >= 600,000 msg/s, 2 jobs (the default on this machine)",
    "read_log >= 11x naive",
    "read_log peak RSS <= output columns + 4 chunks + 300 MB",
    "fit <= 0.012 s per ship",
    "fit faster than naive curve_fit",
    "check <= 2x fit per ship",
    "report figures <= 0.05 s per ship",
    "smoother core >= 300x filterpy",
    "smoother core >= 5 M samples/s",
    "end to end 1x <= 60 s",
    "end to end 1x <= 1.5 GB",
    "end to end linear (time per message within 1.25x over 0.5x-2x)",
    "--jobs 2 >= 1.8x --jobs 1",
]
NUMBER = re.compile(r"\d[\d,]*(\.\d+)?")


def test_quick_benchmark_writes_the_table(tmp_path):
    out = tmp_path / "RESULTS.md"
    committed = ROOT / "benchmarks" / "RESULTS.md"
    before = committed.read_bytes() if committed.exists() else None
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "run.py"),
            "--quick",
            "--out",
            str(out),
            "--workdir",
            str(tmp_path / "work"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    # the committed record is untouched
    assert (committed.read_bytes() if committed.exists() else None) == before

    text = out.read_text(encoding="utf-8")
    assert f"{os.cpu_count()} cores" in text
    for lib in ("ident", "numpy", "scipy", "pandas", "filterpy", "mcap"):
        assert re.search(rf"\b{lib} \d", text), lib
    assert "## Failures" not in text

    results, _, targets = text.partition("## Targets")
    table = [line for line in results.splitlines() if line.startswith("| ")]
    header, body = table[0], table[1:]
    assert header.count("|") == COLUMNS + 1
    cells = {}
    for line in body:
        parts = [p.strip() for p in line.strip().strip("|").split("|")]
        assert len(parts) == COLUMNS, line
        cells[parts[0]] = parts
    assert list(cells) == ROWS

    for name in ROWS[:-1]:
        stage, size, ident, naive, ratio, rss_i, _rss_n, _note = cells[name]
        assert NUMBER.search(size), name
        assert NUMBER.search(ident) and "failed" not in ident, (name, ident)
        assert re.fullmatch(r"[\d,]+ MB", rss_i), (name, rss_i)
        if name in ("end to end 0.5x", "end to end 2x"):  # ident only: linearity
            assert naive == "—" and ratio == "—", (name, naive, ratio)
        elif not name.startswith(("check", "report")):
            assert NUMBER.search(naive) and "failed" not in naive, (name, naive)
            assert re.fullmatch(r"\d+\.\d\dx", ratio), (name, ratio)
    # peak RSS is read from the OS: a Python process with numpy and pandas loaded
    assert all(int(cells[n][5].split()[0].replace(",", "")) > 30 for n in ROWS[:-1])
    # --jobs: measured when the CLI offers it, otherwise said so
    jobs = cells["--jobs 2 vs 1"]
    help_text = subprocess.run(
        [sys.executable, "-m", "ident", "check", "--help"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    ).stdout
    if "--jobs" in help_text:
        assert re.fullmatch(r"\d+\.\d\dx", jobs[4]), jobs
    else:
        assert jobs[2] == "not available"
    # the end-to-end sizes double: 0.5x, 1x, 2x the ships
    ships = [
        int(re.search(r"(\d+) ships", cells[n][1]).group(1))
        for n in ("end to end 0.5x", "end to end 1x", "end to end 2x")
    ]
    assert ships[1] == 2 * ships[0] and ships[2] == 2 * ships[1]
    # every target is judged from the run's own figures
    judged = [line for line in targets.splitlines() if line.startswith("| ")][1:]
    verdicts = {}
    for line in judged:
        what, measured, verdict = (p.strip() for p in line.strip().strip("|").split("|"))
        assert NUMBER.search(measured), line
        verdicts[what] = verdict
    assert list(verdicts) == TARGETS
    assert set(verdicts.values()) <= {"met", "**not met**"}
