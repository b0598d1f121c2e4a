"""Tests of ident.ships: the seed's catalogue, propulsion classes, CSV catalogues."""

from __future__ import annotations

import json
import math

import pytest

from ident import model
from ident.errors import CatalogueError, IdentError
from ident.ships import (
    PROPULSION_MODULES,
    SEED_FLEET,
    PropulsionModule,
    Ship,
    get_module,
    get_ship,
    load_catalogue,
    module_for,
    ships_table,
    ships_to_dicts,
)

# --------------------------------------------------------------------------- the seed fleet


def test_seed_fleet_has_the_twenty_ships_with_printed_values():
    assert len(SEED_FLEET) == 20
    assert [s.name for s in SEED_FLEET[:4]] == ["Rifter", "Incursus", "Punisher", "Merlin"]
    rifter = get_ship("Rifter")
    assert rifter.mass_kg == 1_067_000
    assert rifter.inertia_modifier == 2.15
    assert rifter.max_velocity_mps == 441
    assert rifter.printed == {"tau_s": 2.29, "max_accel_mps2": 192.0}
    assert get_ship("Catalyst").printed_resolution["tau_s"] == pytest.approx(0.01)  # "3.50"
    assert get_ship("Cormorant").printed_resolution["max_accel_mps2"] == pytest.approx(1.0)
    assert all(s.extra["hull"] for s in SEED_FLEET)


def test_exactly_three_ships_are_flagged():
    flagged = {s.name: s.flags for s in SEED_FLEET if s.flags}
    assert set(flagged) == {"Harbinger", "Incursus", "Armageddon"}
    harbinger = flagged["Harbinger"]
    assert len(harbinger) == 2
    assert "printed tau_s 5.94 != 6.41 from mass and inertia" in harbinger[0]
    assert "printed max_accel_mps2 31.6 != 29.3" in harbinger[1]
    assert "follows from the printed tau_s 5.94" in harbinger[1]
    (incursus,) = flagged["Incursus"]
    assert "printed max_accel_mps2 182 != 178.3" in incursus
    (armageddon,) = flagged["Armageddon"]
    assert "printed tau_s 9.09 != 9.05" in armageddon
    assert "0.0864" in armageddon


def test_harbinger_note_names_the_rows_sharing_its_tau():
    (note,) = get_ship("Harbinger").notes
    assert "Hurricane" in note
    assert not get_ship("Hurricane").notes


def test_recomputed_values():
    for ship in SEED_FLEET:
        assert ship.tau_s == pytest.approx(ship.inertia_modifier * ship.mass_kg / 1e6, rel=1e-12)
        assert ship.max_accel_mps2 == pytest.approx(ship.max_velocity_mps / ship.tau_s)
        assert ship.align_time_s == pytest.approx(math.log(4) * ship.tau_s)
        assert ship.align_ticks == model.align_time_ticks(ship.tau_s)
        assert ship.drag_kg_per_s == pytest.approx(1e6 / ship.inertia_modifier)
        assert ship.thrust_n == pytest.approx(ship.drag_kg_per_s * ship.max_velocity_mps)
    harbinger = get_ship("harbinger")
    assert harbinger.tau_s == pytest.approx(6.41, abs=0.005)
    assert harbinger.max_accel_mps2 == pytest.approx(29.3, abs=0.05)
    assert get_ship("Incursus").max_accel_mps2 == pytest.approx(178.3, abs=0.05)
    assert get_ship("Armageddon").tau_s == pytest.approx(9.05, abs=0.005)
    rifter = get_ship("Rifter")
    assert rifter.align_time_s == pytest.approx(3.18, abs=0.005)
    assert rifter.align_ticks == 4


def test_unflagged_printed_values_are_within_one_unit_of_their_last_digit():
    for ship in SEED_FLEET:
        if ship.flags:
            continue
        for key, recomputed in (("tau_s", ship.tau_s), ("max_accel_mps2", ship.max_accel_mps2)):
            unit = ship.printed_resolution[key]
            assert abs(ship.printed[key] - recomputed) <= unit, (ship.name, key)


