"""``qprender bench``: the solver-timing benchmarks, the soak and the bench soak."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich import box
from rich.progress import BarColumn, Progress, TextColumn
from rich.table import Table

from ...outputs import write_csv, write_text
from .common import Force, app, console, fail, output_folder

#: The files ``qprender bench`` writes (without --soak or --bench-soak).
BENCH_FILES = ("render.json", "render.csv", "control.csv", "pacing.csv", "render.png",
               "summary.md")


@app.command()
def bench(
    quick: Annotated[bool, typer.Option("--quick", help="150 states per cell (under a "
                                                        "minute)")] = False,
    out: Annotated[Path, typer.Option(help="folder for JSON, CSV and PNG")] = Path(
        "qprender-bench"),
    soak: Annotated[float | None, typer.Option(
        help="instead: the soak, this many simulated seconds (3600: an hour) of random "
             "targets, stiffness and faults; every command and reaction checked")] = None,
    bench_soak: Annotated[float | None, typer.Option(
        help="instead: the bench soak, this many real seconds (600: ten minutes) on the "
             "two-process SLCAN bench, with faults injected on the wire")] = None,
    study: Annotated[str | None, typer.Option(
        help="instead: a study's throughput (a config path or a shipped one's name, e.g. "
             "index_finger/study): each condition's trials as one batch beside the trial "
             "engine on its first subject, then the whole study on the batch engine")] = None,
    jobs: Annotated[int, typer.Option(help="processes for --study")] = 2,
    live: Annotated[float | None, typer.Option(
        help="instead: the live view's cost, this many real seconds per way and round: "
             "the default run paced at 500 Hz with no log, the log, and the log with the "
             "live view and a Foxglove client")] = None,
    force: Force = False,
) -> None:
    """Time Renderer.step for every strategy × solver × problem × constraints, check every
    answer against the exact reference, and compare with the numpy floor and qpsolvers."""
    import json
    import warnings

    from ...resources import benchmark_module

    if sum(x is not None for x in (soak, bench_soak, study, live)) > 1:
        raise fail(2, "--soak, --bench-soak, --study and --live: choose one")
    if study is not None:
        _study_bench(study, jobs, out, force)
        return
    if live is not None:
        _live_bench(live, out, force)
        return
    for option, seconds, module in (("--soak", soak, "soak"),
                                    ("--bench-soak", bench_soak, "bench_soak")):
        if seconds is None:
            continue
        if not seconds > 0:
            raise fail(2, f"{option}: must be > 0 s (got {seconds})")
        output_folder(out, "--out", (f"{module}.json",), force)
        runner = getattr(benchmark_module(module), module)  # soak.soak, bench_soak.bench_soak
        report = runner(seconds, workdir=out) if module == "bench_soak" else runner(seconds)
        table = Table(title=module.replace("_", " "), show_header=False)
        for key, value in report.rows().items():
            table.add_row(key, f"{value:.4g}" if isinstance(value, float) else str(value))
        console.print(table)
        write_text(out / f"{module}.json", json.dumps(report.rows(), indent=1))
        console.print(f"wrote {out / f'{module}.json'}", highlight=False)
        if not report.ok():
            raise fail(1, f"the {module.replace('_', ' ')} found commands outside the "
                           "limits or faults without a reaction")
        return

    output_folder(out, "--out", BENCH_FILES, force)  # before the benchmark, never after it
    bench_render: Any = benchmark_module("render")
    bench_control: Any = benchmark_module("control")

    facts = bench_render.machine_facts()
    console.print(f"{facts['cpu']}, {facts['cores']} cores, numpy BLAS: "
                  f"{', '.join(facts['blas'])}", highlight=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with Progress(TextColumn("{task.description}"), BarColumn(), console=console,
                      transient=True) as progress:
            task = progress.add_task("benchmarking", total=None)
            cells = bench_render.run_matrix(
                quick, progress=lambda c: progress.update(
                    task, description=f"{c.problem[:14]} {c.strategy} {c.constraints} "
                                      f"{c.solver}"))
            scalar = bench_render.scalar_floor(quick)
            progress.update(task, description="full control steps")
            steps = bench_control.control_steps(quick)
            progress.update(task, description="real-time pacing against an empty loop")
            pacing = bench_control.pacing(quick)
    for table in _render_tables(cells, console.width):
        console.print(table)
    console.print(f"scalar-Python floor, ForceSpace one finger: {scalar:.2f} µs median",
                  highlight=False)
    console.print(_control_table(steps))
    console.print(_pacing_table(pacing, bench_control.miss_ratio(pacing)))
    rows = bench_render.to_rows(cells)
    control = {"steps": bench_control.to_rows(steps), "pacing": bench_control.to_rows(pacing),
               "miss_ratio": bench_control.miss_ratio(pacing)}
    report = {"machine": facts, "quick": quick, "scalar_floor_us": scalar, "cells": rows,
              "control": control}
    write_text(out / "render.json", json.dumps(report, indent=1))
    for name, table_rows in (("render", rows), ("control", control["steps"]),
                             ("pacing", control["pacing"])):
        write_csv(out / f"{name}.csv", table_rows)
    bench_render.plot(cells, out / "render.png", facts, quick)
    write_text(out / "summary.md", bench_render.to_markdown(report, all_rows=True))
    console.print(f"wrote {out / 'render.json'}, render/control/pacing .csv, "
                  f"{out / 'render.png'} and {out / 'summary.md'}", highlight=False)
    failed = [c for c in cells if c.states == 0]
    if failed:
        raise fail(1, f"{len(failed)} cells did not run")


def _render_tables(cells: list[Any], width: int) -> list[Table]:
    """The Renderer.step results: one wide table on a wide terminal; below 140 columns one
    compact table per problem (median, p99, success), the rest being in summary.md and
    render.csv."""
    def f(v: float | None, fmt: str) -> str:
        return "—" if v is None else format(v, fmt)

    if width >= 140:
        table = Table(title="Renderer.step [µs] (median / p99), success = within 1e-6 of "
                            "the exact reference", header_style="bold")
        for col in ("problem", "strategy", "constr.", "solver", "median", "p99", "build",
                    "solve", "it", "max dev", "success", "÷ floor", "÷ peer"):
            table.add_column(col, justify="right" if col not in (
                "problem", "strategy", "solver", "constr.") else "left")
        for c in cells:
            table.add_row(c.problem.split(" ")[0], c.strategy, c.constraints, c.solver,
                          f(c.median_us, ".1f"), f(c.p99_us, ".1f"),
                          f(c.build_median_us, ".1f"), f(c.solve_median_us, ".1f"),
                          f(c.iterations, ".0f"), f(c.max_deviation, ".1e"),
                          f"{100 * c.success_rate:.0f} %", f(c.ratio_to_floor, ".1f"),
                          f(c.ratio_to_peer, ".2f"))
        return [table]
    tables = []
    for problem in dict.fromkeys(c.problem for c in cells):
        table = Table(title=f"Renderer.step [µs], {problem}", box=box.SIMPLE_HEAD,
                      pad_edge=False, header_style="bold",
                      caption="ok: answers within 1e-6 of the exact reference; every column "
                              "is in summary.md and render.csv")
        for col in ("strategy", "constr.", "solver", "median", "p99", "ok"):
            table.add_column(col, justify="left" if col in ("strategy", "constr.", "solver")
                             else "right", no_wrap=True)
        for c in (c for c in cells if c.problem == problem):
            table.add_row(c.strategy, c.constraints, c.solver, f(c.median_us, ".1f"),
                          f(c.p99_us, ".1f"), f"{100 * c.success_rate:.0f} %")
        tables.append(table)
    return tables


def _control_table(rows: list[Any]) -> Table:
    table = Table(title="full controller step [µs] (read → render → filter; physics "
                        "excluded)", header_style="bold", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("setup", "solver", "median", "p99", "max", "≤ 1 ms", "≤ 0.2 ms",
                "wall/step"):
        table.add_column(col, justify="left" if col in ("setup", "solver") else "right")
    for r in rows:
        table.add_row(r.setup, r.solver, f"{r.median_us:.0f}", f"{r.p99_us:.0f}",
                      f"{r.max_us:.0f}", f"{100 * r.within_1ms:.1f} %",
                      f"{100 * r.within_200us:.1f} %", f"{r.wall_per_step_us:.0f}")
    return table


def _pacing_table(rows: list[Any], ratio: float | None) -> Table:
    shown = "n/a (the empty loop missed none)" if ratio is None else f"{ratio:.2f}"
    table = Table(title=f"real-time pacing at 1 kHz [µs]; misses ÷ empty loop's: {shown}",
                  header_style="bold", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("loop", "s", "steps", "missed", "late med", "late p99", "late max",
                "step p99"):
        table.add_column(col, justify="left" if col == "loop" else "right")
    for r in rows:
        table.add_row(r.loop, f"{r.seconds:g}", str(r.steps), str(r.deadline_misses),
                      f"{r.lateness_median_us:.1f}", f"{r.lateness_p99_us:.1f}",
                      f"{r.lateness_max_us:.0f}", f"{r.compute_p99_us:.0f}")
    return table



def _live_bench(seconds: float, out: Path, force: bool) -> None:
    """``qprender bench --live``: benchmarks/live.py's rows, printed and written."""
    from dataclasses import asdict

    from ...resources import benchmark_module

    if not seconds > 0:
        raise fail(2, f"--live: must be > 0 s (got {seconds})")
    output_folder(out, "--out", ("live.json", "live.csv"), force)
    bench_live: Any = benchmark_module("live")
    with console.status("the default run three ways, two rounds"):
        rows = bench_live.bench_live(seconds)
    table = Table(title="the live view's cost, paced at 500 Hz [µs]", box=box.SIMPLE_HEAD)
    for col in ("way", "steps", "step p50", "step p99", "listeners p50", "listeners p99",
                "lateness p99", "misses", "received"):
        table.add_column(col, justify="left" if col == "way" else "right")
    for r in rows:
        table.add_row(r.way, str(r.steps), f"{r.step_median_us:.0f}", f"{r.step_p99_us:.0f}",
                      f"{r.listeners_median_us:.0f}", f"{r.listeners_p99_us:.0f}",
                      f"{r.lateness_p99_us:.0f}", str(r.deadline_misses), str(r.received))
    console.print(table)
    write_text(out / "live.json", bench_live.to_json(rows))
    write_csv(out / "live.csv", [asdict(r) for r in rows])
    console.print(f"wrote {out}/live.json, live.csv", highlight=False)


