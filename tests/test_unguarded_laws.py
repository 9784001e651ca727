"""The unguarded textbook laws (``pinv``, ``dls``) on the real arms: they spike, never NaN.

The README and docs/control-law.md promise that the unguarded laws, which exist to show
what the guards prevent, still give finite commands everywhere: at seeded random
configurations within the limits, at every named singular configuration, and toward
targets near, far from and exactly at the TCP.
"""

from __future__ import annotations

import numpy as np
import pytest

from rrc import Target, load_robot, make_controller

ROBOTS = ("planar2", "ur5", "panda")


def _configurations(robot, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    random = [rng.uniform(robot.lower, robot.upper) for _ in range(count)]
    return random + [np.asarray(q, float) for q in robot.named_configurations.values()]


def _target(position: np.ndarray, mask: str, rng: np.random.Generator) -> Target:
    if mask != "pose":
        return Target(position)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # any orientation, +-1 fixed below
    return Target(position, rotation * np.sign(np.linalg.det(rotation)))


@pytest.mark.parametrize("name", ["pinv", "dls"])
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_unguarded_laws_give_finite_commands_everywhere(name, robot_name):
    robot = load_robot(robot_name)
    rng = np.random.default_rng(7)
    masks = ("planar_xy",) if robot.planar else ("position", "pose")
    for mask in masks:
        controller = make_controller(name, robot, mask)
        for q in _configurations(robot, 60, seed=11):
            here = controller.solve(q, _target(np.zeros(3), mask, rng), np.zeros(robot.nq))
            tcp = np.asarray(here.tcp_position)
            for target in (tcp, tcp + rng.normal(0, 1e-6, 3), tcp + rng.normal(0, 0.3, 3),
                           rng.uniform(-3.0, 3.0, 3)):
                qdot_prev = rng.uniform(-1, 1, robot.nq) * robot.velocity_caps
                solution = controller.solve(q, _target(target, mask, rng), qdot_prev)
                assert np.all(np.isfinite(solution.qdot)), (name, mask, q, target)
