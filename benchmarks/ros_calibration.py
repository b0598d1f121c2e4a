"""Calibration of ident's intervals on simulated ROS 2 diff-drive recordings.

Writes N robots (default 100) with mcap-ros2-support's writer (tests/ros_fixtures.py),
identifies each with the ros2-diff-drive preset and reports how often the 95 %
intervals of K, tau and dead time hold the truth (target 95 +- 3 %).

    PYTHONPATH=.:tests python benchmarks/ros_calibration.py [N]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import ros_fixtures as rf  # noqa: E402

from ident.mapped import identify_mapped  # noqa: E402

Z = 1.959963984540054


def main(n: int = 100, seed: int = 2025) -> dict:
    rng = np.random.default_rng(seed)
    hits: dict[str, list[bool]] = {"gain": [], "tau": [], "dead": []}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        for i in range(n):
            robot = rf.random_robot(i, rng)
            path = Path(d) / f"r{i}.mcap"
            rf.write_ros2(path, [robot])
            (f,) = identify_mapped(path, preset="ros2-diff-drive").files
            for e, truth in zip(f.entities, (robot.linear, robot.angular), strict=True):
                (c,) = e.configurations
                for key, est, val in (
                    ("gain", c.gain, truth.gain),
                    ("tau", c.tau_s, truth.tau_s),
                    ("dead", c.dead_time_s, rf.truth_dead_time(truth, "log")),
                ):
                    hits[key].append(abs(est.value - val) <= Z * est.stderr)
    out = {k: float(np.mean(v)) for k, v in hits.items()}
    out["all"] = float(np.mean(sum(hits.values(), [])))
    out["intervals"] = sum(len(v) for v in hits.values())
    out["seconds"] = time.perf_counter() - t0
    return out


if __name__ == "__main__":
    r = main(int(sys.argv[1]) if len(sys.argv) > 1 else 100)
    print(
        f"coverage of 95 % intervals over {r['intervals'] // 6} robots x 2 axes: "
        f"K {r['gain']:.1%}, tau {r['tau']:.1%}, dead time {r['dead']:.1%}, "
        f"all {r['all']:.1%} ({r['seconds']:.0f} s)"
    )
