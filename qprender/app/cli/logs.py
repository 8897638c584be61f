"""``qprender plot``, ``export`` and ``recover``: what to do with the MCAP log of a run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape

from ...outputs import atomic_path
from ..log import SCHEMAS, LogData, LogFormatError, fields, read_log
from ..log import recover as recover_log
from .common import Force, app, console, errors, fail, output_file, output_folder


@app.command()
def plot(
    log: Annotated[Path, typer.Argument(help="an MCAP log of qprender run")],
    out: Annotated[Path | None, typer.Option(help="folder for the PNGs (default: next to the "
                                                  "log)")] = None,
    force: Force = False,
) -> None:
    """Figures of a run: angles, torques, actuator force, energy, step times (PNG)."""
    from ..plots import FIGURES, plot_run

    _exists(log)
    folder = output_folder(out or log.with_suffix(""), "--out", FIGURES, force)
    data = _read(log)
    for path in plot_run(data, folder):
        console.print(f"wrote {path}", highlight=False)


#: The channels `export` writes: every JSON channel of the log (``/log``, ``/tf`` and
#: ``/scene`` are views of the same events and poses, for Foxglove).
CHANNELS = tuple(topic.lstrip("/") for topic in SCHEMAS)


@app.command()
def export(
    log: Annotated[Path, typer.Argument(help="an MCAP log of qprender run")],
    csv: Annotated[Path | None, typer.Option(
        help="write the control steps as CSV (with --all: a folder, one CSV per "
             "channel)")] = None,
    parquet: Annotated[Path | None, typer.Option(
        help="write them as Parquet, with units and the run's metadata (needs pyarrow; "
             "with --all: a folder)")] = None,
    every: Annotated[bool, typer.Option(
        "--all", help=f"every channel ({', '.join(CHANNELS)}), one file each")] = False,
    force: Force = False,
) -> None:
    """Export a log's control steps (or, with --all, every channel) as CSV or Parquet: one
    column per entry, vectors as name[i]."""
    if csv is None and parquet is None:
        raise fail(2, "say where: --csv PATH or --parquet PATH")
    if parquet is not None:
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise fail(2, "--parquet needs pyarrow: pip install 'qprender[parquet]'") from None
    _exists(log)
    targets: dict[str, list[tuple[str, Path]]] = {}  # format → (channel, file)
    for option, path, suffix in (("--csv", csv, ".csv"), ("--parquet", parquet, ".parquet")):
        if path is None:
            continue
        if every:
            folder = output_folder(path, option, [c + suffix for c in CHANNELS], force)
            targets[suffix] = [(c, folder / (c + suffix)) for c in CHANNELS]
        else:
            targets[suffix] = [("control", output_file(path, option, force))]
    data = _read(log)
    for suffix, files in targets.items():
        for channel, path in files:
            header, table = _columns(data.channel("/" + channel), "/" + channel)
            rows = len(table[0]) if table else 0
            if suffix == ".csv":
                _write_csv(path, header, table)
            else:
                with atomic_path(path) as tmp:
                    pq.write_table(_parquet_table(pa, log, data, channel, header, table), tmp)
            console.print(f"wrote {path} ({rows} rows)", highlight=False)


@app.command()
def recover(
    log: Annotated[Path, typer.Argument(help="an MCAP log whose run was killed")],
    out: Annotated[Path | None, typer.Option(help="the complete log to write (default: "
                                                  "LOG with .recovered.mcap)")] = None,
    force: Force = False,
) -> None:
    """Rewrite the readable part of a cut log as a complete MCAP file.

    A run killed with SIGKILL (or a power cut) leaves a log without its summary and footer:
    `qprender plot` and `export` read it, but standard MCAP tools (Foxglove, the `mcap`
    CLI, the mcap Python reader) refuse it. The copy has every message up to the cut.
    """
    target = out or log.with_name(log.stem + ".recovered.mcap")
    if target.resolve() == log.resolve():
        raise fail(2, "--out: choose a file other than the log itself")
    _exists(log)
    output_file(target, "--out", force)
    try:
        copied = recover_log(log, target)
    except FileNotFoundError:
        raise fail(2, f"{log}: file not found") from None
    except LogFormatError:
        raise fail(2, f"{log}: not an MCAP log") from None
    if copied == 0:
        target.unlink(missing_ok=True)
        raise fail(1, f"{log}: no message before the cut (the file ends before its first "
                       "flushed chunk of messages); nothing written")
    console.print(f"wrote {target} ({copied} messages)", highlight=False)


def _write_csv(path: Path, header: list[str], table: list[list[Any]]) -> None:
    import csv

    with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(zip(*table, strict=True))


def _parquet_table(pa: Any, log: Path, data: LogData, channel: str, header: list[str],
                   table: list[list[Any]]) -> Any:
    """A channel's columns as an Arrow table whose fields carry their unit and description
    (from the log's schema) and whose metadata say where they came from: the log, the
    channel, qprender's version, the configuration's SHA-256 and the device's name."""
    described = fields("/" + channel)
    columns = []
    for name, values in zip(header, table, strict=True):
        description, unit = described.get(name.split("[")[0], ("", ""))
        column = pa.array(values)
        columns.append(pa.field(name, column.type, metadata={
            "unit": unit, "description": description}))
    metadata = {"source": str(log), "qprender": data.version,
                "config_sha256": data.config.get("sha256", ""),
                "device": data.description.get("name", ""), "channel": "/" + channel}
    return pa.Table.from_arrays([pa.array(v) for v in table],
                                schema=pa.schema(columns, metadata=metadata))


def _columns(channel: dict[str, Any], topic: str) -> tuple[list[str], list[list[Any]]]:
    """Flat columns of a channel: vectors become name[i]; a channel without messages, its
    schema's fields with no rows."""
    if not channel:
        names = list(SCHEMAS[topic]["properties"])
        return names, [[] for _ in names]
    header: list[str] = []
    table: list[list[Any]] = []
    for key, values in channel.items():
        if values.ndim == 2:
            for i in range(values.shape[1]):
                header.append(f"{key}[{i}]")
                table.append(values[:, i].tolist())
        else:
            header.append(key)
            table.append(values.tolist())
    return header, table


def _exists(log: Path) -> None:
    """A one-line error (exit 2) when there is no file ``log``: checked before anything is
    made for its outputs."""
    if not log.is_file():
        raise fail(2, f"{log}: file not found")


def _read(log: Path) -> LogData:
    """A log with at least one control step, or a one-line error (exit 2: not a log; exit
    1: a log without steps). A truncated log is read up to where it ends, with a warning."""
    try:
        data = read_log(log)
    except FileNotFoundError:
        raise fail(2, f"{log}: file not found") from None
    except LogFormatError:
        raise fail(2, f"{log}: not an MCAP log of qprender run (plot and export read the "
                       ".mcap a run writes)") from None
    except Exception as exc:  # a corrupt or foreign file
        raise fail(2, f"{log}: not a readable qprender log ({exc})") from None
    if data.steps == 0:
        cut = " (it ends before the first one: truncated)" if data.truncated else ""
        raise fail(1, f"{log}: the log holds no control steps{cut}")
    if data.truncated:
        errors.print(f"[yellow]warning:[/] {escape(str(log))} ends early (a run that was "
                     f"killed): {data.steps} steps read", highlight=False)
    return data

