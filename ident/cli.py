"""The ``ident`` command line.

Exit codes: 0 success (every check passed), 1 a check failed, 2 bad input or usage,
3 an internal error (a bug: reported in one line too).
No traceback reaches a user: bad input is one line on stderr naming the file and the
problem. Output files are written whole or not at all.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

from ident import __version__
from ident.errors import ConfigError, IdentError, InternalError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as an IdentError (exit 2, one line)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ConfigError(f"{self.prog}: {message}")


def write_atomic(path: str | os.PathLike, text: str | bytes) -> None:
    """Write ``text`` to ``path`` via a temporary file and a rename (never half-written)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    mode = "wb" if isinstance(text, bytes) else "w"
    try:
        with open(tmp, mode) as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        from ident.errors import LogReadError

        raise LogReadError(f"{path}: cannot write output ({exc.strerror or exc})") from exc


def _emit(args: argparse.Namespace, text: str) -> None:
    out = getattr(args, "output", None)
    if out:
        write_atomic(out, text if text.endswith("\n") else text + "\n")
    else:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")


def _dumps(obj: object) -> str:
    return json.dumps(obj, indent=2, allow_nan=False)


# --------------------------------------------------------------------------- commands


def cmd_info(args: argparse.Namespace) -> int:
    from ident.read import inspect

    infos = [inspect(p, strict=args.strict, skip_corrupt=args.skip_corrupt) for p in args.files]
    if args.format == "json":
        _emit(args, _dumps({"files": [i.to_dict() for i in infos]}))
    else:
        _emit(args, "\n\n".join(i.summary() for i in infos))
    return EXIT_OK


def cmd_ships(args: argparse.Namespace) -> int:
    from ident import ships

    fleet = ships.load_catalogue(args.catalogue) if args.catalogue else ships.SEED_FLEET
    if args.format == "json":
        _emit(args, _dumps(ships.ships_to_dicts(fleet)))
    else:
        _emit(args, ships.ships_table(fleet))
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    from ident import ships, simulate

    catalogue = ships.load_catalogue(args.catalogue) if args.catalogue else ships.SEED_FLEET
    plan = simulate.load_plan(args.plan, catalogue) if args.plan else None
    names = [s.strip() for s in args.ships.split(",") if s.strip()] if args.ships else None
    kwargs = dict(
        ships=names,
        plan=plan,
        catalogue=catalogue,
        tick_s=args.tick,
        scheme=args.scheme,
        rate_hz=args.rate,
        noise_v=args.noise_v,
        noise_x=args.noise_x,
        seed=args.seed,
        drop=args.drop,
        plates_kg=args.plates,
        module_kind=args.module,
    )
    if args.states:
        kwargs["states"] = args.states
    if args.duration:
        kwargs["duration"] = args.duration
    kwargs.update(tidi=args.tidi, tick_field=args.tick_field, rotate_s=args.rotate)
    if args.fleet is not None:
        for key in ("ships", "plan", "noise_v", "noise_x", "seed", "plates_kg", "module_kind"):
            kwargs.pop(key)
        truth = simulate.simulate_disturbed_fleet(
            args.out,
            args.fleet,
            args.fraction,
            [k for k in (args.disturb or "collision,warp,gap,teleport,session_change").split(",")
             if k.strip()],
            args.noise_v,
            args.seed,
            **kwargs,
        )  # fmt: skip
    else:
        truth = simulate.simulate(args.out, disturb=args.disturb, **kwargs)
    if args.truth:
        write_atomic(args.truth, json.dumps(truth.to_dict(), indent=1, sort_keys=True) + "\n")
    return EXIT_OK


def _fit_kwargs(args: argparse.Namespace) -> dict:
    return dict(
        entity=getattr(args, "entity", None),
        time=args.time,
        input=args.input,
        output=args.output_col,
        timing=args.timing,
        tick_s=args.tick,
        robust=args.robust,
        strict=args.strict,
        skip_corrupt=args.skip_corrupt,
        progress=_progress_wanted(args),
    )


def _progress_wanted(args: argparse.Namespace) -> bool:
    return not getattr(args, "quiet", False) and sys.stderr.isatty()


