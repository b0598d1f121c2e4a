"""Build the notebooks of ``notebooks/`` and store them executed, with their outputs.

Usage (from the repository root)::

    .venv/bin/python notebooks/build.py            # every notebook
    .venv/bin/python notebooks/build.py 01 04      # those whose name starts so

Each notebook is written with nbformat from the cells below, executed top to bottom
with nbclient in a kernel running this interpreter (so the project's venv), with
``notebooks/`` as the working directory, and saved with its outputs so that it reads
well on a code host. ``tests/test_notebooks.py`` executes the stored notebooks again.

The cells use the public API (``ident.identify``, ``ident.identify_table``,
``ident.check``, ``ident.write_report``, ``ident.simulate``, the result types and
their methods) and two modules that have no public equivalent: :mod:`ident.model`
(the EVE formulas: align time, tau from inertia and mass, the propulsion-module
speed and time constant, the piecewise step response) and ``ident.ships.SEED_FLEET``
(the seed's catalogue of 20 ships).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

SETUP = """\
%matplotlib inline
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import ident
from ident import model

plt.rcParams["figure.dpi"] = 80
pd.set_option("display.precision", 4)
# the repository root (where pyproject.toml is) and the third-party reference data in it
ROOT = next(p for p in [Path.cwd(), *Path.cwd().parents] if (p / "pyproject.toml").is_file())
DATA = Path(os.path.relpath(ROOT / "tests" / "data"))
_scratch = tempfile.TemporaryDirectory(prefix="ident-notebook-")  # removed when the kernel exits
work = Path(_scratch.name)  # simulated logs go here"""


def md(text: str):
    return new_markdown_cell(text.strip("\n"))


def code(text: str):
    return new_code_cell(text.strip("\n"))


# --------------------------------------------------------------------------- 01

QUICKSTART = [
    md("""
# Quickstart: simulate → fit → check → plot

ident fits the first-order model of ship motion, `dv/dt = (u - v) / tau`, to a
velocity log and checks the log against it. This notebook runs the whole pipeline
on a simulated Rifter: a server with 1 s ticks, a recorder that adds 2 m/s of noise
to each logged velocity.
"""),
    code(SETUP),
    md("""
## 1. Simulate

`ident.simulate` moves ships the way EVE's server does (the exact exponential update
each tick) and writes an ident log (MCAP). The default scenario: full speed along x,
stop, half speed along (0, 0.6, 0.8), afterburner on, afterburner off, stop. The
returned *truth* holds the parameters that were flown.
"""),
    code("""
log = work / "rifter.mcap"
truth = ident.simulate(log, ships=["Rifter"], noise_v=2.0, seed=1)
rifter = truth["rifter-1"]
for modules, (tau, vmax) in rifter.configurations.items():
    print(f"{' + '.join(modules) or 'hull':20s} tau {tau:.4f} s   VMAX {vmax:7.2f} m/s")
print(f"mass {rifter.mass_kg:.0f} kg, inertia modifier {rifter.inertia_modifier} s/Mkg")
"""),
    md("""
## 2. Fit

`ident.identify` reads the log, cuts it into segments of constant command and module
state, and fits one time constant and one VMAX per configuration, jointly over all
segments and axes, by least squares on the raw samples. With an afterburner segment
in the log it also recovers the inertia modifier and the mass.
"""),
    code("""
result = ident.identify(log)
entity = result.files[0].entities[0]
entity.summary()
"""),
    md("""
The fit itself follows the statsmodels pattern: parameters labelled by name, their
standard errors, covariance and confidence intervals, residuals, AIC/BIC.
"""),
    code("entity.fit.summary()"),
    code("""
frame = result.to_frame()  # every estimate with its standard error
true = pd.DataFrame(
    [(" + ".join(m) or "hull", tau, vmax) for m, (tau, vmax) in rifter.configurations.items()],
    columns=["configuration", "tau true [s]", "VMAX true [m/s]"],
).set_index("configuration")
display(frame.droplevel(["file", "entity"])[["tau_s", "tau_s_stderr", "vmax_mps", "vmax_mps_stderr"]]
        .rename(lambda c: c.replace("+", " + ")).join(true))
print(f"mass: flown {rifter.mass_kg:.0f} kg, fitted {entity.mass_kg:.5g} kg (from tau), "
      f"{entity.mass_kg_from_speed:.5g} kg (from speed)")
print(f"inertia modifier: flown {rifter.inertia_modifier}, fitted {entity.inertia_modifier:.4g} s/Mkg")
"""),
    md("""
## 3. Check

`ident.check` puts the fit through the checks of the first-order model: fit %,
residual whiteness (Ljung–Box), first against second order, symmetry of acceleration
and deceleration, the two module mass estimates, the declared attributes, the
integration scheme and the align time. `ident check` runs the same from a CI job and
exits 1 when any check fails.
"""),
    code("""
checks = ident.check(result)
print(checks.files[0].entities[0].summary())
print("passed:", checks.passed)
"""),
    md("""
## 4. Plot

The report's figures: the velocity with the fitted model (segment boundaries dotted,
afterburner shaded) and the residuals; then the residual autocorrelation with its
per-lag 99 % bounds ±2.58/√N.
"""),
    code("entity.plot()"),
    code('entity.plot("acf")'),
    md("""
All of it as one self-contained HTML file (figures embedded, no external links):
"""),
    code("""
html = ident.write_report(result, checks, work / "report.html")
print(f"{html.name}: {html.stat().st_size / 1e3:.0f} kB")
"""),
    md("""
The same from the command line:

```sh
ident simulate -o rifter.mcap --ships Rifter --noise-v 2 --seed 1
ident fit rifter.mcap
ident check rifter.mcap --junit ident-junit.xml      # exit 0 pass, 1 fail, 2 bad input
ident report rifter.mcap -o report.html --png figures/
```
"""),
]

