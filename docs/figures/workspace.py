"""Draw docs/figures/workspace.png: the surrogate finger module and its workspace.

Run:  python docs/figures/workspace.py
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import qprender as qr

HERE = Path(__file__).resolve().parent
DEVICE = HERE.parents[1] / "devices" / "index_finger" / "device.yaml"


def main() -> None:
    kin = qr.load_device(DEVICE).kinematics
    g = kin.geometry  # type: ignore[attr-defined]  # SI; this figure is drawn in mm
    mm = 1e3
    lo, hi = kin.x_range
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))

    ax = axes[0]
    for x_deg, colour in (([0, 0], "C0"), ([25, 30], "C1"), ([45, 60], "C2")):
        x = np.radians(x_deg)
        q = kin.inverse(x)
        q1, phi = x[0], x[0] + x[1]
        P = mm * g.L1 * np.array([np.cos(q1), -np.sin(q1)])
        T = P + mm * g.L2 * np.array([np.cos(phi), -np.sin(phi)])
        B, R1, R2 = kin.hinge_points(q)  # type: ignore[attr-defined]
        A = mm * np.array(g.A)
        ax.plot([0, P[0], T[0]], [0, P[1], T[1]], "-o", color=colour, lw=3,
                label=f"finger q = ({x_deg[0]}°, {x_deg[1]}°)")
        ax.plot([A[0], B[0]], [A[1], B[1]], "-", color=colour, lw=1.5)
        ax.plot([R1[0], B[0], R2[0]], [R1[1], B[1], R2[1]], "--", color=colour, lw=1.2)
        ax.plot([R1[0], R2[0]], [R1[1], R2[1]], "s", color=colour, ms=5)
    ax.plot(*(mm * np.array(g.G)), "k^", ms=8, label="actuator base G")
    ax.plot(*(mm * np.array(g.A)), "ko", ms=6, label="crank pivot A")
    ax.set_aspect("equal")
    ax.set_xlabel("x, distal [mm]")
    ax.set_ylabel("y, dorsal [mm]")
    ax.set_title("surrogate finger module (solid: finger,\nthin: crank, dashed: rocker)")
    ax.legend(fontsize=7, loc="lower left")

    q1s = np.linspace(lo[0], hi[0], 31)
    q2s = np.linspace(lo[1], hi[1], 31)
    c1 = np.empty((31, 31))
    c2 = np.empty((31, 31))
    lx = np.empty((31, 31))
    qb = np.empty((31, 31))
    cond = np.empty((31, 31))
    guess = None
    for i, a in enumerate(q1s):
        for j, b in enumerate(q2s):
            guess = kin.inverse([a, b], guess)
            c1[j, i], c2[j, i] = kin.slider_travel(guess, [a, b]) * 1e3  # type: ignore[attr-defined]
            lx[j, i], qb[j, i] = guess[0] * 1e3, np.degrees(guess[1])
            cond[j, i] = np.linalg.cond(kin.jacobian(guess, [a, b]))
    ax = axes[1]
    d1, d2 = np.degrees(q1s), np.degrees(q2s)
    cs = ax.contourf(d1, d2, c2, levels=14, cmap="viridis")
    fig.colorbar(cs, ax=ax, label="distal slider travel c2 [mm]")
    cl = ax.contour(d1, d2, c1, levels=8, colors="w", linewidths=0.8)
    ax.clabel(cl, fmt="c1=%.0f mm", fontsize=7)
    ax.set_xlabel("MCP q1 [deg]")
    ax.set_ylabel("PIP q2 [deg]")
    ax.set_title(f"workspace: c1 {c1.min():.1f}–{c1.max():.1f} mm, "
                 f"c2 {c2.min():.1f}–{c2.max():.1f} mm\nmax cond₂(J) = {cond.max():.1f} (SI)")

    ax = axes[2]
    sc = ax.scatter(lx.ravel(), qb.ravel(), c=cond.ravel(), s=8, cmap="magma")
    fig.colorbar(sc, ax=ax, label="cond₂(J), SI units")
    ax.set_xlabel("actuator stroke l_x [mm]")
    ax.set_ylabel("passive rocker q_B [deg]")
    ax.set_title(f"input joints over the workspace\nl_x {lx.min():.1f}–{lx.max():.1f} mm, "
                 f"q_B {qb.min():.1f} to {qb.max() + 0.0:.1f}°")
    fig.tight_layout()
    out = HERE / "workspace.png"
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
