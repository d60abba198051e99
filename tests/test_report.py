"""The run's report page: what it says, and that it renders in a real headless browser."""

import os
import re
import shutil
from html.parser import HTMLParser

import pytest

from formfly.cli import main
from formfly.figures import RUN_FIGURES
from formfly.report import FIGURE_CAPTIONS, render_in_browser


@pytest.fixture(scope="module")
def paper_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "run"
    assert main(["run", "--out", str(out)]) == 0
    return out


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.captions, self.cells, self._in = [], [], [], None
        self.verdict = ""

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.images.append(a["src"])
        self._in = a.get("id") if tag == "p" else tag

    def handle_data(self, data):
        if self._in == "verdict":
            self.verdict += data
        elif self._in == "figcaption":
            self.captions.append(data)
        elif self._in in ("td", "th"):
            self.cells.append(data)

    def handle_endtag(self, tag):
        self._in = None


@pytest.mark.xdist_group("paper_report")  # (its module fixture once, in one worker)
def test_report_has_a_verdict_units_and_every_figure_with_its_caption(paper_report):
    """A verdict line, key figures with units and sensible digits (no raw 16-digit floats,
    no None, no Python lists of tuples), and each of the run's and the plan's figures, present
    in the folder, with a caption."""
    page = _Page()
    text = (paper_report / "report.html").read_text(encoding="utf-8")
    page.feed(text)
    assert page.verdict.startswith("landed: terminal error")
    cells = " ".join(page.cells)
    for needle in ("cm — box ±5 cm", "mm/s — box ±0.4 mm/s", "m/s — first plan", "°/s — ω_max"):
        assert needle in cells
    assert not re.search(r"\d\.\d{9,}", text) and "None" not in cells and "[[" not in cells
    names = {f"{n}.png" for n in RUN_FIGURES} | {
        "plan_trajectory_3d.png", "plan_thrust_components.png", "plan_thrust_magnitude.png",
        "plan_include_angle.png",
    }  # fmt: skip
    assert set(page.images) == names
    assert all((paper_report / name).exists() for name in page.images)
    assert len(page.captions) == len(page.images)
    assert all(c in FIGURE_CAPTIONS.values() for c in page.captions)


def _chromium():
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("CI must have Chromium for the report test (.ci/run installs it)")
        pytest.skip("no Chromium on this machine (apt install chromium)")
    pytest.importorskip("playwright")
    return path


@pytest.mark.xdist_group("paper_report")  # (its module fixture once, in one worker)
def test_report_renders_in_headless_chromium(paper_report, tmp_path):
    """Opened in headless Chromium: no console error, every figure decoded, the verdict on
    screen, and a screenshot taken."""
    seen = render_in_browser(paper_report / "report.html", tmp_path / "shot.png", _chromium())
    assert seen["console_errors"] == []
    assert seen["images"] == 13 and seen["images_loaded"]
    assert seen["verdict"].startswith("landed:")
    png = (tmp_path / "shot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


@pytest.fixture(scope="module")
def open_loop_run(paper):
    from formfly.simulation import simulate

    return simulate(paper, mode="open-loop")  # misses by metres


def _captured(monkeypatch):
    from formfly import figures

    figs = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: figs.append(fig) or path)
    return figs


@pytest.mark.parametrize(("which", "box_key"), [("r", "box_position_m"), ("v", "box_velocity_mps")])
def test_zoom_panels_show_a_miss_of_metres_and_the_box(open_loop_run, monkeypatch, which, box_key):
    """Fig. 4/5 zoom of an open-loop run: its y-range holds the last 10 % of the curves (the
    first release fixed it at ±8 boxes, and they fell outside) and the box, drawn; both panels
    name their quantity and frame."""

    from formfly import figures

    figs = _captured(monkeypatch)
    figures._tracking(open_loop_run, "unused.png", which)
    ax, zoom = figs[0].axes
    scale = 1.0 if which == "r" else 1e3
    idx = slice(0, 3) if which == "r" else slice(3, 6)
    tail = open_loop_run.t >= 0.9 * open_loop_run.t[-1]
    err = (open_loop_run.trajectory[:, 1:7][:, idx] - open_loop_run.desired[:, idx])[tail] * scale
    lo, hi = zoom.get_ylim()
    assert lo <= err.min() and err.max() <= hi
    box = getattr(open_loop_run.scenario.guidance, box_key) * scale
    assert zoom.get_yscale() == "symlog" and hi > box
    assert any(getattr(p, "get_label", lambda: "")() == "terminal box" for p in zoom.patches)
    assert "(RM)" in ax.get_ylabel() and "(RM)" in zoom.get_ylabel()


def test_fig8_names_its_frame(open_loop_run, monkeypatch):
    from formfly import figures

    figs = _captured(monkeypatch)
    figures.run_thrust_components(open_loop_run, "unused.png")
    (ax,) = figs[0].axes
    assert "RM" in ax.get_title() and "(RM)" in ax.get_ylabel()


def test_infeasible_study_points_sit_on_the_axis_per_series(paper, monkeypatch):
    """Infeasible points of the steps study are marked along the x axis, one row per Ts
    series (in axes units, whatever the curves' range), not at an arbitrary height."""
    from formfly import figures
    from formfly.studies import STUDIES

    rows = [
        {"status": "optimal", "guidance.Ts_s": 5.0, "guidance.N": 200, "N": 200, "Ts_s": 5.0,
         "delta_v_mps": 0.68},
        {"status": "infeasible", "guidance.Ts_s": 5.0, "guidance.N": 100, "N": 100, "Ts_s": 5.0},
        {"status": "infeasible", "guidance.Ts_s": 8.0, "guidance.N": 100, "N": 100, "Ts_s": 8.0},
    ]  # fmt: skip
    figs = _captured(monkeypatch)
    figures.study_plot(STUDIES["steps"], rows, paper, "unused.png")
    (ax,) = figs[0].axes
    marks = [ln for ln in ax.lines if ln.get_label().startswith("infeasible")]
    assert len(marks) == 2
    heights = sorted(float(ln.get_ydata()[0]) for ln in marks)
    assert heights[0] < heights[1] < 0.2  # axes units: rows along the axis
    assert all(ln.get_transform() == ax.get_xaxis_transform() for ln in marks)