# --------------------------------------------------------------------------- 02

SEED = [
    md("""
# The seed's table and Figures I-2, I-4 and I-5

The seed article ("Ship Motion in EVE-Online", Dominion-era data) prints a table of
20 ships and three figures built on the first-order model. This notebook rebuilds
the table from `ident.ships` and from fits of simulated traces, and redraws the
figures from simulated traces.
"""),
    code(SETUP),
    md("""
## The table, as printed and recomputed

`ident.ships.SEED_FLEET` keeps the printed values and recomputes tau = I·M/1e6 and
a_max = VMAX/tau. Three printed entries disagree with their own mass and inertia
(beyond one unit of their last printed digit), and the catalogue says why.
"""),
    code("""
from ident.ships import SEED_FLEET

seed_table = pd.DataFrame([
    {
        "hull": s.extra["hull"], "ship": s.name, "mass [kg]": int(s.mass_kg), "I": s.inertia_modifier,
        "tau printed": s.printed["tau_s"], "tau = I M / 1e6": round(s.tau_s, 3),
        "VMAX": s.max_velocity_mps,
        "a_max printed": s.printed["max_accel_mps2"], "a_max = VMAX / tau": round(s.max_accel_mps2, 1),
        "flagged": "yes" if s.flags else "",
    }
    for s in SEED_FLEET
])
seed_table
"""),
    code("""
for s in SEED_FLEET:
    for text in s.flags + s.notes:
        print(f"{s.name}: {text}")
"""),
    md("""
## The table from fits of simulated traces

Each of the 20 ships flies the default scenario on a simulated server (1 s ticks,
1 m/s of noise on each logged velocity); ident fits every entity of the log. The
fitted tau and a_max follow the recomputed values, not the three misprints.
"""),
    code("""
fleet_log = work / "fleet.mcap"
truth = ident.simulate(fleet_log, ships=[s.name for s in SEED_FLEET], noise_v=1.0, seed=2)
fleet = ident.identify(fleet_log)

by_type = {e.attributes["type_name"]: e for e in fleet.files[0].entities}
rows = []
for ship in SEED_FLEET:
    e = by_type[ship.name]
    hull = e.configurations[0]
    rows.append({
        "ship": ship.name,
        "tau printed": ship.printed["tau_s"],
        "tau fitted": hull.tau_s.value, "±": hull.tau_s.stderr,
        "VMAX fitted": hull.vmax_mps.value,
        "a_max printed": ship.printed["max_accel_mps2"],
        "a_max fitted": hull.max_accel_mps2.value,
        "I fitted": e.inertia_modifier.value,
        "mass fitted [kg]": round(e.mass_kg.value),
    })
fitted = pd.DataFrame(rows)
fitted
"""),
    code("""
worst = (fitted["tau fitted"] - fitted["ship"].map({s.name: s.tau_s for s in SEED_FLEET})).abs().max()
print(f"largest |fitted - recomputed| tau over the fleet: {worst:.3g} s")
print(fitted.set_index("ship").loc[["Harbinger", "Incursus", "Armageddon"], ["tau printed", "tau fitted", "a_max printed", "a_max fitted"]])
"""),
    md("""
## Figure I-2: accelerating from rest, decelerating at 8 s

A Rifter is commanded to full speed at t = 0 and to stop at t = 8 s; a client
samples the server's trajectory at 10 Hz. The fit recovers one tau for both
directions: acceleration and deceleration are symmetric (the seed's point 5). tau
is the time to 1 − 1/e = 63.2 % of VMAX (the seed's "62.3 %" is a typo), and the
align time ln 4 · tau the time to 75 %, when warp can start.
"""),
    code("""
plan = {"entities": [{"entity": "rifter", "ship": "Rifter", "actions": [
    {"t": 0.0, "do": "command", "direction": [1, 0, 0], "fraction": 1.0},
    {"t": 8.0, "do": "stop"},
]}], "duration_s": 20.0}
i2_log = work / "figure_i2.mcap"
ident.simulate(i2_log, plan=plan, rate_hz=10.0, states="velocity")
i2 = ident.identify(i2_log).files[0].entities[0]
tau, vmax = i2.configurations[0].tau_s.value, i2.configurations[0].vmax_mps.value
print(f"tau {tau:.4f} s, VMAX {vmax:.2f} m/s, align time {model.align_time(tau):.3f} s")

t, v = i2.fit.experiment.t, i2.fit.experiment.y[:, 0]
fig, ax = plt.subplots(figsize=(8, 4))
ax.plot(t, v, ".", ms=3, color="tab:blue", label="simulated client samples (10 Hz)")
ax.plot(t, i2.fit.fittedvalues[:, 0], "k-", lw=1, label=f"fitted model, tau = {tau:.3f} s")
marks = ((1 - np.exp(-1), "63.2 % of VMAX at t = tau", tau),
         (0.75, "75 % (warp) at t = ln 4 tau", model.align_time(tau)))
for frac, name, at in marks:
    ax.axhline(frac * vmax, color="0.6", ls="--", lw=0.8)
    ax.plot([at, at], [0, frac * vmax], color="0.6", ls=":", lw=0.8)
    ax.annotate(name, (t[-1], frac * vmax), xytext=(0, 2), textcoords="offset points",
                fontsize=8, ha="right")
v8 = vmax * (1 - np.exp(-8 / tau))
ax.annotate("stop at 8 s: 36.8 % left after one tau", (8 + tau, v8 * np.exp(-1)),
            xytext=(10, 15), textcoords="offset points", fontsize=8, arrowprops={"arrowstyle": "->"})
ax.set(xlabel="time [s]", ylabel="speed [m/s]", title="Figure I-2: a velocity-time curve (Rifter)")
ax.legend(loc="upper right", fontsize=8)
ax.set_ylim(0, vmax * 1.15);
"""),
    md("""
## Figures I-4 and I-5: speed against agility

The seed's Figure I-4 plots each frigate's and destroyer's VMAX against its maximum
acceleration VMAX/tau, Figure I-5 the same with an Afterburner II active (heavier
ships gain less: the afterburner's speed depends on mass). `Identification.plot`
draws both from the fits above: filled points fitted, open points what the declared
attributes give, dashed lines constant tau.
"""),
    code("""
small_names = {s.name for s in SEED_FLEET if s.extra["hull"] in ("frigate", "destroyer")}
small = tuple(e for e in fleet.files[0].entities if e.attributes["type_name"] in small_names)
small_fleet = ident.Identification(files=(ident.FileResult(path=str(fleet_log), entities=small),))
small_fleet.plot()
"""),
    code('small_fleet.plot(module="afterburner")'),
    md("""
`ident report fleet.mcap -o report.html` draws the same figures for the whole fleet,
with one fit figure and one autocorrelation figure per ship.
"""),
]

