"""Figures of a logged run (``qprender plot``), with matplotlib, in the figures' style
([`qprender.app.style`][qprender.app.style]): units on every axis, the joints by name, a
title naming the configuration, the strategy and the solver.

A device's joints are laid out as a grid, a finger per row and its joints across
(`grid()`): one finger is one row of two panels, the hand five rows. γ* is drawn with
markers over γ_r, so it stays visible where the two agree (ForceSpace renders γ* exactly),
and a note says so. The first contact (the first step that asks for a torque) is marked on
the time axes; the step times are drawn on a log axis with the control period.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from ..outputs import save_figure
from .log import LogData
from .style import DPI, style

#: The files `plot_run()` writes.
FIGURES = ("angles.png", "torques.png", "actuator.png", "energy.png", "step_times.png")
#: A panel's size [in]; a figure is at most this many panels across.
PANEL = (4.6, 2.9)
MAX_COLUMNS = 5
#: The actuators' panels across (a hand's five: two rows).
ACTUATOR_COLUMNS = 3
#: γ* and γ_r closer than this everywhere are said to agree (the note) [N·m].
AGREE_NM = 1e-9


def run_title(data: LogData) -> str:
    """The configuration's file, its strategy and its solver, as the log recorded them."""
    try:
        resolved = json.loads(data.config.get("resolved_json", "{}"))
    except json.JSONDecodeError:
        resolved = {}
    config = resolved.get("config", {}) if isinstance(resolved, dict) else {}
    name = Path(str(resolved.get("file", "") or "run")).name
    strategy = config.get("strategy", {}).get("name", "?")
    solver = config.get("solver", {}).get("name", "?")
    device = data.description.get("name", "")
    return f"{name}: {strategy} on {solver}" + (f", {device}" if device else "")


def control_period_us(data: LogData) -> float | None:
    """The run's control period [µs], from its configuration (``None``: not recorded)."""
    try:
        rate = json.loads(data.config["resolved_json"])["config"]["control"]["rate_hz"]
        return 1e6 / float(rate)
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return None


def joint_names(data: LogData, n: int) -> list[str]:
    """The joints' names the log recorded, else ``joint j``."""
    names = list(data.joints[:n])
    return names + [f"joint {j}" for j in range(len(names), n)]


def grid(names: list[str]) -> list[list[int]]:
    """The joints as rows of a grid: one row per finger (the joints whose names share
    everything but the last word: ``finger 2 MCP``, ``finger 2 PIP``), at most
    `MAX_COLUMNS` across."""
    rows: list[list[int]] = []
    last: str | None = None
    for j, name in enumerate(names):
        head = name.rsplit(" ", 1)[0] if " " in name else ""
        if rows and head == last and len(rows[-1]) < MAX_COLUMNS:
            rows[-1].append(j)
        else:
            rows.append([j])
        last = head
    return rows


def first_contact(data: LogData) -> float | None:
    """The time of the first step that asked for a torque (|γ_d| > 0), or ``None``."""
    gamma_d = data.control.get("gamma_d")
    t = data.control["t"]
    if gamma_d is None or gamma_d.ndim != 2 or not gamma_d.shape[1]:
        return None
    asked = np.nan_to_num(np.abs(gamma_d)).max(axis=1) > 0
    return float(t[np.argmax(asked)]) if asked.any() else None


def _joint_figure(data: LogData, title: str, ylabel: str,
                  draw: Callable[[Axes, int], None], note: str = "") -> Figure:
    n = data.control["x"].shape[1]
    names = joint_names(data, n)
    rows = grid(names)
    columns = max(len(r) for r in rows)
    fig, axes = plt.subplots(len(rows), columns, squeeze=False, sharex=True,
                             figsize=(PANEL[0] * columns, PANEL[1] * len(rows) + 0.7),
                             layout="constrained")
    contact = first_contact(data)
    for r, row in enumerate(rows):
        for c in range(columns):
            ax = axes[r, c]
            if c >= len(row):
                ax.set_visible(False)
                continue
            j = row[c]
            draw(ax, j)
            if contact is not None:
                ax.axvline(contact, color="0.4", ls=(0, (1, 2)), lw=1.0,
                           label=f"first contact {contact:.2f} s")
            ax.set_title(names[j])
            ax.set_ylabel(ylabel)
            if r == len(rows) - 1 or len(rows[r + 1]) <= c:  # the lowest of its column
                ax.set_xlabel("time [s]")
    axes[0, 0].legend(loc="best")
    fig.suptitle(f"{title} — {run_title(data)}" + (f"\n{note}" if note else ""))
    return fig


def figures(data: LogData) -> dict[str, Figure]:
    """The run's figures by file name (`FIGURES`), drawn in the figures' style; the caller
    saves and closes them."""
    with style():
        return _figures(data)


