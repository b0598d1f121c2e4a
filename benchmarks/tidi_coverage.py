"""Coverage of tau and VMAX 95 % intervals under time dilation and in rotated files.

Issue 9's done-when: with time dilation 0.3 over a third of the recording, base tau
coverage is 95 +- 3 % and the dilation is named (with and without the tick field);
a recording rotated into 3 files gives one result per ship, calibrated.

Fleets of the seed's 20 ships (1 s ticks, 1 m/s and 1 m noise), one file per seed;
the dilation covers the middle third of each file's simulated time.

    python benchmarks/tidi_coverage.py --ships 200      # ~10 files per mode
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import ident  # noqa: E402
from ident.ships import SEED_FLEET  # noqa: E402
from ident.simulate import simulate  # noqa: E402

Z95 = 1.959964


def _score(files, truth, counts):
    for f in files:
        for e in f.entities:
            hull = e.hull
            tau_true, vmax_true = truth.entities[e.entity].configurations[()]
            counts["ships"] += 1
            if hull is None or hull.tau_s is None or hull.tau_s.stderr is None:
                continue
            counts["tau"] += abs(hull.tau_s.value - tau_true) <= Z95 * hull.tau_s.stderr
            counts["vmax"] += abs(hull.vmax_mps.value - vmax_true) <= Z95 * hull.vmax_mps.stderr
            counts["named"] += any(ev.kind == "time_dilation" for ev in e.events)


def run(n_ships: int, mode: str, tmp: str) -> dict:
    counts = {"ships": 0, "tau": 0, "vmax": 0, "named": 0, "results": 0, "dilated": 0}
    names = [s.name for s in SEED_FLEET]
    seed = 0
    while counts["ships"] < n_ships:
        path = os.path.join(tmp, f"{mode}_{seed}.mcap")
        common = dict(ships=names, noise_v=1.0, noise_x=1.0, seed=seed)
        if mode == "rotated":
            truth = simulate(path, rotate_s=150.0, **common)
            paths = [os.path.join(tmp, f["path"]) for f in truth.files]
            files = ident.identify(paths).files
            counts["results"] += sum(len(f.entities) for f in files)
        else:
            end = max(t.end_s for t in simulate(None, **common).entities.values())
            a, b = end / 3, 2 * end / 3  # in simulation s: a third of the recording
            truth = simulate(path, tidi=f"0.3:{a:g}:{b:g}", tick_field=mode == "tick", **common)
            files = ident.identify(path).files
            counts["dilated"] += sum(t.end_s > a for t in truth.entities.values())
        _score(files, truth, counts)
        seed += 1
    return counts


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ships", type=int, default=200, help="ships per mode (default 200)")
    p.add_argument("--modes", default="tick,spacing,rotated")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for mode in args.modes.split(","):
            c = run(args.ships, mode, tmp)
            n = c["ships"]
            line = (
                f"{mode:8s} ships {n:4d}  tau coverage {100 * c['tau'] / n:5.1f} %  "
                f"VMAX coverage {100 * c['vmax'] / n:5.1f} %"
            )
            if mode == "rotated":
                line += f"  results {c['results']} (one per ship: {c['results'] == n})"
            else:
                line += f"  dilation named {c['named']}/{c['dilated']} ships flying in it"
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
