"""Run logs in MCAP with JSON-schema channels (the Foxglove convention), and reading them back.

Channels: ``/control`` (one message per control step: t, x, x_d, `x*`, γ_d, `γ*`, γ_r, `τ_a*`,
τ_a sensed, the command, status, mode, faults), ``/solver`` (solver, status, iterations,
build and solve time), ``/safety`` (every safety event with its cause) and ``/device``
(what the device did outside the steps: the handshake, the final disable frame). Every
message carries the measurement's time ``t`` and the host's monotonic clock ``host_t``.

Times. A message's *log time* is the wall-clock time at which the log was opened plus the
measurement's time since the first message (so a viewer such as Foxglove shows the run's
real date and plays it back on the device's clock), made strictly increasing in write
order: a log reads back in step order whatever the device's clock did. Its *publish time*
is the measurement's own time ``t``.

Metadata: ``config`` (the resolved configuration as JSON under ``resolved_json``, and its
SHA-256), ``qprender`` (the version) and ``device`` (the description file's path, SHA-256
and full text).

The writer flushes (finishes the chunk and flushes the file) at least every
``flush_interval`` seconds of wall time, so a crash loses at most that much. A log whose run
was killed has no summary or footer: `read_log()` reads its flushed part, and
`recover()` writes that part to a complete MCAP file that any MCAP tool reads.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import re
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import Writer

from .. import __version__
from ..can.protocol import DatabaseIdentity
from ..control.controller import StepRecord
from ..control.listener import Listener, LoopEvent
from ..control.safety import SafetyEvent
from ..device import DeviceEvent
from ..errors import LogFormatError as LogFormatError  # defined in the one hierarchy, used here
from ..errors import LogWriteError
from ..outputs import atomic_path

#: a vector; a non-finite entry is null (JSON has no NaN or infinity)
_VEC = {"type": "array", "items": {"type": ["number", "null"]}}
#: a vector of the renderer's, null when the step did not render (a fault before it)
_RENDERED = {"type": ["array", "null"], "items": {"type": ["number", "null"]}}
#: the time base of the measurements, a device's own: the simulated time, or the host's
#: monotonic clock for a CAN device; null when there was none (a lost link)
_DEVICE_T = {"type": ["number", "null"],
             "description": "the device's time base [s] (simulated time, or the host's "
                            "monotonic clock on CAN)"}

SCHEMAS: dict[str, dict[str, Any]] = {
    "/control": {
        "title": "qprender.ControlStep",
        "type": "object",
        "properties": {
            "t": {**_DEVICE_T, "description": "the measurement's time, on the device's time "
                                              "base [s]"},
            "host_t": {"type": ["number", "null"], "description": "host monotonic clock [s]"},
            "x": {**_VEC, "description": "finger pose [rad]"},
            "x_d": {**_VEC, "description": "desired pose [rad]"},
            "x_star": {**_RENDERED, "description": "proxy pose [rad] (OperationalSpace; "
                                                   "null for the other strategies)"},
            "gamma_d": {**_RENDERED, "description": "desired torque [N·m]"},
            "z": {**_RENDERED,
                  "description": "the strategy's decision variable (γ* for ForceSpace)"},
            "gamma_r": {**_RENDERED, "description": "rendered torque J⁻ᵀ[τ_a; 0] [N·m]"},
            "gamma_star": {**_RENDERED, "description": "the strategy's proxy torque γ* [N·m] "
                                                       "(null for ActuatorSpace, Naive)"},
            "tau_a_star": {**_RENDERED, "description": "renderer's actuator force [N]"},
            "tau_a_sensed": {**_VEC, "description": "actuator force sensor [N]"},
            "q_a": {**_VEC, "description": "actuator stroke sensor [m]"},
            "force": {**_VEC, "description": "force set-point after the safety filter [N]"},
            "command": {**_VEC, "description": "value sent: a force, or a geared actuator's PWM "
                                               "duty [N or duty]"},
            "enable": {"type": "boolean"},
            "status": {"type": ["string", "null"], "description": "renderer status"},
            "mode": {"type": "string", "description": "safety filter mode"},
            "faults": {"type": "array", "items": {"type": "string"}},
            "detail": {"type": "string", "description": "the error a fault came from"},
        },
    },
    "/solver": {
        "title": "qprender.SolverStep",
        "type": "object",
        "properties": {
            "t": _DEVICE_T, "solver": {"type": "string"},
            "status": {"type": "string"}, "iterations": {"type": ["integer", "null"]},
            "build_time_us": {"type": "number"}, "solve_time_us": {"type": "number"},
            "compute_time_us": {"type": "number", "description": "the whole control step"},
        },
    },
    "/safety": {
        "title": "qprender.SafetyEvent",
        "type": "object",
        "properties": {"t": _DEVICE_T, "host_t": {"type": ["number", "null"]},
                       "fault": {"type": "string"}, "action": {"type": "string"},
                       "detail": {"type": "string"}},
    },
    "/device": {
        "title": "qprender.DeviceEvent",
        "type": "object",
        "properties": {"t": _DEVICE_T,
                       "what": {"type": "string"},
                       "fault": {"type": "boolean",
                                 "description": "something went wrong (reported by run)"}},
    },
}


def control_fields() -> dict[str, tuple[str, str]]:
    """Each ``/control`` field's (description, unit) from the log's schema: the unit is
    the description's last bracket (``"finger pose [rad]"`` → ``"rad"``), "" when it has
    none."""
    out: dict[str, tuple[str, str]] = {}
    for key, spec in SCHEMAS["/control"]["properties"].items():
        text = str(spec.get("description", ""))
        unit = re.findall(r"\[([^\]]*)\]", text)
        out[key] = (text, unit[-1] if unit else "")
    return out


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _vec(a: Any) -> list[float | None] | None:
    if a is None:
        return None
    return [float(v) if math.isfinite(float(v)) else None for v in np.ravel(a)]


class RunLog(Listener):
    """Writes one run to an MCAP file. Use as a context manager, or call `close()`; as
    a controller's listener ([`StepListener`][qprender.control.listener.StepListener]) it logs every
    step and event it is handed and closes when the listeners are stopped.

    Args:
        path: the .mcap file (its folder is created).
        config: the resolved configuration (stored as JSON metadata with its SHA-256).
        flush_interval: largest wall time between flushes [s].
        device_description: the device description file, stored whole as metadata.
        device_name: the device's name (its description's ``name``), in the same metadata.
        message_database: the CAN message database's path and identity (metadata ``dbc``:
            its SHA-256, VERSION and the two CRC-32 the handshake compares).
    """

    def __init__(self, path: str | Path, config: dict[str, Any],
                 flush_interval: float = 0.25,
                 device_description: str | Path | None = None,
                 message_database: tuple[Path, DatabaseIdentity | None] | None = None,
                 device_name: str | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: IO[bytes] = self.path.open("wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="", library=f"qprender {__version__}")
        self._channels: dict[str, int] = {}
        for topic, schema in SCHEMAS.items():
            sid = self._writer.register_schema(name=schema["title"], encoding="jsonschema",
                                               data=json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        text = json.dumps(config, sort_keys=True, default=str)
        self.config_hash = hashlib.sha256(text.encode()).hexdigest()
        self._writer.add_metadata("config", {"resolved_json": text, "sha256": self.config_hash})
        self._writer.add_metadata("qprender", {"version": __version__})
        if device_description is not None:
            raw = Path(device_description).read_bytes()
            self._writer.add_metadata("device", {
                "path": str(device_description), "sha256": hashlib.sha256(raw).hexdigest(),
                "description": raw.decode("utf-8", errors="replace"),
                **({} if device_name is None else {"name": device_name})})
        dbc, identity = message_database or (None, None)
        if identity is not None:
            self._writer.add_metadata("dbc", {
                "path": str(dbc), "sha256": identity.sha256, "version": identity.version,
                "version_crc32": f"{identity.version_hash:08x}",
                "layout_crc32": f"{identity.layout_hash:08x}"})
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self._seq = 0
        self._origin = time.time_ns()  # the wall-clock date of the run's first message
        self._t0: float | None = None  # the first message's measurement time
        self._stamp = 0
        self._closed = False
        #: why the log stopped being written ("" while it is written)
        self.error = ""

    def _add(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        # log time: the opening's wall clock + the device time since the first message,
        # strictly increasing in write order (a clock that jumps back, or a NaN time, cannot
        # reorder the log); publish time: the measurement's own time
        finite = math.isfinite(t)
        if self._t0 is None and finite:
            self._t0 = t
        offset = round((t - self._t0) * 1e9) if finite and self._t0 is not None else 0
        self._stamp = max(self._stamp + 1, self._origin + offset)
        published = max(round(t * 1e9), 0) if finite else 0
        if self.error:
            return  # it failed before: nothing more is written
        try:
            self._writer.add_message(self._channels[topic], self._stamp,
                                     json.dumps(payload).encode(), published, self._seq)
            self._seq += 1
            now = time.monotonic()
            if now - self._last_flush >= self.flush_interval:
                self._writer.flush()
                self._last_flush = now
        except (OSError, ValueError) as exc:  # a full disk, a closed file
            self._failed(exc)

    def _failed(self, exc: BaseException) -> None:
        self.error = f"{type(exc).__name__}: {exc}"
        raise LogWriteError(f"the log {self.path} could not be written: {self.error}") \
            from None

    def lost(self) -> str:
        """Why the log holds nothing worth keeping, or "": a write failed, or the file is
        gone from its folder (the folder was removed while the run wrote into it)."""
        if self.error:
            return f"it could not be written ({self.error})"
        if not self.path.is_file():
            return "the file was removed while the run wrote it (its folder is gone)"
        return ""

    def step(self, r: StepRecord) -> None:
        """Log one control step (and its solver timing)."""
        p = r.proxy
        self._add("/control", r.t, {
            "t": _num(r.t), "x": _vec(r.x), "x_d": _vec(r.x_d),
            "x_star": _vec(None if p is None else p.x), "gamma_d": _vec(None if p is None else
                                                                       p.gamma_d),
            "z": _vec(None if p is None else p.z),
            "gamma_r": _vec(None if p is None else p.gamma_r),
            "gamma_star": _vec(None if p is None else p.gamma_star),
            "tau_a_star": _vec(None if p is None else p.tau_a),
            "tau_a_sensed": _vec(r.tau_sensed), "q_a": _vec(r.q_a), "force": _vec(r.force),
            "command": _vec(r.command.value), "enable": bool(r.command.enable),
            "status": None if p is None else p.status.value, "mode": r.mode.value,
            "faults": sorted(f.value for f in r.faults), "detail": r.detail,
            "host_t": _num(r.host_t),
        })
        if p is not None:
            self._add("/solver", r.t, {
                "t": _num(r.t), "solver": p.solver, "status": p.status.value,
                "iterations": p.iterations, "build_time_us": p.build_time * 1e6,
                "solve_time_us": p.solve_time * 1e6, "compute_time_us": r.compute_time * 1e6,
            })

    def on_step(self, record: StepRecord) -> None:
        """The listener interface: `step()`."""
        self.step(record)

    def on_event(self, event: LoopEvent) -> None:
        """The listener interface: `event()` or `device_event()`."""
        if isinstance(event, SafetyEvent):
            self.event(event)
        else:
            self.device_event(event)

    def stop(self) -> None:
        """The listener interface: `close()`."""
        self.close()

    def event(self, e: SafetyEvent) -> None:
        """Log one safety event."""
        self._add("/safety", e.t, {"t": _num(e.t), "host_t": _num(e.host_t),
                                   "fault": e.fault.value,
                                   "action": e.action, "detail": e.detail})

    def device_event(self, e: DeviceEvent) -> None:
        """Log what the device did outside the steps (the handshake, the final frame)."""
        self._add("/device", e.t, {"t": _num(e.t), "what": e.what, "fault": e.fault})

    def close(self) -> None:
        """Write the summary and close the file (idempotent, never raises: a failure is
        in `error`, see `lost()`)."""
        if self._closed:
            return
        self._closed = True
        try:
            if not self.error:
                self._writer.finish()
        except (OSError, ValueError) as exc:
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            try:
                self._file.close()
            except OSError as exc:  # the last buffered bytes could not be written
                self.error = self.error or f"{type(exc).__name__}: {exc}"

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


@dataclass(frozen=True)
class LogData:
    """A log read back: the config metadata and one array per field of each channel."""

    config: dict[str, str]
    control: dict[str, np.ndarray]
    solver: dict[str, np.ndarray]
    safety: list[dict[str, Any]]
    device: list[dict[str, Any]] = field(default_factory=list)
    version: str = ""
    #: the file ended before its footer (a run that was killed): what was flushed is here
    truncated: bool = False
    #: the device description the run used: path, sha256 and its full text
    description: dict[str, str] = field(default_factory=dict)
    #: the CAN message database the run spoke: path, sha256, version and its CRC-32s
    dbc: dict[str, str] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.control.get("t", []))


def _stack(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    if not rows:
        return out
    for key in rows[0]:
        values = [row[key] for row in rows]
        first = next((v for v in values if v is not None), None)
        kind = SCHEMAS["/control"]["properties"].get(key, {}).get("type")
        if first is None and "array" in (kind if isinstance(kind, list) else [kind]):
            out[key] = np.full((len(values), 0), np.nan)  # a vector that is never present
        elif isinstance(first, list) and any(isinstance(e, str) for v in values if v
                                             for e in v):
            # a list of names (the faults of a step): one string per row, names joined by "|"
            out[key] = np.array(["|".join(v) if v else "" for v in values], dtype=object)
        elif isinstance(first, list) and not any(v for v in values if v):
            out[key] = np.array(["" for _ in values], dtype=object)  # lists that stay empty
        elif isinstance(first, list):
            width = max(len(v) for v in values if v is not None)
            out[key] = np.array([[np.nan if e is None else e for e in v] if v is not None
                                 else [np.nan] * width for v in values], dtype=np.float64)
        elif isinstance(first, int | float) and not isinstance(first, bool):
            out[key] = np.array([np.nan if v is None else v for v in values], dtype=np.float64)
        else:
            out[key] = np.array(values, dtype=object)
    return out


#: The first bytes of every MCAP file.
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: What reading a file that was cut in the middle of a record raises.
_CUT = (McapError, struct.error, EOFError)




def read_log(path: str | Path) -> LogData:
    """Read a qprender MCAP log back into arrays. Reads sequentially, so the flushed part of
    a log whose run crashed (no footer) reads too (``truncated`` is then set).

    Raises:
        FileNotFoundError: no such file.
        LogFormatError: the file is not an MCAP log (a CSV export, a config).
    """
    rows: dict[str, list[dict[str, Any]]] = {topic: [] for topic in SCHEMAS}
    config: dict[str, str] = {}
    device: dict[str, str] = {}
    dbc: dict[str, str] = {}
    version = ""
    truncated = False
    with Path(path).open("rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise LogFormatError(f"{path}: not an MCAP log (no MCAP header)")
        f.seek(0)
        try:
            for record in NonSeekingReader(f).iter_metadata():
                if record.name == "config":
                    config = dict(record.metadata)
                    if "yaml_resolved" in config:  # logs written before 0.1.0's rename
                        config.setdefault("resolved_json", config.pop("yaml_resolved"))
                elif record.name == "device":
                    device = dict(record.metadata)
                elif record.name == "dbc":
                    dbc = dict(record.metadata)
                elif record.name == "qprender":
                    version = record.metadata.get("version", "")
        except _CUT:
            pass  # a truncated file: the metadata record comes after the messages
        f.seek(0)
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                if channel.topic in rows:
                    rows[channel.topic].append(json.loads(message.data))
        except _CUT:
            truncated = True  # the unflushed tail of a crashed run
    # the file's order is the order of the steps (log times increase in write order)
    return LogData(config, _stack(rows["/control"]), _stack(rows["/solver"]), rows["/safety"],
                   rows["/device"], version, truncated, device, dbc)


def recover(source: str | Path, target: str | Path) -> int:
    """Write the readable part of a log (one whose run was killed: no summary, no footer)
    to ``target`` as a complete MCAP file, with its schemas, channels, metadata and every
    message up to where ``source`` ends. Returns the number of messages copied.

    Raises:
        FileNotFoundError: no such file.
        LogFormatError: the file is not an MCAP log.
    """
    src = Path(source)
    with src.open("rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise LogFormatError(f"{src}: not an MCAP log (no MCAP header)")
        f.seek(0)
        metadata: list[tuple[str, dict[str, str]]] = []
        with contextlib.suppress(*_CUT):  # the cut: the records before it are kept
            for record in NonSeekingReader(f).iter_metadata():
                metadata.append((record.name, dict(record.metadata)))
        f.seek(0)
        dst = Path(target)
        dst.parent.mkdir(parents=True, exist_ok=True)
        copied = 0
        with atomic_path(dst) as tmp, tmp.open("wb") as out:  # never half a copy
            writer = Writer(out)
            writer.start(profile="", library="qprender recover")
            schemas: dict[int, int] = {}
            channels: dict[int, int] = {}
            try:
                for schema, channel, message in NonSeekingReader(f).iter_messages(
                        log_time_order=False):
                    if schema is not None and schema.id not in schemas:
                        schemas[schema.id] = writer.register_schema(schema.name,
                                                                    schema.encoding,
                                                                    schema.data)
                    if channel.id not in channels:
                        channels[channel.id] = writer.register_channel(
                            channel.topic, channel.message_encoding,
                            schemas.get(channel.schema_id, 0), dict(channel.metadata))
                    writer.add_message(channels[channel.id], message.log_time, message.data,
                                       message.publish_time, message.sequence)
                    copied += 1
            except _CUT:
                pass  # the cut: everything before it is copied
            for name, data in metadata:
                writer.add_metadata(name, data)
            writer.finish()
    return copied
