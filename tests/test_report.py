"""Tests of ident.report: figures, the self-contained HTML report, PNG files, the CLI."""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from ident import report
from ident.cli import main
from ident.errors import IdentError
from ident.pipeline import identify, identify_table
from ident.results import Identification
from ident.simulate import simulate
from ident.validate import validate_identification

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
#: Anything that would make the page fetch or link outside itself.
EXTERNAL = re.compile(
    r"(?:https?|ftp|file):|//[a-z]|(?:src|href)\s*=\s*(?![\"']?(?:data:|#))", re.I
)


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.imgs: list[dict] = []
        self.links: list[str] = []
        self.scripts = 0
        self.sections: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a)
        elif tag in ("a", "link"):
            self.links.append(a.get("href", ""))
        elif tag == "script":
            self.scripts += 1
        elif tag == "section":
            self.sections.append(a.get("id", ""))


def _parse(text: str) -> _Tags:
    tags = _Tags()
    tags.feed(text)
    return tags


def _assert_self_contained(text: str) -> _Tags:
    without_images = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "data:", text)
    assert not EXTERNAL.search(without_images), EXTERNAL.search(without_images)
    tags = _parse(text)
    assert tags.scripts == 0
    assert all(h.startswith("#") for h in tags.links)
    for img in tags.imgs:
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]).startswith(PNG_MAGIC)
    return tags


@pytest.fixture(scope="module")
def fleet(logs_dir: Path):
    result = identify(logs_dir / "seed_fleet.mcap")
    return result, validate_identification(result)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    """Three ships, 5 m/s velocity noise at 4 Hz: residuals that are not rounding error."""
    path = tmp_path_factory.mktemp("noisy") / "noisy.mcap"
    simulate(path, ships=["Rifter", "Thorax", "Rokh"], rate_hz=4.0, noise_v=5.0, seed=3)
    return identify(path)


@pytest.fixture(scope="module")
def tclab(data_dir: Path):
    fr = identify_table(
        data_dir / "tclab" / "initial_models.csv", time="Time", input="H1", output="T1"
    )
    result = Identification(files=(fr,))
    return result, validate_identification(result)


# --------------------------------------------------------------------------- figures


def test_fit_figure_plots_the_measured_samples_and_the_model(noisy):
    result = noisy
    e = result.files[0].entities[0]
    fig = report.fit_figure(e)
    assert isinstance(fig, Figure)
    ax, axr = fig.axes[:2]
    ex, fit = e.experiment, e.fit
    # x is the only axis the first segment moves along; every moving axis is drawn
    drawn = [np.asarray(line.get_ydata(), float) for line in ax.get_lines()]
    assert any(d.shape == ex.y[:, 0].shape and np.allclose(d, ex.y[:, 0]) for d in drawn)
    assert any(d.shape == ex.y[:, 0].shape and np.allclose(d, fit.yhat[:, 0]) for d in drawn)
    resid = [np.asarray(line.get_ydata(), float) for line in axr.get_lines()]
    assert any(d.size == ex.t.size and np.allclose(d, fit.residuals[:, 0]) for d in resid)
    assert "tau" in ax.get_title()


def test_acf_figure_has_the_per_lag_bound(noisy):
    result = noisy
    e = result.files[0].entities[1]
    fig = report.acf_figure(e)
    (ax,) = fig.axes
    n = e.experiment.t.size
    label = " ".join(t.get_text() for t in ax.get_legend().get_texts())
    assert f"{2.58 / np.sqrt(n):.3g}" in label
    bars = [p for p in ax.patches if p.get_width() < 1]
    assert len(bars) >= 25


def test_fleet_figures_label_every_ship(fleet):
    result, _ = fleet
    figs = report.fleet_figures(result)
    assert set(figs) == {"fleet_hull", "fleet_afterburner"}
    ax = figs["fleet_hull"].axes[0]
    labels = {t.get_text() for t in ax.texts}
    names = {e.attributes["type_name"] for _, e in result.entities()}
    assert len(names) == 20 and names <= labels
    assert "bare hulls" in ax.get_title()
    assert "Afterburner" in figs["fleet_afterburner"].axes[0].get_title()


def test_fleet_figure_points_are_the_fitted_speeds_and_accelerations(noisy):
    result = noisy
    fig = report.fleet_figure(result)
    ax = fig.axes[0]
    xs, ys = [], []
    for line in ax.get_lines():
        if line.get_marker() == "o" and line.get_markerfacecolor() != "none":
            xs += list(line.get_xdata())
            ys += list(line.get_ydata())
    want = sorted(
        (e.configurations[0].max_accel_mps2.value, e.configurations[0].vmax_mps.value)
        for _, e in result.entities()
    )
    got = sorted(zip(xs, ys, strict=True))
    assert np.allclose(got, want, rtol=1e-12)


