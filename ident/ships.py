"""Ship catalogue: the seed's fleet, propulsion modules, and user CSV catalogues.

A :class:`Ship` holds what a catalogue prints (mass, inertia modifier, base VMAX, and
optionally the printed time constant and maximum acceleration) and recomputes the
derived quantities through :mod:`ident.model`. Where a printed value disagrees with
its recomputation the ship carries a flag that says so and why.

Comparison rule
---------------
A printed value agrees with its recomputation when they differ by at most one unit
in the printed value's last digit (0.01 s for a tau printed as ``2.29``, 1 m/s^2 for
an acceleration printed as ``182``). Half a unit is what rounding the true value
allows; the other half covers the two ways the seed's numbers were produced from
intermediate printed values: accelerations computed from an already-rounded tau
(Merlin: 335 / 2.35 = 142.6 printed 143, recomputed 142.4) and truncated rather than
rounded (Thrasher 127.9 printed 127, Rokh 11.46 printed 11.4). Over the seed's 20
ships the largest accepted deviation is 0.9 units (Thrasher's acceleration) and the
smallest rejected one 3.7 units (Incursus's), so the rule is not tuned to a knife
edge. A relative tolerance would not do: the Armageddon's printed 9.09 s is only
0.47 % above the 9.05 s its printed mass and inertia give, yet it is 4 units of its
last digit off -- it was computed from an unrounded inertia modifier 0.0864.

Exactly three of the seed's ships are flagged: Harbinger (tau is the Hurricane's, and
its acceleration follows from that tau), Incursus (acceleration 182 for 178.3) and
Armageddon (tau from the unrounded I). The seed's drag-coefficient column (1/I in
Mkg/s) is kept in ``extra`` but not compared: it is truncated, not rounded, and the
Omen's 2.58 does not match its own 1/0.378 = 2.65 (it is 1/0.3876).

Examples
--------
>>> rifter = get_ship("rifter")
>>> round(rifter.tau_s, 3), rifter.align_ticks
(2.294, 4)
>>> [s.name for s in SEED_FLEET if s.flags]
['Incursus', 'Harbinger', 'Armageddon']
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from decimal import Decimal, InvalidOperation
from types import MappingProxyType

from ident import model
from ident.errors import CatalogueError
from ident.numeric import is_positive_finite

__all__ = [
    "PROPULSION_MODULES",
    "PropulsionModule",
    "SEED_FLEET",
    "Ship",
    "get_module",
    "get_ship",
    "load_catalogue",
    "module_for",
    "ships_table",
    "ships_to_dicts",
]

#: Server tick used for :attr:`Ship.align_ticks`, s.
SERVER_TICK_S = 1.0

#: Printed quantities a catalogue may carry, and how each is recomputed.
PRINTED_KEYS = ("tau_s", "max_accel_mps2")

_REQUIRED_COLUMNS = ("name", "mass_kg", "inertia_modifier", "max_velocity_mps")


def _resolution(text: str) -> float:
    """One unit in the last printed digit of ``text`` (``"3.50"`` -> 0.01)."""
    exponent = Decimal(text.strip()).as_tuple().exponent
    return 10.0 ** int(exponent)


def _decimals(resolution: float) -> int:
    return max(0, -round(math.log10(resolution)))


def _fmt(value: float, resolution: float) -> str:
    return f"{value:.{_decimals(resolution)}f}"


def _frozen(mapping: Mapping | None) -> Mapping:
    return MappingProxyType(dict(mapping or {}))


# --------------------------------------------------------------------------- propulsion


@dataclass(frozen=True, slots=True)
class PropulsionModule:
    """A propulsion module (afterburner or microwarpdrive).

    Parameters
    ----------
    name : str
        Module name, e.g. ``"1MN Afterburner II"``.
    mass_addition_kg : float
        Mass added to the hull while active, kg.
    thrust_n : float
        Thrust F of the size class, N.
    speed_factor : float
        g, as a fraction (EVE's speedFactor attribute / 100).

    Notes
    -----
    ``VMAX_mod = VMAX_base (1 + g F / (M + M_mod))`` and ``tau_mod = I (M + M_mod) / 1e6``
    (see :func:`ident.model.propulsion_vmax`, :func:`ident.model.propulsion_tau`).
    """

    name: str
    mass_addition_kg: float
    thrust_n: float
    speed_factor: float

    def __post_init__(self) -> None:
        for label in ("mass_addition_kg", "thrust_n", "speed_factor"):
            value = getattr(self, label)
            if not is_positive_finite(value):
                raise CatalogueError(
                    f"module {self.name!r}: {label} must be a positive number, got {value!r}"
                )

    def vmax_mps(self, vmax_base_mps: float, mass_kg: float) -> float:
        """VMAX with this module active on a hull of ``mass_kg`` (kg), m/s."""
        return model.propulsion_vmax(
            vmax_base_mps, self.speed_factor, self.thrust_n, mass_kg, self.mass_addition_kg
        )

    def tau_s(self, inertia_modifier: float, mass_kg: float) -> float:
        """Time constant with this module active on a hull of ``mass_kg`` (kg), s."""
        return model.propulsion_tau(inertia_modifier, mass_kg, self.mass_addition_kg)

    def to_dict(self) -> dict:
        """JSON-safe dict of the module's fields."""
        return {
            "name": self.name,
            "mass_addition_kg": self.mass_addition_kg,
            "thrust_n": self.thrust_n,
            "speed_factor": self.speed_factor,
        }


#: Afterburner II speed factor (fraction).
AFTERBURNER_II_SPEED_FACTOR = 1.35
#: Microwarpdrive II speed factor (fraction); 5.0 in 2011, 5.1 now.
MICROWARPDRIVE_II_SPEED_FACTOR = 5.1

# size classes of the seed: (mass addition kg, thrust N) for small / medium / large
_SIZE_CLASSES = ((0.5e6, 1.5e6), (5e6, 15e6), (50e6, 150e6))
_AB_NAMES = ("1MN Afterburner II", "10MN Afterburner II", "100MN Afterburner II")
_MWD_NAMES = ("5MN Microwarpdrive II", "50MN Microwarpdrive II", "500MN Microwarpdrive II")

#: The seed's size classes with current (Tech II) speed factors, by name.
PROPULSION_MODULES: Mapping[str, PropulsionModule] = MappingProxyType(
    {
        name: PropulsionModule(name, m, f, g)
        for names, g in (
            (_AB_NAMES, AFTERBURNER_II_SPEED_FACTOR),
            (_MWD_NAMES, MICROWARPDRIVE_II_SPEED_FACTOR),
        )
        for name, (m, f) in zip(names, _SIZE_CLASSES, strict=True)
    }
)

_KINDS = {
    "afterburner": _AB_NAMES,
    "ab": _AB_NAMES,
    "microwarpdrive": _MWD_NAMES,
    "mwd": _MWD_NAMES,
}


def module_for(mass_kg: float, kind: str = "afterburner") -> PropulsionModule:
    """The propulsion module of the size class that fits a hull.

    Parameters
    ----------
    mass_kg : float
        Hull mass, kg. Below 10**6.5 kg (frigates, destroyers, ~1e6 kg) the small class
        (1MN AB / 5MN MWD), below 10**7.5 kg (cruisers, battlecruisers, ~1e7 kg) the
        medium class (10MN / 50MN), above that (battleships, ~1e8 kg) the large class.
    kind : {"afterburner", "ab", "microwarpdrive", "mwd"}

    Returns
    -------
    PropulsionModule

    Examples
    --------
    >>> module_for(1_067_000).name
    '1MN Afterburner II'
    >>> module_for(105_200_000, "mwd").name
    '500MN Microwarpdrive II'
    """
    names = _KINDS.get(str(kind).lower())
    if names is None:
        raise CatalogueError(
            f"unknown propulsion kind {kind!r}; known: {', '.join(sorted(_KINDS))}"
        )
    if not is_positive_finite(mass_kg):
        raise CatalogueError(f"hull mass must be a positive number, got {mass_kg!r}")
    size = 0 if mass_kg < 10**6.5 else 1 if mass_kg < 10**7.5 else 2
    return PROPULSION_MODULES[names[size]]


def get_module(name: str) -> PropulsionModule:
    """A module of :data:`PROPULSION_MODULES` by name (case-insensitive)."""
    key = str(name).strip().lower()
    for module_name, module in PROPULSION_MODULES.items():
        if module_name.lower() == key:
            return module
    raise CatalogueError(
        f"unknown propulsion module {name!r}; known: {', '.join(PROPULSION_MODULES)}"
    )


# --------------------------------------------------------------------------- ships


@dataclass(frozen=True, slots=True)
class Ship:
    """A hull with its printed attributes and the quantities derived from them.

    Parameters
    ----------
    name : str
        Type name, e.g. ``"Rifter"``.
    mass_kg : float
        Hull mass M, kg (> 0).
    inertia_modifier : float
        Inertia modifier I ("agility"), s per million kg (> 0).
    max_velocity_mps : float
        Base maximum velocity VMAX, m/s (> 0).
    printed : Mapping[str, float], optional
        Values the catalogue prints and :attr:`flags` compares: ``"tau_s"`` (s) and
        ``"max_accel_mps2"`` (m/s^2).
    extra : Mapping[str, object], optional
        Anything else the catalogue carries (hull class, further CSV columns).
    printed_resolution : Mapping[str, float], optional
        One unit in the last printed digit of each printed value (``2.29`` -> 0.01).
        Read from the text where the catalogue has it; otherwise from the shortest
        representation of the float (so ``3.50`` given as a float counts as ``3.5``).
    notes : tuple of str, optional
        Remarks that come from the catalogue as a whole (e.g. a printed value shared
        with another entry); shown after the flags.

    Notes
    -----
    ``tau = I M / 1e6``, ``a_max = VMAX / tau``, ``drag = 1e6 / I``,
    ``thrust = drag VMAX``, ``align time = tau ln 4`` (all via :mod:`ident.model`).
    """

    name: str
    mass_kg: float
    inertia_modifier: float
    max_velocity_mps: float
    printed: Mapping[str, float] = field(default_factory=dict, hash=False)
    extra: Mapping[str, object] = field(default_factory=dict, hash=False)
    printed_resolution: Mapping[str, float] | None = field(default=None, hash=False)
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not str(self.name).strip():
            raise CatalogueError("a ship needs a non-empty name")
        for label in ("mass_kg", "inertia_modifier", "max_velocity_mps"):
            value = getattr(self, label)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise CatalogueError(f"ship {self.name!r}: {label} must be a number, got {value!r}")
            if not is_positive_finite(value):
                raise CatalogueError(
                    f"ship {self.name!r}: {label} must be positive and finite, got {value!r}"
                )
            object.__setattr__(self, label, float(value))
        printed = {}
        for key, value in dict(self.printed).items():
            if key not in PRINTED_KEYS:
                raise CatalogueError(
                    f"ship {self.name!r}: unknown printed value {key!r}; known: {', '.join(PRINTED_KEYS)}"
                )
            if not is_positive_finite(value):
                raise CatalogueError(
                    f"ship {self.name!r}: printed {key} must be a positive number, got {value!r}"
                )
            printed[key] = float(value)
        resolution = dict(self.printed_resolution or {})
        for key, value in printed.items():
            resolution.setdefault(key, _resolution(repr(value)))
        object.__setattr__(self, "printed", _frozen(printed))
        object.__setattr__(self, "printed_resolution", _frozen({k: resolution[k] for k in printed}))
        object.__setattr__(self, "extra", _frozen(self.extra))
        object.__setattr__(self, "notes", tuple(self.notes))

    # -- derived quantities
    @property
    def tau_s(self) -> float:
        """Time constant, s: ``I M / 1e6``."""
        return model.tau_from_inertia(self.inertia_modifier, self.mass_kg)

    @property
    def max_accel_mps2(self) -> float:
        """Acceleration from rest at full command, m/s^2: ``VMAX / tau``."""
        return model.max_acceleration(self.max_velocity_mps, self.tau_s)

    @property
    def align_time_s(self) -> float:
        """Time from rest to 75 % of VMAX, s: ``tau ln 4``."""
        return model.align_time(self.tau_s)

    @property
    def align_ticks(self) -> int:
        """Whole 1 s server ticks from rest until warp can start."""
        return model.align_time_ticks(self.tau_s, SERVER_TICK_S)

    @property
    def drag_kg_per_s(self) -> float:
        """Drag coefficient, kg/s: ``M / tau = 1e6 / I``."""
        return model.drag_coefficient(self.inertia_modifier)

    @property
    def thrust_n(self) -> float:
        """Thrust balancing drag at full speed, N: ``drag VMAX``."""
        return model.thrust_at_full_speed(self.max_velocity_mps, self.inertia_modifier)

    def configuration(
        self, module: PropulsionModule | None = None, plates_kg: float = 0.0
    ) -> tuple[float, float]:
        """Time constant (s) and VMAX (m/s) as flown.

        Parameters
        ----------
        module : PropulsionModule, optional
            Active propulsion module, if any.
        plates_kg : float
            Extra hull mass (armour plates), kg; adds to the mass (so to tau and to
            the module speed's denominator) but leaves base VMAX unchanged.
        """
        mass_kg = self.mass_kg + plates_kg
        if module is None:
            return model.tau_from_inertia(self.inertia_modifier, mass_kg), self.max_velocity_mps
        return (
            module.tau_s(self.inertia_modifier, mass_kg),
            module.vmax_mps(self.max_velocity_mps, mass_kg),
        )

    # -- consistency
    @property
    def flags(self) -> tuple[str, ...]:
        """Every printed value that disagrees with its recomputation, with the reason.

        A printed value agrees when it is within one unit of its last printed digit
        of the recomputed value (see the module notes for why).
        """
        out = []
        tau_flagged = False
        if "tau_s" in self.printed:
            p, res = self.printed["tau_s"], self.printed_resolution["tau_s"]
            tau = self.tau_s
            if abs(p - tau) > res * (1 + 1e-9):
                reason = (
                    f"printed tau_s {_fmt(p, res)} != {_fmt(tau, res)} from mass and inertia"
                    f" ({self.inertia_modifier:g} x {self.mass_kg:.0f} kg / 1e6 = {tau:.5g} s)"
                )
                implied = model.inertia_from_tau(p, self.mass_kg)
                i_res = _resolution(repr(self.inertia_modifier))
                if abs(implied - self.inertia_modifier) <= 0.5 * i_res * (1 + 1e-9):
                    reason += (
                        f"; it implies the unrounded I = {implied:.{_decimals(i_res) + 1}f},"
                        f" printed as {self.inertia_modifier:g}"
                    )
                out.append(reason)
                tau_flagged = True
        if "max_accel_mps2" in self.printed:
            p, res = self.printed["max_accel_mps2"], self.printed_resolution["max_accel_mps2"]
            a = self.max_accel_mps2
            if abs(p - a) > res * (1 + 1e-9):
                reason = (
                    f"printed max_accel_mps2 {_fmt(p, res)} != {_fmt(a, res / 10)} from VMAX / tau"
                    f" ({self.max_velocity_mps:g} / {self.tau_s:.5g} s = {a:.5g} m/s^2)"
                )
                tau_p = self.printed.get("tau_s")
                if tau_flagged:
                    a_p = model.max_acceleration(self.max_velocity_mps, tau_p)
                    if abs(p - a_p) <= res * (1 + 1e-9):
                        reason += (
                            f"; it follows from the printed tau_s {tau_p:g}"
                            f" ({self.max_velocity_mps:g} / {tau_p:g} = {a_p:.5g})"
                        )
                out.append(reason)
        return tuple(out)

    def to_dict(self) -> dict:
        """JSON-safe dict: the attributes, the derived quantities, printed values, flags."""
        return {
            "name": self.name,
            "mass_kg": self.mass_kg,
            "inertia_modifier": self.inertia_modifier,
            "max_velocity_mps": self.max_velocity_mps,
            "tau_s": self.tau_s,
            "max_accel_mps2": self.max_accel_mps2,
            "align_time_s": self.align_time_s,
            "align_ticks": self.align_ticks,
            "drag_kg_per_s": self.drag_kg_per_s,
            "thrust_n": self.thrust_n,
            "printed": dict(self.printed),
            "flags": list(self.flags),
            "notes": list(self.notes),
            "extra": {k: v for k, v in self.extra.items()},
        }


def _cross_reference(ships: Sequence[Ship]) -> tuple[Ship, ...]:
    """Add catalogue-level notes: a flagged printed value that other entries share."""
    out = []
    for ship in ships:
        notes = list(ship.notes)
        flags = ship.flags
        for key in PRINTED_KEYS:
            if key not in ship.printed or not any(f.startswith(f"printed {key} ") for f in flags):
                continue
            value = ship.printed[key]
            same = [o.name for o in ships if o is not ship and o.printed.get(key) == value]
            if same:
                res = ship.printed_resolution[key]
                notes.append(
                    f"printed {key} {_fmt(value, res)} is also printed for {', '.join(same)}"
                    f" (copied from another row?)"
                )
        out.append(replace(ship, notes=tuple(notes)) if len(notes) != len(ship.notes) else ship)
    return tuple(out)


# --------------------------------------------------------------------------- the seed's fleet

# The seed's table (Dominion era, all skills at V), as printed: hull class, ship, mass kg,
# inertia modifier, drag coefficient (Mkg/s, = 1/I), tau s, VMAX m/s, a_max m/s^2.
_SEED_TABLE = """\
frigate       Rifter      1067000    2.15   0.47  2.29  441  192
frigate       Incursus    1028000    2.28   0.44  2.34  418  182
frigate       Punisher    1047000    2.84   0.35  2.97  359  121
frigate       Merlin      997000     2.36   0.42  2.35  335  143
destroyer     Thrasher    1542000    1.79   0.56  2.76  353  127
destroyer     Catalyst    1761000    1.99   0.50  3.50  320  91.4
destroyer     Coercer     1665000    1.96   0.51  3.26  315  96.6
destroyer     Cormorant   1892000    1.61   0.62  3.05  305  100
cruiser       Rupture     11650000   0.364  2.74  4.24  240  56.6
cruiser       Thorax      11280000   0.394  2.54  4.44  213  47.9
cruiser       Omen        11650000   0.378  2.58  4.40  226  51.4
cruiser       Moa         13000000   0.364  2.74  4.73  205  43.3
battlecruiser Hurricane   12500000   0.475  2.10  5.94  206  34.7
battlecruiser Brutix      13250000   0.475  2.10  6.29  181  28.8
battlecruiser Harbinger   13500000   0.475  2.10  5.94  188  31.6
battlecruiser Ferox       14010000   0.424  2.36  5.94  175  29.5
battleship    Tempest     103300000  0.081  12.3  8.37  150  17.9
battleship    Megathron   98400000   0.086  11.6  8.46  131  15.5
battleship    Armageddon  105200000  0.086  11.6  9.09  131  14.4
battleship    Rokh        105300000  0.092  10.8  9.69  111  11.4
"""


def _seed_fleet() -> tuple[Ship, ...]:
    ships = []
    for line in _SEED_TABLE.splitlines():
        hull, name, mass, inertia, drag, tau, vmax, amax = line.split()
        ships.append(
            Ship(
                name,
                float(mass),
                float(inertia),
                float(vmax),
                printed={"tau_s": float(tau), "max_accel_mps2": float(amax)},
                extra={"hull": hull, "printed_drag_mkg_per_s": float(drag)},
                printed_resolution={"tau_s": _resolution(tau), "max_accel_mps2": _resolution(amax)},
            )
        )
    return _cross_reference(ships)


#: The seed's 20 ships with their printed values (three are flagged).
SEED_FLEET: tuple[Ship, ...] = _seed_fleet()


def get_ship(name: str, catalogue: Iterable[Ship] = SEED_FLEET) -> Ship:
    """A ship by name, case-insensitive.

    Raises
    ------
    CatalogueError
        If no ship of the catalogue has that name (the message lists the known names).
    """
    ships = tuple(catalogue.values() if isinstance(catalogue, Mapping) else catalogue)
    key = str(name).strip().lower()
    for ship in ships:
        if ship.name.lower() == key:
            return ship
    raise CatalogueError(f"unknown ship {name!r}; known: {', '.join(s.name for s in ships)}")


# --------------------------------------------------------------------------- CSV catalogues


def load_catalogue(path: str | os.PathLike) -> tuple[Ship, ...]:
    """Read a ship catalogue from CSV.

    Parameters
    ----------
    path : str or PathLike
        A CSV file with a header row. Required columns: ``name``, ``mass_kg`` (kg),
        ``inertia_modifier`` (s per million kg), ``max_velocity_mps`` (m/s). Optional
        printed columns ``tau_s`` (s) and ``max_accel_mps2`` (m/s^2) are compared with
        their recomputation like the seed's (an empty cell means not printed); any
        other column is kept, as text, in :attr:`Ship.extra`.

    Returns
    -------
    tuple of Ship

    Raises
    ------
    CatalogueError
        One line naming the file and the problem: unreadable file, no header or no
        rows, a missing column, a non-numeric or non-positive value (with its line),
        a duplicate name.
    """
    where = os.fspath(path)
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CatalogueError(f"{where}: cannot read the catalogue: {exc}") from exc
    numbered = [(i + 1, row) for i, row in enumerate(rows) if any(c.strip() for c in row)]
    if not numbered:
        raise CatalogueError(f"{where}: empty catalogue (no header row)")
    header_line, header = numbered[0]
    columns = [c.strip().lower() for c in header]
    missing = [c for c in _REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise CatalogueError(
            f"{where}: missing column(s) {', '.join(missing)} (header has: {', '.join(columns)})"
        )
    dupes = sorted({c for c in columns if columns.count(c) > 1})
    if dupes:
        raise CatalogueError(f"{where}: duplicate column(s) {', '.join(dupes)}")
    if len(numbered) == 1:
        raise CatalogueError(f"{where}: no ships (only a header row)")

    ships = []
    seen: dict[str, int] = {}
    for line, row in numbered[1:]:
        if len(row) != len(columns):
            raise CatalogueError(
                f"{where}: line {line}: expected {len(columns)} fields, got {len(row)}"
            )
        cells = dict(zip(columns, (c.strip() for c in row), strict=True))
        name = cells["name"]
        if not name:
            raise CatalogueError(f"{where}: line {line}: empty name")
        label = f"{where}: line {line} ({name})"
        if name.lower() in seen:
            raise CatalogueError(
                f"{where}: duplicate ship name {name!r} (lines {seen[name.lower()]} and {line})"
            )
        seen[name.lower()] = line

        def number(column: str, text: str, label: str = label) -> float:
            try:
                value = float(Decimal(text))
            except (InvalidOperation, ValueError):
                raise CatalogueError(f"{label}: {column} {text!r} is not a number") from None
            if not is_positive_finite(value):
                raise CatalogueError(f"{label}: {column} must be positive, got {text!r}")
            return value

        values = [number(c, cells[c]) for c in _REQUIRED_COLUMNS[1:]]
        printed, resolution = {}, {}
        for key in PRINTED_KEYS:
            text = cells.get(key, "")
            if text:
                printed[key] = number(key, text)
                resolution[key] = _resolution(text)
        extra = {c: v for c, v in cells.items() if c not in _REQUIRED_COLUMNS + PRINTED_KEYS}
        ships.append(
            Ship(
                name,
                *values,
                printed=printed,
                extra=extra,
                printed_resolution=resolution,
            )
        )
    return _cross_reference(ships)


# --------------------------------------------------------------------------- output


def ships_to_dicts(ships: Iterable[Ship]) -> list[dict]:
    """JSON-safe list of :meth:`Ship.to_dict` objects (name, attributes, derived, flags)."""
    return [ship.to_dict() for ship in ships]


def ships_table(ships: Iterable[Ship]) -> str:
    """A readable text table of ships; flags and notes follow as numbered notes.

    Columns: mass (kg), inertia modifier, tau (s; recomputed, then printed), VMAX
    (m/s), a_max (m/s^2; recomputed, then printed), align time (s) and whole ticks,
    drag coefficient (kg/s), thrust at full speed (N).
    """
    ships = tuple(ships)
    header = (
        "ship",
        "mass_kg",
        "I",
        "tau_s",
        "printed",
        "vmax_mps",
        "a_max_mps2",
        "printed",
        "align_s",
        "ticks",
        "drag_kg_s",
        "thrust_n",
        "notes",
    )
    rows = []
    notes: list[str] = []
    for ship in ships:
        marks = []
        for text in ship.flags + ship.notes:
            notes.append(f"{ship.name}: {text}")
            marks.append(f"[{len(notes)}]")
        p_tau = ship.printed.get("tau_s")
        p_acc = ship.printed.get("max_accel_mps2")
        res = ship.printed_resolution
        rows.append(
            (
                ship.name,
                f"{ship.mass_kg:.0f}",
                f"{ship.inertia_modifier:g}",
                f"{ship.tau_s:.3f}",
                "" if p_tau is None else _fmt(p_tau, res["tau_s"]),
                f"{ship.max_velocity_mps:g}",
                f"{ship.max_accel_mps2:.4g}",
                "" if p_acc is None else _fmt(p_acc, res["max_accel_mps2"]),
                f"{ship.align_time_s:.2f}",
                str(ship.align_ticks),
                f"{ship.drag_kg_per_s:.4g}",
                f"{ship.thrust_n:.4g}",
                " ".join(marks),
            )
        )
    widths = [max(len(r[i]) for r in (header, *rows)) for i in range(len(header))]
    left = {0, len(header) - 1}

    def line(cells: Sequence[str]) -> str:
        parts = [
            c.ljust(w) if i in left else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ]
        return "  ".join(parts).rstrip()

    out = [line(header), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]
    if notes:
        out += ["", "Notes"]
        out += [f"[{i}] {text}" for i, text in enumerate(notes, 1)]
    return "\n".join(out)