def test_get_ship_is_case_insensitive_and_lists_known_names():
    assert get_ship("  rIfTeR ").name == "Rifter"
    with pytest.raises(CatalogueError, match=r"unknown ship 'Drake'; known: Rifter, Incursus"):
        get_ship("Drake")
    with pytest.raises(ValueError):  # CatalogueError narrows ValueError
        get_ship("Drake")
    custom = (Ship("Drake", 1.3e7, 0.5, 170.0),)
    assert get_ship("drake", custom) is custom[0]
    assert get_ship("DRAKE", {"x": custom[0]}) is custom[0]


def test_ship_validation():
    with pytest.raises(CatalogueError, match="mass_kg must be positive"):
        Ship("X", -1.0, 2.0, 300.0)
    with pytest.raises(CatalogueError, match="inertia_modifier must be positive"):
        Ship("X", 1e6, math.nan, 300.0)
    with pytest.raises(CatalogueError, match="must be a number"):
        Ship("X", "heavy", 2.0, 300.0)
    with pytest.raises(CatalogueError, match="unknown printed value"):
        Ship("X", 1e6, 2.0, 300.0, printed={"vmax": 3.0})
    with pytest.raises(CatalogueError, match="non-empty name"):
        Ship(" ", 1e6, 2.0, 300.0)


def test_ship_is_frozen_and_hashable():
    rifter = get_ship("Rifter")
    with pytest.raises(AttributeError):
        rifter.mass_kg = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        rifter.printed["tau_s"] = 1.0  # type: ignore[index]
    assert len({rifter, get_ship("Rifter"), get_ship("Incursus")}) == 2


def test_printed_resolution_from_a_float():
    # a float's shortest repr gives the printed digits: 2.01 -> unit 0.01
    ship = Ship("X", 1e6, 2.0, 300.0, printed={"tau_s": 2.01})
    assert ship.printed_resolution["tau_s"] == pytest.approx(0.01)
    assert ship.flags == ()  # 1 unit off: agrees
    (flag,) = Ship("X", 1e6, 2.0, 300.0, printed={"tau_s": 2.03}).flags
    assert flag.startswith("printed tau_s 2.03 != 2.00 from mass and inertia")
    (flag,) = Ship("X", 1e6, 2.5, 300.0, printed={"tau_s": 2.1}).flags
    assert flag.startswith("printed tau_s 2.1 != 2.5")
    assert "unrounded" not in flag  # 1e6 * 2.1 / M = 2.1 does not round to I = 2.5


def test_ships_to_dicts_is_json_safe_and_complete():
    dicts = ships_to_dicts(SEED_FLEET)
    text = json.dumps(dicts)
    assert json.loads(text) == dicts
    keys = {
        "name",
        "mass_kg",
        "inertia_modifier",
        "max_velocity_mps",
        "tau_s",
        "max_accel_mps2",
        "align_time_s",
        "align_ticks",
        "drag_kg_per_s",
        "thrust_n",
        "printed",
        "flags",
    }
    assert keys <= set(dicts[0])
    by_name = {d["name"]: d for d in dicts}
    assert len(by_name["Harbinger"]["flags"]) == 2
    assert by_name["Rifter"]["flags"] == []
    assert by_name["Rifter"]["printed"]["tau_s"] == 2.29


def test_ships_table_lists_flags_as_numbered_notes():
    table = ships_table(SEED_FLEET)
    lines = table.splitlines()
    assert lines[0].split()[:4] == ["ship", "mass_kg", "I", "tau_s"]
    assert any(line.startswith("Rifter") for line in lines)
    assert "Notes" in lines
    notes = [line for line in lines if line.startswith("[")]
    assert len(notes) == 5  # 4 flags + the Harbinger's note
    assert notes[0].startswith("[1] Incursus: printed max_accel_mps2 182")
    harbinger_row = next(line for line in lines if line.startswith("Harbinger"))
    assert harbinger_row.endswith("[2] [3] [4]")
    assert "Notes" not in ships_table([get_ship("Rifter")])


