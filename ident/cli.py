"""The ``ident`` command line.

Exit codes: 0 success (every check passed), 1 a check failed, 2 bad input or usage,
3 an internal error (a bug: reported in one line too).
No traceback reaches a user: bad input is one line on stderr naming the file and the
problem. Output files are written whole or not at all. The parser is here; what each
subcommand does is in :mod:`ident.cli_commands`.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
import warnings
from collections.abc import Callable, Sequence

from ident import __version__
from ident.atomic import write_atomic  # noqa: F401 - re-exported
from ident.cli_commands import (  # noqa: F401 - the subcommands, re-exported
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERNAL,
    EXIT_OK,
    cmd_check,
    cmd_fit,
    cmd_info,
    cmd_report,
    cmd_schema,
    cmd_ships,
    cmd_simulate,
)
from ident.errors import ConfigError, IdentError, InternalError

#: Mapping presets (ident.mapping.PRESETS; listed here so the parser needs no mcap import).
_PRESET_NAMES = ("ros2-ackermann", "ros2-diff-drive", "ros2-joint", "ros2-twist-stamped")


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as an IdentError (exit 2, one line)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ConfigError(f"{self.prog}: {message}")


def _examples(*lines: str) -> str:
    """The epilog of a subcommand's help: its examples, one command a line."""
    return "examples:\n" + "\n".join(f"  {line}" for line in lines)


