"""What each ``ident`` subcommand does, once its arguments are parsed (:mod:`ident.cli`).

Each ``cmd_*`` takes the parsed arguments and returns the exit code: 0 success, 1 a
check failed, 2 bad input (a bad file among several: one line on stderr each, an
``error`` entry in JSON and JUnit, the others still processed). Output files are
written whole or not at all (:func:`ident.atomic.write_atomic`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

from ident.atomic import write_atomic
from ident.errors import ConfigError, IdentError, InternalError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


def _emit(args: argparse.Namespace, text: str) -> None:
    out = getattr(args, "output", None)
    if out:
        write_atomic(out, text if text.endswith("\n") else text + "\n")
    else:
        sys.stdout.write(text if text.endswith("\n") else text + "\n")


#: Version of the JSON output's structure (docs/json-output.md), its top-level field.
JSON_FORMAT_VERSION = 1


def _dumps(obj: object) -> str:
    if isinstance(obj, dict):
        obj = {"format_version": JSON_FORMAT_VERSION, **obj}
    return json.dumps(obj, indent=2, allow_nan=False)


# --------------------------------------------------------------------------- commands


def cmd_info(args: argparse.Namespace) -> int:
    from ident.read import inspect

    args.files = _expand(args.files)
    infos = [inspect(p, strict=args.strict, skip_corrupt=args.skip_corrupt) for p in args.files]
    maps = [_mappable(i) for i in infos]
    if args.format == "json":
        dicts = [i.to_dict() for i in infos]
        for d, m in zip(dicts, maps, strict=True):
            if m is not None:
                d["mappable"] = [t.to_dict() for t in m]
        _emit(args, _dumps({"files": dicts}))
    else:
        texts = [i.summary() for i in infos]
        if any(m is not None for m in maps):
            from ident.mapping import describe_text

            texts = [
                t if m is None else f"{t}\n{describe_text(m)}"
                for t, m in zip(texts, maps, strict=True)
            ]
        _emit(args, "\n\n".join(texts))
    return EXIT_OK


def _mappable(info):
    """For an MCAP file that is not an ident log: what ident can map on it, else None."""
    if info.entities or any(t.topic.startswith("/ship/") for t in info.topics) or not info.topics:
        return None
    from ident.mapping import describe

    return describe(info.path)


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
    if not (args.time_col or args.input_col or args.output_col):
        from ident.tables import is_table_path, require_columns

        for path in args.files:
            if is_table_path(path):
                require_columns(path, time=None, output=None, sep=args.sep, decimal=args.decimal)
    return dict(
        entity=getattr(args, "entity", None),
        time=args.time_col,
        input=args.input_col,
        output=args.output_col,
        sep=args.sep,
        decimal=args.decimal,
        timing=args.timing,
        tick_s=args.tick,
        robust=args.robust,
        strict=args.strict,
        skip_corrupt=args.skip_corrupt,
        progress=_progress_wanted(args),
        jobs=getattr(args, "jobs", 1),
    )


def _progress_wanted(args: argparse.Namespace) -> bool:
    return not getattr(args, "quiet", False) and sys.stderr.isatty()


def _expand(files: Sequence[str]) -> list[str]:
    """The files with each URL glob (``s3://bucket/day/*.mcap``) expanded (:mod:`ident.storage`)."""
    if not any("://" in str(f) for f in files):
        return list(files)
    from ident.storage import expand

    return expand([str(f) for f in files])


def _client(args: argparse.Namespace):
    """The Dask client of ``--scheduler`` (or ``$DASK_SCHEDULER_ADDRESS``), connected once
    per command (the dashboard's link on stderr unless -q); None without a scheduler."""
    client = getattr(args, "dask_client", None)
    if client is not None:
        return client
    address = getattr(args, "scheduler", None) or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if not address:
        return None
    from ident.distributed import connect, dashboard_link

    client = args.dask_client = connect(address)
    link = dashboard_link(client)
    if link and not getattr(args, "quiet", False):
        print(f"ident: Dask dashboard: {link}", file=sys.stderr)
    return client


def _close_client(args: argparse.Namespace) -> None:
    client = getattr(args, "dask_client", None)
    if client is not None:
        args.dask_client = None
        client.close()


def _identify_on(args: argparse.Namespace, client, check=None) -> tuple:
    """:func:`_identify_each` on a Dask cluster (logs only); with ``check``
    (thresholds, expected catalogue), each entity's checks run in its fit's task:
    ``(identification, bad, report)``."""
    from ident.distributed import check_logs_on
    from ident.results import Identification

    if args.time_col or args.input_col or args.output_col:
        raise ConfigError("--scheduler runs logs (MCAP), not tables (--time-col/--input-col)")
    thresholds, expect = check if check is not None else (None, None)
    good, bad, report = check_logs_on(
        client,
        args.files,
        thresholds,
        expect,
        separate=getattr(args, "separate", False),
        entity=getattr(args, "entity", None),
        timing=args.timing,
        tick_s=args.tick,
        robust=args.robust,
        strict=args.strict,
        skip_corrupt=args.skip_corrupt,
        progress=_progress_wanted(args),
    )
    if not good:
        for _n, _path, exc in bad[1:]:
            print(f"ident: error: {exc}", file=sys.stderr)
        raise bad[0][2]
    return Identification(files=tuple(good)), bad, report


def _identify_each(args: argparse.Namespace, check=None, keep_fits: bool = True) -> tuple:
    """Identify each file on its own: the results of the good ones and the bad ones' errors.

    Returns the :class:`~ident.results.Identification` of the files that could be read,
    ``(position in args.files, path, error)`` for each that could not, and with
    ``check`` (thresholds, expected ships) the validation report of the logs' entities,
    each checked in its fit's job (None for tables: they are checked after); without
    ``keep_fits`` the logs' results are stubs (:func:`ident.logfit._check_logs`). When no
    file could be read the first error is raised after the others are printed (one
    line each), so nothing is written.
    """
    from ident.logfit import _check_logs
    from ident.pipeline import _identify, identify, identify_logs
    from ident.results import Identification

    kwargs = _fit_kwargs(args)
    if len(args.files) == 1:
        result, report = _identify(args.files, check=check, keep_fits=keep_fits, **kwargs)
        return result, [], report
    good, bad, report = [], [], None
    if not (args.time_col or args.input_col or args.output_col):  # logs: rotated files joined
        for key in ("time", "input", "output", "sep", "decimal"):
            kwargs.pop(key)
        kwargs["separate"] = getattr(args, "separate", False)
        if check is None:
            good, bad = identify_logs(args.files, **kwargs)
        else:
            good, bad, report = _check_logs(args.files, *check, keep_fits=keep_fits, **kwargs)
    for n, path in enumerate(args.files if not (good or bad) else ()):
        try:
            good.extend(identify([path], **kwargs).files)
        except InternalError:
            raise
        except IdentError as exc:
            bad.append((n, str(path), exc))
    if not good:
        for _n, _path, exc in bad[1:]:
            print(f"ident: error: {exc}", file=sys.stderr)
        raise bad[0][2]
    return Identification(files=tuple(good)), bad, report


def _report_file_errors(bad: Sequence[tuple[int, str, IdentError]]) -> None:
    """One line on stderr per file that could not be processed."""
    for _n, _path, exc in bad:
        print(f"ident: error: {exc}", file=sys.stderr)


def _error_entry(path: str, exc: IdentError) -> dict:
    return {"path": path, "error": {"type": type(exc).__name__, "message": str(exc)}}


def _with_error_entries(files: list, bad: Sequence[tuple[int, str, IdentError]]) -> list:
    """The JSON ``files`` list with an ``error`` entry at each bad file's position."""
    out = list(files)
    for n, path, exc in bad:  # ascending positions: each insert lands where the file was
        out.insert(n, _error_entry(path, exc))
    return out


def _junit_with_errors(xml: str, bad: Sequence[tuple[int, str, IdentError]]) -> str:
    """The JUnit document with a testsuite holding one ``error`` testcase per bad file."""
    if not bad:
        return xml
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    for n, path, exc in bad:
        suite = ET.Element("testsuite", name=path, tests="1", failures="0", errors="1")
        suite.set("skipped", "0")
        case = ET.SubElement(suite, "testcase", classname=path, name="read", time="0")
        err = ET.SubElement(case, "error", message=str(exc), type=f"ident.{type(exc).__name__}")
        err.text = str(exc)
        root.insert(n, suite)
    root.set("tests", str(int(root.get("tests", "0")) + len(bad)))
    root.set("errors", str(int(root.get("errors", "0")) + len(bad)))
    ET.indent(root)
    body = ET.tostring(root, encoding="us-ascii", xml_declaration=False).decode("ascii")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + body + "\n"


def _worst(code: int, bad: Sequence) -> int:
    return max(code, EXIT_BAD_INPUT) if bad else code


def _is_mapped(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "command_map", None) or getattr(args, "state", None) or args.preset)


