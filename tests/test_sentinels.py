"""Sentinel witnesses: an arm geom's extra damper points against the world's planes and boxes.

The closest point of a link can jump (a link parallel to the floor: one end, then the
other), and a row at the near end says nothing of the far end swinging down. Each
sentinel's distance is checked here against a closed form, against MuJoCo's own
distance on the shipped arms (never closer than the geom, equal where a corner is the
closest feature), and in the closed loop on the reach that showed the jump. (The closed
form is in tests/test_collision_law.py, where the mutation check runs it.)
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rrc.law.collision import sentinel_witnesses


@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_no_sentinel_is_closer_than_mujocos_distance_and_box_corners_attain_it(robot_name):
    from rrc.control.factory import make_controller
    from rrc.models import load_robot

    robot = load_robot(robot_name)
    collision = make_controller("guarded", robot, "position").collision
    model, data = collision.model, collision.data
    assert collision._sentinels  # every shipped arm has links facing the floor and table
    rng = np.random.default_rng(3)
    corners_checked = 0
    for _ in range(100):
        data.qpos[collision._qpos] = rng.uniform(robot.lower, robot.upper)
        mujoco.mj_kinematics(model, data)
        for k, (points, radius, kind) in collision._sentinels.items():
            g1, g2 = collision.pairs[k]
            distance = mujoco.mj_geomDistance(model, data, g1, g2, 10.0, None)
            found, _ = sentinel_witnesses(points, radius, data.geom_xpos[g1],
                                          data.geom_xmat[g1], kind, data.geom_xpos[g2],
                                          data.geom_xmat[g2], model.geom_size[g2], 10.0)
            assert found.min() >= distance - 1e-9
            if kind == 0 and model.geom_type[g1] == mujoco.mjtGeom.mjGEOM_BOX:
                assert found.min() == pytest.approx(distance, abs=1e-9)  # a box's lowest corner
                corners_checked += 1
    assert robot_name == "ur5" or corners_checked > 0


def test_a_link_swinging_down_parallel_to_the_floor_does_not_touch_it():
    """ur5-random_pair-009 of docs/random_reaches.json: the upper arm passes horizontal
    about 3 cm above the floor with the shoulder lifting at 2.4 rad/s. Its closest point
    stayed at the shoulder end (a row with almost no lever) while the elbow end swung
    down: with one witness a pair, 87 steps of arm contact and 2.8 x a cap measured;
    with the sentinels, no contact and the measured speed within the cap on one machine,
    and 84 steps of contact on another (an AMD EPYC: the same reach up to rounding): the
    elbow end met its damper at 10 cm closing at 1 m/s, more than the acceleration caps
    could stop. Watched from 25 cm (``WORLD_WATCH``), it keeps twice the safety distance."""
    from rrc.control.factory import make_controller
    from rrc.law.task import Target
    from rrc.loop.closed_loop import ReachSettings, run_reach
    from rrc.loop.metrics import summarize
    from rrc.models import load_robot

    robot = load_robot("ur5")
    controller = make_controller("guarded", robot, "position")
    start = np.array([-2.100347429112497, -0.6881110897056955, -2.4786896114477717,
                      -0.3330786385093525, 0.5491846640179716, 0.6282393220061007])
    target = Target(np.array([-0.24752955545912975, -0.38786443229266165,
                              0.10705877642336242]))
    run = run_reach(controller, target, start, ReachSettings(duration=6.0))
    metrics = summarize(run)
    assert run.end_reason == "reached"
    assert metrics["arm_contact_steps"] == 0
    assert metrics["peak_measured_speed_ratio"] <= 1.05
    # Never closer to the floor and table than the safety distance the dampers keep.
    collision = controller.collision
    model, data = collision.model, collision.data
    world = [pair for pair, watch in zip(collision.pairs, collision.watch, strict=True)
             if watch > collision.influence]
    assert world  # the floor and the table
    closest = np.inf
    for q in run.trace.q:
        data.qpos[collision._qpos] = q
        mujoco.mj_kinematics(model, data)
        closest = min(closest, *(mujoco.mj_geomDistance(model, data, g1, g2, 1.0, None)
                                 for g1, g2 in world))
    assert closest >= controller.params.collision_safety


def test_a_pair_no_joint_can_move_closer_is_not_watched():
    # planar2's links over the floor: both hinges turn about the floor's normal, so the
    # height of every point is fixed; the pair (6 cm: within the dampers' 10 cm) was
    # measured every step for a zero row. A UR5 link over the floor is watched.
    from rrc.control.collision import candidate_pairs, plane_distance_invariant
    from rrc.control.factory import make_controller
    from rrc.models import load_robot

    robot = load_robot("planar2")
    controller = make_controller("guarded", robot, "planar_xy")
    model, data = controller.collision.model, controller.collision.data
    everything = candidate_pairs(model)
    assert everything and controller.collision.pairs == []
    rng = np.random.default_rng(3)
    joints = controller.collision._joints
    for g1, g2 in everything:
        assert plane_distance_invariant(model, data, joints, (g1, g2))
        distances = []
        for _ in range(20):
            data.qpos[controller.collision._qpos] = rng.uniform(robot.lower, robot.upper)
            mujoco.mj_kinematics(model, data)
            distances.append(mujoco.mj_geomDistance(model, data, g1, g2, 1.0, None))
        assert np.ptp(distances) < 1e-12  # the same distance at every configuration
    ur5 = make_controller("guarded", load_robot("ur5"), "position").collision
    names = [(ur5.model.body(ur5.model.geom_bodyid[a]).name, ur5.model.geom(b).name)
             for a, b in ur5.pairs]
    assert ("robot/upper_arm_link", "floor") in names
    assert len(ur5.pairs) == len(candidate_pairs(ur5.model))  # no UR5 pair is invariant


@pytest.mark.parametrize("reach_id", ["ur5-random_pair-009", "panda-random_pair-000"])
def test_skipping_the_far_pairs_too_slow_to_bind_changes_no_command(reach_id):
    """Beyond the influence distance a world pair is measured only when it could close
    faster than its line allows (``rrc.law.collision``): the rows skipped could not bind
    within the step's acceleration window. (They may still shape the law's first solve,
    within the caps alone, on other reaches: docs/control-law.md.) On these two, every
    command equals the one with every pair within its watch distance measured."""
    from rrc.bench.random_reaches import reach_by_id
    from rrc.control.factory import make_controller
    from rrc.law.task import Target
    from rrc.loop.closed_loop import ReachSettings, run_reach
    from rrc.models import load_robot

    reach = reach_by_id(reach_id)
    robot = load_robot(reach.robot)
    runs, measured = [], []
    for skip in (True, False):
        controller = make_controller("guarded", robot, reach.mask)
        if not skip:
            controller.collision.speed_limits[:] = np.inf  # any speed: never skipped
        target = Target.from_rpy(np.array(reach.target),
                                 None if reach.rpy is None else np.array(reach.rpy))
        runs.append(run_reach(controller, target, np.array(reach.start),
                              ReachSettings(duration=reach.duration)))
        measured.append(controller.collision.evaluated)
    assert runs[0].steps == runs[1].steps
    np.testing.assert_array_equal(runs[0].trace.qdot, runs[1].trace.qdot)
    assert measured[0] < measured[1]  # and it did skip some
