"""Paths and device descriptions the tests share (one place to derive them)."""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from qprender.control import Controller, ForceLoop, SafetyFilter, StepRecord
from qprender.control.controller import delivered_works
from qprender.device import Command, CommandMode, Device
from qprender.render import Renderer
from qprender.scenarios import Scenario

#: the repository's root
ROOT = Path(__file__).resolve().parents[1]
#: the shipped device folders
DEVICES = ROOT / "devices"
#: the surrogate index finger: its description, configurations and CAN database
FINGER_DIR = DEVICES / "index_finger"
FINGER_FILE = FINGER_DIR / "device.yaml"
FINGER_CONFIGS = FINGER_DIR / "configs"
FINGER_DBC = FINGER_DIR / "can.dbc"
#: the five-finger hand
HAND_DIR = DEVICES / "hand"
HAND_FILE = HAND_DIR / "device.yaml"
HAND_CONFIGS = HAND_DIR / "configs"
#: the shipped devices' names
DEVICE_NAMES = ("index_finger", "hand")
#: every shipped run file (the study configs: tests/test_study.py; the two-process bench's:
#: tests/test_hil_bench.py)
RUN_CONFIGS = sorted(p for d in DEVICE_NAMES for p in (DEVICES / d / "configs").glob("*.yaml")
                     if "study" not in p.stem and "bench" not in p.stem)
#: the shipped ForceSpace grasp's run file, as text (the base of every edited config)
GOOD = (FINGER_CONFIGS / "grasp-force-space.yaml").read_text()
#: A study of four short grasp trials (two subjects, ForceSpace and OperationalSpace-RLS),
#: its device to be filled in (``.format(device=...)``).
TINY_GRASP_STUDY = """device: {device}
seed: 0
subjects: 2
grasp:
  conditions: [force_space, operational_space_rls]
  closing_time: 0.3
  duration: 0.4
cycle: null
tracking: null
sweep: null
"""


def write_run(tmp_path: Path, text: str) -> Path:
    """``text`` as ``run.yaml`` in ``tmp_path``, beside a copy of the finger's device.yaml
    (its ``../device.yaml`` made ``device.yaml``)."""
    (tmp_path / "device.yaml").write_text(FINGER_FILE.read_text())
    p = tmp_path / "run.yaml"
    p.write_text(text.replace("../device.yaml", "device.yaml"), encoding="utf-8")
    return p


def line_of(text: str, needle: str) -> int:
    """The 1-based number of the first line of ``text`` holding ``needle``."""
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


def grasp_controller(stack: ExitStack) -> Controller:
    """The controller of the shipped ForceSpace grasp, on its simulator (closed with
    ``stack``), built as ``qprender run`` builds it."""
    from qprender.app.assembly import build_controller, build_device
    from qprender.app.config import load_config

    run = load_config(FINGER_CONFIGS / "grasp-force-space.yaml")
    device, sim = build_device(run, 0, stack)
    return build_controller(run, device, sim)


def run(device: Device, renderer: Renderer, scenario: Scenario, steps: int, dt: float,
        force_loop: ForceLoop | None = None, safety: SafetyFilter | None = None,
        estimator: Any = None) -> list[StepRecord]:
    """``steps`` control steps on a simulated clock (as fast as the machine goes), every
    step's record kept."""
    records: list[StepRecord] = []
    controller = Controller(device, renderer, scenario, dt, safety, force_loop, estimator,
                            records)
    controller.start()
    for _ in range(steps):
        controller.step()
    return records


def command(mode: CommandMode | str, value: ArrayLike, enable: bool = True) -> Command:
    """A command from a mode's name and a list of values."""
    return Command(CommandMode(mode), np.asarray(value, dtype=np.float64).reshape(-1), enable)


def delivered_energy(records: Sequence[StepRecord]) -> float:
    """The actuators' work on the finger over a run [J]: the sum of ``delivered_works``."""
    return float(delivered_works(records).sum())


def _strict_json(text: str) -> object:
    """JSON as the standard has it: NaN and Infinity are not JSON."""
    import json

    def refuse(name: str) -> object:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


def log_messages(path: Path) -> tuple[dict[str, int], dict[str, list[object]], list[str]]:
    """Every message of an MCAP log checked against the schema the log stores for its
    channel: a JSON channel's messages validated as strict JSON (jsonschema, draft
    2020-12), a protobuf channel's decoded (mcap-protobuf-support). Returns the messages
    per topic, the decoded protobuf messages per topic, and every failure (topic and
    reason)."""
    import jsonschema
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    counts: dict[str, int] = {}
    decoded: dict[str, list[object]] = {}
    failures: list[str] = []
    factory = DecoderFactory()
    validators: dict[int, Any] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if schema is None:
                failures.append(f"{topic}: no schema")
            elif schema.encoding == "protobuf":
                decode = factory.decoder_for(channel.message_encoding, schema)
                try:
                    decoded.setdefault(topic, []).append(decode(message.data))  # type: ignore[misc]
                except Exception as exc:  # a message its own schema cannot read
                    failures.append(f"{topic}: {exc}")
            elif schema.encoding == "jsonschema":
                if schema.id not in validators:
                    validators[schema.id] = jsonschema.Draft202012Validator(
                        _strict_json(schema.data.decode()))
                try:
                    payload = _strict_json(message.data.decode())
                except ValueError as exc:
                    failures.append(f"{topic}: {exc}")
                    continue
                failures += [f"{topic}: {e.message}"
                             for e in validators[schema.id].iter_errors(payload)]
            else:
                failures.append(f"{topic}: schema encoding {schema.encoding}")
    return counts, decoded, failures
