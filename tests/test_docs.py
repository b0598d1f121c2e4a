"""Docs that cannot go stale: every runnable snippet of README.md and docs/*.md runs.

- ```` ```sh ```` blocks: each line (comments stripped) runs in a temporary directory
  that holds the repository's ``logs/`` and ``tests/data/`` (as ``tests/data``): a line
  that is just ``ident ARGS`` through ``ident.cli.main`` in-process (what the console
  script runs; this saves an interpreter start per line), any other in a shell with
  ``ident`` and ``python`` on PATH that run this interpreter (``python -m pytest`` is
  the suite's pytest, with ident's plugin); a line ending in
  ``# -> exit N`` must exit N, every other line 0.
- ```` ```python ```` blocks run as a script (in-process) in such a directory, raising
  nothing (and, as everywhere in the suite, warning nothing).
- ```` ```toml ```` blocks parse, and a ``[tool.ident.check]`` table is loaded by
  ``ident.validate.load_thresholds`` (as ``ident check --config`` loads it).
- A block right after ``<!-- not-run: reason -->`` is not run; the only such block is
  the README's install commands, which ``.ci/run`` runs (checked here).
- The threshold table of docs/checks.md is generated from ``ident.validate.Thresholds``
  (``python tests/test_docs.py --write`` rewrites it); the check names, the CLI options
  and the log format's fields in the docs match the code.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import re
import shlex
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [ROOT / "README.md", *DOCS]
RUNNABLE = ("sh", "python", "toml")
NOT_RUN = re.compile(r"<!--\s*not-run:\s*(.+?)\s*-->\s*$")
EXPECT = re.compile(r"#\s*->\s*exit\s+(\d+)\s*$")
CHECKS_PAGE = ROOT / "docs" / "checks.md"
BEGIN, END = "<!-- thresholds:begin -->", "<!-- thresholds:end -->"


@dataclasses.dataclass(frozen=True)
class Block:
    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    not_run: str | None

    @property
    def id(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}:{self.lang}"


def blocks(page: Path) -> list[Block]:
    """Every fenced block of ``page``, with its language and not-run marker."""
    out, lines = [], page.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = re.match(r"^```(\w*)\s*$", lines[i])
        if not m:
            i += 1
            continue
        start, body = i, []
        i += 1
        while i < len(lines) and not lines[i].startswith("```"):
            body.append(lines[i])
            i += 1
        prev = next((lines[j] for j in range(start - 1, -1, -1) if lines[j].strip()), "")
        marker = NOT_RUN.search(prev)
        out.append(
            Block(page, start + 1, m.group(1), "\n".join(body) + "\n", marker and marker.group(1))
        )
        i += 1
    return out


ALL = [b for p in PAGES for b in blocks(p)]
RUN = [b for b in ALL if b.lang in RUNNABLE and b.not_run is None]


def test_the_docs_exist_and_the_readme_links_them():
    names = {p.name for p in DOCS}
    assert {"index.md", "log-format.md", "model.md", "checks.md", "json-output.md"} <= names
    assert {"exit-codes.md", "cli.md"} <= names
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for name in names:
        assert f"docs/{name}" in readme, f"README does not link docs/{name}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_links_stay_inside_the_repository(page):
    text = page.read_text(encoding="utf-8")
    assert "/".join(["..", "shared"]) not in text and "SPEC" not in text  # nothing outside
    assert not re.search(r"\]\(https?://", text), "a link to outside the repository"
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        assert (page.parent / target).exists(), f"{page.name}: broken link {target}"


def test_only_the_install_commands_are_not_run():
    skipped = [b for b in ALL if b.not_run is not None]
    assert [(b.page.name, b.lang) for b in skipped] == [("README.md", "sh")]
    (install,) = skipped
    assert "pip install" in install.text and "pytest" in install.text


def test_there_are_snippets_of_each_kind():
    kinds = {b.lang for b in RUN}
    assert kinds == set(RUNNABLE)
    assert len(RUN) >= 10


# --------------------------------------------------------------------------- running
@pytest.fixture
def workdir(tmp_path):
    """A temp dir with logs/ and tests/data/ of the repository; ``ident``, ``python`` on PATH."""
    (tmp_path / "tests").mkdir()
    os.symlink(ROOT / "logs", tmp_path / "logs", target_is_directory=True)
    os.symlink(ROOT / "tests" / "data", tmp_path / "tests" / "data", target_is_directory=True)
    bin_dir = tmp_path / ".bin"
    bin_dir.mkdir()
    for name, run in (("ident", "-m ident "), ("python", "")):  # this interpreter's
        shim = bin_dir / name
        shim.write_text(f'#!/bin/sh\nexec {shlex.quote(sys.executable)} {run}"$@"\n')
        shim.chmod(0o755)
    env = dict(os.environ)
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])
    env["MPLBACKEND"] = "Agg"
    return tmp_path, env


def _shell_lines(text: str) -> list[tuple[str, int]]:
    """(command, expected exit code) per non-comment line of a sh block."""
    out = []
    for raw in text.splitlines():
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        m = EXPECT.search(raw)
        code = int(m.group(1)) if m else 0
        out.append((raw, code))
    return out


def _plain_ident(command: str) -> list[str] | None:
    """The arguments of a line that is just ``ident ARGS`` (no shell syntax), else None."""
    if re.search(r"[|&;<>$`*?(){}]", command.split("#", 1)[0]):
        return None
    argv = shlex.split(command, comments=True)
    return argv[1:] if argv and argv[0] == "ident" else None


@pytest.mark.skipif(os.name == "nt", reason="the sh snippets need a POSIX shell")
@pytest.mark.parametrize("block", RUN, ids=lambda b: b.id)
def test_snippet_runs(block, workdir, monkeypatch, capsys):
    cwd, env = workdir
    if block.lang == "sh":
        for command, expected in _shell_lines(block.text):
            argv = _plain_ident(command)
            if argv is not None:  # in-process: the same main() the console script runs
                from ident.cli import main

                monkeypatch.chdir(cwd)
                capsys.readouterr()
                code = main(argv)
                err = capsys.readouterr().err
            else:
                proc = subprocess.run(
                    ["sh", "-c", command], cwd=cwd, env=env, capture_output=True, text=True
                )
                code, err = proc.returncode, proc.stderr
            assert code == expected, (
                f"{block.id}: `{command}` exited {code}, documented {expected}\n{err[-2000:]}"
            )
            if expected == 2:  # bad input: one line, no traceback
                assert err.count("\n") == 1 and "Traceback" not in err
    elif block.lang == "python":  # in-process, as a script in that directory
        monkeypatch.chdir(cwd)
        for key in ("PATH", "PYTHONPATH", "MPLBACKEND"):
            monkeypatch.setenv(key, env[key])
        exec(compile(block.text, block.id, "exec"), {"__name__": "__main__"})
    else:
        from ident.validate import Thresholds, load_thresholds

        path = cwd / "snippet.toml"
        path.write_text(block.text, encoding="utf-8")
        table = _toml(path)
        check = table.get("tool", {}).get("ident", {}).get("check")
        assert check, f"{block.id}: no [tool.ident.check] table"
        loaded = load_thresholds(config=path)
        assert isinstance(loaded, Thresholds)
        assert {k: getattr(loaded, k) for k in check} == check


def _toml(path: Path) -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    with open(path, "rb") as fh:
        return tomllib.load(fh)


# --------------------------------------------------------------------------- the README's commands
def _readme_commands() -> list[str]:
    (install,) = [b for b in ALL if b.not_run is not None]
    return [c for c, _ in _shell_lines(install.text)]


def test_ci_runs_the_readme_test_command_verbatim():
    """.ci/run extracts the README's second command: the line after its comment."""
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    marker = "# install the test extras and run the tests"
    sed = f"sed -n '/^{marker}$/{{n;p;q}}' README.md"
    assert f"TEST_CMD=$({sed})" in ci, ".ci/run no longer extracts the test command"
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    extracted = lines[lines.index(marker) + 1]  # what that sed prints
    fit, test = _readme_commands()
    assert extracted == test
    assert "pip install -e '.[test]'" in test and test.endswith("python -m pytest")
    assert re.search(r'^eval "\$TEST_CMD"', ci, re.M) or 'bash -c "$TEST_CMD"' in ci
    assert "IDENT_REQUIRE_ALL=1" in ci and "'.[fuzz]'" in ci and "npm ci" in ci
    assert "logs/rifter_ab.mcap" in fit


