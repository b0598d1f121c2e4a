"""Coverage of tau and VMAX on disturbed fleets (issue 9, SPEC section 2.1).

Simulates fleets of noisy ships (1 s ticks, 1 m/s and 1 m noise) where three quarters
meet one disturbance each (collision, warp, gap, teleport, session change; see
:func:`ident.simulate.simulate_disturbed_fleet`), identifies every ship and counts
how often the base (hull) tau's and VMAX's 95 % intervals cover the truth, per
parameter and per disturbance kind. It also compares the events named with the
injected ones (every event but a plain gap must be named) and counts the clean ships
with an event claimed, and the ships ``ident check`` fails.

Targets: coverage 95 +- 3 %; every ship has a base tau and VMAX; events claimed on at
most 1 % of clean ships; ``ident check`` fails at most 5 % of the disturbed fleet.

Usage::

    python benchmarks/disturbed_coverage.py               # 10 fleets of 40 ships
    python benchmarks/disturbed_coverage.py --fleets 3 --seed 100

Not a timed test; ``tests/test_disturbed.py`` runs a reduced version.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

from ident.pipeline import identify_entity
from ident.read import read_log
from ident.simulate import simulate_disturbed_fleet

#: Two-sided 95 % normal quantile.
Z95 = 1.959963984540054
#: The kinds a disturbed fleet deals.
KINDS = ("collision", "warp", "gap", "teleport", "session_change")


@dataclass
class Tally:
    """Counts over ships: covered / total per (parameter, kind), events, failures."""

    covered: Counter = field(default_factory=Counter)
    total: Counter = field(default_factory=Counter)
    missing: list = field(default_factory=list)
    named: Counter = field(default_factory=Counter)
    injected: Counter = field(default_factory=Counter)
    extra: Counter = field(default_factory=Counter)
    clean_claimed: int = 0
    clean_ships: int = 0
    check_failed: list = field(default_factory=list)
    ships: int = 0


def _covers(est, truth: float) -> bool:
    if est is None or est.value is None or est.stderr is None:
        return False
    return abs(est.value - truth) <= Z95 * est.stderr


def run_fleet(seed: int, tally: Tally, *, n_ships: int = 40, check: bool = True) -> None:
    """Simulate, identify (and check) one fleet, adding to ``tally``."""
    from ident.validate import validate_entity

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fleet.mcap"
        truth = simulate_disturbed_fleet(path, n_ships=n_ships, seed=seed)
        log = read_log(path)
    for name, e in log.entities.items():
        tr = truth[name]
        kinds = sorted({ev.kind for ev in tr.events}) or ["clean"]
        kind = kinds[0]
        r = identify_entity(name, e.states, e.commands, e.modules, e.attributes)
        tally.ships += 1
        hull = r.hull
        tau = hull.tau_s if hull is not None else None
        vmax = hull.vmax_mps if hull is not None else None
        if tau is None or tau.value is None or vmax is None or vmax.value is None:
            tally.missing.append((seed, name, kind))
        for pname, est, true in (("tau", tau, tr.tau_s), ("vmax", vmax, tr.vmax_mps)):
            ok = _covers(est, true)
            for key in ((pname, kind), (pname, "all")):
                tally.total[key] += 1
                tally.covered[key] += ok
        found = Counter(ev.kind for ev in getattr(r, "events", ()))
        want = Counter(ev.kind for ev in tr.events)
        for k, n in want.items():
            tally.injected[k] += n
            tally.named[k] += min(n, found.get(k, 0))
        for k, n in found.items():
            if n > want.get(k, 0):
                tally.extra[k] += n - want.get(k, 0)
        if not tr.events:
            tally.clean_ships += 1
            tally.clean_claimed += bool(found)
        if check:
            v = validate_entity(r, states=e.states)
            if not v.passed:
                failed = [c.name for c in v.checks if c.passed is False]
                tally.check_failed.append((seed, name, kind, failed))


def report(tally: Tally) -> str:
    lines = [f"{tally.ships} ships"]
    for pname in ("tau", "vmax"):
        parts = []
        for kind in ("all", "clean", *KINDS):
            n = tally.total[(pname, kind)]
            if n:
                parts.append(f"{kind} {tally.covered[(pname, kind)] / n:.1%} ({n})")
        lines.append(f"coverage {pname}: " + ", ".join(parts))
    lines.append(f"ships without a base tau or VMAX: {len(tally.missing)} {tally.missing[:5]}")
    lines.append(
        "events named/injected: "
        + ", ".join(f"{k} {tally.named[k]}/{tally.injected[k]}" for k in sorted(tally.injected))
    )
    lines.append("events claimed beyond the injected: " + str(dict(tally.extra)))
    lines.append(f"clean ships with an event claimed: {tally.clean_claimed}/{tally.clean_ships}")
    if tally.ships:
        lines.append(
            f"ident check fails: {len(tally.check_failed)}/{tally.ships} "
            f"({len(tally.check_failed) / tally.ships:.1%})"
        )
        by = defaultdict(int)
        for *_, kind, failed in tally.check_failed:
            for c in failed:
                by[(kind, c)] += 1
        lines.append("  by kind and check: " + str(dict(by)))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fleets", type=int, default=10)
    p.add_argument("--ships", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-check", action="store_true", help="skip ident check")
    a = p.parse_args(argv)
    tally = Tally()
    for i in range(a.fleets):
        run_fleet(a.seed + i, tally, n_ships=a.ships, check=not a.no_check)
        print(f"fleet {i + 1}/{a.fleets} done", file=sys.stderr, flush=True)
    print(report(tally))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
