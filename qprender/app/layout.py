"""The Foxglove layout of a run's channels (foxglove-sdk's ``foxglove.layouts``): the finger
and its proxy in 3D, the joint angles, the torques, the actuator force, the step time and
the safety log. The repository ships it as ``docs/foxglove/qprender-layout.json``
(`LAYOUT_FILE`, written by ``python -m qprender.app.layout``; tests/test_live.py checks
that the file is this layout), and ``qprender run --live`` names it.

A plot draws each entry of a vector (``/control.x[:]``), so one layout serves a finger and
a hand.
"""

from __future__ import annotations

import sys
from pathlib import Path

import foxglove.layouts as fl

#: Where the repository keeps the layout (relative to its root).
LAYOUT_FILE = Path("docs/foxglove/qprender-layout.json")


def _plot(title: str, label: str, *series: tuple[str, str]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=value, label=name) for value, name in series],
        y_axis_label=label, show_legend=True))


def layout() -> fl.Layout:
    """The layout: 3D scene and log on the left, four plots on the right."""
    scene = fl.ThreeDeePanel(title="finger (blue), target (grey), proxy x* (orange)",
                             config=fl.ThreeDeeConfig(
                                 follow_tf="world",
                                 topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(
                                     visible=True)}))
    log = fl.LogPanel(title="safety and device events", config=fl.LogConfig(
        topic_to_render="/log", show_level=True, show_name=True))
    plots = [
        _plot("joint angles", "rad", ("/control.x[:]", "x"), ("/control.x_d[:]", "x_d"),
              ("/control.x_star[:]", "x*")),
        _plot("joint torques", "N·m", ("/control.gamma_d[:]", "γ_d"),
              ("/control.gamma_r[:]", "γ_r"), ("/control.gamma_star[:]", "γ*")),
        _plot("actuator force", "N", ("/control.tau_a_star[:]", "τ_a*"),
              ("/control.force[:]", "set-point"), ("/control.tau_a_sensed[:]", "sensed")),
        _plot("controller step", "µs", ("/solver.compute_time_us", "step"),
              ("/solver.solve_time_us", "solve")),
    ]
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=1, content=log)])
    right = fl.SplitContainer(direction="column",
                              items=[fl.SplitItem(proportion=1, content=p) for p in plots])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=left), fl.SplitItem(proportion=1, content=right)]))


def layout_json() -> str:
    """The layout as the file holds it (indented JSON, one trailing newline)."""
    import json

    return json.dumps(json.loads(layout().to_json()), indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":  # python -m qprender.app.layout [FILE]
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else LAYOUT_FILE
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(layout_json(), encoding="utf-8")
    print(f"wrote {target}")