def _study_bench(config: str, jobs: int, out: Path, force: bool) -> None:
    """``qprender bench --study``: benchmarks/study.py's report, printed and written."""
    import json

    from ...resources import benchmark_module, resolve_config
    from ...yamlio import ConfigFileError

    if jobs < 1:
        raise fail(2, f"--jobs: must be ≥ 1 for --study (got {jobs})")
    try:
        path = resolve_config(config)
    except ConfigFileError as exc:
        raise fail(2, str(exc)) from None
    output_folder(out, "--out", ("study.json", "study.csv", "study.md"), force)
    bench_study: Any = benchmark_module("study")
    with console.status(f"timing {path.name}'s trials on both engines"):
        try:
            report = bench_study.bench_study(path, jobs)
        except ConfigFileError as exc:
            raise fail(2, str(exc)) from None
    table = Table(title=f"{path.name}: trial-seconds per wall second, one core",
                  box=box.SIMPLE_HEAD)
    for col in ("experiment", "condition", "trials", "batch", "trial", "×"):
        table.add_column(col, justify="left" if col in ("experiment", "condition") else "right")
    for r in report.rows:
        where = r.experiment + (f" {r.trajectory}" if r.trajectory else "") + (
            f" k={r.stiffness:g}" if r.experiment == "sweep" else "")
        table.add_row(where, r.condition, str(r.trials), f"{r.batch_rate:.1f}",
                      f"{r.trial_rate:.2f}", f"{r.speedup:.0f}")
    console.print(table)
    console.print(f"the whole study, batch engine, {jobs} processes: {report.wall_s:.1f} s "
                  f"wall for {report.trial_seconds:.0f} trial-seconds ({report.rate:.0f} per "
                  "s)", highlight=False)
    write_text(out / "study.json", json.dumps({**{k: v for k, v in vars(report).items()
                                                  if k != "rows"}, "rows": report.table()},
                                              indent=1))
    write_csv(out / "study.csv", report.table())
    write_text(out / "study.md", bench_study.to_markdown(report))
    console.print(f"wrote {out}/study.json, study.csv, study.md", highlight=False)
