"""The channels of a run, typed, on foxglove-sdk: what a log writes and a live view serves.

JSON channels with their JSON schemas (`SCHEMAS`): ``/control`` (one message per control
step: t, x, x_d, `x*`, γ_d, `γ*`, γ_r, `τ_a*`, τ_a sensed, the command, status, mode,
faults), ``/solver`` (solver, status, iterations, build and solve time), ``/safety``
(every safety event with its cause) and ``/device`` (what the device did outside the steps:
the handshake, the final disable frame). Foxglove's well-known schemas (protobuf): ``/log``
(``foxglove.Log``: each safety and device event, for the Log panel), ``/tf``
(``foxglove.FrameTransforms``) and ``/scene`` (``foxglove.SceneUpdate``): the measured finger,
its desired pose and the proxy pose `x*` for the 3D panel (`qprender.app.scene`): the
joints' frames at most `SCENE_RATE` times per second of the device's time, the drawing
locked to them every `SCENE_REFRESH` s.

Clocks. Each message's field ``t`` is the measurement's time on the device's time base
(the simulated time, or the host's monotonic clock on CAN); ``host_t`` is the host's
monotonic clock. A message's *log time* is the wall-clock date at which the channels were
opened plus ``t`` since the first message (so Foxglove shows the run's real date and plays
it back on the device's clock), made strictly increasing in publishing order: a log reads
back in step order whatever the device's clock did.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel
from foxglove.messages import FrameTransforms, Log, LogLevel

from ..control.controller import StepRecord
from ..control.listener import Listener, LoopEvent
from ..control.safety import SafetyEvent
from ..device import DeviceEvent
from ..kinematics import FingerChain
from . import scene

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
            "t": _DEVICE_T,
            "solver": {"type": "string", "description": "the QP backend's name"},
            "status": {"type": "string", "description": "renderer status"},
            "iterations": {"type": ["integer", "null"],
                           "description": "the solver's iterations (null: not reported)"},
            "build_time_us": {"type": "number", "description": "the QP's assembly [µs]"},
            "solve_time_us": {"type": "number", "description": "the solve [µs]"},
            "compute_time_us": {"type": "number",
                                "description": "the whole control step [µs]"},
        },
    },
    "/safety": {
        "title": "qprender.SafetyEvent",
        "type": "object",
        "properties": {"t": _DEVICE_T,
                       "host_t": {"type": ["number", "null"],
                                  "description": "host monotonic clock [s]"},
                       "fault": {"type": "string", "description": "the fault's name"},
                       "action": {"type": "string",
                                  "description": "what the safety filter did"},
                       "detail": {"type": "string", "description": "the error it came from"}},
    },
    "/device": {
        "title": "qprender.DeviceEvent",
        "type": "object",
        "properties": {"t": _DEVICE_T,
                       "what": {"type": "string", "description": "what the device did"},
                       "fault": {"type": "boolean",
                                 "description": "something went wrong (reported by run)"}},
    },
}


def fields(topic: str) -> dict[str, tuple[str, str]]:
    """Each field of a JSON channel (`SCHEMAS`) with its (description, unit): the unit is
    the description's last bracket (``"finger pose [rad]"`` → ``"rad"``), "" when it has
    none."""
    out: dict[str, tuple[str, str]] = {}
    for key, spec in SCHEMAS[topic]["properties"].items():
        text = str(spec.get("description", ""))
        unit = re.findall(r"\[([^\]]*)\]", text)
        out[key] = (text, unit[-1] if unit else "")
    return out


def control_fields() -> dict[str, tuple[str, str]]:
    """`fields()` of ``/control``."""
    return fields("/control")


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _vec(a: Any) -> list[float | None] | None:
    """A vector as JSON numbers, a non-finite entry ``None``."""
    if a is None:
        return None
    values: list[float | None] = np.asarray(a, dtype=np.float64).ravel().tolist()
    if all(map(math.isfinite, values)):  # type: ignore[arg-type]
        return values
    return [v if math.isfinite(v) else None for v in values]  # type: ignore[arg-type]


#: The most pose messages (``/tf``) per second of the device's time [Hz].
SCENE_RATE = 50.0
#: How often the drawing (``/scene``) and the fixed frames are sent again [s of device
#: time]: a viewer that connects late has them within that.
SCENE_REFRESH = 1.0


@dataclass
class _Every:
    """Due once ``period`` of device time has passed since it was last taken, or when the
    clock went back; never at a NaN time."""

    period: float
    last: float = -math.inf

    def due(self, t: float) -> bool:
        return t - self.last >= self.period or t < self.last


class RunChannels(Listener):
    """The run's channels in a foxglove-sdk `Context` of their own (so that two runs in one
    process never mix): as a controller's listener it publishes every step and event to
    whatever sinks the context has (an MCAP file: [`RunLog`][qprender.app.log.RunLog]; a
    WebSocket server: [`LiveView`][qprender.app.live.LiveView]). A channel with no sink
    costs a check.

    Args:
        chains: the device's fingers to draw (`Kinematics.chains()`); ``()``: no
            ``/tf`` or ``/scene`` messages.
        scene_rate: the most ``/tf`` messages per second of device time [Hz].
        step_rate: the most steps (``/control``, ``/solver``) per second of device time
            [Hz]; ``None`` (a log): every step. Events are always published.
    """

    def __init__(self, chains: tuple[FingerChain, ...] = (),
                 scene_rate: float = SCENE_RATE, step_rate: float | None = None) -> None:
        for name, rate in (("scene_rate", scene_rate), ("step_rate", step_rate)):
            if rate is not None and not (math.isfinite(rate) and rate > 0):
                raise ValueError(f"{name}: must be finite and > 0 Hz (got {rate!r})")
        self._steps = None if step_rate is None else _Every(1.0 / step_rate)
        self.context = foxglove.Context()
        self._json = {topic: foxglove.Channel(topic, schema=schema, context=self.context)
                      for topic, schema in SCHEMAS.items()}
        self._log = LogChannel("/log", context=self.context)
        self.chains = chains
        self._tf = FrameTransformsChannel("/tf", context=self.context)
        self._scene = SceneUpdateChannel("/scene", context=self.context)
        self._poses = _Every(1.0 / scene_rate)
        self._drawing = _Every(SCENE_REFRESH)
        self._drawn: tuple[str, ...] = ()
        self._origin = time.time_ns()  # the wall-clock date of the run's first message
        self._t0: float | None = None  # the first message's measurement time
        self._stamp = 0
        self._on_stop: list[Callable[[], None]] = []

    def stop_with(self, callback: Callable[[], None]) -> None:
        """Call ``callback`` when the listeners stop (a live view's server: after the
        device's final frame was published)."""
        self._on_stop.append(callback)

    def stop(self) -> None:
        """The listener interface: the run is over."""
        for callback in self._on_stop:
            callback()
        self._on_stop.clear()

    def _time(self, t: float) -> int:
        """The log time of a message measured at ``t`` (see the module docstring)."""
        finite = math.isfinite(t)
        if self._t0 is None and finite:
            self._t0 = t
        offset = round((t - self._t0) * 1e9) if finite and self._t0 is not None else 0
        self._stamp = max(self._stamp + 1, self._origin + offset)
        return self._stamp

    def _open(self) -> bool:
        """Whether messages are still published (`RunLog` stops after a failed write)."""
        return True

    def _published(self) -> None:
        """Called after each message (`RunLog` flushes when due and reports a failure)."""

    def _json_message(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        if self._open():
            self._json[topic].log(payload, log_time=self._time(t))
            self._published()

    def step(self, r: StepRecord) -> None:
        """Publish one control step (and its solver timing, and the scene when due); with
        a ``step_rate``, only a step that comes a step period after the last published
        (a step without a time, or whose clock went back, is published)."""
        if self._steps is not None and math.isfinite(r.t):
            if not self._steps.due(r.t):
                return
            self._steps.last = r.t
        self._json_message("/control", r.t, control_payload(r))
        p = r.proxy
        if p is not None:
            self._json_message("/solver", r.t, {
                "t": _num(r.t), "solver": p.solver, "status": p.status.value,
                "iterations": p.iterations, "build_time_us": p.build_time * 1e6,
                "solve_time_us": p.solve_time * 1e6, "compute_time_us": r.compute_time * 1e6,
            })
        if self.chains and self._poses.due(r.t):
            poses = {"finger": r.x, "target": r.x_d}
            if p is not None and p.x is not None:
                poses["proxy"] = p.x
            if all(np.all(np.isfinite(v)) for v in poses.values()) and self._open():
                self._publish_pose(r.t, poses)

    def _publish_pose(self, t: float, poses: dict[str, Any]) -> None:
        """The joints' frames; with them, the drawing and the fixed frames when they are due
        (every `SCENE_REFRESH` s, or when a pose appears)."""
        self._poses.last = t
        ns = self._time(t)
        transforms = scene.joint_transforms(self.chains, poses, ns)
        names = tuple(poses)
        if names != self._drawn or self._drawing.due(t):
            self._drawing.last, self._drawn = t, names
            transforms += scene.static_transforms(self.chains, names, ns)
            self._scene.log(scene.scene(self.chains, names, ns), log_time=ns)
        self._tf.log(FrameTransforms(transforms=transforms), log_time=ns)
        self._published()

    def event(self, e: SafetyEvent) -> None:
        """Publish one safety event (``/safety`` and ``/log``)."""
        self._json_message("/safety", e.t, {"t": _num(e.t), "host_t": _num(e.host_t),
                                            "fault": e.fault.value, "action": e.action,
                                            "detail": e.detail})
        level = LogLevel.Error if e.action.startswith("safe state") else LogLevel.Warning
        text = f"{e.fault.value}: {e.action}" + (f" ({e.detail})" if e.detail else "")
        self._log_message(e.t, level, text, "qprender.safety")

    def device_event(self, e: DeviceEvent) -> None:
        """Publish what the device did outside the steps (``/device`` and ``/log``)."""
        self._json_message("/device", e.t, {"t": _num(e.t), "what": e.what, "fault": e.fault})
        self._log_message(e.t, LogLevel.Error if e.fault else LogLevel.Info, e.what,
                          "qprender.device")

    def _log_message(self, t: float, level: LogLevel, text: str, name: str) -> None:
        if self._open():
            ns = self._time(t)
            self._log.log(Log(timestamp=scene.timestamp(ns), level=level, message=text,
                              name=name), log_time=ns)
            self._published()

    def on_step(self, record: StepRecord) -> None:
        """The listener interface: `step()`."""
        self.step(record)

    def on_event(self, event: LoopEvent) -> None:
        """The listener interface: `event()` or `device_event()`."""
        if isinstance(event, SafetyEvent):
            self.event(event)
        else:
            self.device_event(event)


def control_payload(r: StepRecord) -> dict[str, Any]:
    """A step's ``/control`` message."""
    p = r.proxy
    return {
        "t": _num(r.t), "x": _vec(r.x), "x_d": _vec(r.x_d),
        "x_star": _vec(None if p is None else p.x),
        "gamma_d": _vec(None if p is None else p.gamma_d),
        "z": _vec(None if p is None else p.z),
        "gamma_r": _vec(None if p is None else p.gamma_r),
        "gamma_star": _vec(None if p is None else p.gamma_star),
        "tau_a_star": _vec(None if p is None else p.tau_a),
        "tau_a_sensed": _vec(r.tau_sensed), "q_a": _vec(r.q_a), "force": _vec(r.force),
        "command": _vec(r.command.value), "enable": bool(r.command.enable),
        "status": None if p is None else p.status.value, "mode": r.mode.value,
        "faults": sorted(f.value for f in r.faults), "detail": r.detail,
        "host_t": _num(r.host_t),
    }

