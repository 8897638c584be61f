"""Run logs in MCAP, and reading them back.

`RunLog` writes the run's channels ([`qprender.app.channels`][qprender.app.channels]:
``/control``, ``/solver``, ``/safety``, ``/device`` as JSON with their JSON schemas;
``/log``, ``/tf``, ``/scene`` in Foxglove's well-known schemas) with foxglove-sdk's MCAP
writer. A message's log time (and its publish time, which the SDK makes the same) is the
run's date plus the measurement's time ``t`` since the first message; ``t`` itself is in
every JSON message.

Metadata: ``config`` (the resolved configuration as JSON under ``resolved_json``, and its
SHA-256), ``qprender`` (the version: the MCAP header's ``library`` names the SDK that
wrote the file) and ``device`` (the description file's path, SHA-256, full text and the
device's name).

The writer flushes (finishes the chunk and flushes the file) at least every
``flush_interval`` seconds of wall time, so a crash loses at most that much. A log whose run
was killed has no summary or footer: `read_log()` reads its flushed part, and
`recover()` writes that part to a complete MCAP file that any MCAP tool reads.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import foxglove
import numpy as np
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.writer import Writer

from .. import __version__
from ..can.protocol import DatabaseIdentity
from ..errors import LogFormatError as LogFormatError  # defined in the one hierarchy, used here
from ..errors import LogWriteError
from ..kinematics import FingerChain
from ..outputs import atomic_path
from .channels import SCHEMAS, RunChannels, control_fields, fields
from .style import joint_labels

__all__ = ["SCHEMAS", "LogData", "LogFormatError", "RunLog", "control_fields", "fields",
           "read_log", "recover"]


class _File:
    """The log's file as foxglove-sdk's writer sees it: the first write that failed is kept
    (the SDK would only print it) and raised again, which stops the writer."""

    def __init__(self, path: Path) -> None:
        self._f: IO[bytes] = path.open("wb")
        self.error: OSError | None = None

    def _failed(self, exc: OSError) -> OSError:
        self.error = self.error or exc
        return exc

    def write(self, data: bytes | bytearray) -> int:
        try:
            return self._f.write(data)
        except OSError as exc:  # a full disk
            raise self._failed(exc) from None

    def seek(self, offset: int, whence: int = 0) -> int:
        try:
            return self._f.seek(offset, whence)  # flushes the file's buffer first
        except OSError as exc:
            raise self._failed(exc) from None

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as exc:
            raise self._failed(exc) from None

    def close(self) -> None:
        try:
            self._f.close()
        except OSError as exc:  # the last buffered bytes could not be written
            self._failed(exc)


class RunLog(RunChannels):
    """Writes one run to an MCAP file (foxglove-sdk's writer, on the run's channels: see
    [`qprender.app.channels`][qprender.app.channels]). Use as a context manager, or call
    `close()`; as a controller's listener
    ([`StepListener`][qprender.control.listener.StepListener]) it logs every step and event it
    is handed and closes when the listeners are stopped. A live view
    ([`LiveView`][qprender.app.live.LiveView]) may serve the same channels.

    Args:
        path: the .mcap file (its folder is created; an existing file is replaced).
        config: the resolved configuration (stored as JSON metadata with its SHA-256).
        flush_interval: largest wall time between flushes [s].
        device_description: the device description file, stored whole as metadata.
        device_name: the device's name (its description's ``name``), in the same metadata.
        message_database: the CAN message database's path and identity (metadata ``dbc``:
            its SHA-256, VERSION and the two CRC-32 the handshake compares).
        chains: the device's fingers, drawn on ``/tf`` and ``/scene``
            (`Kinematics.chains()`).
    """

    def __init__(self, path: str | Path, config: dict[str, Any],
                 flush_interval: float = 0.25,
                 device_description: str | Path | None = None,
                 message_database: tuple[Path, DatabaseIdentity | None] | None = None,
                 device_name: str | None = None,
                 chains: tuple[FingerChain, ...] = ()) -> None:
        super().__init__(chains)
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _File(self.path)
        # LZ4: a flush (in the control thread, every flush_interval) finishes its chunk in
        # about a tenth of zstd's time, for files about 1.5× larger
        self._writer = foxglove.open_mcap(self._file, context=self.context,
                                          writer_options=MCAPWriteOptions(
                                              compression=MCAPCompression.Lz4))
        text = json.dumps(config, sort_keys=True, default=str)
        self.config_hash = hashlib.sha256(text.encode()).hexdigest()
        self._metadata("config", {"resolved_json": text, "sha256": self.config_hash})
        self._metadata("qprender", {"version": __version__})
        if chains:  # the joints as figures name them, in x's order
            n = 1 + max(j for chain in chains for j in chain.joints)
            self._metadata("joints", {"labels": json.dumps(joint_labels(chains, n))})
        if device_description is not None:
            raw = Path(device_description).read_bytes()
            self._metadata("device", {
                "path": str(device_description), "sha256": hashlib.sha256(raw).hexdigest(),
                "description": raw.decode("utf-8", errors="replace"),
                **({} if device_name is None else {"name": device_name})})
        dbc, identity = message_database or (None, None)
        if identity is not None:
            self._metadata("dbc", {
                "path": str(dbc), "sha256": identity.sha256, "version": identity.version,
                "version_crc32": f"{identity.version_hash:08x}",
                "layout_crc32": f"{identity.layout_hash:08x}"})
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self._closed = False
        #: why the log stopped being written ("" while it is written)
        self.error = ""

    def _metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record; a failed write is kept for the first message to raise."""
        with contextlib.suppress(RuntimeError):  # the SDK's error: the file's is kept
            self._writer.write_metadata(name, data)

    def _open(self) -> bool:
        return not self.error  # it failed before: nothing more is written

    def _published(self) -> None:
        now = time.monotonic()
        try:
            if now - self._last_flush >= self.flush_interval:
                self._writer.flush()
                self._last_flush = now
        except RuntimeError:  # the SDK's error for a write that failed: the file's is kept
            pass
        if self._file.error is not None:
            self._failed(self._file.error)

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

    def stop(self) -> None:
        """The listener interface: `close()` (and what else waits for the end: a live
        view)."""
        self.close()
        super().stop()

    def close(self) -> None:
        """Write the summary and close the file (idempotent, never raises: a failure is
        in `error`, see `lost()`)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.close()
        except RuntimeError as exc:
            self.error = self.error or f"{type(exc).__name__}: {exc}"
        finally:
            self._file.close()
            failure = self._file.error
            if failure is not None and not self.error:
                self.error = f"{type(failure).__name__}: {failure}"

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
    #: each joint's human name (``"index MCP"``), in x's order; empty in a log without them
    joints: list[str] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.control.get("t", []))

    def channel(self, topic: str) -> dict[str, np.ndarray]:
        """One JSON channel's messages as one array per field (``"/control"``,
        ``"/solver"``, ``"/safety"``, ``"/device"``)."""
        if topic not in SCHEMAS:
            raise KeyError(f"{topic}: not a channel of the log (its channels: "
                           f"{', '.join(SCHEMAS)})")
        return {"/control": self.control, "/solver": self.solver}.get(topic) \
            or _stack(self.safety if topic == "/safety" else self.device, topic)


def _stack(rows: list[dict[str, Any]], topic: str = "/control") -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    if not rows:
        return out
    for key in rows[0]:
        values = [row[key] for row in rows]
        first = next((v for v in values if v is not None), None)
        kind = SCHEMAS[topic]["properties"].get(key, {}).get("type")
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
    joints: list[str] = []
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
                elif record.name == "joints":
                    joints = list(json.loads(record.metadata.get("labels", "[]")))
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
    return LogData(config, _stack(rows["/control"]), _stack(rows["/solver"], "/solver"),
                   rows["/safety"], rows["/device"], version, truncated, device, dbc, joints)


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
