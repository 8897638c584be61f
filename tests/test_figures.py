"""The figures a reviewer reads: each drawn figure is captured as it is saved and checked
for what issue 13 found wrong (bars on a log axis, clipped labels, a missing time axis, a
target sharing a condition's colour, a title claiming what is not drawn, γ* hidden)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors as mcolors
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from typer.testing import CliRunner

from qprender.app.cli import app
from qprender.outputs import PARTIAL
from qprender.resources import benchmark_module, devices_dir

CONFIGS = devices_dir() / "index_finger" / "configs"


@pytest.fixture
def saved(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """file name → the figure saved there (still written to disk)."""
    figures: dict[str, Figure] = {}
    original = Figure.savefig

    def capture(self: Figure, fname: Any, *args: Any, **kwargs: Any) -> None:
        name = Path(str(fname)).name
        if name.endswith(PARTIAL):  # written beside its final name, then renamed
            name = name[1:].rsplit(".", 2)[0]
        figures[name] = self
        original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", capture)
    return figures


def _inside(fig: Figure) -> None:
    """Every axis label and title lies within the figure (none clipped)."""
    canvas = FigureCanvasAgg(fig)  # the figure was closed: draw it on a canvas of its own
    canvas.draw()
    renderer = canvas.get_renderer()
    box = fig.bbox
    for ax in fig.axes:
        for text in (ax.yaxis.label, ax.xaxis.label, ax.title):
            if not text.get_text():
                continue
            extent = text.get_window_extent(renderer)
            assert extent.x0 >= box.x0 - 1 and extent.x1 <= box.x1 + 1, text.get_text()
            assert extent.y0 >= box.y0 - 1 and extent.y1 <= box.y1 + 1, text.get_text()


def test_bench_plot_draws_points_on_one_log_axis_and_names_the_machine(
        saved: dict[str, Figure], tmp_path: Path) -> None:
    render = benchmark_module("render")
    names = {f.name for f in dataclasses.fields(render.Cell)}
    cells = []
    for problem in ("finger", "hand"):
        for strategy in ("force_space", "operational_space", "actuator_space"):
            for solver, median in (("closed-form", 20.0), ("daqp", 80.0)):
                values: dict[str, Any] = {name: 0.0 for name in names}
                values.update(problem=problem, strategy=strategy, constraints="equality",
                              solver=solver, median_us=median, p99_us=3 * median)
                cells.append(render.Cell(**values))
    machine = {"cpu": "Test CPU", "cores": 2, "python": "3.x", "date": "today"}
    render.plot(cells, tmp_path / "render.png", machine, quick=True)
    fig = saved["render.png"]
    assert "Test CPU" in fig._suptitle.get_text() and "quick" in fig._suptitle.get_text()
    for ax in fig.axes:
        assert ax.get_yscale() == "log"
        assert not ax.patches, "bars on a log axis"
    assert fig.axes[0].get_ylim() == fig.axes[1].get_ylim()  # one y-range
    _inside(fig)


def _readable(fig: Figure, path: Path, largest: tuple[int, int] = (2000, 2000)) -> None:
    """The saved PNG is no larger than ``largest`` pixels (width, height), and no text
    of the figure is smaller than the style's minimum (read from the artists)."""
    from matplotlib.image import imread

    from qprender.app.style import MIN_FONT_PT, small_texts

    height, width = imread(path).shape[:2]
    assert width <= largest[0] and height <= largest[1], (path.name, width, height)
    assert not small_texts(fig), (path.name, MIN_FONT_PT, small_texts(fig)[:5])


def test_the_run_plots_say_what_they_draw(saved: dict[str, Figure], tmp_path: Path) -> None:
    """Failed first (issue 27): a 10-panel strip named joint 0…9 for the hand, 15 series
    under one legend, γ* hidden under γ_r, no title naming the run, a linear step-time
    axis without the control period, 8 pt legends."""
    log = tmp_path / "run.mcap"
    runner = CliRunner()
    assert runner.invoke(app, ["run", "--duration", "1.3", "--log", str(log)]).exit_code == 0
    assert runner.invoke(app, ["plot", str(log), "--out", str(tmp_path)]).exit_code == 0
    title = saved["energy.png"].axes[0].get_title()
    assert "user put in" not in title and "delivered" in title
    for name, fig in saved.items():
        _inside(fig)
        _readable(fig, tmp_path / name)
        assert "grasp-force-space.yaml: force_space on daqp" in fig.get_suptitle(), name
    angles = saved["angles.png"]
    assert [ax.get_title() for ax in angles.axes] == ["index MCP", "index PIP"]
    torques = {line.get_label(): line for line in saved["torques.png"].axes[0].get_lines()}
    star = next(line for label, line in torques.items() if label.startswith("proxy γ*"))
    assert star.get_marker() == "o" and star.get_zorder() > torques["rendered γ_r"].get_zorder()
    assert "equals γ_r" in saved["torques.png"].get_suptitle()  # ForceSpace: γ* = γ_r
    assert any(label.startswith("first contact") for label in torques)
    steps = saved["step_times.png"].axes[0]
    assert steps.get_xscale() == "log"
    assert any(line.get_label() == "control period 1000 µs" for line in steps.get_lines())


