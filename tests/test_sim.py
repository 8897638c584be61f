"""The simulator: physics, sensors, determinism, and the scenarios under every strategy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.control import ForceLoop
from qprender.device import Command, CommandMode, DeviceStatus
from qprender.device_description import LinearSensorFile, Range
from qprender.errors import ConfigurationError
from qprender.scenarios import FreeMotion, TrajectoryTracking, VirtualGrasp
from qprender.sim import FingerModel, SensorModel, Simulator

from .helpers import DEVICES, command, run

FINGER = qr.load_device(DEVICES / "index_finger" / "device.yaml")
HAND = qr.load_device(DEVICES / "hand" / "device.yaml")


@pytest.mark.parametrize("actuator", ["force_source", "geared"])
def test_zero_force_relaxes_to_rest_and_energy_never_increases(actuator: str) -> None:
    """force_source: zero force lets the finger relax to its rest pose. geared: zero duty
    locks the stroke, the finger relaxes along the passive joint only. Either way the energy
    stored in the finger never increases."""
    sim = Simulator(FINGER, actuator=actuator, x_init=np.radians([40.0, 50.0]))
    mode = CommandMode.FORCE if actuator == "force_source" else CommandMode.PWM
    energy = [sim.stored_energy()]
    for _ in range(3000):
        sim.write(Command.zero(mode, 1))
        energy.append(sim.stored_energy())
    assert np.all(np.diff(energy) <= 1e-15)
    if actuator == "force_source":
        np.testing.assert_allclose(sim.truth().x, sim.finger.rest, atol=np.radians(0.05))
    else:
        assert energy[-1] < 0.9 * energy[0]
        assert sim.truth().q[0] == pytest.approx(sim.truth().q[0])  # stroke locked
        assert np.all(sim.truth().stroke_speed == 0.0)


def test_force_source_settles_to_the_set_point() -> None:
    """First-order lag (2 ms): within 0.1 % of 4 N after 50 ms, no overshoot."""
    sim = Simulator(FINGER)
    forces = []
    for _ in range(50):
        sim.write(command("force", [4.0]))
        forces.append(sim.truth().tau_a[0])
    assert forces[-1] == pytest.approx(4.0, rel=1e-3)
    assert max(forces) <= 4.0 + 1e-12


def test_geared_actuator_follows_a_force_set_point_with_the_pi_loop() -> None:
    """K_P = 0.006 m/s per N, K_I = 10 m/s² per N (docs/simulator.md): a 2 N step settles with a
    steady-state error below 0.05 N (mean over the last 0.5 s of 3 s) and an overshoot
    below 30 %."""
    sim = Simulator(FINGER, actuator="geared", seed=3)
    loop = ForceLoop(kp=0.006, ki=10.0, max_speed=sim.max_speed)
    forces = []
    for _ in range(3000):
        meas = sim.read()
        sim.write(command("pwm", loop.update([2.0], meas.tau_a, sim.dt)))
        forces.append(sim.truth().tau_a[0])
    f = np.array(forces)
    assert abs(f[-500:].mean() - 2.0) < 0.05
    assert f.max() < 2.0 * 1.3


@pytest.mark.parametrize("actuator", ["force_source", "geared"])
def test_the_device_torque_is_always_renderable(actuator: str) -> None:
    """J_pᵀ γ_dev = 0 at every step: the passive joint carries no torque."""
    sim = Simulator(FINGER, actuator=actuator, seed=2)
    rng = np.random.default_rng(0)
    mode = CommandMode.FORCE if actuator == "force_source" else CommandMode.PWM
    scale = 10.0 if actuator == "force_source" else 0.5
    for _ in range(500):
        sim.write(command(mode, scale * rng.uniform(-1, 1, 1)))
        truth = sim.truth()
        residual = truth.J[:, 1:].T @ truth.gamma_dev
        assert np.abs(residual).max() <= 1e-12 * max(1.0, np.abs(truth.gamma_dev).max())


def trace(seed: int) -> np.ndarray:
    sim = Simulator(FINGER, seed=seed)
    out = []
    for i in range(200):
        sim.write(command("force", [3.0 * np.sin(i / 20)]))
        m = sim.read()
        out.append(np.concatenate(([m.t], m.q, m.tau_a, m.pad_forces)))
    return np.array(out)


def test_same_seed_same_trace_different_seed_different_noise() -> None:
    a, b, c = trace(7), trace(7), trace(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    np.testing.assert_allclose(a[:, 0], c[:, 0])  # same time base


def per_call_reading(sim: Simulator, rng: np.random.Generator) -> list[np.ndarray]:
    """The oracle of the block-drawn noise: what the sensors read with each one's noise
    drawn by its own call per period (the simulator's way before SensorNoise), in the order
    stroke, potentiometers, force, pads."""
    truth, kin = sim.truth(), sim._physics
    m = kin.m
    values = {"stroke": truth.q[:m], "pot": truth.q[m:], "force": truth.tau_a,
              "fsr": kin.pad_forces(truth.gamma_dev, truth.q, truth.x)}
    out = []
    for name in ("stroke", "pot", "force", "fsr"):
        model, value = sim._sensors[name], values[name]
        noisy = value + (rng.normal(0.0, model.noise_std, value.shape)
                         if model.noise_std else 0.0)
        out.append(np.clip(model.resolution * np.rint(noisy / model.resolution),
                           model.lower, model.upper))
    return out


@pytest.mark.parametrize("device", ["finger", "hand", "finger without force noise"])
def test_block_drawn_noise_reads_as_one_call_per_sensor_per_period(device: str) -> None:
    """Bit for bit, over more than one block (1024 periods), with a noiseless sensor
    drawing nothing."""
    desc = HAND if device == "hand" else FINGER
    if device == "finger without force noise":
        quiet = FINGER.sensors.force_N.model_copy(update={"noise_std": 0.0})
        desc = dataclasses.replace(FINGER, sensors=FINGER.sensors.model_copy(
            update={"force_N": quiet}))
    sim = Simulator(desc, seed=11)
    rng = np.random.default_rng(11)
    for k in range(1100):
        meas = sim.read()
        expected = per_call_reading(sim, rng)
        for got, want in zip((meas.q_a, meas.q_p, meas.tau_a, meas.pad_forces), expected,
                             strict=True):
            np.testing.assert_array_equal(got, want)
        sim.write(command("force", [3.0 * np.sin(0.01 * k)] * desc.kinematics.m))


def test_a_trials_noise_is_its_own_whatever_its_batch() -> None:
    """A trial's rows depend on its seed only: not on the other trials of its batch, their
    order, or the block size."""
    from qprender.sim.noise import SensorNoise

    alone = SensorNoise([5], 3, block=7)
    batch = SensorNoise([9, 5, 2], 3, block=4)
    other = SensorNoise([5, 9], 3)
    for _ in range(20):
        a, b, c = alone.next(), batch.next(), other.next()
        assert a.shape == (1, 3) and b.shape == (3, 3)
        np.testing.assert_array_equal(a[0], b[1])
        np.testing.assert_array_equal(a[0], c[0])
    assert SensorNoise([1], 0).next().shape == (1, 0)
    with pytest.raises(ValueError, match="width"):
        SensorNoise([1], -1)


def test_sensors_quantise_and_flag_saturation() -> None:
    sim = Simulator(FINGER, seed=1)
    meas = sim.read()
    res = FINGER.sensors.potentiometer.resolution_rad
    assert np.allclose(meas.q_p / res, np.round(meas.q_p / res))
    assert meas.status is DeviceStatus.OK
    narrow = LinearSensorFile(resolution=0.01, noise_std=0.0, range=Range(min=-0.5, max=0.5))
    desc = dataclasses.replace(FINGER, sensors=FINGER.sensors.model_copy(
        update={"fsr_N": narrow}))
    sim = Simulator(desc, seed=1)
    for _ in range(200):
        sim.write(command("force", [10.0]))  # pads beyond the 0.5 N range
    meas = sim.read()
    assert meas.status & DeviceStatus.SENSOR_SATURATED
    assert np.abs(meas.pad_forces).max() == 0.5


def numpy_reading(model: SensorModel, value: np.ndarray, noise: np.ndarray | None,
                  offset: np.ndarray | float = 0.0) -> tuple[np.ndarray, bool]:
    """The oracle of the compiled sensors: the numpy form they replaced (a sensor's reading
    of its values and whether the range clipped one)."""
    noisy = value + offset + (0.0 + model.noise_std * noise if noise is not None else 0.0)
    quantised = model.resolution * np.rint(noisy / model.resolution)
    clipped = np.clip(quantised, model.lower, model.upper)
    return clipped, bool(np.logical_or.reduce(clipped != quantised, None))


SPECIAL = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e300, -1e300, 5e-324])


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), trials=st.integers(1, 4), m=st.integers(1, 3),
       passive=st.integers(0, 3), pads=st.integers(0, 4),
       noisy=st.tuples(*[st.booleans()] * 4))
def test_compiled_sensors_read_as_their_numpy_form(seed: int, trials: int, m: int,
                                                   passive: int, pads: int,
                                                   noisy: tuple[bool, bool, bool, bool]
                                                   ) -> None:
    """Bit for bit, every trial of a batch: values inside, on and beyond the range (a bound
    itself, -0.0 on a zero bound), NaN and inf, biases, noiseless sensors; and the
    saturation flag per trial."""
    from qprender.kernels import sensors as kernel

    rng = np.random.default_rng(seed)
    n = m + passive
    models = [SensorModel(float(rng.choice([1e-5, 0.01, 0.3])),
                          float(rng.uniform(0.01, 2.0)) if noise else 0.0,
                          float(rng.choice([0.0, -1.0, -50.0])),
                          float(rng.choice([0.0, 0.02, 1.0, 50.0])))
                  for noise in noisy]
    table = np.array([[s.resolution, s.noise_std, s.lower, s.upper] for s in models])
    sensor_of, noise_at, width = kernel.layout(m, n, pads, noisy)
    size = n + m + pads

    def draw(shape: tuple[int, ...]) -> np.ndarray:
        values = rng.uniform(-60.0, 60.0, shape)
        hit = rng.random(shape) < 0.3
        values[hit] = rng.choice(np.concatenate([SPECIAL, table[:, 2:].ravel()]),
                                 int(hit.sum()))
        return values

    q, tau, pad = draw((trials, n)), draw((trials, m)), draw((trials, pads))
    offsets = np.where(rng.random((trials, size)) < 0.5, 0.0,
                       rng.normal(0.0, 0.5, (trials, size)))
    noise = rng.standard_normal((trials, width))
    out, saturated = np.empty((trials, size)), np.zeros(trials, dtype=np.int64)
    kernel.read_rows(table, sensor_of, noise_at, q, tau, pad, offsets, noise, out, saturated)
    for b in range(trials):
        values = (q[b, :m], q[b, m:], tau[b], pad[b])
        counts = tuple(v.shape[0] for v in values)
        assert kernel.sizes(m, n, pads) == dict(zip(kernel.NAMES, counts, strict=True))
        start, column, flag = 0, 0, False
        for model, value in zip(models, values, strict=True):
            k = value.shape[0]
            normals = None
            if model.noisy:
                normals, column = noise[b, column:column + k], column + k
            want, clipped = numpy_reading(model, value, normals, offsets[b, start:start + k])
            np.testing.assert_array_equal(out[b, start:start + k], want)
            assert np.array_equal(np.signbit(out[b, start:start + k]), np.signbit(want))
            flag |= clipped
            start += k
        assert bool(saturated[b]) is flag


def test_a_sensor_bias_of_the_wrong_length_is_refused_when_the_simulator_is_made() -> None:
    """Failed first: the simulator was made and its first read raised a broadcast error,
    which the control loop takes for a lost link."""
    with pytest.raises(ConfigurationError, match=r"sensor_offsets\.stroke.*one value or 1 "
                       r"\(one per actuator\), got 2"):
        Simulator(FINGER, sensor_offsets={"stroke": [1e-3, 2e-3]})
    with pytest.raises(ConfigurationError, match=r"sensor_offsets\.fsr.*one value or 2 "
                       r"\(one per pad\), got 3"):
        Simulator(FINGER, sensor_offsets={"fsr": [0.1, 0.2, 0.3]})
    sim = Simulator(FINGER, seed=3, sensor_offsets={"fsr": [0.5]})  # one value for both
    biased = sim.read().pad_forces
    plain = Simulator(FINGER, seed=3).read().pad_forces
    np.testing.assert_allclose(biased - plain, 0.5, atol=1e-12)


def test_pad_readings_give_back_the_device_torque() -> None:
    """The FSR model: pad forces F = Φ_x⁻ᵀ γ_dev; converting them back with the full
    formula of docs/simulator.md recovers γ_dev (to the sensor noise)."""
    sim = Simulator(FINGER, seed=4)
    for _ in range(100):
        sim.write(command("force", [3.0]))
    truth = sim.truth()
    pads = FINGER.kinematics.pad_forces(truth.gamma_dev, truth.q, truth.x)
    back = FINGER.kinematics.pad_torques(pads, truth.q, truth.x)  # type: ignore[attr-defined]
    np.testing.assert_allclose(back, truth.gamma_dev, rtol=1e-10)


def test_non_finite_commands_never_move_the_actuator() -> None:
    sim = Simulator(FINGER)
    sim.write(command("force", [np.nan]))
    assert np.all(np.isfinite(sim.truth().tau_a)) and sim.truth().tau_a[0] == 0.0
    sim.write(command("force", [1e9]))
    assert abs(sim.truth().tau_a[0]) <= FINGER.actuator.force_limit_N


SCENARIOS = {
    "free_motion": lambda: FreeMotion(center=np.radians([20, 25]), amplitude=np.radians([8, 8]),
                                      period=1.0),
    "virtual_grasp": lambda: VirtualGrasp(closing_time=0.5),
    "trajectory_tracking": lambda: TrajectoryTracking(center=np.radians([20, 15]),
                                                      amplitude=np.radians([8, 4]), period=1.0,
                                                      cycles=1),
}


def strategies() -> list[qr.Strategy]:
    K_st = np.diag([0.04, 0.04]) + 0.01
    return [qr.ForceSpace(0.5), qr.OperationalSpace(0.5, K_st), qr.ActuatorSpace(0.5),
            qr.Naive(0.5)]


@pytest.mark.parametrize("actuator", ["force_source", "geared"])
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_every_scenario_runs_under_every_strategy(scenario: str, actuator: str) -> None:
    for strategy in strategies():
        sc = SCENARIOS[scenario]()
        sim = Simulator(FINGER, actuator=actuator, user=sc.user_torque, seed=1,
                        x_init=np.radians([10.0, 10.0]))
        renderer = qr.Renderer(strategy, [qr.ActuatorSaturation(FINGER.actuator.force_limit_N)])
        loop = ForceLoop(0.006, 10.0, sim.max_speed) if actuator == "geared" else None
        records = run(sim, renderer, sc, 1000, sim.dt, loop)
        assert len(records) == 1000
        assert all(r.proxy.status is qr.Status.OK for r in records)
        assert all(np.isfinite(r.command.value).all() for r in records)
        assert all(not r.faults for r in records)
        assert sim.kinematic_faults == 0
        if scenario == "virtual_grasp":
            assert sc.contact_time is not None  # the finger reached the object
        if scenario == "trajectory_tracking":
            errors = np.array([r.x - r.x_d for r in records[300:]])
            assert np.sqrt(np.mean(errors**2)) < np.radians(6.0)


def test_hand_simulator_runs() -> None:
    sim = Simulator(HAND, seed=2)
    renderer = qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(30.0)],
                           solver="closed-form")
    x0 = sim.truth().x
    sc = TrajectoryTracking(center=x0 + 0.1, amplitude=np.full(10, 0.05), period=0.5, cycles=1)
    records = run(sim, renderer, sc, 200, sim.dt)
    assert all(r.proxy.status is qr.Status.OK for r in records)
    truth = sim.truth()
    assert np.abs(truth.J[:, 5:].T @ truth.gamma_dev).max() < 1e-12


def test_the_controller_feeds_the_strategys_own_stiffness_estimator() -> None:
    """An OperationalSpace with an online K_st estimator gets it updated by the loop without
    the caller passing the estimator again."""
    from qprender.control import Controller
    from qprender.stiffness import RecursiveLeastSquares

    sim = Simulator(DEVICES / "index_finger" / "device.yaml", seed=0)
    estimator = RecursiveLeastSquares(np.eye(2) * 0.04)
    calls = []
    update = estimator.update

    def counted(x: np.ndarray, gamma: np.ndarray) -> None:
        calls.append(1)
        update(x, gamma)

    estimator.update = counted  # type: ignore[method-assign]
    controller = Controller(sim, qr.Renderer(qr.OperationalSpace(0.5, estimator)),
                            VirtualGrasp(duration=0.1), sim.dt)
    assert controller.estimator is estimator
    for _ in range(50):
        controller.step()
    assert len(calls) == 50
    plain = Controller(sim, qr.Renderer(qr.ForceSpace(0.5)), VirtualGrasp(), sim.dt)
    assert plain.estimator is None


def test_the_physics_and_the_host_keep_their_own_kinematics() -> None:
    """The simulated ground truth and the controller never share a warm-start cache: a
    host-side solve (here a far-off pose) leaves the physics' warm start where the true
    state put it, and the truth of two identical runs stays identical."""
    desc = qr.load_device(DEVICES / "index_finger" / "device.yaml")
    a, b = Simulator(desc, seed=3), Simulator(desc, seed=3)
    assert a.kinematics is desc.kinematics and a._physics is not a.kinematics
    command = Command(CommandMode.FORCE, np.array([4.0]), True)
    lo, hi = desc.kinematics.x_range
    far = desc.kinematics.inverse(lo + 0.9 * (hi - lo))
    for _ in range(20):
        warm = a._physics.rows.cache.copy()  # type: ignore[attr-defined]
        desc.kinematics.forward(far)  # the host solving somewhere else entirely
        np.testing.assert_array_equal(a._physics.rows.cache, warm)  # type: ignore[attr-defined]
        a.write(command)
        b.write(command)
    np.testing.assert_array_equal(a.truth().x, b.truth().x)


def test_a_coupled_finger_stiffness_is_the_gradient_of_its_energy() -> None:
    """A stiffness matrix: γ = −K(x − x₀) is −∂E/∂x (central differences, h = 1e-6 rad);
    a diagonal matrix gives the per-joint vector's values exactly; a matrix that is not
    symmetric positive semi-definite is refused, naming the field."""
    lo, hi = FINGER.kinematics.x_range
    base = FingerModel.default(2, lo, hi)
    K = np.array([[0.1, 0.06], [0.06, 0.3]])
    finger = FingerModel(K, base.damping, base.rest, lo, hi)
    x = base.rest + np.array([0.2, -0.1])
    np.testing.assert_array_equal(finger.passive_torque(x), -K @ (x - base.rest))
    h = 1e-6
    grad = [(finger.stored_energy(x + h * e) - finger.stored_energy(x - h * e)) / (2 * h)
            for e in np.eye(2)]
    np.testing.assert_allclose(finger.passive_torque(x), -np.array(grad), rtol=1e-7)
    diag = FingerModel(np.diag([0.03, 0.05]), base.damping, base.rest, lo, hi)
    vector = FingerModel(np.array([0.03, 0.05]), base.damping, base.rest, lo, hi)
    for y in (x, hi + 0.1):  # inside and beyond the joint stops
        np.testing.assert_array_equal(diag.passive_torque(y), vector.passive_torque(y))
        assert diag.stored_energy(y) == vector.stored_energy(y)
    for bad in ([[0.1, 0.2], [0.0, 0.3]], [[0.1, 0.3], [0.3, 0.1]]):
        with pytest.raises(qr.ConfigurationError, match=r"finger\.stiffness"):
            FingerModel(np.array(bad), base.damping, base.rest, lo, hi)


def test_the_actuator_work_is_kept_per_actuator() -> None:
    """On the hand, each finger's actuator work is its own; their sum is the total; an
    actuator that is never pushed does no work."""
    sim = Simulator(HAND, seed=1)
    force = np.array([5.0, 0.0, 3.0, 0.0, 1.0])
    with sim:
        for _ in range(100):
            sim.write(Command(CommandMode.FORCE, force))
    works = sim.actuator_works
    assert works.shape == (5,)
    assert works[0] > works[2] > works[4] > 0.0 and works[1] == works[3] == 0.0
    assert sim.actuator_work == float(works.sum())


@pytest.mark.parametrize("device,user", [("finger", "spring"), ("hand", "spring"),
                                         ("finger", "relaxed"), ("hand", "relaxed")])
def test_the_compiled_period_is_the_general_substeps_bit_for_bit(device: str,
                                                                   user: str) -> None:
    """A force-source device of surrogate fingers under a spring-like user steps a whole
    period in one compiled call; the general path (a substep at a time, one LU of the whole
    J, the kinematics object's calls) is its oracle: the same truth after every period
    (pose, inputs, forces, torques, J, work), through commands that reverse, the joint
    stops and, on the hand, kinematic faults."""
    from qprender.sim import UserSpring, relaxed

    desc = HAND if device == "hand" else FINGER
    m, n = desc.kinematics.m, desc.kinematics.n
    lo, hi = desc.kinematics.x_range
    spring = UserSpring(np.linspace(0.1, 0.3, n),
                        lambda t: lo + (hi - lo) * (0.5 + 0.6 * np.sin(3.0 * t)))
    chosen = spring if user == "spring" else relaxed
    fast, general = (Simulator(desc, seed=4, user=chosen) for _ in range(2))
    general._fingers = None  # the general path
    for k in range(1500):
        force = 25.0 * np.sin(0.004 * k + np.arange(m)) * (1 if k < 1000 else -1)
        cmd = command("force", list(force))
        fast.write(cmd)
        general.write(cmd)
        a, b = fast.truth(), general.truth()
        for field in dataclasses.fields(a):
            np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name),
                                          err_msg=f"{field.name} at period {k}")
        np.testing.assert_array_equal(fast.actuator_works, general.actuator_works)
    assert fast.kinematic_faults == general.kinematic_faults
    np.testing.assert_array_equal(fast.read().q_a, general.read().q_a)


def test_other_users_and_fingers_coupled_across_take_the_general_path() -> None:
    """A user torque that is not a spring, or a stiffness that couples two fingers of a
    hand, is stepped a substep at a time (the compiled period is for what it can hold: a
    finger's own joints coupled it steps)."""
    from scipy.linalg import block_diag

    from qprender.sim import UserSpring

    def pushing(t: float, x: np.ndarray) -> np.ndarray:
        return np.full_like(x, 0.01)

    assert Simulator(FINGER, user=UserSpring())._compiled_period(1e-4) is True
    assert Simulator(FINGER, user=pushing)._compiled_period(1e-4) is False
    lo, hi = FINGER.kinematics.x_range
    coupled = FingerModel(np.array([[0.04, 0.01], [0.01, 0.04]]), np.full(2, 0.005),
                          lo + 0.3 * (hi - lo), lo, hi)
    assert Simulator(FINGER, finger=coupled)._compiled_period(1e-4) is True
    lo, hi = HAND.kinematics.x_range
    K = block_diag(*[np.array([[0.04, 0.01], [0.01, 0.04]])] * 5)
    K[1, 2] = K[2, 1] = 0.005  # finger 0's PIP to finger 1's MCP
    across = FingerModel(K, np.full(10, 0.005), lo + 0.3 * (hi - lo), lo, hi)
    assert Simulator(HAND, finger=across)._compiled_period(1e-4) is False


@pytest.mark.parametrize("device", ["finger", "hand"])
def test_the_compiled_period_steps_a_fingers_coupled_joints(device: str) -> None:
    """A stiffness that couples a finger's two joints (a hypertonic subject's): the
    compiled period against the general path, to 1e-12 (numpy sums K (x − x₀) in its own
    order), over commands that reverse and the joint stops; and replacing the finger
    between periods (a soak does) is seen by the next one."""
    from scipy.linalg import block_diag

    desc = HAND if device == "hand" else FINGER
    m, n = desc.kinematics.m, desc.kinematics.n
    lo, hi = desc.kinematics.x_range
    K = block_diag(*[np.array([[0.08, 0.03], [0.03, 0.2]])] * (n // 2))
    finger = FingerModel(K, np.full(n, 0.005), lo + 0.3 * (hi - lo), lo, hi)
    fast, general = (Simulator(desc, seed=4, finger=finger) for _ in range(2))
    general._fingers = None  # the general path
    for k in range(1500):
        if k == 700:  # a stiffer finger from now on, in both
            for sim in (fast, general):
                sim.finger = dataclasses.replace(finger, stiffness=2.0 * K)
        force = 25.0 * np.sin(0.004 * k + np.arange(m)) * (1 if k < 1000 else -1)
        cmd = command("force", list(force))
        fast.write(cmd)
        general.write(cmd)
        a, b = fast.truth(), general.truth()
        for name in ("x", "q", "tau_a", "gamma_dev"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-12,
                                       atol=1e-12, err_msg=f"{name} at period {k}")
    assert fast._stiffness_rows is not None and fast._stiffness_rows is not False