# --------------------------------------------------------------------------- generated from the code
def threshold_table() -> str:
    """The markdown table of ``Thresholds``: key, default, first sentence of its doc."""
    from ident.validate import Thresholds

    doc = inspect.getdoc(Thresholds) or ""
    params = doc.split("----------\n", 1)[1]
    entries: dict[str, list[str]] = {}
    name = None
    for line in params.splitlines():
        m = re.match(r"^(\w+) : (.+)$", line)
        if m:
            name = m.group(1)
            entries[name] = []
        elif name and line.strip():
            entries[name].append(line.strip())
    rows = ["| config key | default | meaning |", "|---|---|---|"]
    for f in dataclasses.fields(Thresholds):
        text = re.sub(r"\s*\(default[^)]*\)", "", " ".join(entries.get(f.name, [])))
        first = re.split(r"(?<=\.)\s", text)[0].replace("|", "\\|")
        rows.append(f"| `{f.name}` | {f.default!r} | {first} |")
    return "\n".join(rows)


def _documented_table() -> str:
    text = CHECKS_PAGE.read_text(encoding="utf-8")
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip()


def test_threshold_table_is_the_codes():
    assert _documented_table() == threshold_table(), (
        "docs/checks.md's threshold table is stale: run `python tests/test_docs.py --write`"
    )


