"""Registries and plugins: the example plugin (examples/plugin) seen through entry points,
usable by name from YAML, `qprender validate`, `run` and `info`; its strategy's closed form
against every solver; and the registry's errors."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

import qprender as qr
from qprender.app.assembly import build_device
from qprender.app.config import load_config, run_config_model
from qprender.app.schemas import CONSTRAINTS, DEVICES, ESTIMATORS, SCENARIOS, STRATEGIES
from qprender.registry import PluginError, Registry
from qprender.solvers import available_solvers

from .generators import make_case
from .helpers import ROOT, command

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

PLUGIN = ROOT / "examples" / "plugin"
CONFIG = PLUGIN / "hold-weighted.yaml"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example plugin as an installed distribution on a path of its own: its package
    and a dist-info whose entry_points.txt is written from the plugin's pyproject.toml (what
    pip would install, without a build)."""
    site = tmp_path_factory.mktemp("site")
    shutil.copytree(PLUGIN / "src" / "qprender_plugin_example",
                    site / "qprender_plugin_example")
    project = tomllib.loads((PLUGIN / "pyproject.toml").read_text())["project"]
    info = site / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {project['name']}\n"
                                   f"Version: {project['version']}\n")
    lines = []
    for group, entries in project["entry-points"].items():
        lines.append(f"[{group}]")
        lines += [f"{name} = {target}" for name, target in entries.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return site


@pytest.fixture
def installed(site: Path) -> Iterator[Path]:
    """The plugin visible to this process (sys.path), the registries re-read; afterwards
    the plugin is off the path *before* they are re-read again (a test's own monkeypatch
    is undone only after this teardown: the registries then still saw the plugin, and a
    later test of the built-ins found it)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(str(site))
        for registry in (STRATEGIES, SCENARIOS, DEVICES):
            registry.refresh()
        yield site
    for registry in (STRATEGIES, SCENARIOS, DEVICES):
        registry.refresh()
    run_config_model()  # back to the built-ins for the other tests


def _cli(site: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(site), *filter(None, [os.environ.get("PYTHONPATH")])]), "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "qprender", *args], capture_output=True,
                          text=True, env=env, cwd=ROOT, timeout=120)


def test_info_lists_the_plugin_components_with_their_origin(site: Path) -> None:
    out = _cli(site, "info")
    assert out.returncode == 0, out.stderr
    text = " ".join(out.stdout.split())
    assert "weighted_force_space (qprender-plugin-example)" in text
    assert "hold_pose (qprender-plugin-example)" in text
    assert "delayed_sim (qprender-plugin-example)" in text


def test_validate_and_run_a_config_that_names_all_three(site: Path, tmp_path: Path) -> None:
    out = _cli(site, "validate", str(CONFIG))
    assert out.returncode == 0, out.stderr
    assert "weighted_force_space" in out.stdout and "hold_pose" in out.stdout
    out = _cli(site, "run", str(CONFIG), "--log", str(tmp_path / "run.mcap"))
    assert out.returncode == 0, out.stderr + out.stdout
    from qprender.app.log import read_log

    assert read_log(tmp_path / "run.mcap").steps == 1000  # 1 s at 1 kHz


def test_without_the_plugin_the_config_is_refused_naming_the_known_components() -> None:
    with pytest.raises(qr.ConfigFileError) as error:
        load_config(CONFIG)
    message = str(error.value)
    assert "device.kind: must be one of 'sim', 'can' (got 'delayed_sim')" in message
    assert "strategy.name: must be one of 'force_space'" in message
    assert "scenario.name: must be one of 'free_motion'" in message


def test_the_plugin_config_builds_its_objects(installed: Path) -> None:
    run = load_config(CONFIG)
    assert type(run.strategy).__name__ == "WeightedForceSpace"
    assert type(run.scenario).__name__ == "HoldPose"
    np.testing.assert_allclose(run.scenario.pose, np.radians([25.0, 30.0]))


def test_the_plugin_device_opens_from_yaml_and_delays_its_measurements(
        installed: Path) -> None:
    """``device.kind: delayed_sim`` opens the plugin's simulator through its schema: a
    measurement reaches the controller two periods after the sensors took it."""
    run = load_config(CONFIG)
    with ExitStack() as stack:
        device, sim = build_device(run, 0, stack)
        assert type(device).__name__ == "DelayedSimulator" and sim is device
        times = []
        for _ in range(5):
            times.append(device.read().t)
            device.write(command("force", [0.0]))
    np.testing.assert_allclose(times, [0.0, 0.0, 0.0, run.dt, 2 * run.dt], atol=1e-12)
    assert device.closed  # the stack closed it


def test_a_plugin_scenario_pose_is_checked_against_the_joint_range(installed: Path,
                                                                    tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    text = CONFIG.read_text().replace("pose_deg: [25.0, 30.0]", "pose_deg: [300.0, 30.0]")
    bad.write_text(text.replace("../../devices", str(ROOT / "devices")))
    with pytest.raises(qr.ConfigFileError, match=r"scenario.pose_deg: 300° on joint 0"):
        load_config(bad)


def test_the_plugin_strategy_closed_form_equals_every_solver(installed: Path,
                                                             qp_solver: str) -> None:
    """The plugin's weighted projection against each QP solver on random states (the rule
    for every strategy, plugins included): commands within 1e-6 relative."""
    from qprender_plugin_example import WeightedForceSpace

    for seed in range(20):
        case = make_case(seed, 3, 1)
        strategy = WeightedForceSpace(case.k, [1.0, 4.0, 0.5])
        exact = qr.render(case.state, case.x_d, strategy, solver="closed-form")
        got = qr.render(case.state, case.x_d, strategy, solver=qp_solver)
        assert got.status is qr.Status.OK, got.message
        scale = max(float(np.abs(exact.tau_a).max()), 1e-9)
        np.testing.assert_allclose(got.tau_a, exact.tau_a, atol=1e-6 * scale, rtol=0)
        problem = qr.Renderer(strategy).build(case.state, case.x_d)
        assert np.abs(case.state.J_p.T @ exact.z).max() <= 1e-9 * max(
            float(np.abs(exact.z).max()), 1.0)
        assert problem.qp.d == case.n


PLUGIN_STUDY = """device: {device}
seed: 0
subjects: 2
conditions:
  weighted:
    strategy: {{name: weighted_force_space, weights: [1.0, 4.0]}}
  rate_limited:
    strategy: {{name: force_space}}
    constraints:
      - {{name: actuator_rate_limit, max_step: 0.05}}
