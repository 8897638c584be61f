"""Figures of a logged run (``qprender plot``), with matplotlib; units on every axis."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from ..outputs import save_figure
from .log import LogData


def _joints(ax_row: np.ndarray, t: np.ndarray, series: list[tuple[str, np.ndarray, str]],
            ylabel: str) -> None:
    for j, ax in enumerate(ax_row):
        for label, values, style in series:
            if values.ndim == 2 and values.shape[1] > j and np.isfinite(values[:, j]).any():
                ax.plot(t, values[:, j], style, label=label, lw=1.2)
        ax.set_title(f"joint {j}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)


#: The files `plot_run()` writes.
FIGURES = ("angles.png", "torques.png", "actuator.png", "energy.png", "step_times.png")


def plot_run(data: LogData, folder: str | Path) -> list[Path]:
    """Write the PNGs of a run into ``folder``; return their paths."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    c = data.control
    t = c["t"]
    n = c["x"].shape[1]
    paths = []

    def save(fig: Figure, name: str) -> None:
        fig.tight_layout()
        path = out / name
        save_figure(fig, path, dpi=100)
        plt.close(fig)
        paths.append(path)

    fig, axes = plt.subplots(1, n, figsize=(5 * n, 3.6), squeeze=False)
    _joints(axes[0], t, [("pose x", np.degrees(c["x"]), "-"),
                         ("desired x_d", np.degrees(c["x_d"]), "--"),
                         ("proxy x*", np.degrees(c["x_star"]), ":")], "angle [deg]")
    save(fig, "angles.png")

    fig, axes = plt.subplots(1, n, figsize=(5 * n, 3.6), squeeze=False)
    _joints(axes[0], t, [("desired γ_d", c["gamma_d"], "--"),
                         ("proxy γ*", c["gamma_star"], ":"),
                         ("rendered γ_r", c["gamma_r"], "-")], "torque [N·m]")
    save(fig, "torques.png")

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for j in range(c["force"].shape[1]):
        ax.plot(t, c["tau_a_star"][:, j], "--", label=f"renderer τ_a* [{j}]")
        ax.plot(t, c["force"][:, j], "-", label=f"set-point after safety [{j}]")
        ax.plot(t, c["tau_a_sensed"][:, j], ":", label=f"sensed [{j}]")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("actuator force [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    if not np.allclose(c["command"], c["force"], equal_nan=True):  # a PWM device
        duty = ax.twinx()
        duty.plot(t, c["command"], "k-", lw=0.6, alpha=0.6, label="PWM duty sent")
        duty.set_ylabel("PWM duty [-1, 1]")
        duty.legend(fontsize=8, loc="upper right")
    save(fig, "actuator.png")

    fig, ax = plt.subplots(figsize=(7, 3.6))
    dq = np.diff(c["q_a"], axis=0)
    power = np.nansum(c["force"][:-1] * dq, axis=1)
    ax.plot(t[1:], np.cumsum(power), label="energy delivered by the actuators")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("energy [J]")
    ax.set_title("cumulative energy the actuators delivered (> 0: given to the finger)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "energy.png")

    fig, ax = plt.subplots(figsize=(7, 3.6))
    steps = data.solver.get("compute_time_us", np.zeros(0))
    if steps.size:
        ax.hist(steps, bins=60)
        ax.axvline(np.median(steps), color="k", ls="--",
                   label=f"median {np.median(steps):.0f} µs")
        ax.axvline(np.percentile(steps, 99), color="r", ls="--",
                   label=f"p99 {np.percentile(steps, 99):.0f} µs")
        ax.legend(fontsize=8)
    ax.set_xlabel("controller step time [µs]")
    ax.set_ylabel("steps")
    save(fig, "step_times.png")
    return paths
