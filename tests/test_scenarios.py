"""The scenarios (qprender/scenarios): their runtime classes take SI only, with the
paper's poses written once in degrees beside them; the virtual grasp latches its contact;
the grasp cycle closes, holds, opens and walls each joint."""

from __future__ import annotations

import numpy as np
import pytest

from qprender.app.schemas.scenarios import GraspCycle
from qprender.scenarios import GraspAndRelease, VirtualGrasp
from qprender.scenarios.virtual_grasp import (
    LIMITS,
    LIMITS_DEG,
    SQUEEZE,
    SQUEEZE_DEG,
    START,
    START_DEG,
)


def test_the_defaults_are_the_papers_poses_in_radians() -> None:
    for radians, degrees in ((LIMITS, LIMITS_DEG), (START, START_DEG),
                             (SQUEEZE, SQUEEZE_DEG)):
        np.testing.assert_array_equal(radians, np.radians(degrees))
    grasp = VirtualGrasp()
    np.testing.assert_array_equal(grasp.limits, np.radians([30.0, 30.0]))
    np.testing.assert_array_equal(grasp.squeeze, np.radians([42.0, 50.0]))
    # the schema's defaults are the same degrees, so a config without them builds the same
    schema = GraspCycle()
    assert schema.limits_deg == list(LIMITS_DEG) and schema.start_deg == list(START_DEG)


def test_the_virtual_grasp_follows_the_finger_until_contact_then_latches() -> None:
    grasp = VirtualGrasp(closing_time=1.0)
    free = np.radians([20.0, 25.0])
    np.testing.assert_array_equal(grasp.target(0.1, free), free)
    assert grasp.contact_time is None
    np.testing.assert_array_equal(grasp.target(0.5, np.radians([31.0, 20.0])), grasp.limits)
    assert grasp.contact_time == 0.5
    # latched: the target stays the object even when the finger opens again
    np.testing.assert_array_equal(grasp.target(0.6, free), grasp.limits)
    np.testing.assert_allclose(grasp.referent(0.5), 0.5 * (grasp.start + grasp.squeeze))
    np.testing.assert_allclose(grasp.user_torque(2.0, grasp.squeeze), 0.0)
    grasp.reset()
    assert grasp.contact_time is None


@pytest.mark.parametrize("shape", [(3,), (2, 2)])
def test_poses_keep_the_shape_given(shape: tuple[int, ...]) -> None:
    """A runtime scenario takes the array it is given (a hand's poses are per joint)."""
    pose = np.full(shape, 0.3)
    assert VirtualGrasp(pose, pose, pose).limits.shape == shape


def test_the_grasp_cycle_closes_and_walls_each_joint() -> None:
    scenario = GraspAndRelease(np.radians([30.0, 30.0]), np.radians([10.0, 10.0]),
                               np.radians([42.0, 50.0]), 2.0, 1.0, 2.0, 0.5)
    assert scenario.duration == pytest.approx(6.0)
    start, squeeze = np.radians([10.0, 10.0]), np.radians([42.0, 50.0])
    for t, expected in ((0.0, start), (0.5, start), (2.5, squeeze), (3.0, squeeze),
                        (4.5, 0.5 * (start + squeeze)), (5.5, start), (6.0, start)):
        np.testing.assert_allclose(scenario.referent(t), expected, atol=1e-12)
    x = np.radians([35.0, 20.0])
    np.testing.assert_allclose(scenario.target(1.0, x), np.radians([30.0, 20.0]))
    assert scenario.contact_time == 1.0
    np.testing.assert_allclose(scenario.target(5.0, np.radians([20.0, 20.0])),
                               np.radians([20.0, 20.0]))  # released: no pull back


def test_a_scenarios_user_is_a_spring_where_its_torque_is_one() -> None:
    """The simulator steps whole periods compiled for a spring-like user: the scenarios
    whose user steers to a referent say so, with the same torque as user_torque; a
    subclass that overrides user_torque gets its method back."""
    import numpy as np

    from qprender.scenarios import FreeMotion, TrajectoryTracking, VirtualGrasp
    from qprender.sim import RELAXED, UserSpring

    x = np.radians([12.0, 20.0])
    for scenario in (VirtualGrasp(), FreeMotion([0.3, 0.4], [0.1, 0.1])):
        user = scenario.user()
        assert isinstance(user, UserSpring)
        for t in (0.0, 0.7, 2.5):
            np.testing.assert_array_equal(user(t, x), scenario.user_torque(t, x))
    assert TrajectoryTracking([0.3, 0.4], [0.1, 0.1]).user() is RELAXED

    class Pushing(VirtualGrasp):
        def user_torque(self, t: float, x: np.ndarray) -> np.ndarray:
            return np.full_like(x, 0.01)

    pushing = Pushing()
    assert pushing.user() == pushing.user_torque
