"""Check time against fit time per ship (target: a check costs at most ~2x its fit).

For every entity of a log (default ``logs/seed_fleet.mcap``, noise-free) and of a
simulated noisy fleet (the false-alarm benchmark's good ships), times
``identify_entity`` (the fit) and ``validate_entity`` (all checks) one after the
other, in one run, and prints the medians and totals per ship, their ratio, and the
time of each check.

Usage::

    python benchmarks/check_speed.py                 # seed fleet + 20 noisy ships
    python benchmarks/check_speed.py -n 40 --log other.mcap
    python benchmarks/check_speed.py --model-order   # the screen against the full fit
    python benchmarks/check_speed.py --refits        # symmetry refits against fresh fits
    python benchmarks/check_speed.py --figures       # the report's figures per ship

Not a timed test. BLAS is pinned to one thread (as a ``--jobs`` worker would be).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import ident.validate as validate  # noqa: E402
from ident import simulate  # noqa: E402
from ident.pipeline import identify_entity  # noqa: E402
from ident.read import read_log  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_CHECKS = ("fit_percent", "whiteness", "model_order", "symmetry", "module_mass",
           "declared", "scheme", "align")  # fmt: skip


def _timed_checks(per: dict[str, float]) -> None:
    """Wrap each check function of ident.validate to accumulate its time in ``per``."""
    for name in _CHECKS:
        attr = f"_check_{name}"
        fun = getattr(validate, attr)

        def wrapped(*args, _fun=fun, _name=name, **kwargs):
            t0 = time.perf_counter()
            try:
                return _fun(*args, **kwargs)
            finally:
                per[_name] = per.get(_name, 0.0) + time.perf_counter() - t0

        setattr(validate, attr, wrapped)


def measure(entities) -> dict:
    """Fit and check every ``(name, entity)``; times in s per ship."""
    fit_t, check_t = [], []
    for name, e in entities:
        t0 = time.perf_counter()
        r = identify_entity(name, e.states, e.commands, e.modules, e.attributes)
        t1 = time.perf_counter()
        validate.validate_entity(r, states=e.states)
        t2 = time.perf_counter()
        fit_t.append(t1 - t0)
        check_t.append(t2 - t1)
    f, c = np.array(fit_t), np.array(check_t)
    return {
        "n": f.size,
        "fit_median": float(np.median(f)),
        "check_median": float(np.median(c)),
        "fit_mean": float(f.mean()),
        "check_mean": float(c.mean()),
        "ratio_total": float(c.sum() / f.sum()),
        "ratio_median": float(np.median(c / f)),
    }


def noisy_fleet(n: int, seed: int, workdir: Path):
    """The false-alarm benchmark's good noisy ships, read back from MCAP."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from false_alarms import trial_settings

    out = []
    for s in trial_settings(n, seed):
        path = workdir / f"ship-{s['index']}.mcap"
        simulate.simulate(path, s["ship"], rate_hz=s["rate_hz"], noise_v=s["noise_v"],
                          noise_x=s["noise_x"], module_kind=s["module"], seed=s["seed"])  # fmt: skip
        log = read_log(path)
        out.extend((f"{name}#{s['index']}", e) for name, e in log.entities.items())
    return out


def model_order_gap(entities) -> None:
    """The model-order screen's BIC difference against the full multi-start fit's.

    For every noisy velocity entity: the value the check reports (the screen's) and
    ``BIC_1 - BIC_2`` of :func:`ident.fit.fit_second_order` with its four starts, and
    the screen's evaluations. The screen passes an entity only 20 below the
    threshold, so the largest gap on good ships must stay under 20.
    """
    from ident import stats as st
    from ident.fit import fit_second_order

    th = validate.Thresholds()
    gaps, evals = [], []
    for _name, e in entities:
        r = identify_entity(_name, e.states, e.commands, e.modules, e.attributes)
        ex, fit = r.experiment, r.fit
        if ex is None or ex.measured != "velocity" or st.is_noise_free(fit.sigma, ex.y):
            continue
        c = validate._check_model_order(r, ex, fit, th)
        full = fit_second_order(ex, fit)
        n, floor = fit.n_obs, st.noise_floor(ex.y, th.rel_floor)
        b1 = st.information_criteria(fit.sse, n, fit.n_params, sse_floor=n * floor**2)[1]
        b2 = st.information_criteria(full.sse, n, full.n_params, sse_floor=n * floor**2)[1]
        gaps.append((b1 - b2) - c.value)
        m = re.search(r"\((\d+) evaluations\)", c.detail)
        evals.append(int(m.group(1)) if m else 0)
    g = np.array(gaps)
    print(
        f"model order on {g.size} noisy ships: full-fit BIC difference minus the "
        f"screen's: median {np.median(g):+.1f}, largest {g.max():+.1f}, smallest "
        f"{g.min():+.1f}; screen evaluations median {np.median(evals):.0f}, max {max(evals)}"
    )