def _figures(data: LogData) -> dict[str, Figure]:
    c = data.control
    t = c["t"]
    out: dict[str, Figure] = {}

    def angles(ax: Axes, j: int) -> None:
        for label, key, fmt in (("pose x", "x", "-"), ("desired x_d", "x_d", "--"),
                                ("proxy x*", "x_star", ":")):
            values = c[key]
            if values.ndim == 2 and values.shape[1] > j and np.isfinite(values[:, j]).any():
                ax.plot(t, np.degrees(values[:, j]), fmt, label=label, lw=1.3)

    out["angles.png"] = _joint_figure(data, "joint angles", "angle [deg]", angles)

    star, rendered = c["gamma_star"], c["gamma_r"]
    agree = (star.shape == rendered.shape and star.size > 0 and bool(
        np.nanmax(np.abs(star - rendered), initial=0.0) <= AGREE_NM))

    def torques(ax: Axes, j: int) -> None:
        ax.plot(t, c["gamma_d"][:, j], "--", color="C0", lw=1.3, label="desired γ_d")
        ax.plot(t, rendered[:, j], "-", color="C2", lw=2.4, alpha=0.6, label="rendered γ_r")
        if star.ndim == 2 and star.shape[1] > j and np.isfinite(star[:, j]).any():
            every = max(len(t) // 25, 1)
            ax.plot(t, star[:, j], ls="none", marker="o", ms=3.5, mfc="none", color="C1",
                    markevery=every, zorder=3, label="proxy γ*" + (" (= γ_r)" if agree
                                                                   else ""))

    out["torques.png"] = _joint_figure(
        data, "joint torques", "torque [N·m]", torques,
        "γ* equals γ_r within 1e-9 N·m at every step: its markers sit on γ_r" if agree
        else "")

    out["actuator.png"] = _actuator_figure(data)

    fig, ax = plt.subplots(figsize=(7.5, 3.8), layout="constrained")
    dq = np.diff(c["q_a"], axis=0)
    power = np.nansum(c["force"][:-1] * dq, axis=1)
    ax.plot(t[1:], np.cumsum(power), label="energy delivered by the actuators")
    ax.axhline(0.0, color="k", lw=0.6)
    contact = first_contact(data)
    if contact is not None:
        ax.axvline(contact, color="0.4", ls=(0, (1, 2)), lw=1.0,
                   label=f"first contact {contact:.2f} s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("energy [J]")
    ax.set_title("cumulative energy the actuators delivered (> 0: given to the finger)")
    ax.legend(loc="best")
    fig.suptitle(run_title(data))
    out["energy.png"] = fig

    out["step_times.png"] = _step_time_figure(data)
    return out


def _actuator_figure(data: LogData) -> Figure:
    """One panel per actuator: the renderer's force, the set-point after the safety filter,
    the sensed force (and a PWM device's duty on a second axis)."""
    c = data.control
    t = c["t"]
    m = c["force"].shape[1]
    columns = min(m, ACTUATOR_COLUMNS)
    rows = -(-m // columns)
    fig, axes = plt.subplots(rows, columns, squeeze=False, sharex=True,
                             figsize=(PANEL[0] * columns, PANEL[1] * rows + 0.7),
                             layout="constrained")
    pwm = not np.allclose(c["command"], c["force"], equal_nan=True)
    for k, ax in enumerate(axes.ravel()):
        if k >= m:
            ax.set_visible(False)
            continue
        ax.plot(t, c["tau_a_star"][:, k], "--", label="renderer τ_a*")
        ax.plot(t, c["force"][:, k], "-", label="set-point after safety")
        ax.plot(t, c["tau_a_sensed"][:, k], ":", label="sensed")
        ax.set_title(f"actuator {k + 1}" if m > 1 else "actuator")
        ax.set_ylabel("force [N]")
        ax.set_xlabel("time [s]")
        if pwm:
            duty = ax.twinx()
            duty.plot(t, c["command"][:, k], "k-", lw=0.6, alpha=0.6, label="PWM duty sent")
            duty.set_ylabel("PWM duty [-1, 1]")
            duty.grid(False)
    axes[0, 0].legend(loc="best")
    fig.suptitle(f"actuator force — {run_title(data)}")
    return fig


def _step_time_figure(data: LogData) -> Figure:
    """The controller step's times on a log axis, with the median, the p99 and the control
    period."""
    fig, ax = plt.subplots(figsize=(7.5, 3.8), layout="constrained")
    steps = data.solver.get("compute_time_us", np.zeros(0))
    steps = steps[np.isfinite(steps) & (steps > 0)]
    period = control_period_us(data)
    if steps.size:
        low, high = float(steps.min()), float(max(steps.max(), period or 0.0))
        bins = np.geomspace(low, high * 1.05, 60).tolist()
        ax.hist(steps, bins=bins, color="0.6")
        ax.set_xscale("log")
        plain = FuncFormatter(lambda v, _: f"{v:g}")  # 300, 400, 1000: not 3×10²
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_formatter(plain)
        ax.axvline(np.median(steps), color="k", ls="--",
                   label=f"median {np.median(steps):.0f} µs")
        ax.axvline(np.percentile(steps, 99), color="C3", ls="--",
                   label=f"p99 {np.percentile(steps, 99):.0f} µs")
        if period is not None:
            ax.axvline(period, color="C0", lw=2.0,
                       label=f"control period {period:.0f} µs")
        ax.legend(loc="best")
    ax.set_xlabel("controller step time [µs] (log)")
    ax.set_ylabel("steps")
    ax.set_title("controller step times")
    fig.suptitle(run_title(data))
    return fig


def plot_run(data: LogData, folder: str | Path) -> list[Path]:
    """Write the PNGs of a run into ``folder``; return their paths."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in figures(data).items():
        path = out / name
        save_figure(fig, path, dpi=DPI)
        plt.close(fig)
        paths.append(path)
    return paths