grasp:
  conditions: [force_space, weighted, rate_limited]
  closing_time: 0.3
  duration: 0.4
cycle: null
tracking: null
sweep: null
"""


def test_a_plugin_condition_runs_on_the_trial_engine_beside_a_batch(
        installed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The batch engine with a plugin's strategy and a constraint it does not batch (a
    rate limit) in the study: those trials run one at a time on the trial engine (the
    generic path), the built-in condition's in a batch, and every metric equals the trial
    engine's run of the whole study."""
    from qprender.app.study import load_study, run_tasks, tasks
    from qprender.app.study import runner as study_runner

    path = tmp_path / "plugin-study.yaml"
    path.write_text(PLUGIN_STUDY.format(device=ROOT / "devices" / "index_finger" /
                                        "device.yaml"), encoding="utf-8")
    study = load_study(path)
    alone: list[str] = []
    real = study_runner.run_task

    def spy(study_, task, centers):  # type: ignore[no-untyped-def]
        alone.append(task.condition)
        return real(study_, task, centers)

    monkeypatch.setattr(study_runner, "run_task", spy)
    batched = run_tasks(study, tasks(study), engine="batch")
    assert sorted(alone) == ["rate_limited", "rate_limited", "weighted", "weighted"]
    one_by_one = run_tasks(study, tasks(study), engine="trial")
    for a, b in zip(batched, one_by_one, strict=True):
        assert a.task == b.task
        for key, value in b.metrics.items():
            assert np.isclose(a.metrics[key], value, rtol=1e-9, atol=1e-12,
                              equal_nan=True), (a.task, key)


def test_register_adds_a_component_in_process_and_refuses_a_built_in() -> None:
    registry = Registry("strategy", "qprender.test.none", {"force_space": "x:y"})
    registry.register("mine", "qprender.app.schemas.strategies:NaiveSchema")
    assert registry.names() == ["force_space", "mine"]
    assert registry.entry("mine").origin == "register()"
    with pytest.raises(qr.ConfigurationError, match="built-in"):
        registry.register("force_space", "a.b:C")
    with pytest.raises(qr.ConfigurationError, match=r"package\.module:Attribute"):
        registry.register("other", "no_colon")
    registry.unregister("mine")
    assert registry.names() == ["force_space"]


def test_unknown_names_and_broken_targets_are_clear_errors() -> None:
    registry = Registry("scenario", "qprender.test.none",
                        {"gone": "qprender.no_such_module:X", "typo": "qprender.app.config:Nope"},
                        field="scenario.name")
    with pytest.raises(qr.ConfigurationError, match="unknown scenario 'warp'; known: gone, typo"):
        registry.load("warp")
    with pytest.raises(PluginError, match="scenario 'gone' from qprender cannot be imported"):
        registry.load("gone")
    with pytest.raises(PluginError, match="has no 'Nope'"):
        registry.load("typo")


