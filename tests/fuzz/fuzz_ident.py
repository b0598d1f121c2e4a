"""Coverage-guided fuzzing (atheris / libFuzzer) of ident's reader and its whole fit path.

Each input is taken as the bytes of an MCAP file and run through
``ident.read.read_messages`` (with and without ``skip_corrupt``), ``ident.read.inspect``,
``ident.read.read_log`` and, when the log reads (target ``fit``, the default), through
``ident.pipeline.identify`` and the result's text summary and JSON (allow_nan=False,
as the CLI writes it): the whole ``ident fit`` path. Target ``read`` stops after the
reader and runs some 20 times faster (a fit takes ~40 ms). An
:class:`ident.errors.IdentError` is the expected way to refuse bad input; any other
exception is a crash (libFuzzer saves the input as ``crash-<sha1>``). So is a warning
that is not an :class:`ident.errors.IdentWarning`: it is raised where it is issued,
as the test suite's ``filterwarnings = error`` does; set ``IDENT_FUZZ_WARNINGS=ignore``
to let them pass.

Usage (see README.md in this directory)::

    python tests/fuzz/fuzz_ident.py [--target=fit|read] [libFuzzer flags] [CORPUS_DIR ...]

Without a corpus directory the seed corpus (``seeds.py``) is written to a temporary
one; an empty corpus directory is filled with it. ``--write-seeds DIR`` only writes
the seeds and exits. ``-rss_limit_mb`` defaults to 2048 and ``-timeout`` to 20 s.
``-dict`` defaults to ``ident.dict`` (JSON tokens and hostile numbers, which byte-level
mutations would rarely spell). ``--target`` may also be given as ``IDENT_FUZZ_TARGET``. With
``IDENT_FUZZ_KEEP_GOING=DIR`` a crash does not stop the run: its input and traceback
go to ``DIR/<signature>/`` (the signature is the exception type and the innermost
ident frame; three inputs are kept per signature) and ``DIR/signatures.txt`` counts
them, so one long run lists every distinct bug it met.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import tempfile
import traceback
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

# Third-party modules first, uninstrumented: only ident's own code is instrumented
# (instrumenting numpy/pandas' Python code would slow every input for nothing).
import lz4.frame  # noqa: E402,F401
import mcap.writer  # noqa: E402,F401
import numpy  # noqa: E402,F401
import pandas  # noqa: E402,F401
import scipy.optimize  # noqa: E402,F401
import scipy.signal  # noqa: E402,F401
import zstandard  # noqa: E402,F401

try:
    import atheris
except ImportError:  # pragma: no cover - reported to whoever runs it
    sys.exit(
        "fuzz_ident.py needs atheris: pip install -e '.[fuzz]' "
        "(atheris builds against libFuzzer; CPython 3.8-3.12 on Linux/macOS)"
    )

with atheris.instrument_imports(include=["ident"]):
    import ident.cli
    import ident.derive
    import ident.fit
    import ident.model
    import ident.pipeline
    import ident.read
    import ident.results
    import ident.segment

    try:
        import ident.smooth  # lazily imported by the pipeline's blind path
    except ImportError:  # pragma: no cover - a stage still being written
        pass
    from ident.errors import IdentError, IdentWarning

import seeds  # noqa: E402  (uninstrumented: only builds the corpus)

_WORK = Path(tempfile.mkdtemp(prefix="ident-fuzz-"))
_INPUT = _WORK / "input.mcap"
_STRICT_WARNINGS = os.environ.get("IDENT_FUZZ_WARNINGS", "error") != "ignore"


def run_one(path: Path, fit: bool = True) -> None:
    """Everything a user can do to a file; raises only for a bug (not for IdentError).

    Warnings other than IdentWarning are raised as errors where they are issued, so the
    traceback points at the code that issued them (the suite's filterwarnings=error).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("error" if _STRICT_WARNINGS else "ignore")
        warnings.simplefilter("ignore", IdentWarning)
        for skip in (False, True):
            try:
                ident.read.read_messages(path, skip_corrupt=skip)
            except IdentError:
                pass
        try:
            ident.read.inspect(path, skip_corrupt=True)
        except IdentError:
            pass
        try:
            ident.read.read_log(path, skip_corrupt=True)
        except IdentError:
            return
        if not fit:
            return
        try:
            result = ident.pipeline.identify(path, skip_corrupt=True)
        except IdentError:
            return
        # what `ident fit` prints, as text and as JSON
        result.summary()
        json.dumps(result.to_dict(), allow_nan=False)


_FIT = True
#: IDENT_FUZZ_KEEP_GOING=DIR: record each crash under DIR (deduplicated by where it
#: happened) and go on fuzzing, instead of stopping at the first one (for long runs)
_KEEP_GOING = os.environ.get("IDENT_FUZZ_KEEP_GOING")
_SEEN: dict[str, int] = {}


def signature(exc: BaseException) -> str:
    """Exception type and the innermost ident frame: one bug, one signature."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "/ident/" in f.filename.replace(os.sep, "/")]
    where = ours[-1] if ours else frames[-1]
    return f"{type(exc).__name__}@{Path(where.filename).name}:{where.lineno}"


def _record(data: bytes, exc: BaseException) -> None:
    sig = signature(exc)
    n = _SEEN[sig] = _SEEN.get(sig, 0) + 1
    out = Path(_KEEP_GOING)
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", sig)
    if n <= 3:  # keep a few inputs per signature; the smallest is the one to minimise
        (out / slug).mkdir(parents=True, exist_ok=True)
        name = hashlib.sha1(data).hexdigest()[:16]
        (out / slug / f"{name}.mcap").write_bytes(data)
        (out / slug / f"{name}.txt").write_text(
            "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        )
    lines = [f"{count:8d}  {s}" for s, count in sorted(_SEEN.items(), key=lambda kv: -kv[1])]
    (out / "signatures.txt").write_text("\n".join(lines) + "\n")


def TestOneInput(data: bytes) -> None:  # noqa: N802 - atheris' name
    _INPUT.write_bytes(data)
    try:
        run_one(_INPUT, fit=_FIT)
    except Exception as exc:
        if _KEEP_GOING is None:
            raise
        _record(data, exc)


def _prepare_argv(argv: list[str]) -> list[str]:
    flags = [a for a in argv[1:] if a.startswith("-")]
    dirs = [a for a in argv[1:] if not a.startswith("-")]
    if not any(f.startswith("-rss_limit_mb") for f in flags):
        flags.append("-rss_limit_mb=2048")
    if not any(f.startswith("-timeout") for f in flags):
        flags.append("-timeout=20")
    if not any(f.startswith("-dict") for f in flags):
        flags.append(f"-dict={HERE / 'ident.dict'}")
    reproducing = any(Path(d).is_file() for d in dirs)  # libFuzzer: run these inputs
    if not reproducing:
        if not dirs:
            dirs = [str(_WORK / "corpus")]
        first = Path(dirs[0])
        if not first.is_dir() or not any(first.iterdir()):
            seeds.write_corpus(first)
    return [argv[0], *flags, *dirs]


def main() -> None:
    global _FIT
    if len(sys.argv) == 3 and sys.argv[1] == "--write-seeds":
        for p in seeds.write_corpus(sys.argv[2]):
            print(p)
        return
    argv = []
    for arg in sys.argv:
        if arg.startswith("--target="):
            target = arg.split("=", 1)[1]
            if target not in ("fit", "read"):
                sys.exit(f"fuzz_ident.py: --target must be fit or read, not {target!r}")
            os.environ["IDENT_FUZZ_TARGET"] = target  # for libFuzzer's -fork children
        else:
            argv.append(arg)
    _FIT = os.environ.get("IDENT_FUZZ_TARGET", "fit") != "read"
    atheris.Setup(_prepare_argv(argv), TestOneInput)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
