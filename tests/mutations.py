"""Mutation check of the safety mechanisms: each one removed in a copy of the package, the
tests that guard it run against the copy, and each must go red.

Run on demand (it takes a few minutes; not part of every CI run)::

    python tests/mutations.py            # every mutation
    python tests/mutations.py hold ramp  # some of them

Each mutation is a source edit (an exact text, found exactly once, replaced); the copy is
put first on ``PYTHONPATH`` so that the edited package is the one imported. A mutation whose
tests stay green is a mechanism no test protects: the script lists it and exits 1.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # run as a script: no package imports


@dataclass(frozen=True)
class Mutation:
    """Remove one mechanism: replace ``old`` by ``new`` in ``file``; ``tests`` must fail."""

    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]


MUTATIONS = (
    Mutation("force-clip", "qprender/control/safety.py",
             "        target = np.clip(force, -lim.max_force, lim.max_force) * ramp\n"
             "        step = lim.max_slew * self.dt\n"
             "        out = np.clip(target, self._last - step, self._last + step)\n"
             "        out = np.clip(out, -lim.max_force, lim.max_force)\n",
             "        target = force * ramp\n"
             "        step = lim.max_slew * self.dt\n"
             "        out = np.clip(target, self._last - step, self._last + step)\n",
             ("tests/test_safety.py::test_engage_ramp_and_slew_limit",)),
    Mutation("slew", "qprender/control/safety.py",
             "        out = np.clip(target, self._last - step, self._last + step)",
             "        out = target", ("tests/test_safety.py::test_the_slew_limit_binds",)),
    Mutation("ramp", "qprender/control/safety.py",
             "        target = np.clip(force, -lim.max_force, lim.max_force) * ramp",
             "        target = np.clip(force, -lim.max_force, lim.max_force)",
             ("tests/test_safety.py",)),
    Mutation("ramp-from-arming", "qprender/control/safety.py",
             "        self._armed_periods = 0\n", "",
             ("tests/test_safety.py::test_rearm_ramps_again_from_zero_on_a_late_clock",)),
    Mutation("hold-limit", "qprender/control/safety.py",
             "            if self._held > lim.hold_periods:",
             "            if False:", ("tests/test_safety.py", "tests/test_controller.py")),
    Mutation("hold-decay", "qprender/control/safety.py",
             "            self._last = self._last * (1.0 - 1.0 / (lim.hold_periods + 2 - "
             "self._held))\n", "",
             ("tests/test_safety.py::test_hold_decays_to_zero_then_safe_latched_until_rearm",)),
    Mutation("fault-window", "qprender/control/safety.py",
             "        if self._faults.push(1 if hold else 0) > lim.max_window_faults:",
             "        if False:",
             ("tests/test_safety.py::test_an_intermittent_fault_reaches_the_safe_state",)),
    Mutation("miss-window", "qprender/control/safety.py",
             " or in_window > lim.max_window_misses", "",
             ("tests/test_safety.py::test_overload_trips_on_the_window_of_deadline_misses",)),
    Mutation("consecutive-misses", "qprender/control/safety.py",
             "self._consecutive >= lim.max_deadline_misses or ", "",
             ("tests/test_safety.py::test_realtime_runner_skips_after_a_stall_instead_of_"
              "bursting",)),
    Mutation("safe-latch", "qprender/control/safety.py",
             "        if self.mode is SafetyMode.SAFE:\n"
             "            return FilterOutput(np.zeros(self.m), False, SafetyMode.SAFE, faults)\n",
             "",
             ("tests/test_safety.py::test_hold_decays_to_zero_then_safe_latched_until_rearm",)),
    Mutation("non-finite-measurement", "qprender/device.py",
             "and np.isfinite(self.pad_forces).all())", ")",
             ("tests/test_safety.py",)),
    Mutation("device-fault-bit", "qprender/control/controller.py",
             "        if status & DeviceStatus.FAULT:\n"
             "            faults.add(Fault.DEVICE_FAULT)\n",
             "", ("tests/test_controller.py",)),
    Mutation("disabled-bit", "qprender/control/controller.py",
             "        if status & DeviceStatus.DISABLED and self._enabled_streak > DISABLED_GRACE:",
             "        if False:", ("tests/test_controller.py",)),
    Mutation("stale-age", "qprender/control/controller.py",
             "        if age + late > limits.stale_after:",
             "        if False:",
             ("tests/test_controller.py::test_an_overrunning_step_drops_its_command",)),
    Mutation("step-errors", "qprender/control/controller.py",
             "            except Exception as exc:  # nothing escapes the step",
             "            except ArithmeticError as exc:  # nothing escapes the step",
             ("tests/test_controller.py",)),
    Mutation("can-state-timeout", "qprender/can/device.py",
             "        if stale:\n            status |= DeviceStatus.STALE", "        if False:\n"
             "            pass", ("tests/test_can_device.py::test_emulator_silence_makes_the_"
                                 "host_go_safe",)),
    Mutation("can-status-bits", "qprender/can/device.py",
             "            status |= DeviceStatus(bits & _STATUS_BITS)", "            pass",
             ("tests/test_can_device.py",)),
    Mutation("final-frame", "qprender/can/device.py",
             '                    self._send("COMMAND", self._command_values(0.0, 0.0, '
             'FrameMode.DISABLED,\n'
             '                                                               False), i + 1,\n'
             '                               timeout=FINAL_FRAME_TIMEOUT)\n',
             "                    pass\n", ("tests/test_can_device.py",)),
    Mutation("codec-clamp", "qprender/can/codec.py",
             "            if v < lo or v > hi:\n                v = lo if v < lo else hi\n",
             "            if v < lo or v > hi:\n                pass\n",
             ("tests/test_can_protocol.py",)),
    Mutation("firmware-watchdog", "qprender/can/emulator.py",
             "        if now - silent_since > self.heartbeat_timeout:", "        if False:",
             ("tests/test_can_device.py",)),
    Mutation("guard-rows", "qprender/guard.py",
             '    if not ineq <= 1.0:\n', '    if False:\n', ("tests/test_guard.py",)),
    Mutation("guard-command", "qprender/guard.py",
             "    if not cmd <= 1.0:\n", "    if False:\n", ("tests/test_guard.py",)),
    Mutation("rating", "qprender/app/config.py",
             "    if spec.safety.max_force_N > rating:", "    if False:",
             ("tests/test_config.py::test_limits_are_checked_against_the_device_and_"
              "bounded",)),
    Mutation("signal-shield", "qprender/control/signals.py",
             "        if self._shielded:\n", "        if False:\n",
             ("tests/test_signals.py",)),
)


def run(mutation: Mutation, workdir: Path) -> bool:
    """True when the mutation is caught (its tests fail)."""
    copy = workdir / mutation.name
    for part in ("qprender", "tests", "devices", "benchmarks"):
        shutil.copytree(ROOT / part, copy / part,
                        ignore=shutil.ignore_patterns("__pycache__", ".hypothesis"))
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    target = copy / mutation.file
    text = target.read_text(encoding="utf-8")
    if text.count(mutation.old) != 1:
        raise SystemExit(f"{mutation.name}: the text to mutate is not found exactly once in "
                         f"{mutation.file}; update tests/mutations.py")
    target.write_text(text.replace(mutation.old, mutation.new), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(copy)}
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p",
                             "no:cacheprovider", *mutation.tests], cwd=copy, env=env,
                            capture_output=True, text=True)
    return result.returncode != 0


def main(names: list[str]) -> int:
    unknown = sorted(set(names) - {m.name for m in MUTATIONS})
    if unknown:
        print(f"unknown mutation(s) {', '.join(unknown)}; known: "
              f"{', '.join(m.name for m in MUTATIONS)}", file=sys.stderr)
        return 2
    chosen = [m for m in MUTATIONS if not names or m.name in names]
    survivors = []
    with tempfile.TemporaryDirectory(prefix="qprender-mutations-") as tmp:
        for mutation in chosen:
            caught = run(mutation, Path(tmp))
            print(f"{'caught  ' if caught else 'SURVIVED'} {mutation.name}", flush=True)
            if not caught:
                survivors.append(mutation.name)
    if survivors:
        print(f"{len(survivors)} of {len(chosen)} mutations survived: "
              f"{', '.join(survivors)}")
        return 1
    print(f"all {len(chosen)} mutations caught")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
