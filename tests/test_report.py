"""Tests of ident.report: figures, the self-contained HTML report, PNG files, the CLI."""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from ident import report, report_figures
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
    assert "±2.58/√N" in label
    assert f"99 % bounds ±{2.58 / np.sqrt(n):.3g}" in ax.get_title()
    # the bars (one collection per axis) reach the autocorrelation of the residuals
    from ident.validate import residual_acf

    axes = report_figures._moving(np.asarray(e.fit.yhat))
    _lags, acf, _bound = residual_acf(np.asarray(e.fit.residuals)[:, axes], nlags=25)
    acf = np.asarray(acf).reshape(25, -1)
    colls = [c for c in ax.collections if isinstance(c, PolyCollection) and c.get_visible()]
    assert len(colls) == acf.shape[1]
    for j, coll in enumerate(colls):
        paths = coll.get_paths()
        assert len(paths) == 25
        tops = [p.vertices[1, 1] for p in paths]
        assert np.allclose(tops, acf[:, j])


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


def test_a_fleet_of_more_than_max_labels_ships_labels_the_most_isolated(tmp_path):
    """75 ships: exactly MAX_LABELS (60) labels, the least crowded points, and the
    title says so."""
    from matplotlib.text import Annotation

    from ident import report_fleet
    from ident.ships import SEED_FLEET

    names = [s.name for s in SEED_FLEET]
    path = tmp_path / "fleet75.mcap"
    simulate(path, ships=[names[i % len(names)] for i in range(75)], noise_v=2.0,
             duration=40.0, seed=1)  # fmt: skip
    result = identify(path)
    assert report_fleet.MAX_LABELS == 60
    points = report_fleet._fleet_points(result, None)
    assert len(points) == 75
    ax = report.fleet_figure(result).axes[0]
    assert ax.get_title().endswith("bare hulls; 75 ships (60 most isolated labelled)")
    labels = [
        t for t in ax.texts if isinstance(t, Annotation) and not t.get_text().startswith("τ =")
    ]
    assert len(labels) == 60
    by_xy = {(p.a, p.v): p.label for p in points}
    assert all(by_xy[tuple(t.xy)] == t.get_text() for t in labels)
    centres = np.array([ax.transData.transform((p.a, p.v)) for p in points])
    crowd = report_fleet._crowding(centres)
    labelled = {tuple(t.xy) for t in labels}
    inside = [c for p, c in zip(points, crowd, strict=True) if (p.a, p.v) in labelled]
    outside = [c for p, c in zip(points, crowd, strict=True) if (p.a, p.v) not in labelled]
    assert len(outside) == 15 and max(inside) <= min(outside)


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


@pytest.mark.parametrize("make", [report.fit_figure, report.acf_figure])
def test_a_reused_figure_draws_what_a_new_one_does(noisy, make):
    """Redrawing one figure for each entity (fast) gives the same pixels as new ones."""
    a, b, c = noisy.files[0].entities
    fresh = [report.figure_png(make(e)) for e in (b, c)]
    fig = make(a)
    for e, want in zip((b, c), fresh, strict=True):
        again = make(e, reuse=fig)
        assert again is fig
        assert report.figure_png(again) == want


def test_reuse_of_another_layout_makes_a_new_figure(noisy, tclab):
    ship = noisy.files[0].entities[0]
    table = tclab[0].files[0].entities[0]
    fig = report.fit_figure(ship)
    other = report.fit_figure(table, reuse=fig)
    assert other is not fig and len(other.axes) == 3 and len(fig.axes) == 2


def _png_size(png: bytes) -> tuple[int, int]:
    assert png.startswith(PNG_MAGIC) and png[12:16] == b"IHDR"
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


def test_figures_have_twice_the_pixels_they_are_shown_at(noisy):
    text = report.render_report(noisy)
    tags = _parse(text)
    assert len(tags.imgs) == 3 * 2 + 2
    for img in tags.imgs:
        w, h = int(img["width"]), int(img["height"])
        png = base64.b64decode(img["src"].split(",", 1)[1])
        assert _png_size(png) == (report.PIXEL_RATIO * w, report.PIXEL_RATIO * h)
        assert report.PIXEL_RATIO >= 2 and w >= 500


def test_values_with_standard_errors_never_wrap(fleet):
    result, checks = fleet
    text = report.render_report(result, checks)
    assert text.count("±") > 100
    # every ± sits between non-breaking spaces, and numeric cells do not wrap
    assert text.count("\u00a0±\u00a0") > 100
    assert not re.search(r"\s±|±\s", text.replace("\u00a0", ""))
    css = text.split("<style>", 1)[1].split("</style>", 1)[0]
    assert re.search(r"th,td\{[^}]*white-space:nowrap", css)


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
    assert "gain K" in text and re.search(r">0\.9\d*\u00a0±\u00a00\.0\d+<", text)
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
    args = [str(csv), "--time-col", "Time", "--input-col", "H1", "--output-col", "T1", "-q"]
    # the real heater's residuals are correlated and second order wins: check exits 1,
    # and so does report (after writing the report that shows why)
    assert main(["check", *args]) == 1
    code = main(["report", *args, "-o", str(out)])
    assert code == 1, capsys.readouterr().err
    text = out.read_text(encoding="utf-8")
    assert text.count("<img") == 2
    assert "FAIL" in re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", text)


