"""The dampers' travel bounds on the shipped arms (``rrc.control.collision``).

Which pairs a step measures rests on two any-``q`` bounds: ``joint_reach`` (over the
whole arm) and ``pair_reach`` (over one pair's geoms) on how far a geom's points lie
from each joint's axis. Checked here at seeded random configurations against MuJoCo's
own kinematics: each geom's bounding sphere (its centre's distance from the axis plus
``geom_rbound``, the lever ``rrc.law.collision`` records) never lies beyond either.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rrc.control.factory import make_controller
from rrc.models import load_robot


@pytest.mark.parametrize("robot_name", ["panda", "ur5", "z1", "so100"])
def test_every_pairs_geoms_lie_within_its_reach_from_each_axis_at_any_configuration(
        robot_name):
    robot = load_robot(robot_name)
    dampers = make_controller("guarded", robot, "position").collision
    model, data = dampers.model, dampers.data
    reach, moving = dampers.pair_reach, dampers.moving
    assert reach.shape == moving.shape == (len(dampers.pairs), robot.nq)
    assert (reach[~moving] == 0.0).all() and (reach[moving] > 0.0).all()
    assert (reach <= dampers.reach).all()  # never the whole arm's, at most
    assert (reach < dampers.reach).any()  # and shorter for links nearer the base
    rng = np.random.default_rng(11)
    tightest = np.inf
    for _ in range(30):
        data.qpos[dampers._qpos] = rng.uniform(robot.lower, robot.upper)
        mujoco.mj_kinematics(model, data)
        for k, pair in enumerate(dampers.pairs):
            for j in np.flatnonzero(moving[k]):
                joint = dampers._joints[j]
                axis, anchor = data.xaxis[joint], data.xanchor[joint]
                for geom in pair:
                    if model.body_weldid[model.geom_bodyid[geom]] == 0:
                        continue  # the static world: no joint moves it
                    lever = (np.linalg.norm(np.cross(data.geom_xpos[geom] - anchor, axis))
                             + model.geom_rbound[geom])
                    below = _joint_above(model, dampers, j, geom)
                    if below:
                        assert lever <= reach[k, j] + 1e-9
                        assert lever <= dampers.reach[j] + 1e-9
                        tightest = min(tightest, reach[k, j] - lever)
    assert tightest < 0.05  # the bound is near what the arm attains (not vacuous)


def _joint_above(model: mujoco.MjModel, dampers, j: int, geom: int) -> bool:
    """True when arm joint ``j`` lies above ``geom``'s body (it moves the geom)."""
    body, joint_body = model.geom_bodyid[geom], model.jnt_bodyid[dampers._joints[j]]
    while body > 0:
        if body == joint_body:
            return True
        body = model.body_parentid[body]
    return False