def cmd_fit(args: argparse.Namespace) -> int:
    from ident.pipeline import identify

    result = identify(args.files, **_fit_kwargs(args))
    validation = None
    if getattr(args, "validate", None):  # --validate: the trained model on other data
        from ident.crossval import cross_validate

        kw = _fit_kwargs(args)
        cols = {k: kw.pop(k) for k in ("time", "input", "output")}
        validation = cross_validate(result, args.validate, **cols, **kw)
    if args.format == "json":
        d = result.to_dict()
        if validation is not None:
            d["validation"] = validation.to_list()
        _emit(args, _dumps(d))
    else:
        text = result.summary()
        if validation is not None:
            text += "\n\n" + validation.summary()
        _emit(args, text)
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    from ident.pipeline import identify
    from ident.validate import load_thresholds, validate_identification

    thresholds = load_thresholds(config=args.config, overrides=args.threshold or [])
    expect = None
    if args.expect:
        from ident import ships

        expect = ships.load_catalogue(args.expect)
    result = identify(args.files, **_fit_kwargs(args))
    report = validate_identification(result, thresholds=thresholds, expect=expect)
    if args.junit:
        write_atomic(args.junit, report.to_junit())
    if args.format == "json":
        _emit(args, _dumps(report.to_dict()))
    else:
        _emit(args, report.summary())
    return EXIT_OK if report.passed else EXIT_FAILED


def cmd_report(args: argparse.Namespace) -> int:
    from ident.pipeline import identify
    from ident.report import write_report
    from ident.validate import load_thresholds, validate_identification

    thresholds = load_thresholds(config=args.config, overrides=[])
    result = identify(args.files, **_fit_kwargs(args))
    report = validate_identification(result, thresholds=thresholds)
    write_report(result, report, args.out, png_dir=args.png)
    return EXIT_OK


# --------------------------------------------------------------------------- parser


def _add_read_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--strict", action="store_true", help="a cut log is an error, not a warning")
    p.add_argument(
        "--skip-corrupt",
        action="store_true",
        help="skip corrupt chunks (reported) instead of stopping",
    )