def test_cli_report_to_a_missing_directory_exits_2(logs_dir: Path, tmp_path, capsys):
    out = tmp_path / "no" / "r.html"
    assert main(["report", str(logs_dir / "rifter_ab.mcap"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and "Traceback" not in err


def test_long_traces_are_drawn_by_their_envelope_only():
    rng = np.random.default_rng(5)
    y = rng.normal(size=20_000)
    y[12_345] = 40.0  # an outlier must stay visible
    y[777] = np.nan
    k = report_figures._draw_index(y, max_points=600)
    assert k.size <= 600 and np.all(np.diff(k) > 0)
    assert 12_345 in k and 777 not in k
    assert np.nanargmin(y) in k and np.nanargmax(y) in k
    # every run of the envelope keeps its own extremes
    edges = np.linspace(0, y.size, 201).astype(int)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        assert a + np.nanargmax(y[a:b]) in k and a + np.nanargmin(y[a:b]) in k
    short = np.arange(50.0)
    assert np.array_equal(report_figures._draw_index(short, max_points=600), np.arange(50))


def test_a_long_trace_is_decimated_for_drawing_not_for_statistics(tmp_path):
    path = tmp_path / "long.mcap"
    simulate(path, ships=["Rifter"], rate_hz=10.0, noise_v=3.0, seed=8, duration=600.0)
    (e,) = identify(path).files[0].entities
    n = e.experiment.t.size
    assert n > 1.5 * report.MAX_DRAW_POINTS
    fig = report.fit_figure(e)
    ax, axr = fig.axes[:2]
    assert all(len(line.get_xdata()) <= report.MAX_DRAW_POINTS for line in ax.get_lines())
    # the residual rms in the title is that of every sample, not of the drawn ones
    assert f"rms {e.fit.sigma:.3g}" in axr.get_title()
    lines = [np.asarray(line.get_ydata()) for line in axr.get_lines()[:-1]]
    assert lines and all(d.size <= report.MAX_DRAW_POINTS < n for d in lines)
    drawn = np.concatenate(lines)
    assert np.nanmax(np.abs(drawn)) == np.nanmax(np.abs(e.fit.residuals))


def test_a_reused_figure_has_the_pixels_of_a_full_draw(fleet):
    """Background drawn once, legends', x axes' and texts' pixels kept: as a full draw.

    The full draw keeps no text's pixels (each text drawn by matplotlib).
    """
    import matplotlib as mpl

    from ident import report_render

    result, _ = fleet
    figs: dict = {}
    pasted = xpasted = 0
    for _, e in result.entities():
        for key, make in (("fit", report.fit_figure), ("acf", report.acf_figure)):
            fig = figs[key] = make(e, reuse=figs.get(key))
            known = set(fig._ident_layers.legends)
            known_x = set(fig._ident_layers.xaxes)
            report.figure_png(fig)
            pasted += fig.axes[0].get_legend()._ident_key in known
            xpasted += all(k in known_x for k, _a, _b in report_render._xaxis_strips(fig))
            renderer = fig.canvas.get_renderer()
            fast = np.asarray(fig.canvas.buffer_rgba()).copy()
            renderer.keep_texts = False
            with mpl.rc_context(report_render._RC):
                fig.canvas.draw()
            renderer.keep_texts = True
            assert np.array_equal(fast, np.asarray(fig.canvas.buffer_rgba())), (e.entity, key)
    assert pasted >= 20  # most legends repeat in a fleet: their pixels were reused
    assert xpasted >= 19  # the acf figure's x axis is the same for every entity
    # tick labels repeat: most were pasted (some 15 a ship)
    assert sum(f.canvas.get_renderer().pasted for f in figs.values()) >= 10 * len(result.entities())


def test_figures_drawn_in_workers_are_the_same(fleet, tmp_path):
    result, checks = fleet
    assert len(result.entities()) >= 2 * report.POOL_MIN_ENTITIES  # the pool is used
    for jobs in (1, 2):
        report.write_report(result, checks, tmp_path / f"{jobs}.html", tmp_path / f"png{jobs}",
                            jobs=jobs)  # fmt: skip
    one = sorted((tmp_path / "png1").glob("*.png"))
    assert len(one) == 2 * 20 + 2
    for f in one:
        assert f.read_bytes() == (tmp_path / "png2" / f.name).read_bytes(), f.name
    html = [re.sub(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", "", (tmp_path / f"{j}.html").read_text())
            for j in (1, 2)]  # fmt: skip
    assert html[0] == html[1]


@pytest.mark.parametrize("pillow", [False, True], ids=["libpng", "pillow"])
def test_pngs_hold_the_drawn_pixels_and_the_dpi(noisy, pillow):
    """Either PNG writer is lossless and says the figure's dpi (a pHYs chunk)."""
    import io

    from conftest import require
    from PIL import Image

    from ident import report_render

    if not pillow:
        require(report_render._png_writer() is not None, "imagecodecs (libpng) is not installed")
    fig = report.fit_figure(noisy.files[0].entities[0])
    report.figure_png(fig)
    drawn = np.asarray(fig.canvas.buffer_rgba()).copy()
    dpi = report.DPI * report.PIXEL_RATIO
    png = report_render._encode_png(drawn, dpi, opaque=True, pillow=pillow)
    image = Image.open(io.BytesIO(png))
    assert np.array_equal(np.asarray(image.convert("RGBA")), drawn)
    assert image.info["dpi"] == pytest.approx((dpi, dpi), abs=0.01)


def test_the_report_module_imports_no_matplotlib():
    """With --jobs the figures are drawn in workers: the parent never imports matplotlib."""
    import subprocess
    import sys

    code = "import sys, ident.report; print('matplotlib' in sys.modules, 'PIL' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
    assert report.fit_figure is report_figures.fit_figure  # re-exported on first use
