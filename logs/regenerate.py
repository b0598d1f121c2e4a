"""Regenerate the sample logs of ``logs/`` with ident's simulator (deterministic).

Usage (from the repository root)::

    .venv/bin/python logs/regenerate.py                  # all logs, into logs/
    .venv/bin/python logs/regenerate.py rifter_ab orbit  # some of them
    .venv/bin/python logs/regenerate.py --out /tmp/logs  # somewhere else

Each log ``NAME.mcap`` comes with ``NAME.truth.json``, the true parameters
(:meth:`ident.simulate.SimulationTruth.to_dict`). ``tests/test_simulate.py`` rebuilds
every log into a temporary directory and checks that its messages and its truth are
identical to the committed ones. The recipes are in :data:`RECIPES`; logs/README.md
lists them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ident.ships import SEED_FLEET
from ident.simulate import SimulationTruth, simulate

HERE = Path(__file__).resolve().parent

#: name -> keyword arguments of :func:`ident.simulate.simulate` (``plan`` relative to logs/)
RECIPES: dict[str, dict] = {
    # a Rifter through the default scenario with its 1MN Afterburner II; 1 s ticks, exact
    "rifter_ab": {"ships": "Rifter"},
    # the seed's 20 ships, each through the default scenario with the module of its class
    "seed_fleet": {"ships": [s.name for s in SEED_FLEET], "states": "velocity"},
    # a client watching a Rifter at 10 Hz: positions only, 3 m noise per axis
    "client_10hz_position_noisy": {
        "ships": "Rifter",
        "rate_hz": 10.0,
        "states": "position",
        "noise_x": 3.0,
        "seed": 1,
    },
    # a faulty server stepping a Rifter with forward Euler
    "euler_server": {"ships": "Rifter", "scheme": "euler"},
    # a Rifter flying 500 t of armour plates it does not declare
    "rifter_plates": {"ships": "Rifter", "plates_kg": 500_000.0},
    # approach, orbit at 2500 m with the afterburner on for a while, stop
    "orbit": {"plan": "plans/orbit.json"},
}


def build(name: str, out_dir: Path) -> SimulationTruth:
    """Write ``out_dir/NAME.mcap`` and ``out_dir/NAME.truth.json`` for one recipe.

    The sample logs predate log format 1.1: they are made without the ``tick`` field
    (``tick_field=False``), so they stay 1.0 logs that every reader must accept.
    """
    kwargs = {"tick_field": False, **RECIPES[name]}
    if "plan" in kwargs:
        kwargs["plan"] = HERE / kwargs["plan"]
    out_dir.mkdir(parents=True, exist_ok=True)
    truth = simulate(out_dir / f"{name}.mcap", **kwargs)
    text = json.dumps(truth.to_dict(), indent=1, sort_keys=True) + "\n"
    (out_dir / f"{name}.truth.json").write_text(text, encoding="utf-8")
    return truth


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "names", nargs="*", help=f"logs to build (default all: {', '.join(RECIPES)})"
    )
    parser.add_argument("--out", type=Path, default=HERE, help="output directory (default logs/)")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in RECIPES]
    if unknown:
        parser.error(f"unknown log(s) {', '.join(unknown)}; known: {', '.join(RECIPES)}")
    for name in args.names or RECIPES:
        truth = build(name, args.out)
        size = (args.out / f"{name}.mcap").stat().st_size
        print(f"{name}.mcap: {sum(truth.n_messages.values())} messages, {size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