def _add_fit_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--entity", help="only this entity")
    p.add_argument("--time", help="table: time column (s)")
    p.add_argument("--input", help="table: input column")
    p.add_argument("--output", dest="output_col", help="table: output column")
    p.add_argument(
        "--timing",
        choices=["auto", "tick", "dead_time", "immediate"],
        default="auto",
        help="when a command takes effect (default: auto, the better of tick and dead time)",
    )
    p.add_argument("--tick", type=float, help="server tick, s (default: detected)")
    p.add_argument("--robust", action="store_true", help="outlier-resistant (soft-L1) loss")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    _add_read_flags(p)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="ident",
        description="System identification for first-order motion (tau, VMAX, inertia, mass).",
    )
    parser.add_argument("--version", action="version", version=f"ident {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="print the traceback of an internal error (exit 3)"
    )
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)

    p = sub.add_parser("info", help="topics, schemas, counts and entities of MCAP files")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--format", choices=["text", "json"], default="text")
    _add_read_flags(p)
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("ships", help="the ship catalogue with recomputed tau and flags")
    p.add_argument("--format", choices=["text", "json"], default="text")
    p.add_argument("--catalogue", metavar="FILE", help="a CSV catalogue instead of the seed's")
    p.set_defaults(func=cmd_ships)

    p = sub.add_parser("simulate", help="write a server-like simulated log")
    p.add_argument("-o", dest="out", required=True, metavar="OUT.mcap")
    p.add_argument("--ships", help="comma-separated ship names (default: Rifter)")
    p.add_argument("--plan", metavar="FILE", help="a flight-plan JSON file")
    p.add_argument("--catalogue", metavar="FILE", help="a CSV ship catalogue")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tick", type=float, default=1.0, help="server tick, s")
    p.add_argument("--scheme", choices=["exact", "euler"], default="exact")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="client sample rate")
    p.add_argument("--noise-v", type=float, default=0.0, metavar="SIG", help="m/s")
    p.add_argument("--noise-x", type=float, default=0.0, metavar="SIG", help="m")
    p.add_argument("--states", choices=["both", "velocity", "position"], default=None)
    p.add_argument("--drop", type=float, default=0.0, help="fraction of state samples dropped")
    p.add_argument("--plates", type=float, default=0.0, metavar="KG", help="armour plates, kg")
    p.add_argument("--module", choices=["afterburner", "microwarpdrive"], default="afterburner")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument(
        "--disturb",
        metavar="KIND[:N[:SIZE]],...",
        help="live-server disturbances per ship: collision, warp, teleport, gap, "
        "session_change (N per ship, default 1; SIZE in the kind's unit, see ident.disturb)",
    )
    p.add_argument(
        "--tidi",
        action="append",
        metavar="FACTOR[:START:END]",
        help="time dilation, EVE's factor 0 < FACTOR <= 1 (0.3: a 1 s tick takes 3.33 s of "
        "log time), START-END in simulation s (default all); repeatable",
    )
    p.add_argument(
        "--rotate",
        type=float,
        default=None,
        metavar="SECONDS",
        help="split into files of this much log time: OUT_0.mcap, OUT_1.mcap, ...",
    )
    p.add_argument(
        "--tick-field",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="write the server tick number on /ship/state (log format 1.1; "
        "default on for tick-rate logs)",
    )
    p.add_argument(
        "--fleet",
        type=int,
        default=None,
        metavar="N",
        help="N catalogue ships with --noise-v noise (m/s and m), a --fraction of them "
        "meeting one --disturb event each (kinds dealt in turn)",
    )
    p.add_argument("--fraction", type=float, default=0.75, help="with --fleet (default 0.75)")
    p.add_argument("--truth", metavar="FILE", help="write the ground truth (JSON) here")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("fit", help="fit tau, VMAX, inertia and mass")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--format", choices=["text", "json"], default="text")
    p.add_argument("-o", dest="output", metavar="OUT", help="write the result here")
    p.add_argument(
        "--validate",
        action="append",
        metavar="FILE",
        help="also print the fit %% of the trained model on FILE (MATLAB's compare); repeatable",
    )
    _add_fit_flags(p)
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("check", help="validate against the first-order model (exit 1 on failure)")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--format", choices=["text", "json"], default="text")
    p.add_argument("-o", dest="output", metavar="OUT", help="write the report here")
    p.add_argument("--expect", metavar="CATALOGUE.csv", help="expected ships by type_name")
    p.add_argument("--junit", metavar="OUT.xml", help="also write a JUnit XML file")
    p.add_argument(
        "--config", metavar="FILE", help="pyproject.toml or TOML with [tool.ident.check]"
    )
    p.add_argument(
        "--threshold",
        action="append",
        metavar="NAME=VALUE",
        help="override a check threshold (repeatable)",
    )
    _add_fit_flags(p)
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("report", help="a self-contained HTML report with figures")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("-o", dest="out", required=True, metavar="report.html")
    p.add_argument("--png", metavar="DIR", help="also write each figure as a PNG here")
    p.add_argument("--config", metavar="FILE")
    _add_fit_flags(p)
    p.set_defaults(func=cmd_report)
    return parser


def _run(func: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            code = func(args)
        finally:
            for w in caught:
                print(f"ident: warning: {w.message}", file=sys.stderr)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    parser = build_parser()
    debug = "--debug" in (sys.argv[1:] if argv is None else list(argv))
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_BAD_INPUT
        return _run(args.func, args)
    except InternalError as exc:  # a bug in ident (e.g. inside a check): never a verdict
        _print_traceback(debug)
        print(f"ident: internal error: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    except IdentError as exc:
        print(f"ident: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("ident: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # a bug in ident: one line, the traceback only with --debug
        _print_traceback(debug)
        print(
            f"ident: internal error ({type(exc).__name__}: {exc}); please report it",
            file=sys.stderr,
        )
        return EXIT_INTERNAL


def _print_traceback(debug: bool) -> None:
    if debug:
        import traceback

        traceback.print_exc(file=sys.stderr)


if __name__ == "__main__":
    raise SystemExit(main())