def test_every_check_is_documented():
    from ident.validate import CHECK_NAMES, Thresholds

    text = CHECKS_PAGE.read_text(encoding="utf-8")
    rows = re.findall(r"^\| `(\w+)` \|", text.split("## Thresholds")[0], re.M)
    assert tuple(rows) == CHECK_NAMES
    keys = set(re.findall(r"`(\w+)`", text.split("## Thresholds")[0]))
    assert {f.name for f in dataclasses.fields(Thresholds)} - {"rel_floor"} <= keys


def test_cli_reference_names_every_command_and_option():
    from ident.cli import build_parser

    text = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.choices and isinstance(a.choices, dict)]
    assert set(re.findall(r"^## `ident (\w+)", text, re.M)) == set(sub.choices)
    common = text.split("\n## ", 1)[0]  # the options shared by several commands
    for name, p in sub.choices.items():
        section = text.split(f"## `ident {name}", 1)[1].split("\n## ", 1)[0]
        for action in p._actions:
            for opt in action.option_strings:
                if opt in ("-h", "--help"):
                    continue
                documented = f"`{opt}" in section or (f"`{opt}" in common and "common" in section)
                assert documented, f"docs/cli.md: ident {name} {opt} missing"


def test_log_format_fields_match_the_schemas():
    from ident.logformat import SCHEMAS

    text = (ROOT / "docs" / "log-format.md").read_text(encoding="utf-8")
    for topic, (name, schema) in SCHEMAS.items():
        (row,) = [r for r in text.splitlines() if r.startswith(f"| `{topic}` | `{name}` |")]
        documented = set(re.findall(r"`(\w+)`", row.split("|")[3]))
        assert documented == set(schema["properties"]), f"{topic}: {documented}"


def test_json_output_top_level_is_documented(capsys):
    from ident.cli import main

    text = (ROOT / "docs" / "json-output.md").read_text(encoding="utf-8")
    for argv in (["fit"], ["check"], ["info"]):
        main([*argv, str(ROOT / "logs" / "rifter_ab.mcap"), "--format", "json"])
        doc = json.loads(capsys.readouterr().out)
        assert doc["format_version"] == 1
        documented = re.search(rf"`ident {argv[0]}[^`]*`: `(\{{.+?\}})`", text)
        assert documented, f"docs/json-output.md: no top-level line for ident {argv[0]}"
        keys = re.findall(r'"(\w+)"', documented.group(1))
        assert keys == list(doc), (argv, list(doc))


if __name__ == "__main__":  # python tests/test_docs.py --write
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python tests/test_docs.py --write")
    text = CHECKS_PAGE.read_text(encoding="utf-8")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    CHECKS_PAGE.write_text(f"{head}{BEGIN}\n{threshold_table()}\n{END}{tail}", encoding="utf-8")
    print(textwrap.indent(threshold_table(), "  "))