def _mapped(args: argparse.Namespace):
    """The identification of mapped recordings (--command/--state/--preset), or None."""
    if not _is_mapped(args):
        return None
    from ident.mapped import identify_mapped

    if args.input_col or args.output_col:
        raise ConfigError("--command/--state/--preset read MCAP recordings, not table columns")
    return identify_mapped(
        args.files,
        command=args.command_map,
        state=args.state,
        entity=args.entity,
        time=args.time_source or "log",
        preset=args.preset,
        robust=args.robust,
    )


def _identify_or_map(args: argparse.Namespace, check=None, keep_fits: bool = True) -> tuple:
    """``(identification, bad files, report)``: a mapped recording's identification,
    else :func:`_identify_each` (on a Dask cluster with --scheduler). With ``check``
    (thresholds, expected ships) each log entity's checks run in its fit's job and
    ``report`` holds them; it is None without ``check``, and for mapped recordings
    and tables (checked after their fit). ``keep_fits``: as
    :func:`ident.logfit._check_logs`, on the local path."""
    args.files = _expand(args.files)
    client = _client(args)
    if client is not None:
        if _is_mapped(args):
            raise ConfigError("--scheduler runs ident logs, not mapped recordings (--command)")
        result, bad, report = _identify_on(args, client, check)
        return result, bad, report if check is not None else None
    mapped = _mapped(args)
    if mapped is not None:
        return mapped, [], None
    return _identify_each(args, check, keep_fits)