def test_a_schema_that_is_not_a_schema_or_misnames_itself_is_refused() -> None:
    STRATEGIES.register("not_a_schema", "qprender.strategies:ForceSpace")
    try:
        with pytest.raises(PluginError,
                           match=r"must be a subclass of qprender\.app\.config\.StrategySchema"):
            run_config_model()
    finally:
        STRATEGIES.unregister("not_a_schema")
    STRATEGIES.register("misnamed", "qprender.app.schemas.strategies:NaiveSchema")
    try:
        with pytest.raises(PluginError, match=r"NaiveSchema.name must be Literal\['misnamed'\]"):
            run_config_model()
    finally:
        STRATEGIES.unregister("misnamed")
    run_config_model()


def test_every_built_in_loads() -> None:
    for registry in (STRATEGIES, CONSTRAINTS, SCENARIOS, ESTIMATORS, DEVICES):
        assert registry.load_all()


def test_a_device_kind_that_cannot_be_imported_is_named(tmp_path: Path) -> None:
    DEVICES.register("broken", "qprender_no_such_backend:DeviceConfig")
    bad = tmp_path / "bad.yaml"
    bad.write_text((ROOT / "devices" / "index_finger" / "configs" / "grasp-force-space.yaml")
                   .read_text().replace("kind: sim", "kind: broken")
                   .replace("../device.yaml", str(ROOT / "devices" / "index_finger" /
                                                  "device.yaml")))
    try:
        with pytest.raises(qr.ConfigFileError, match=r"bad\.yaml: device\.kind: device "
                                                     r"'broken' from register\(\) cannot be "
                                                     r"imported"):
            load_config(bad)
    finally:
        DEVICES.unregister("broken")
        run_config_model()


def test_a_device_kind_is_a_device_schema() -> None:
    DEVICES.register("a_class", "qprender.sim:Simulator")
    try:
        with pytest.raises(PluginError, match=r"subclass of qprender\.app\.config\."
                                              r"DeviceSchema"):
            run_config_model()
    finally:
        DEVICES.unregister("a_class")
        run_config_model()


def test_an_estimator_blend_reaches_the_regularizer(tmp_path: Path) -> None:
    """``limits.blend`` pulls the estimate toward the strategy's K_i (it used to be
    accepted and dropped)."""
    source = ROOT / "devices" / "index_finger" / "configs" / "grasp-operational-space.yaml"
    text = source.read_text().replace("../device.yaml", str(ROOT / "devices" / "index_finger"
                                                            / "device.yaml"))
    text = text.replace("    kind: fixed\n    matrix: [[0.04, 0.0], [0.0, 0.04]]\n",
                        "    kind: rls\n    initial: [[0.04, 0.0], [0.0, 0.04]]\n"
                        "    limits: {blend: 0.25}\n")
    path = tmp_path / "blend.yaml"
    path.write_text(text)
    run = load_config(path)
    limits = run.strategy.estimator.regularizer.limits  # type: ignore[attr-defined]
    assert limits.blend == 0.25
    np.testing.assert_array_equal(limits.target, np.diag([0.5, 0.5]))


def test_a_solver_backend_plugin_is_available_by_name_and_still_guarded() -> None:
    """The native backends are a registry like the others (group ``qprender.solvers``): a
    registered backend is listed and used by name; its answers go through the guard like
    any solver's; without ``bounded = True`` it is kept out of the device loop."""
    from qprender.solvers import loop_solvers, make_backend
    from qprender.solvers.base import SolverResult
    from qprender.solvers.registry import NATIVE

    NATIVE.register("exact", "qprender.solvers.closed_form:ClosedFormBackend")
    NATIVE.register("liar", "tests.test_registry:LyingBackend")
    NATIVE.register("absent", "qprender_no_such_solver:Backend")
    try:
        assert {"exact", "liar"} <= set(available_solvers())
        assert "absent" not in available_solvers()
        assert "exact" in loop_solvers() and "liar" not in loop_solvers()
        case = make_case(5, 4, 1)
        strategy = qr.ForceSpace(case.k)
        exact = qr.render(case.state, case.x_d, strategy, solver="exact")
        assert exact.status is qr.Status.OK
        lied = qr.render(case.state, case.x_d, strategy, solver="liar")
        assert lied.status is qr.Status.FALLBACK  # "solved" is never trusted
        np.testing.assert_allclose(lied.tau_a, exact.tau_a, rtol=1e-9)
        assert LyingBackend.calls and isinstance(LyingBackend.calls[0], SolverResult)
        with pytest.raises(qr.SolverNotFound, match="No module named 'qprender_no_such"):
            make_backend("absent")
    finally:
        for name in ("exact", "liar", "absent"):
            NATIVE.unregister(name)
    assert "exact" not in available_solvers()


class LyingBackend:
    """A backend that claims success with an answer far from the optimum."""

    calls: ClassVar[list[object]] = []

    def solve(self, problem: object) -> object:
        from qprender.solvers.base import SolverResult

        result = SolverResult(np.full(4, 1e3), True, 1, "solved")
        LyingBackend.calls.append(result)
        return result

    def reset(self) -> None:
        pass