def test_a_hand_is_plotted_as_a_grid_of_fingers_by_joints(saved: dict[str, Figure],
                                                          tmp_path: Path) -> None:
    log = tmp_path / "hand.mcap"
    config = devices_dir() / "hand" / "configs" / "grasp-force-space.yaml"
    runner = CliRunner()
    assert runner.invoke(app, ["run", str(config), "--duration", "0.3", "--log",
                               str(log)]).exit_code == 0
    assert runner.invoke(app, ["plot", str(log), "--out", str(tmp_path)]).exit_code == 0
    angles = saved["angles.png"]
    assert angles.axes[0].get_subplotspec().get_gridspec().get_geometry() == (5, 2)
    assert [ax.get_title() for ax in angles.axes[:4]] == [
        "finger 1 MCP", "finger 1 PIP", "finger 2 MCP", "finger 2 PIP"]
    actuator = saved["actuator.png"]
    visible = [ax for ax in actuator.axes if ax.get_visible()]
    assert len(visible) == 5 and all(len(ax.get_lines()) == 3 for ax in visible)
    for name, fig in saved.items():
        _inside(fig)
        _readable(fig, tmp_path / name)


def test_the_headline_figure_draws_every_subject_and_each_paired_difference(
        saved: dict[str, Figure], tmp_path: Path) -> None:
    """The study's headline figure from made-up per-subject values: per trajectory, the
    two error panels hold a dot per subject and condition and one CI per condition; the
    difference panels a dot per subject and the test's CI, sign-corrected when the test
    was written the other way round, with its adjusted p; no text under the minimum."""
    from qprender.app.study import figures
    from qprender.app.study.metrics import adjust, all_pairs

    rng = np.random.default_rng(1)
    conditions = ("force_space", "operational_space", "naive")
    values = {m: {c: (0.5 + 0.1 * k + 0.02 * rng.standard_normal(6)).tolist()
                  for k, c in enumerate(conditions)} for m in ("torque_error", "pose_error")}
    tests = {m: adjust(all_pairs(values[m], m)) for m in values}
    tests["pose_error"] = [dataclasses.replace(t, a=t.b, b=t.a, mean_difference=-t.mean_difference,
                                               ci_low=-t.ci_high, ci_high=-t.ci_low)
                           for t in tests["pose_error"]]  # written as (b, a)
    path = tmp_path / "headline.png"
    from qprender.app.study.analysis import study_intervals
    from qprender.app.study.results import Interval

    rows = [{"experiment": "tracking", "trajectory": "inside", "stiffness": 0.5,
             "condition": c, **{m: values[m][c][s] for m in values}}
            for c in conditions for s in range(6)]
    computed = study_intervals(rows)

    def interval(metric: str, condition: str) -> Interval:
        return computed[("tracking", "inside", 0.5, metric, condition)]

    figures.headline({"inside": values}, {"inside": tests}, {"inside": interval},
                     "force_space", "made up", path)
    fig = saved["headline.png"]
    _inside(fig)
    _readable(fig, path)
    errors, differences = fig.axes[0], fig.axes[2]
    assert sum(len(c.get_offsets()) for c in errors.collections
               if c.get_offsets().shape[0] == 6) == 6 * len(conditions)
    assert [t.get_text() for t in errors.get_xticklabels()] == [
        "ForceSpace", "OperationalSpace, true K_st", "Naive"]
    for metric, ax in (("torque_error", differences), ("pose_error", fig.axes[3])):
        for k, name in enumerate(conditions[1:]):
            expected = float(np.mean(np.subtract(values[metric][name],
                                                 values[metric]["force_space"])))
            marker = [line for line in ax.get_lines() if line.get_marker() == "D"][k]
            assert marker.get_ydata()[0] == pytest.approx(expected, rel=1e-12)
        assert len([t for t in ax.texts if t.get_text()[0].isdigit()]) == 2  # adjusted p


@pytest.mark.slow
def test_the_study_figures(saved: dict[str, Figure], study_quick: Path,
                           tmp_path: Path) -> None:
    """The report of study-quick drawn again from the trials the session's run kept (the
    figures are what is checked here, not the trials)."""
    import shutil

    shutil.copytree(study_quick / "trials", tmp_path / "trials")
    # one job: the figures are drawn in this process, where the fixture sees them
    result = CliRunner().invoke(app, ["study", str(CONFIGS / "study-quick.yaml"), "--jobs",
                                      "1", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "all 64 trials already done" in " ".join(result.output.split())
    for name in ("grasp_passivity.png", "fsr_check.png", "reachable.png", "grasp_traces.png"):
        _inside(saved[name])
    for name, fig in saved.items():  # every figure of the report, the headline's too
        _readable(fig, tmp_path / name, largest=(2400, 2400))
    assert "headline.png" in saved
    for ax in saved["fsr_check.png"].axes[-2:]:  # the bottom row has its time axis
        assert ax.get_xlabel() == "t [s]"
    for ax in saved["reachable.png"].axes:  # the target grey or black, the conditions not
        lines = {line.get_label(): line for line in ax.get_lines()}

        def saturation(label: str, lines: dict[str, Any] = lines) -> float:
            rgb = mcolors.to_rgb(lines[label].get_color())
            return float(mcolors.rgb_to_hsv(rgb)[1])

        assert saturation("desired x_d") < 0.05
        for label in lines:
            if label not in ("desired x_d", "holdable poses (relaxed, nominal subject)"):
                assert saturation(label) > 0.3, label
    traces = saved["grasp_traces.png"]
    for ax in traces.axes[len(traces.axes) // 3:]:  # the torque rows
        lines = {line.get_label(): line for line in ax.get_lines()}
        star, rendered = lines["γ* proxy"], lines["γ rendered (sensed)"]
        assert star.get_zorder() > rendered.get_zorder()
        assert star.get_linestyle() != "-" and rendered.get_linewidth() > star.get_linewidth()
        assert np.isfinite(star.get_ydata()).any()