# --------------------------------------------------------------------------- 03

MASS = [
    md("""
# Mass and inertia from an afterburner segment

tau alone gives only the product I·M. A propulsion module separates them: it adds a
known mass M_mod (and thrust F, speed factor g) and leaves the inertia modifier I
unchanged, so a log with the module on for part of the time gives

- from the time constants: I = 1e6 (tau_mod − tau_base) / M_mod and
  M = M_mod · tau_base / (tau_mod − tau_base);
- independently, from the terminal speeds: M = g F / (VMAX_mod / VMAX_base − 1) − M_mod.

Two mass estimates from independent data: their agreement, within their
uncertainties, tests the model (the `module_mass_consistency` check).
"""),
    code(SETUP),
    md("""
## The seed's worked example

A 1e6 kg frigate with I = 2.32 s/Mkg and VMAX 300 m/s fits an oversized 10MN-class
afterburner (5e6 kg, 15e6 N, g = 1.26):
"""),
    code("""
m, inertia, vmax = 1e6, 2.32, 300.0
m_ab, f_ab, g_ab = 5e6, 15e6, 1.26
print(f"tau base {model.tau_from_inertia(inertia, m):.2f} s")
print(f"VMAX with the AB {model.propulsion_vmax(vmax, g_ab, f_ab, m, m_ab):.0f} m/s")
print(f"tau with the AB {model.propulsion_tau(inertia, m, m_ab):.2f} s")
"""),
    md("""
## The same frigate flown, fitted, and weighed

We fly it on a simulated server (1 s ticks, 1 m/s noise): full speed, afterburner
on, afterburner off, stop. The module event in the log carries M_mod, F and g.
"""),
    code("""
ab = {"name": "10MN Afterburner (g 1.26)", "mass_addition_kg": m_ab, "thrust_n": f_ab, "speed_factor": g_ab}
plan = {"entities": [{
    "entity": "frigate", "type_name": "Seed frigate",
    "mass_kg": m, "inertia_modifier": inertia, "max_velocity_mps": vmax,
    "actions": [
        {"t": 1.0, "do": "command", "direction": [1, 0, 0], "fraction": 1.0},
        {"t": 20.0, "do": "module_on", "module": ab},
        {"t": 130.0, "do": "module_off"},
        {"t": 150.0, "do": "stop"},
    ],
}]}
log = work / "frigate.mcap"
ident.simulate(log, plan=plan, noise_v=1.0, seed=4)
result = ident.identify(log)
frigate = result.files[0].entities[0]
frigate.summary()
"""),
    code("frigate.plot()"),
    code("""
checks = ident.check(result).files[0].entities[0]
for name in ("module_mass_consistency", "declared_attributes"):
    c = checks.check(name)
    print(f"{name}: {c.verdict}\\n    {c.detail}")
"""),
    md("""
## Armour plates that are not declared

A Rifter flies 500 t of armour plates while its `/ship/attributes` still declare the
bare hull's 1,067,000 kg. Plates add mass but leave the base VMAX unchanged, so only
tau and the afterburner speed show them. Both mass estimates find the flown
1,567,000 kg (within their 95 % intervals, below) and not the declared one; the
declaration fails.
"""),
    code("""
plated_log = work / "plated.mcap"
ident.simulate(plated_log, ships=["Rifter"], plates_kg=500_000.0, noise_v=1.0, seed=5)
plated_result = ident.identify(plated_log)
plated = plated_result.files[0].entities[0]
plated_checks = ident.check(plated_result).files[0].entities[0]
c = plated_checks.check("declared_attributes")
print(f"mass from tau   {plated.mass_kg:.6g} kg")
print(f"mass from speed {plated.mass_kg_from_speed:.6g} kg")
print(f"declared_attributes: {c.verdict}")
"""),
    code("""
fig, ax = plt.subplots(figsize=(7, 2.8))
cases = [("seed frigate", frigate, m), ("plated Rifter", plated, 1_567_000.0)]
for i, (name, e, true_mass) in enumerate(cases):
    for j, (label, est) in enumerate((("from tau", e.mass_kg), ("from speed", e.mass_kg_from_speed))):
        y = i + 0.15 * (1 - 2 * j)
        ax.errorbar(est.value / true_mass, y, xerr=1.96 * est.stderr / true_mass, fmt="o",
                    color=f"C{j}", capsize=3, label=label if i == 0 else None)
ax.axvline(1.0, color="k", lw=0.8)
ax.set_yticks(range(len(cases)), [c[0] for c in cases])
ax.set_ylim(-0.6, len(cases) - 0.4)
ax.set_xlabel("estimated / flown mass (95 % intervals)")
ax.set_title("two mass estimates from independent data")
ax.legend(fontsize=8, loc="lower right");
"""),
]