def _subcommand(sub, name: str, help: str, description: str, *examples: str):  # noqa: A002
    """A subcommand whose help ends with its examples (kept as written)."""
    return sub.add_parser(
        name,
        help=help,
        description=textwrap.fill(description, 79),
        epilog=_examples(*examples),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def _threshold_names() -> str:
    """The threshold names with their defaults, from :class:`ident.validate.Thresholds`."""
    import dataclasses

    from ident.validate import Thresholds

    return ", ".join(f"{f.name} ({f.default})" for f in dataclasses.fields(Thresholds))


def _add_read_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--strict", action="store_true", help="a cut log is an error, not a warning")
    p.add_argument(
        "--skip-corrupt",
        action="store_true",
        help="skip corrupt chunks (reported) instead of stopping",
    )


class _Deprecated(argparse.Action):
    """A former flag name: stores into the new one, with a one-line note on stderr."""

    def __init__(self, *args, new: str, **kwargs) -> None:
        self.new = new
        super().__init__(*args, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(
            f"ident: warning: {option_string} is deprecated, use {self.new} "
            "(the old name goes in the next release)",
            file=sys.stderr,
        )
        setattr(namespace, self.dest, values)


class _TimeFlag(argparse.Action):
    """``--time log|header`` for mapped recordings; any other value is the old ``--time-col``."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        if values in ("log", "header"):
            namespace.time_source = values
            return
        print(
            f"ident: warning: {option_string} is deprecated, use --time-col "
            "(the old name goes in the next release)",
            file=sys.stderr,
        )
        namespace.time_col = values


def _add_table_flags(p: argparse.ArgumentParser) -> None:
    """Tables (CSV, Parquet, ...): column names, separator, decimal mark."""
    g = p.add_argument_group("tables (CSV, TSV, Parquet, ...)")
    g.add_argument(
        "--time-col", metavar="NAME", help="time column: seconds, or date-times (ISO strings)"
    )
    g.add_argument(
        "--input-col",
        metavar="NAME",
        help="input column (omit it for an output-only table: blind segmentation)",
    )
    g.add_argument(
        "--output-col",
        metavar="NAME",
        help="output column (a header's unit, T1 [degC], is taken off its name)",
    )
    g.add_argument(
        "--sep", metavar="SEP", help="field separator: , ; tab | whitespace (default: detected)"
    )
    g.add_argument("--decimal", metavar="CHAR", help="decimal mark: . or , (default: detected)")
    g.add_argument(
        "--time",
        dest="time_source",
        action=_TimeFlag,
        metavar="log|header",
        help="with --command/--state/--preset: message time from the MCAP log time (default) "
        "or the header stamp (any other value: the former name of --time-col)",
    )
    for old, dest in (("--input", "input_col"), ("--output", "output_col")):
        g.add_argument(
            old, dest=dest, action=_Deprecated, new=f"--{dest.replace('_', '-')}",
            help=argparse.SUPPRESS,
        )  # fmt: skip


def _add_fit_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--entity",
        help="only this entity; with --command/--state: the FIELD (or TOPIC:FIELD) naming "
        "the robot in a multi-robot recording, e.g. header.frame_id",
    )
    p.add_argument(
        "--command",
        dest="command_map",
        action="append",
        metavar="TOPIC:FIELD",
        help="any MCAP recording: the command field of one axis, e.g. /cmd_vel:linear.x "
        "(repeatable, one per --state; see docs/mapping.md)",
    )
    p.add_argument(
        "--state",
        action="append",
        metavar="TOPIC:FIELD",
        help="the measured field the command drives, e.g. /odom:twist.twist.linear.x "
        "(a position field is differentiated by the smoother)",
    )
    p.add_argument(
        "--preset",
        choices=sorted(_PRESET_NAMES),
        help="a mapping for a common layout (ros2-diff-drive: /cmd_vel -> /odom, "
        "linear.x and angular.z)",
    )
    _add_table_flags(p)
    p.add_argument(
        "--timing",
        choices=["auto", "tick", "dead_time", "immediate"],
        default="auto",
        help="when a command takes effect (default: auto, the better of tick and dead time)",
    )
    p.add_argument("--tick", type=float, metavar="S", help="server tick, s (default: detected)")
    p.add_argument("--robust", action="store_true", help="outlier-resistant (soft-L1) loss")
    p.add_argument(
        "--separate",
        action="store_true",
        help="fit each file on its own (default: files of one recording, rotated, are "
        "joined per entity)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.add_argument(
        "--jobs",
        type=_positive_int,
        default=None,
        metavar="N",
        help="worker processes over the entities (default: the machine's cores, "
        f"{os.cpu_count() or 1}; 1: in this process); the results are the same",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run on a Dask cluster: the scheduler's address, e.g. tcp://10.0.0.5:8786 "
        "(default: $DASK_SCHEDULER_ADDRESS; unset: this machine); files are read on the "
        "workers, and may be URLs (s3://bucket/day/*.mcap)",
    )
    _add_read_flags(p)


def _positive_int(text: str) -> int:
    """``--jobs``: a positive integer, else a usage error (exit 2)."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return n


def _add_check_flags(p: argparse.ArgumentParser) -> None:
    """The options of the checks, shared by ``check`` and ``report``."""
    p.add_argument(
        "--expect",
        metavar="CATALOGUE.csv",
        help="a ship catalogue: check each ship against its entry, matched by type_name",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="thresholds from a pyproject.toml with [tool.ident.check], or a plain TOML "
        "file (default: ./pyproject.toml when it has that table)",
    )
    p.add_argument(
        "--threshold",
        action="append",
        metavar="NAME=VALUE",
        help="override a check threshold (repeatable; dashes may stand for underscores). "
        f"NAME (default) is one of: {_threshold_names()}",
    )
    p.add_argument("--junit", metavar="OUT.xml", help="also write the checks as JUnit XML")


def _add_format(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--format", choices=["text", "json"], default="text", help="output format (default: text)"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="ident",
        description="System identification for first-order motion (tau, VMAX, inertia, mass).",
        epilog=_examples(
            "ident fit logs/rifter_ab.mcap",
            "ident check logs/*.mcap --junit ident.xml",
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"ident {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="print the traceback of an internal error (exit 3)"
    )
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    files_help = "MCAP logs, or CSV tables with --time/--input/--output"

    p = _subcommand(
        sub,
        "info",
        "topics, schemas, counts and entities of MCAP files",
        "List each file's topics with their schemas and message counts, and its entities "
        "with their sample counts and time spans (no fitting).",
        "ident info logs/seed_fleet.mcap",
        "ident info --format json a.mcap b.mcap",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="MCAP files")
    _add_format(p)
    _add_read_flags(p)
    p.set_defaults(func=cmd_info)

    p = _subcommand(
        sub,
        "ships",
        "the ship catalogue with recomputed tau and flags",
        "Print the ship catalogue (the seed article's 20 ships, or your CSV) with tau, "
        "maximum acceleration and align time recomputed from mass and inertia, and flags "
        "where the published figures disagree.",
        "ident ships",
        "ident ships --catalogue my_ships.csv --format json",
    )
    _add_format(p)
    p.add_argument(
        "--catalogue",
        metavar="FILE",
        help="a CSV catalogue (name, mass_kg, inertia_modifier, max_velocity_mps) "
        "instead of the seed's",
    )
    p.set_defaults(func=cmd_ships)

    p = _subcommand(
        sub,
        "simulate",
        "write a server-like simulated log",
        "Write an MCAP log of simulated ships flying a flight plan, as a server (or a "
        "client at --rate) would record it.",
        "ident simulate -o rifter.mcap --ships Rifter --noise-v 2 --seed 1",
        "ident simulate -o fleet.mcap --ships Rifter,Thorax --scheme euler --rate 10",
    )
    p.add_argument("-o", dest="out", required=True, metavar="OUT.mcap", help="the log to write")
    p.add_argument("--ships", help="comma-separated ship names (default: Rifter)")
    p.add_argument("--plan", metavar="FILE", help="a flight-plan JSON file")
    p.add_argument("--catalogue", metavar="FILE", help="a CSV ship catalogue")
    p.add_argument("--seed", type=int, default=0, help="random seed of the noise (default: 0)")
    p.add_argument("--tick", type=float, default=1.0, metavar="S", help="server tick, s")
    p.add_argument(
        "--scheme",
        choices=["exact", "euler"],
        default="exact",
        help="the server's per-tick update (default: exact)",
    )
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="client sample rate, Hz")
    p.add_argument(
        "--noise-v", type=float, default=0.0, metavar="SIG", help="velocity noise sigma, m/s"
    )
    p.add_argument(
        "--noise-x", type=float, default=0.0, metavar="SIG", help="position noise sigma, m"
    )
    p.add_argument(
        "--states",
        choices=["both", "velocity", "position"],
        default=None,
        help="what /ship/state carries (default: both)",
    )
    p.add_argument("--drop", type=float, default=0.0, help="fraction of state samples dropped")
    p.add_argument("--plates", type=float, default=0.0, metavar="KG", help="armour plates, kg")
    p.add_argument(
        "--module",
        choices=["afterburner", "microwarpdrive"],
        default="afterburner",
        help="the propulsion module fitted (default: afterburner)",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="flight length, s")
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

    p = _subcommand(
        sub,
        "fit",
        "fit tau, VMAX, inertia and mass",
        "Fit the first-order model to every entity of every file: tau and VMAX per "
        "configuration, the inertia modifier and mass, with standard errors. A file that "
        "cannot be read is reported (one line on stderr) and the others are still fitted; "
        "the exit code is then 2.",
        "ident fit logs/rifter_ab.mcap",
        "ident fit run.csv --time Time --input H1 --output T1 --format json -o fit.json",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help=files_help)
    _add_format(p)
    p.add_argument("-o", dest="output", metavar="OUT", help="write the result here")
    p.add_argument(
        "--validate",
        action="append",
        metavar="FILE",
        help="also print the fit %% of the trained model on FILE (MATLAB's compare); repeatable",
    )
    p.add_argument(
        "--annotate",
        metavar="OUT.mcap",
        help="write a copy of the recording with the fit, residuals, segments, events and "
        "parameters added as /ident/* JSON channels (for Foxglove; docs/foxglove.md)",
    )
    _add_fit_flags(p)
    p.set_defaults(func=cmd_fit)

    p = _subcommand(
        sub,
        "check",
        "validate against the first-order model (exit 1 on failure)",
        "Fit, then run every check of each entity (fit, whiteness, model order, symmetry, "
        "module mass, declared attributes, integration scheme, align time). Exit 0 when "
        "all pass, 1 when a check failed, 2 on bad input (a bad file among several is "
        "reported and the others still checked).",
        "ident check logs/*.mcap --junit ident.xml",
        "ident check fleet.mcap --expect ships.csv --threshold z_max=4 --format json",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help=files_help)
    _add_format(p)
    p.add_argument("-o", dest="output", metavar="OUT", help="write the report here")
    _add_check_flags(p)
    _add_fit_flags(p)
    p.set_defaults(func=cmd_check)

    p = _subcommand(
        sub,
        "report",
        "a self-contained HTML report with figures",
        "Fit and check as `ident check` does (same options, same exit codes), then write "
        "one HTML file with the figures embedded: a summary table, fleet figures, and per "
        "entity its parameters, fit, residual autocorrelation, checks and notes.",
        "ident report logs/seed_fleet.mcap -o report.html",
        "ident report fleet.mcap -o report.html --expect ships.csv --png figures/",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help=files_help)
    p.add_argument("-o", dest="out", required=True, metavar="report.html", help="the HTML file")
    p.add_argument("--png", metavar="DIR", help="also write each figure as a PNG here")
    _add_check_flags(p)
    _add_fit_flags(p)
    p.set_defaults(func=cmd_report)

    p = _subcommand(
        sub,
        "schema",
        "print the log format's JSON Schemas",
        "Print the JSON Schemas that ident's log writer registers (docs/log-format.md): "
        "all of them with their topics, or the one named by its schema name or topic.",
        "ident schema",
        "ident schema /ship/state",
    )
    p.add_argument("name", nargs="?", help="a schema name or topic (default: all, with topics)")
    p.set_defaults(func=cmd_schema)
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


def _prestart_pool(words: Sequence[str]) -> None:
    """For ``fit``/``check``/``report`` over the local pool, start its fork server
    before the (slow) imports and the parse (:func:`ident.parallel.prestart`)."""
    if not words or words[0] not in ("fit", "check", "report"):
        return
    if any(w in ("-h", "--help") or w.startswith("--scheduler") for w in words):
        return
    jobs = None  # the default: the machine's cores
    for i, w in enumerate(words):
        if w == "--jobs" and i + 1 < len(words):
            jobs = words[i + 1]
        elif w.startswith("--jobs="):
            jobs = w.partition("=")[2]
    if jobs is not None and not jobs.strip().isdigit():
        return  # the parser reports it
    from ident.parallel import prestart

    prestart(None if jobs is None else int(jobs), figures=words[0] == "report")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    words = sys.argv[1:] if argv is None else list(argv)
    _prestart_pool(words)
    parser = build_parser()
    debug = "--debug" in words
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