# --------------------------------------------------------------------------- propulsion


def test_propulsion_size_classes():
    ab = PROPULSION_MODULES
    assert ab["1MN Afterburner II"] == PropulsionModule("1MN Afterburner II", 0.5e6, 1.5e6, 1.35)
    assert ab["10MN Afterburner II"].mass_addition_kg == 5e6
    assert ab["100MN Afterburner II"].thrust_n == 150e6
    assert ab["5MN Microwarpdrive II"] == PropulsionModule(
        "5MN Microwarpdrive II", 0.5e6, 1.5e6, 5.1
    )
    assert ab["50MN Microwarpdrive II"].thrust_n == 15e6
    assert ab["500MN Microwarpdrive II"].mass_addition_kg == 50e6
    assert get_module("1mn afterburner ii") is ab["1MN Afterburner II"]
    with pytest.raises(CatalogueError, match="unknown propulsion module"):
        get_module("Warp Disruptor")


@pytest.mark.parametrize(
    ("ship", "ab", "mwd"),
    [
        ("Rifter", "1MN Afterburner II", "5MN Microwarpdrive II"),
        ("Cormorant", "1MN Afterburner II", "5MN Microwarpdrive II"),
        ("Thorax", "10MN Afterburner II", "50MN Microwarpdrive II"),
        ("Ferox", "10MN Afterburner II", "50MN Microwarpdrive II"),
        ("Megathron", "100MN Afterburner II", "500MN Microwarpdrive II"),
    ],
)
def test_module_for_picks_the_class_fitting_the_hull(ship, ab, mwd):
    mass = get_ship(ship).mass_kg
    assert module_for(mass).name == ab
    assert module_for(mass, "ab").name == ab
    assert module_for(mass, kind="microwarpdrive").name == mwd
    assert module_for(mass, "MWD").name == mwd


def test_module_for_rejects_unknown_kinds():
    with pytest.raises(CatalogueError, match="unknown propulsion kind"):
        module_for(1e6, "warpdrive")
    with pytest.raises(CatalogueError, match="positive"):
        module_for(-1.0)


def test_configuration_with_module_and_plates():
    rifter = get_ship("Rifter")
    ab = module_for(rifter.mass_kg)
    assert rifter.configuration() == (rifter.tau_s, 441.0)
    tau, vmax = rifter.configuration(ab)
    assert tau == pytest.approx(model.propulsion_tau(2.15, 1_067_000, 0.5e6))
    assert vmax == pytest.approx(model.propulsion_vmax(441.0, 1.35, 1.5e6, 1_067_000, 0.5e6))
    # plates: slower module speed and longer tau, base VMAX unchanged
    tau_p, vmax_p = rifter.configuration(None, plates_kg=400_000)
    assert vmax_p == 441.0 and tau_p == pytest.approx(2.15 * 1.467)
    tau_pm, vmax_pm = rifter.configuration(ab, plates_kg=400_000)
    assert vmax_pm < vmax and tau_pm > tau
    # the seed's example through a custom module
    frigate = Ship("frigate", 1e6, 2.32, 300.0)
    assert frigate.configuration(PropulsionModule("10MN AB", 5e6, 15e6, 1.26)) == pytest.approx(
        (13.92, 1245.0)
    )


def test_module_validation():
    with pytest.raises(CatalogueError, match="thrust_n must be a positive number"):
        PropulsionModule("bad", 1e6, -1.0, 1.0)


# --------------------------------------------------------------------------- CSV catalogues