# --------------------------------------------------------------------------- 04

REAL = [
    md("""
# Real data: a heater that is first order, and one that is not

ident fits any first-order process with an input and an output (first order plus
dead time, `dy/dt = (K (u(t − theta) − u0) + y0 − y) / tau`). Two real data sets
(third-party, copied with their licences into `tests/data/` of the repository):

- TCLab (Park, Martin, Kelly & Hedengren 2020): a heater driven by steps, its
  temperature measured at ~1 Hz. The paper publishes a first-order-plus-dead-time
  fit of T1 against H1: **Kp 0.920 °C/%, tau 175.18 s, theta 15.62 s**.
- DaISy 99-001, a heating system (lamp voltage → plate temperature) that is *not*
  first order: a model-validation stage must reject it.
"""),
    code(SETUP),
    md("## TCLab: fitting `initial_models.csv`"),
    code("""
tclab = DATA / "tclab"
fitted = ident.identify_table(tclab / "initial_models.csv", time="Time", input="H1", output="T1")
t1 = fitted.entities[0]
c = t1.configurations[0]
published = {"Kp [degC/%]": 0.920, "tau [s]": 175.18, "theta [s]": 15.62}
ours = {"Kp [degC/%]": c.gain, "tau [s]": c.tau_s, "theta [s]": c.dead_time_s}
pd.DataFrame({
    "published": published,
    "ident": {k: v.value for k, v in ours.items()},
    "ident stderr": {k: v.stderr for k, v in ours.items()},
    "difference [%]": {k: 100 * (ours[k].value / published[k] - 1) for k in published},
})
"""),
    md("""
Within 2 % of the published values. The standard errors are far smaller than the
differences because they assume white residuals, and these are not (the residual
panel below): the sensor is quantised to ~0.32 °C and the heater is not exactly first
order. The checks say so.
"""),
    code("t1.plot()"),
    md("""
## Predicting `validation.csv`

The model fitted above predicts a second run it never saw (H1 steps 0/30/80/20/70 %),
from that run's input and its initial temperature. MATLAB's fit %,
100 (1 − ‖y − ŷ‖ / ‖y − mean(y)‖), scores the prediction; the published model is
scored the same way.
"""),
    code("""
val = pd.read_csv(tclab / "validation.csv")
t, u, y = (val[c].to_numpy(dtype=float) for c in ("Time", "H1", "T1"))
# the fitted model, driven by the new run's input from its initial temperature
yhat = t1.fit.predict(t, pd.DataFrame({"t_s": t, "u": u}), initial=[y[0]], input_offset=u[0])[:, 0]

def fit_percent(y, yhat):
    return 100 * (1 - np.linalg.norm(y - yhat) / np.linalg.norm(y - y.mean()))

# the published model, simulated with ident.model.piecewise_response (input held
# between samples, delayed by theta)
change = np.flatnonzero(np.diff(u)) + 1
T = np.r_[t[0], t[change] + published["theta [s]"]]
U = (published["Kp [degC/%]"] * (np.r_[u[0], u[change]] - u[0]))[:, None]
y_pub = y[0] + model.piecewise_response(t, T, U, np.full(T.size, published["tau [s]"]), [0.0])["v"][:, 0]

print(f"ident's model predicts validation.csv with fit {fit_percent(y, yhat):.1f} %")
print(f"the published model:                      fit {fit_percent(y, y_pub):.1f} %")
"""),
    code("""
fig, (ax, axu) = plt.subplots(2, 1, figsize=(8, 4.5), sharex=True, height_ratios=(2.5, 1))
ax.plot(t, y, ".", ms=2.5, color="tab:blue", label="T1 measured (validation.csv)")
ax.plot(t, yhat, "k-", lw=1, label="predicted by ident's fit of initial_models.csv")
ax.plot(t, y_pub, "--", color="tab:red", lw=1, label="predicted by the published model")
ax.set(ylabel="T1 [degC]", title="TCLab: prediction of data the fit never saw")
ax.legend(fontsize=8)
axu.step(t, u, where="post", color="k", lw=1)
axu.set(xlabel="time [s]", ylabel="H1 [%]");
"""),
    md("""
## DaISy heating system: rejected

`ident.check` on the heating system's table fails: the residuals of the best first-order
fit are strongly correlated (whiteness) and a second-order model is decisively better
(model order). `ident check` on the command line exits 1, as a CI job would see it.
"""),
    code("""
heating = DATA / "daisy" / "heating_system.csv"
heating_result = ident.identify_table(heating, time="t", input="u", output="y")
heating_checks = ident.check(heating_result)
print(heating_checks.files[0].entities[0].summary())
print("passed:", heating_checks.passed)
"""),
    code("""
heating_fit = heating_result.entities[0]
heating_fit.plot("acf")
"""),
]