def cmd_fit(args: argparse.Namespace) -> int:
    if getattr(args, "annotate", None) and (
        len(args.files) != 1 or args.time_col or args.input_col or args.output_col
    ):
        raise ConfigError("--annotate takes one MCAP recording (not several files, not a table)")
    try:
        result, bad, _ = _identify_or_map(args)
    finally:
        _close_client(args)
    validation = None
    if getattr(args, "validate", None):  # --validate: the trained model on other data
        from ident.crossval import cross_validate

        kw = _fit_kwargs(args)
        cols = {k: kw.pop(k) for k in ("time", "input", "output")}
        kw.pop("jobs")
        validation = cross_validate(result, args.validate, **cols, **kw)
    if getattr(args, "annotate", None):  # --annotate: the recording plus the results
        _annotate(args, result)
    if args.format == "json":
        d = result.to_dict()
        d["files"] = _with_error_entries(d["files"], bad)
        if validation is not None:
            d["validation"] = validation.to_list()
        text = _dumps(d)
    else:
        text = result.summary()
        text += "".join(f"\nfile {path}: error: {exc}" for _n, path, exc in bad)
        if validation is not None:
            text += "\n\n" + validation.summary()
    _report_file_errors(bad)
    _emit(args, text)
    return _worst(EXIT_OK, bad)


def _annotate(args: argparse.Namespace, result) -> None:
    """``fit --annotate OUT.mcap``: copy the one recording with the results added."""
    from ident.annotate import mapped_origin_ns, write_annotated

    t0_ns = None
    if _is_mapped(args):
        t0_ns = mapped_origin_ns(
            args.files[0],
            command=args.command_map,
            state=args.state,
            entity=args.entity,
            time=args.time_source or "log",
            preset=args.preset,
        )
    write_annotated(args.files[0], args.annotate, result.files[0], t0_ns=t0_ns)


def _checked(args: argparse.Namespace, keep_fits: bool = True) -> tuple[object, object, list]:
    """Identify and check once: ``(identification, validation report, bad files)``.

    ``check`` and ``report`` both call this, so the checks run once per invocation;
    ``check`` prints only the checks, so its log entities' results are stubs without
    fits or samples (``keep_fits=False``, :func:`ident.logfit._check_logs`).
    Thresholds and the expected catalogue are read first: a bad option fails before
    the (slow) fitting.
    """
    from ident.validate import load_thresholds, validate_identification

    thresholds = load_thresholds(config=args.config, overrides=args.threshold or [])
    expect = None
    if args.expect:
        from ident import ships

        expect = ships.load_catalogue(args.expect)
    try:  # each log entity checked in its fit's job (or task)
        result, bad, report = _identify_or_map(args, (thresholds, expect), keep_fits)
    finally:
        _close_client(args)
    if report is None:  # a mapped recording or tables
        report = validate_identification(
            result, thresholds=thresholds, expect=expect, jobs=getattr(args, "jobs", 1)
        )
    return result, report, bad


def _write_junit(args: argparse.Namespace, report, bad: Sequence) -> None:
    if args.junit:
        write_atomic(args.junit, _junit_with_errors(report.to_junit(), bad))


def _check_exit(report, bad: Sequence) -> int:
    return _worst(EXIT_OK if report.passed else EXIT_FAILED, bad)


def cmd_check(args: argparse.Namespace) -> int:
    _result, report, bad = _checked(args, keep_fits=False)
    if args.format == "json":
        d = report.to_dict()
        d["files"] = _with_error_entries(d["files"], bad)
        if bad:
            d["passed"] = False
        text = _dumps(d)
    else:
        text = report.summary()
        text += "".join(f"\nfile {path}: error: {exc}" for _n, path, exc in bad)
    _write_junit(args, report, bad)
    _report_file_errors(bad)
    _emit(args, text)
    return _check_exit(report, bad)


def cmd_report(args: argparse.Namespace) -> int:
    from ident.report import write_report

    result, report, bad = _checked(args)
    file_errors = [(path, str(exc)) for _n, path, exc in bad]
    write_report(
        result,
        report,
        args.out,
        png_dir=args.png,
        progress=_progress_wanted(args),
        file_errors=file_errors,
        jobs=getattr(args, "jobs", 1),
    )
    _write_junit(args, report, bad)
    _report_file_errors(bad)
    return _check_exit(report, bad)


def cmd_schema(args: argparse.Namespace) -> int:
    from ident.logformat import schema_document

    _emit(args, json.dumps(schema_document(args.name), indent=2))
    return EXIT_OK


# --------------------------------------------------------------------------- parser