def test_no_fleet_figures_for_one_ship(logs_dir: Path):
    result = identify(logs_dir / "rifter_ab.mcap")
    assert report.fleet_figures(result) == {}


def test_position_only_trace_shows_a_velocity(logs_dir: Path):
    result = identify(logs_dir / "client_10hz_position_noisy.mcap")
    e = result.files[0].entities[0]
    assert e.measured == "position"
    fig = report.fit_figure(e)
    assert fig.axes[0].get_ylabel() == "velocity [m/s]"
    assert fig.axes[1].get_ylabel() == "residual [m]"


# --------------------------------------------------------------------------- the report


def test_fleet_report_is_self_contained_with_figures_per_entity(fleet, tmp_path):
    result, checks = fleet
    out = tmp_path / "fleet.html"
    pngs = tmp_path / "png" / "nested"
    assert report.write_report(result, checks, out, png_dir=pngs) == out
    text = out.read_text(encoding="utf-8")
    tags = _assert_self_contained(text)
    entities = result.entities()
    assert len(entities) == 20
    assert len(tags.sections) == 20
    for n, (_, e) in enumerate(entities):
        section = text.split(f"id='e{n}'", 1)[1].split("</section>", 1)[0]
        assert e.entity in section
        assert section.count("<img") >= 1
        assert "module_mass_consistency" in section
    assert len(tags.imgs) == 2 * 20 + 2
    files = sorted(pngs.glob("*.png"))
    assert len(files) == 2 * 20 + 2
    assert all(f.read_bytes().startswith(PNG_MAGIC) for f in files)
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob(".*partial"))
    assert out.stat().st_size < 8e6  # modest DPI: a 20-ship fleet stays a few MB
    assert "verdict" in text and "Summary" in text


def test_table_report(tclab, tmp_path):
    result, checks = tclab
    out = tmp_path / "tclab.html"
    report.write_report(result, checks, out, png_dir=tmp_path / "png")
    text = out.read_text(encoding="utf-8")
    tags = _assert_self_contained(text)
    assert len(tags.imgs) == 2  # fit (with the input) and residual autocorrelation
    assert "gain K" in text and re.search(r">0\.9\d* ± 0\.00\d+<", text)
    assert len(list((tmp_path / "png").glob("*.png"))) == 2


def test_report_shows_failed_checks(logs_dir: Path, tmp_path):
    result = identify(logs_dir / "euler_server.mcap")
    checks = validate_identification(result)
    assert not checks.passed
    text = report.render_report(result, checks)
    assert "FAIL" in text
    assert "integration_scheme" in text


def test_report_without_checks(noisy, tmp_path):
    result = noisy
    text = report.render_report(result)
    tags = _assert_self_contained(text)
    assert len(tags.imgs) == 3 * 2 + 2
    assert "verdict:" not in text


def test_unwritable_report_is_an_ident_error_and_leaves_nothing(noisy, tmp_path):
    with pytest.raises(IdentError, match="cannot write"):
        report.write_report(noisy, None, tmp_path / "missing" / "r.html")
    assert not (tmp_path / "missing").exists()


# --------------------------------------------------------------------------- CLI


def test_cli_report(logs_dir: Path, tmp_path, capsys):
    out = tmp_path / "r.html"
    pngs = tmp_path / "figs"
    code = main(["report", str(logs_dir / "rifter_ab.mcap"), "-o", str(out), "--png", str(pngs)])
    assert code == 0, capsys.readouterr().err
    _assert_self_contained(out.read_text(encoding="utf-8"))
    assert len(list(pngs.glob("*.png"))) == 2


def test_cli_report_of_a_table(data_dir: Path, tmp_path, capsys):
    out = tmp_path / "t.html"
    csv = data_dir / "tclab" / "initial_models.csv"
    args = ["report", str(csv), "--time-col", "Time", "--input-col", "H1", "--output-col", "T1"]
    code = main([*args, "-o", str(out)])
    assert code == 0, capsys.readouterr().err
    assert out.read_text(encoding="utf-8").count("<img") == 2


def test_cli_report_to_a_missing_directory_exits_2(logs_dir: Path, tmp_path, capsys):
    out = tmp_path / "no" / "r.html"
    assert main(["report", str(logs_dir / "rifter_ab.mcap"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and "Traceback" not in err
