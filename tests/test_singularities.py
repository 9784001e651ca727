"""The singularity finder: deterministic, and it finds the known singular sets."""

import math

import numpy as np
import pytest

from rrc.law.task import TASK_ROWS
from rrc.models import Kinematics, load_robot
from rrc.models.singularities import MASK_ROWS, SINGULAR_SIGMA, find_singularities, sigma_values


def test_mask_rows_are_the_controllers():
    assert {k: tuple(v) for k, v in TASK_ROWS.items()} == MASK_ROWS


def test_planar2_stretched_and_deterministic():
    robot = load_robot("planar2")
    first = find_singularities(robot, "planar_xy", starts=12, seed=3)
    again = find_singularities(robot, "planar_xy", starts=12, seed=3)
    assert [s.q.tolist() for s in first] == [s.q.tolist() for s in again]
    assert len(first) == 1  # q2 = 0 (q2 = pi is outside joint2's +-2.9 rad)
    (stretched,) = first
    assert stretched.joints == ("joint2",) and abs(stretched.q[1]) < 1e-4
    # The lost direction is along the stretched arm: (cos q1, sin q1)
    q1 = stretched.q[0]
    assert abs(abs(np.dot(stretched.direction, [math.cos(q1), math.sin(q1)])) - 1) < 1e-6
    assert stretched.sigma_min < SINGULAR_SIGMA


def ur5_condition(q: np.ndarray) -> str | None:
    """Which known UR5 singular set q lies on (models.md), or None."""
    if abs(math.sin(q[4])) < 1e-3:
        return "wrist"
    if abs(math.sin(q[2])) < 1e-3:
        return "elbow"
    shoulder = (0.425 * math.cos(q[1]) + 0.39225 * math.cos(q[1] + q[2])
                - 0.09465 * math.sin(q[1] + q[2] + q[3]))
    if abs(shoulder) < 1e-3:
        return "shoulder"
    return None


def test_ur5_finds_the_three_known_singular_sets_and_nothing_else():
    robot = load_robot("ur5")
    found = find_singularities(robot, "pose", starts=48, seed=0)
    kinds = [ur5_condition(s.q) for s in found]
    assert None not in kinds
    assert set(kinds) == {"wrist", "elbow", "shoulder"}
    kinematics = Kinematics(robot)
    for singularity in found:
        sigma = sigma_values(kinematics, singularity.q, MASK_ROWS["pose"])[-1]
        assert sigma == pytest.approx(singularity.sigma_min, abs=1e-12)
        assert np.all((robot.lower <= singularity.q) & (singularity.q <= robot.upper))
        assert np.linalg.norm(singularity.direction) == pytest.approx(1.0)
        # u_k is lost: J^T u_k ~ 0
        jacobian = kinematics.tcp_jacobian(singularity.q)
        assert np.linalg.norm(jacobian.T @ singularity.direction) < 1e-5


@pytest.mark.parametrize("name", ["ur10", "z1", "so100"])
def test_the_named_singular_configurations_of_the_new_arms(name):
    robot = load_robot(name)
    kinematics = Kinematics(robot)
    for label, q in robot.named_configurations.items():
        if label != "home":
            assert sigma_values(kinematics, q, MASK_ROWS["pose"])[-1] < 1e-9, label
