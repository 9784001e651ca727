"""The committed suites' targets are what their files claim, checked without the controller.

The gate itself checks the claims a run can show (``sigma_below``: the run came
that close to a singularity; ``limit_within``: to a joint limit; ``reach``: the
guarded controller arrived). What a run cannot show is that an unreachable
target's stated residual is the true distance to the workspace: that is
checked here by bounded least squares from many seeded starts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from rrc.law.names import TASK_ROWS
from rrc.law.svd import jacobian_svd
from rrc.models import Kinematics, load_robot
from rrc.suite.task_file import load_suites

SUITES = Path(__file__).resolve().parents[1] / "scenes" / "suites"
REACHES = [(suite.robot, reach) for suite in load_suites(sorted(SUITES.glob("*.toml")))
           for reach in suite.reaches]
CLOSEST = [pytest.param(robot, reach, id=f"{robot}-{reach.name}") for robot, reach in REACHES
           if reach.expect == "closest" and robot != "planar2"]


def _distance_to_workspace(robot_name: str, target: np.ndarray, starts: int = 16) -> float:
    """min |p(q) - target| over the joint limits: bounded least squares from seeded starts."""
    robot = load_robot(robot_name)
    kinematics = Kinematics(robot)
    rng = np.random.default_rng(0)
    low, high = np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi)
    best = np.inf
    for _ in range(starts):
        solution = least_squares(lambda q: kinematics.tcp_pose(q)[0] - target,
                                 rng.uniform(low, high),
                                 jac=lambda q: kinematics.update(q)[2][:3],
                                 bounds=(robot.lower, robot.upper),
                                 xtol=1e-12, ftol=1e-12, gtol=1e-12)
        best = min(best, float(np.linalg.norm(kinematics.tcp_pose(solution.x)[0] - target)))
    return best


@pytest.mark.parametrize("robot,reach", CLOSEST)
def test_stated_residual_is_the_distance_to_the_workspace(robot, reach):
    assert len(CLOSEST) >= 6
    distance = _distance_to_workspace(robot, np.array(reach.target))
    assert distance > 0.1  # truly unreachable
    assert reach.residual == pytest.approx(distance, abs=2e-5)


@pytest.mark.parametrize("robot,label", sorted({(r, reach.start_label) for r, reach in REACHES
                                                if reach.sigma_below == 1e-9}))
def test_singular_starts_are_exactly_singular(robot, label):
    arm = load_robot(robot)
    _, _, jacobian = Kinematics(arm).update(arm.named_configurations[label])
    rows = TASK_ROWS["planar_xy" if arm.planar else "pose"]
    assert jacobian_svd(jacobian[list(rows)]).sigma[-1] < 1e-9
