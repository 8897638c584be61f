"""Rendering benchmark: ``Renderer.step`` per strategy × solver × problem × constraints, on
states from a simulated 1 kHz trajectory, against the numpy floor and the generic
``qpsolvers.solve_qp`` peer in the same run.

Each cell times ``Renderer.step`` after warm-up (median, p99, max in µs, verify off, as in
the loop) and checks every output against the exact reference: the closed form for
equality-only problems, the closed-form solver's exact per-actuator clip with saturation
(both problems separate per actuator). A solve counts as a success only when its command is
within ``TOLERANCE`` of the reference, never because the solver says so.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import qpsolvers

import qprender as qr
from qprender.app.config import build_strategy
from qprender.control import Controller, SafetyFilter, SafetyLimits
from qprender.outputs import save_figure
from qprender.resources import devices_dir
from qprender.scenarios import TrajectoryTracking
from qprender.sim import Simulator
from qprender.solvers.generic import TIGHT_SETTINGS
from qprender.solvers.registry import distinct_solvers

#: A command agrees with the reference when |τ − τ_ref|∞ ≤ TOLERANCE · max(‖τ_ref‖∞, 1e-9 N).
TOLERANCE = 1e-6
DEVICES = devices_dir()


@dataclass(frozen=True)
class Problem:
    """A benchmark problem: a name and its sequence of states and targets."""

    name: str
    n: int
    m: int
    states: list[qr.RenderState]
    targets: list[np.ndarray]
    K_st: np.ndarray


def trajectory(device_file: Path, steps: int, seed: int = 0) -> Problem:
    """States of a simulated tracking run at 1 kHz (the loop's own sequence)."""
    desc = qr.load_device(device_file)
    kin = desc.kinematics
    sim = Simulator(desc, seed=seed)
    x0 = sim.truth().x
    n, m = kin.n, kin.m
    scenario = TrajectoryTracking(center=x0 + np.radians(8.0),
                                  amplitude=np.resize(np.radians([8.0, 3.0]), n), period=0.5,
                                  cycles=max(1, int(np.ceil(steps / 500))))
    ctrl = Controller(sim, qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(25.0)]),
                      scenario, 1e-3, SafetyFilter(SafetyLimits(25.0), m, 1e-3))
    states, targets = [], []
    for _ in range(steps):
        rec = ctrl.step()
        truth = sim.truth()
        J = kin.jacobian(truth.q, truth.x)
        states.append(qr.RenderState(truth.x, J[:, :m], J[:, m:]))
        targets.append(rec.x_d)
    K_st = np.diag(np.full(n, 0.04)) + 0.01 * np.kron(np.eye(n // 2), np.ones((2, 2)))
    return Problem(f"{desc.name} (n={n}, m={m})", n, m, states, targets, K_st)


#: DIP angle per PIP angle of the synthetic third joint (the biomechanical coupling ≈ 2/3).
DIP_PER_PIP = 0.7


def with_distal_joints(problem: Problem) -> Problem:
    """The two-joint-per-finger hand with a third, distal (DIP) joint per finger, n = 15.

    Each DIP angle follows the PIP angle through a passive joint of its own,
    x_DIP = 0.7·x_PIP + q_DIP, so J grows to [[J, 0], [C J, I]] (C picks 0.7 × each PIP row):
    still invertible, with the same m = 5 actuators and 10 passive joints. The MCP and PIP
    states are the simulated trajectory's; the DIP rows are derived from them (no
    three-joint finger model is simulated).
    """
    n0, m = problem.n, problem.m
    fingers = n0 // 2
    C = np.zeros((fingers, n0))
    C[np.arange(fingers), 2 * np.arange(fingers) + 1] = DIP_PER_PIP
    states, targets = [], []
    for s, x_d in zip(problem.states, problem.targets, strict=True):
        J_a = np.vstack((s.J_a, C @ s.J_a))
        J_p = np.block([[s.J_p, np.zeros((n0, fingers))], [C @ s.J_p, np.eye(fingers)]])
        states.append(qr.RenderState(np.concatenate((s.x, C @ s.x)), J_a, J_p))
        targets.append(np.concatenate((x_d, C @ x_d)))
    n = n0 + fingers
    K_st = np.zeros((n, n))
    K_st[:n0, :n0] = problem.K_st
    K_st[n0:, n0:] = np.diag(np.full(fingers, 0.04))
    name = problem.name.split(" (")[0] + f"+DIP (n={n}, m={m})"
    return Problem(name, n, m, states, targets, K_st)


def strategy(name: str, problem: Problem) -> qr.Strategy:
    """The registered strategy ``name`` at k = 0.5 (with the problem's K_st as a fixed matrix
    where it takes one), built by its schema as a configuration would."""
    return build_strategy({"name": name, "stiffness": 0.5}, problem.n, problem.m,
                          user_stiffness=problem.K_st)


def saturation_limit(strat: qr.Strategy, problem: Problem) -> np.ndarray:
    """Per-actuator limits that make about half of the states saturate."""
    taus = np.array([qr.render(s, x, strat, solver="closed-form").tau_a
                     for s, x in zip(problem.states, problem.targets, strict=True)])
    return np.maximum(np.median(np.abs(taus), axis=0), 1e-6)


@dataclass
class Cell:
    problem: str
    strategy: str
    constraints: str
    solver: str
    states: int
    median_us: float
    p99_us: float
    max_us: float
    iterations: float | None
    max_deviation: float
    success_rate: float
    saturated_fraction: float
    build_median_us: float = 0.0
    solve_median_us: float = 0.0
    floor_median_us: float | None = None
    peer_median_us: float | None = None
    ratio_to_floor: float | None = None
    ratio_to_peer: float | None = None


def _time_renderer(renderer: qr.Renderer, problem: Problem, warmup: int
                   ) -> tuple[np.ndarray, list[qr.Proxy]]:
    times, proxies = [], []
    for i, (s, x) in enumerate(zip(problem.states, problem.targets, strict=True)):
        t0 = time.perf_counter_ns()
        p = renderer.step(s, x)
        t1 = time.perf_counter_ns()
        if i >= warmup:
            times.append((t1 - t0) / 1e3)
        proxies.append(p)
    return np.array(times), proxies


def floor_times(strat_name: str, problem: Problem, warmup: int,
                limit: np.ndarray | None = None) -> np.ndarray:
    """The same closed form written directly in numpy with preallocated arrays: the floor
    no framework can beat. With ``limit``, the command is clipped to it — the exact
    saturated solution here, since every problem separates per actuator."""
    n, m = problem.n, problem.m
    gamma = np.empty(n)
    out = []
    k = 0.5
    for i, (s, x) in enumerate(zip(problem.states, problem.targets, strict=True)):
        Ja, Jp, xs = s.J_a, s.J_p, s.x
        t0 = time.perf_counter_ns()
        np.subtract(x, xs, out=gamma)
        if strat_name == "actuator_space":
            dq = np.linalg.solve(s.J, gamma)
            tau = k * np.mean(np.linalg.norm(Ja, axis=0)) ** 2 * dq[:m]
        else:
            if strat_name == "force_space":
                gamma *= k
                B = Jp
            else:
                B = problem.K_st.T @ Jp
            y = np.linalg.solve(B.T @ B, B.T @ gamma)
            gamma -= B @ y
            tau = Ja.T @ (gamma if strat_name == "force_space" else k * gamma)
        if limit is not None:
            np.clip(tau, -limit, limit, out=tau)
        t1 = time.perf_counter_ns()
        del tau
        if i >= warmup:
            out.append((t1 - t0) / 1e3)
    return np.array(out)


def scalar_floor_times(problem: Problem, warmup: int) -> np.ndarray:
    """ForceSpace for one finger (n=2, m=1) in scalar Python: the absolute floor."""
    out = []
    for i, (s, x) in enumerate(zip(problem.states, problem.targets, strict=True)):
        a0, a1 = float(s.J_a[0, 0]), float(s.J_a[1, 0])
        p0, p1 = float(s.J_p[0, 0]), float(s.J_p[1, 0])
        x0, x1, d0, d1 = float(s.x[0]), float(s.x[1]), float(x[0]), float(x[1])
        t0 = time.perf_counter_ns()
        g0, g1 = 0.5 * (d0 - x0), 0.5 * (d1 - x1)
        c = (p0 * g0 + p1 * g1) / (p0 * p0 + p1 * p1)
        tau = a0 * (g0 - c * p0) + a1 * (g1 - c * p1)
        t1 = time.perf_counter_ns()
        del tau
        if i >= warmup:
            out.append((t1 - t0) / 1e3)
    return np.array(out)


def peer_times(renderer: qr.Renderer, solver: str, problem: Problem, warmup: int
               ) -> np.ndarray | None:
    """``qpsolvers.solve_qp`` on the same QPs with the same solver and tolerances, the way
    most users call it (no kept workspace)."""
    name = solver.removeprefix("qpsolvers:")
    if name not in qpsolvers.available_solvers:
        return None
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            _peer_loop(renderer, name, problem, warmup, out)
        except Exception:  # e.g. qpsolvers' LSQR stand-in for clarabel on unconstrained QPs
            return None
    return np.array(out)


def _peer_loop(renderer: qr.Renderer, name: str, problem: Problem, warmup: int,
               out: list[float]) -> None:
    for i, (s, x) in enumerate(zip(problem.states, problem.targets, strict=True)):
        qp = renderer.build(s, x).qp
        up, lo = np.isfinite(qp.upper), np.isfinite(qp.lower)
        G = np.vstack((qp.G[up], -qp.G[lo])) if qp.G.shape[0] else None
        h = np.concatenate((qp.upper[up], -qp.lower[lo])) if qp.G.shape[0] else None
        A = qp.A if qp.A.shape[0] else None
        b = qp.b if qp.A.shape[0] else None
        t0 = time.perf_counter_ns()
        qpsolvers.solve_qp(qp.P, qp.q, G, h, A, b, solver=name, **TIGHT_SETTINGS.get(name, {}))
        t1 = time.perf_counter_ns()
        if i >= warmup:
            out.append((t1 - t0) / 1e3)


def run_matrix(quick: bool = False, progress: Any = None) -> list[Cell]:
    """Every cell of the rendering matrix."""
    steps = 150 if quick else 1500
    warmup = steps // 10
    hand = trajectory(DEVICES / "hand" / "device.yaml", steps)
    problems = [trajectory(DEVICES / "index_finger" / "device.yaml", steps), hand,
                with_distal_joints(hand)]
    solvers = distinct_solvers()
    cells: list[Cell] = []
    for problem in problems:
        for strat_name in ("force_space", "operational_space", "actuator_space"):
            strat = strategy(strat_name, problem)
            limit = saturation_limit(strat, problem)
            floors = {"equality": floor_times(strat_name, problem, warmup),
                      "saturation": floor_times(strat_name, problem, warmup, limit)}
            for constraint_name, constraints in (("equality", []),
                                                 ("saturation", [qr.ActuatorSaturation(limit)])):
                reference = [qr.render(s, x, strat, constraints, solver="closed-form").tau_a
                             for s, x in zip(problem.states, problem.targets, strict=True)]
                cf_taus = [qr.render(s, x, strat, solver="closed-form").tau_a
                           for s, x in zip(problem.states, problem.targets, strict=True)]
                saturated = float(np.mean([np.any(np.abs(t) > limit) for t in cf_taus]))
                for solver in solvers:
                    renderer = qr.Renderer(strat, constraints, solver=solver)
                    times, proxies = _time_renderer(renderer, problem, warmup)
                    dev = [float(np.max(np.abs(p.tau_a - r))) / max(float(np.max(np.abs(r))),
                                                                    1e-9)
                           for p, r in zip(proxies, reference, strict=True)]
                    its = [p.iterations for p in proxies if p.iterations is not None]
                    peer = peer_times(renderer, solver, problem, warmup) \
                        if solver != "closed-form" else None
                    med = float(np.median(times))
                    fl = float(np.median(floors[constraint_name]))
                    pe = None if peer is None else float(np.median(peer))
                    cells.append(Cell(
                        problem.name, strat_name, constraint_name, solver, len(times), med,
                        float(np.percentile(times, 99)), float(np.max(times)),
                        float(np.median(its)) if its else None, float(max(dev)),
                        float(np.mean([d <= TOLERANCE for d in dev])),
                        saturated if constraint_name == "saturation" else 0.0,
                        float(np.median([p.build_time for p in proxies[warmup:]])) * 1e6,
                        float(np.median([p.solve_time for p in proxies[warmup:]])) * 1e6,
                        fl, pe, None if fl is None else med / fl,
                        None if pe is None else med / pe))
                    if progress is not None:
                        progress(cells[-1])
    return cells


def scalar_floor(quick: bool = False) -> float:
    """Median µs of the scalar-Python ForceSpace floor for one finger."""
    steps = 150 if quick else 1500
    problem = trajectory(DEVICES / "index_finger" / "device.yaml", steps)
    return float(np.median(scalar_floor_times(problem, steps // 10)))


def to_rows(cells: list[Cell]) -> list[dict[str, Any]]:
    return [asdict(c) for c in cells]


def machine_facts() -> dict[str, Any]:
    """CPU, cores, numpy's BLAS and the versions of what is measured."""
    import os
    import platform
    from importlib.metadata import version

    try:
        from threadpoolctl import threadpool_info

        blas = [f"{i.get('internal_api')} {i.get('version')}" for i in threadpool_info()]
    except ImportError:
        blas = ["unknown (threadpoolctl not installed)"]
    versions = {}
    for pkg in ("qprender", "numpy", "scipy", "qpsolvers", "osqp", "clarabel", "daqp",
                "proxsuite", "quadprog", "piqp"):
        try:
            versions[pkg] = version(pkg)
        except Exception:  # not installed
            versions[pkg] = None
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if "model name" in line)
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "blas": blas, "versions": versions,
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


def plot(cells: list[Cell], path: Path, machine: dict[str, Any] | None = None,
         quick: bool = False) -> None:
    """Time per step per solver: the median as a point and a line up to the p99, one point
    per strategy, on a log axis shared by every panel, with the 1 kHz budget drawn. Points,
    not bars: a bar's length on a log axis depends on where the axis starts. The title
    names the machine and says whether this was a quick run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({(c.problem, c.constraints) for c in cells})
    fig, axes = plt.subplots(len(groups), 1, figsize=(11, 3.2 * len(groups)), squeeze=False,
                             sharey=True)
    markers = {"force_space": "o", "operational_space": "s", "actuator_space": "^"}
    for ax, (problem, constraint) in zip(axes[:, 0], groups, strict=True):
        sel = [c for c in cells if c.problem == problem and c.constraints == constraint]
        labels = sorted({c.solver for c in sel}, key=lambda s: [c.solver for c in sel].index(s))
        for k, (strat, marker) in enumerate(markers.items()):
            med = np.array([next((c.median_us for c in sel
                                  if c.solver == s and c.strategy == strat), np.nan)
                            for s in labels])
            p99 = np.array([next((c.p99_us for c in sel if c.solver == s and c.strategy == strat),
                                 np.nan) for s in labels])
            xs = np.arange(len(labels)) + 0.22 * (k - 1)
            line = ax.plot(xs, med, marker, ms=5, ls="none", label=f"{strat}: median")[0]
            ax.vlines(xs, med, p99, color=line.get_color(), lw=1.2)
        ax.axhline(1000.0, color="r", ls="--", lw=1, label="1 kHz budget (1000 µs)")
        ax.set_yscale("log")
        ax.set_xticks(np.arange(len(labels)), labels, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel("Renderer.step [µs]")
        ax.set_title(f"{problem}, {constraint} (point: median; line: up to p99)", fontsize=9)
        ax.grid(axis="y", which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=4)
    if machine is not None:
        fig.suptitle(f"{machine.get('cpu', '')}, {machine.get('cores', '?')} cores, Python "
                     f"{machine.get('python', '')}, {machine.get('date', '')}"
                     f"{' (quick run: few states per cell)' if quick else ''}", fontsize=9)
    # leave the title its own 0.35 inch above the panels
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.35 / fig.get_figheight()))
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def to_markdown(data: dict[str, Any], all_rows: bool = False) -> str:
    """Markdown tables of a ``render.json``: the rendering matrix (every one-finger row and,
    unless ``all_rows``, the hands' daqp, osqp and closed-form rows), the control steps and
    the pacing."""
    m = data["machine"]
    versions = ", ".join(f"{k} {v}" for k, v in m["versions"].items() if v)
    lines = [f"{m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy BLAS "
             f"{', '.join(m['blas'])}; {versions}; {m['date']}"
             f"{' (quick run)' if data.get('quick') else ''}.", "",
             "| problem | strategy | constraints | solver | median µs | p99 µs | build µs | "
             "solve µs | max deviation | success | ÷ numpy floor | ÷ qpsolvers peer |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def f(v: float | None, fmt: str) -> str:
        return "—" if v is None else format(v, fmt)

    for c in data["cells"]:
        if not (all_rows or "n=2," in c["problem"]
                or c["solver"] in ("closed-form", "daqp", "osqp", "qpsolvers:osqp")):
            continue
        lines.append(
            f"| {c['problem']} | {c['strategy']} | {c['constraints']} | {c['solver']} | "
            f"{c['median_us']:.0f} | {c['p99_us']:.0f} | {c['build_median_us']:.0f} | "
            f"{c['solve_median_us']:.0f} | {c['max_deviation']:.1e} | "
            f"{100 * c['success_rate']:.1f} % | {f(c['ratio_to_floor'], '.1f')} | "
            f"{f(c['ratio_to_peer'], '.2f')} |")
    lines += ["", f"Scalar-Python ForceSpace floor, one finger: **{data['scalar_floor_us']:.2f} "
              "µs** median.", ""]
    control = data.get("control")
    if control:
        lines += ["| full controller step | median µs | p99 µs | max µs | ≤ 1 ms | ≤ 0.2 ms | "
                  "wall per step µs (physics included) |", "|---|---|---|---|---|---|---|"]
        for r in control["steps"]:
            lines.append(f"| {r['setup']} ({r['solver']}) | {r['median_us']:.0f} | "
                         f"{r['p99_us']:.0f} | {r['max_us']:.0f} | "
                         f"{100 * r['within_1ms']:.1f} % | {100 * r['within_200us']:.1f} % | "
                         f"{r['wall_per_step_us']:.0f} |")
        ratio = control["miss_ratio"]
        lines += ["", "| real-time pacing at 1 kHz | seconds | steps | missed deadlines | "
                  "lateness median µs | lateness p99 µs | compute p99 µs |",
                  "|---|---|---|---|---|---|---|"]
        for r in control["pacing"]:
            lines.append(f"| {r['loop']} | {r['seconds']:g} | {r['steps']} | "
                         f"{r['deadline_misses']} | {r['lateness_median_us']:.1f} | "
                         f"{r['lateness_p99_us']:.0f} | {r['compute_p99_us']:.0f} |")
        lines += ["", "Missed deadlines ÷ the empty loop's: "
                  + ("n/a (the empty loop missed none)" if ratio is None else f"**{ratio:.2f}**")
                  + "."]
    return "\n".join(lines) + "\n"