def refit_gap(entities) -> None:
    """The symmetry check's one-axis refits against a fresh multi-start fit.

    For every moving axis of every entity: :func:`ident.checkrefit.refit_from`
    (started at the joint fit) and :func:`ident.fit.fit_experiment` on the axis
    alone; for each time constant either calls identified, the difference in units
    of the fresh fit's standard error, and the refit's model evaluations.
    """
    import dataclasses

    from ident import checkmodel as cm
    from ident import checkrefit as cr
    from ident.fit import fit_experiment

    th = validate.Thresholds()
    gaps, evals, mismatch = [], [], 0
    for _name, e in entities:
        r = identify_entity(_name, e.states, e.commands, e.modules, e.attributes)
        ex, fit = r.experiment, r.fit
        if ex is None or fit is None:
            continue
        for a in cm._moving_axes(ex, fit, th):
            exa = dataclasses.replace(ex, y=ex.y[:, [a]], w=ex.w[:, [a]])
            fresh = fit_experiment(exa, tau_grid=cm.seed_taus(fit))
            init_a = np.asarray(fit.initial).reshape(-1, ex.k)[:, a]
            fa, info = cr.refit_from(exa, np.r_[fit.tau_s, fit.gain, fit.shift_s, init_a])
            evals.append(fa.nfev)
            se_fresh = cm._tau_information_se(exa, fresh, cm._sigma_eff(fresh, exa, th))
            se_refit = cr.info_se(info, cm._sigma_eff(fa, exa, th))
            for g in range(exa.n_tau):
                ok_f, se = cm._identified(fresh.tau_s[g], fresh.tau_stderr[g], se_fresh[g])
                ok_r, _ = cm._identified(fa.tau_s[g], fa.tau_stderr[g], se_refit[g])
                mismatch += ok_f != ok_r
                if ok_f and ok_r:
                    gaps.append(abs(fa.tau_s[g] - fresh.tau_s[g]) / se)
    g = np.array(gaps)
    print(
        f"symmetry refits on {len(evals)} axes, {g.size} identified taus: |refit - fresh| "
        f"/ se median {np.median(g):.1e}, largest {g.max():.1e}; identified differently: "
        f"{mismatch}; refit evaluations median {np.median(evals):.0f}, mean "
        f"{np.mean(evals):.1f}, max {max(evals)}"
    )


def figure_speed(entities, repeats: int = 4) -> None:
    """The report's figures per ship (``ident.report._render_all``).

    Best of ``repeats`` renderings of every entity's figures (figures reused as the
    report does), CPU and wall time per ship.
    """
    from ident import report
    from ident.results import FileResult, Identification

    results = [
        identify_entity(n, e.states, e.commands, e.modules, e.attributes) for n, e in entities
    ]
    ident_ = Identification((FileResult("fleet.mcap", tuple(results)),))
    report._render_all(ident_, report.DPI)  # warm-up: fonts, caches
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        report._render_all(ident_, report.DPI)
        cpu.append((time.process_time() - c0) / len(results))
        wall.append((time.perf_counter() - w0) / len(results))
    print(
        f"report figures on {len(results)} ships: {min(cpu) * 1e3:.0f} ms/ship CPU, "
        f"{min(wall) * 1e3:.0f} ms/ship wall (best of {repeats}); load {os.getloadavg()[0]:.1f}"
    )


def _print(label: str, m: dict, per: dict) -> None:
    print(
        f"{label}: {m['n']} ships; fit {m['fit_mean'] * 1e3:.1f} ms/ship "
        f"(median {m['fit_median'] * 1e3:.1f}), check {m['check_mean'] * 1e3:.1f} ms/ship "
        f"(median {m['check_median'] * 1e3:.1f}); check/fit {m['ratio_total']:.2f} "
        f"(median per ship {m['ratio_median']:.2f})"
    )
    for name, t in sorted(per.items(), key=lambda kv: -kv[1]):
        print(f"    {name:<14} {t / m['n'] * 1e3:8.2f} ms/ship")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", default=str(ROOT / "logs" / "seed_fleet.mcap"))
    parser.add_argument("-n", type=int, default=20, help="noisy simulated ships (0: none)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--model-order", action="store_true", help="the screen against the full fit instead"
    )
    parser.add_argument(
        "--refits", action="store_true", help="the symmetry refits against fresh fits instead"
    )
    parser.add_argument(
        "--figures", action="store_true", help="the report's figures per ship instead"
    )
    args = parser.parse_args(argv)
    if args.figures:
        figure_speed(list(read_log(args.log).entities.items()))
        return 0
    if args.refits:
        with tempfile.TemporaryDirectory() as tmp:
            ships = list(read_log(args.log).entities.items())
            refit_gap(ships + (noisy_fleet(args.n, args.seed, Path(tmp)) if args.n else []))
        return 0
    if args.model_order:
        with tempfile.TemporaryDirectory() as tmp:
            model_order_gap(noisy_fleet(args.n or 20, args.seed, Path(tmp)))
        return 0
    per: dict[str, float] = {}
    _timed_checks(per)
    log = read_log(args.log)
    m = measure(list(log.entities.items()))
    _print(Path(args.log).name, m, per)
    if args.n:
        per.clear()
        with tempfile.TemporaryDirectory() as tmp:
            ships = noisy_fleet(args.n, args.seed, Path(tmp))
            m2 = measure(ships)
        _print(f"noisy fleet (seed {args.seed})", m2, per)
    return 0


if __name__ == "__main__":
    sys.exit(main())