def _write(tmp_path, text, name="ships.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_load_good_catalogue(tmp_path):
    path = _write(
        tmp_path,
        "name,mass_kg,inertia_modifier,max_velocity_mps,tau_s,max_accel_mps2,faction\n"
        "Rifter,1067000,2.15,441,2.29,192,Minmatar\n"
        "Slasher, 1000000 ,2.90,450,3.50,,Minmatar\n"
        "Comet,1000000,2.0,400,,,Gallente\n"
        "\n",
    )
    ships = load_catalogue(path)
    assert [s.name for s in ships] == ["Rifter", "Slasher", "Comet"]
    rifter, slasher, comet = ships
    assert rifter.flags == () and rifter.extra == {"faction": "Minmatar"}
    assert slasher.printed == {"tau_s": 3.5}
    assert slasher.printed_resolution["tau_s"] == pytest.approx(0.01)
    assert len(slasher.flags) == 1 and "printed tau_s 3.50 != 2.90" in slasher.flags[0]
    assert comet.printed == {}
    assert get_ship("comet", ships) is comet


def test_load_catalogue_with_bom_and_header_case(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(
        "\ufeffName, Mass_kg ,inertia_modifier,max_velocity_mps\nX,1e6,2,300\n".encode()
    )
    (ship,) = load_catalogue(path)
    assert ship.name == "X" and ship.mass_kg == 1e6


def test_load_catalogue_flags_a_copied_tau(tmp_path):
    path = _write(
        tmp_path,
        "name,mass_kg,inertia_modifier,max_velocity_mps,tau_s\n"
        "A,1000000,2.0,300,2.00\n"
        "B,1500000,2.0,300,2.00\n",
    )
    a, b = load_catalogue(path)
    assert a.flags == () and len(b.flags) == 1
    assert b.notes and "A" in b.notes[0]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty catalogue"),
        ("name,mass_kg,inertia_modifier\nX,1,2\n", r"missing column\(s\) max_velocity_mps"),
        ("name,mass_kg,inertia_modifier,max_velocity_mps\n", "no ships"),
        (
            "name,mass_kg,inertia_modifier,max_velocity_mps\nX,heavy,2,300\n",
            r"line 2 \(X\): mass_kg 'heavy' is not a number",
        ),
        (
            "name,mass_kg,inertia_modifier,max_velocity_mps\nX,1e6,0,300\n",
            r"line 2 \(X\): inertia_modifier must be positive",
        ),
        (
            "name,mass_kg,inertia_modifier,max_velocity_mps\nX,1e6,2,-3\n",
            "max_velocity_mps must be positive",
        ),
        ("name,mass_kg,inertia_modifier,max_velocity_mps\nX,1e6,2,nan\n", "must be positive"),
        ("name,mass_kg,inertia_modifier,max_velocity_mps\nX,1e6,2,inf\n", "must be positive"),
        ("name,mass_kg,inertia_modifier,max_velocity_mps\nX,1e6,2,\n", "'' is not a number"),
        (
            "name,mass_kg,inertia_modifier,max_velocity_mps\nX,1e6,2,300\nx,1e6,2,300\n",
            r"duplicate ship name 'x' \(lines 2 and 3\)",
        ),
        ("name,mass_kg,inertia_modifier,max_velocity_mps\n,1e6,2,300\n", "line 2: empty name"),
        (
            "name,mass_kg,inertia_modifier,max_velocity_mps\nX,1e6,2,300,9\n",
            "line 2: expected 4 fields, got 5",
        ),
        (
            "name,mass_kg,inertia_modifier,max_velocity_mps,tau_s\nX,1e6,2,300,fast\n",
            "tau_s 'fast' is not a number",
        ),
        (
            "name,mass_kg,mass_kg,inertia_modifier,max_velocity_mps\nX,1,1,2,3\n",
            r"duplicate column\(s\) mass_kg",
        ),
    ],
)
def test_bad_catalogues(tmp_path, text, match):
    path = _write(tmp_path, text)
    with pytest.raises(CatalogueError, match=match) as info:
        load_catalogue(path)
    message = str(info.value)
    assert message.startswith(str(path))
    assert "\n" not in message
    assert isinstance(info.value, (IdentError, ValueError))


def test_missing_catalogue_file(tmp_path):
    with pytest.raises(CatalogueError, match="cannot read the catalogue"):
        load_catalogue(tmp_path / "nope.csv")


def test_binary_catalogue_file(tmp_path):
    path = tmp_path / "ships.csv"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    with pytest.raises(CatalogueError, match="ships.csv"):
        load_catalogue(path)