NOTEBOOKS = {
    "01_quickstart.ipynb": QUICKSTART,
    "02_seed_table_and_figures.ipynb": SEED,
    "03_mass_and_inertia.ipynb": MASS,
    "04_real_data.ipynb": REAL,
}

KERNELSPEC = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}


def kernel_env() -> dict:
    """Environment in which the kernel is this interpreter (a kernelspec made for it).

    A ``python3`` kernelspec in ``JUPYTER_PATH`` (searched first) whose argv is
    ``sys.executable``, so the kernel is the venv's ipykernel whatever other
    kernelspecs the machine has.
    """
    spec_root = Path(tempfile.mkdtemp(prefix="ident-kernels-"))
    spec_dir = spec_root / "kernels" / "python3"
    spec_dir.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "Python 3 (ipykernel)",
        "language": "python",
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec), encoding="utf-8")
    return {"JUPYTER_PATH": str(spec_root), "JUPYTER_PLATFORM_DIRS": "1"}


def build(name: str, cells: list) -> float:
    nb = new_notebook(cells=cells)
    nb.metadata["kernelspec"] = KERNELSPEC
    nb.metadata["language_info"] = {"name": "python"}
    client = NotebookClient(
        nb,
        timeout=300,
        kernel_name="python3",
        resources={"metadata": {"path": str(HERE)}},
        record_timing=False,
    )
    start = time.perf_counter()
    client.execute()
    elapsed = time.perf_counter() - start
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
    nbformat.validate(nb)
    path = HERE / name
    tmp = path.with_suffix(".partial")
    nbformat.write(nb, tmp)
    os.replace(tmp, path)
    return elapsed


def main(argv: list[str]) -> int:
    os.environ.update(kernel_env())
    chosen = {n: c for n, c in NOTEBOOKS.items() if not argv or any(n.startswith(a) for a in argv)}
    for name, cells in chosen.items():
        elapsed = build(name, cells)
        print(f"{name}: executed in {elapsed:.1f} s, {(HERE / name).stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
