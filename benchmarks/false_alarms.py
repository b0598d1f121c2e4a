"""False alarms of ``ident check``: how often good data fail any check.

Simulates a fleet of good noisy ships -- the seed's hulls, EVE's exact tick update,
the default scenario (steps from rest, a stop, a half-speed oblique step, a
propulsion module on and off) with Gaussian noise on velocity and position -- writes
each to an MCAP log, reads and identifies it, and validates it at the default
thresholds (the positions go to the integration-scheme check). Prints the fraction of
ships failing any check, with a 95 % upper confidence bound, and which checks failed.

The target (docs/checks.md): at most about 2 % of good ships fail any check.

Usage::

    python benchmarks/false_alarms.py            # 200 ships
    python benchmarks/false_alarms.py -n 400 --seed 7

Not a timed test; ``tests/test_validate.py`` runs a reduced, deterministic version.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ident import simulate
from ident.pipeline import identify_entity
from ident.read import read_log
from ident.ships import SEED_FLEET
from ident.validate import CHECK_NAMES, EntityValidation, Thresholds, validate_entity

#: Velocity noise as a fraction of the ship's VMAX, drawn uniformly.
NOISE_V_FRACTION = (0.002, 0.03)
#: Position noise, m, drawn uniformly.
NOISE_X_M = (0.5, 10.0)
#: Sampling: one state per server tick, or a client at 2 Hz.
RATES_HZ = (None, None, 2.0)
MODULES = ("afterburner", "microwarpdrive")


@dataclass(frozen=True, slots=True)
class Trial:
    """One simulated ship and its validation."""

    index: int
    ship: str
    noise_v: float
    noise_x: float
    rate_hz: float | None
    module: str
    seed: int
    validation: EntityValidation

    @property
    def failed(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.validation.checks if c.passed is False)


def trial_settings(n: int, seed: int, rates: tuple = RATES_HZ) -> list[dict]:
    """The fleet: ship, noise, sampling and module of each of ``n`` trials."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        ship = SEED_FLEET[int(rng.integers(len(SEED_FLEET)))]
        out.append(
            {
                "index": i,
                "ship": ship.name,
                "noise_v": float(ship.max_velocity_mps * rng.uniform(*NOISE_V_FRACTION)),
                "noise_x": float(rng.uniform(*NOISE_X_M)),
                "rate_hz": rates[int(rng.integers(len(rates)))],
                "module": MODULES[int(rng.integers(len(MODULES)))],
                "seed": int(rng.integers(2**31)),
            }
        )
    return out


def run_trial(settings: dict, workdir: Path, thresholds: Thresholds | None = None) -> Trial:
    """Simulate, read, identify and validate one ship."""
    path = workdir / f"ship-{settings['index']}.mcap"
    simulate.simulate(
        path,
        settings["ship"],
        rate_hz=settings["rate_hz"],
        noise_v=settings["noise_v"],
        noise_x=settings["noise_x"],
        module_kind=settings["module"],
        seed=settings["seed"],
    )
    log = read_log(path)
    (name, entity), *_ = log.entities.items()
    result = identify_entity(
        name, entity.states, entity.commands, entity.modules, entity.attributes
    )
    validation = validate_entity(result, thresholds, states=entity.states)
    path.unlink()
    return Trial(validation=validation, **settings)


def run(
    n: int = 200,
    seed: int = 0,
    thresholds: Thresholds | None = None,
    *,
    rates: tuple = RATES_HZ,
    progress: bool = False,
) -> list[Trial]:
    """Validate ``n`` good simulated ships; deterministic for a given ``seed``.

    ``rates``: the sampling choices (None: one state per tick; a number: client Hz).
    """
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for s in trial_settings(n, seed, rates):
            out.append(run_trial(s, Path(tmp), thresholds))
            if progress:
                print(f"  {len(out)}/{n} {s['ship']}: {', '.join(out[-1].failed) or 'ok'}",
                      file=sys.stderr, flush=True)  # fmt: skip
    return out


def upper_bound(failures: int, n: int, level: float = 0.95) -> float:
    """One-sided Clopper--Pearson upper bound of a binomial rate."""
    from scipy import stats

    if failures >= n:
        return 1.0
    return float(stats.beta.ppf(level, failures + 1, n - failures))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=200, help="number of ships (default 200)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--progress", action="store_true", help="one line per ship on stderr")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    trials = run(args.n, args.seed, progress=args.progress)
    elapsed = time.perf_counter() - start
    failed = [tr for tr in trials if tr.failed]
    by_check = Counter(name for tr in failed for name in tr.failed)
    n_applied = Counter(
        c.name for tr in trials for c in tr.validation.checks if c.passed is not None
    )
    rate = len(failed) / len(trials)
    print(f"{len(trials)} good simulated ships (seed {args.seed}), {elapsed:.0f} s")
    print(
        f"false-alarm rate (any check failed): {len(failed)}/{len(trials)} = {100 * rate:.1f} % "
        f"(95 % upper bound {100 * upper_bound(len(failed), len(trials)):.1f} %; target <= 2 %)"
    )
    fits = [tr.validation.check("fit_percent").value for tr in trials]
    fits = [f for f in fits if f is not None]
    if fits:
        print(f"lowest fit: {min(fits):.1f} % (threshold {Thresholds().fit_percent_min:g} %)")
    print(f"{'check':<26}{'applied':>8}{'failed':>8}")
    for name in CHECK_NAMES:
        print(f"{name:<26}{n_applied[name]:>8}{by_check[name]:>8}")
    for tr in failed:
        rate_txt = f"{tr.rate_hz:g} Hz" if tr.rate_hz else "tick"
        print(
            f"  #{tr.index} {tr.ship} ({tr.module}, noise {tr.noise_v:.3g} m/s, "
            f"{tr.noise_x:.3g} m, {rate_txt}, seed {tr.seed}): {', '.join(tr.failed)}"
        )
        for c in tr.validation.checks:
            if c.passed is False:
                print(f"      {c.name}: {c.detail}")
    return 0 if rate <= 0.02 else 1


if __name__ == "__main__":
    sys.exit(main())
