"""A pose task's path: the TCP point straight (default) or the SE(3) geodesic (``screw``)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rrc.common.errors import UnknownName
from rrc.law.params import ControllerParams
from rrc.law.task import Target, rotation_error, screw_position_error

unit = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
# Angles near 0 and pi on purpose: the series and the axis-from-symmetric-part branches.
angle = st.one_of(st.floats(0.0, np.pi), st.sampled_from(
    [0.0, 1e-9, 1e-4, 9.99e-4, 1e-3, 1.001e-3, np.pi - 1e-3, np.pi - 1e-7, np.pi]))
point = st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2))


def _axis(values):
    axis = np.asarray(values, dtype=float)
    return axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-3 else np.array([0, 0, 1.0])


@settings(max_examples=400, deadline=None, derandomize=True)
@given(base_axis=unit, base_angle=st.floats(0, 3), axis=unit, turn=angle, p=point, p_t=point)
@example(base_axis=(0.0, 0.375, 0.3527371198223135), base_angle=2.0, axis=(0.0, 0.0, 0.0),
         turn=np.pi, p=(0.0, 0.0, 0.0), p_t=(0.0, 1.0, 0.0))  # the other branch at pi
def test_screw_error_is_the_world_aligned_linear_part_of_log6(base_axis, base_angle, axis, turn,
                                                             p, p_t):
    rotation = pin.exp3(base_angle * _axis(base_axis))
    target_rotation = pin.exp3(turn * _axis(axis)) @ rotation
    current, goal = pin.SE3(rotation, np.array(p)), pin.SE3(target_rotation, np.array(p_t))
    reference = rotation @ pin.log6(current.inverse() * goal).linear
    turning = rotation_error(target_rotation, rotation)  # world-aligned omega
    ours = screw_position_error(np.array(p_t) - np.array(p), turning)
    if turn < np.pi - 1e-3:
        assert np.allclose(ours, reference, atol=1e-9)
        return
    # Near pi the rotation's axis is defined to ~1e-7 only (both logs), hence the tolerance;
    # at pi its sign is not (omega and -omega are both logs; a survey of 8 x the examples
    # drew turn = pi, where pinocchio took the other): there ours must be a log, its
    # exponential the relative pose.
    if turn < np.pi - 1e-7:
        assert np.allclose(ours, reference, atol=1e-6)
    twist = pin.Motion(rotation.T @ ours, rotation.T @ turning)  # the body frame's
    assert np.allclose(pin.exp6(twist).homogeneous,
                       (current.inverse() * goal).homogeneous, atol=1e-6)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(p=point, p_t=point)
def test_without_turning_left_the_screw_error_is_the_position_error(p, p_t):
    error = np.array(p_t) - np.array(p)
    assert np.array_equal(screw_position_error(error, np.zeros(3)), error)


def test_an_unknown_pose_path_is_refused_with_the_names_allowed():
    with pytest.raises(UnknownName, match="pose_path: unknown 'spiral'; allowed: straight, screw"):
        ControllerParams(pose_path="spiral")


@pytest.fixture(scope="module")
def panda():
    from rrc.models import load_robot

    return load_robot("panda")


def _first_twist(panda, path, q, target):
    from rrc.control.factory import make_controller

    controller = make_controller("guarded", panda, "pose", pose_path=path)
    return controller.solve(q, target, np.zeros(panda.nq)).twist


def test_the_law_demands_the_twist_of_its_path(panda):
    from rrc.control.factory import make_controller

    rng = np.random.default_rng(7)
    kinematics = make_controller("guarded", panda, "pose").kinematics
    gain = ControllerParams().gain
    for _ in range(20):
        q = rng.uniform(panda.lower, panda.upper)
        goal = rng.uniform(panda.lower, panda.upper)
        position, rotation = kinematics.tcp_pose(q)
        goal_position, goal_rotation = kinematics.tcp_pose(goal)
        target = Target(goal_position, goal_rotation)
        xi = pin.log6(pin.SE3(rotation, position).inverse() * pin.SE3(goal_rotation, goal_position))
        w = rotation @ xi.angular
        screw = np.concatenate((rotation @ xi.linear, w))
        straight = np.concatenate((goal_position - position, w))
        assert np.allclose(_first_twist(panda, "screw", q, target), gain * screw, atol=1e-9)
        assert np.allclose(_first_twist(panda, "straight", q, target), gain * straight,
                           atol=1e-9)
        assert np.array_equal(_first_twist(panda, "straight", q, target),
                              make_controller("guarded", panda, "pose")
                              .solve(q, target, np.zeros(panda.nq)).twist)


def _reach(panda, path):
    from rrc.bench.random_bench import _simulation
    from rrc.control.factory import make_controller
    from rrc.loop.closed_loop import ReachSettings, run_reach

    controller = make_controller("guarded", panda, "pose", pose_path=path)
    home = panda.named_configurations["home"]
    start_pose = pin.SE3(*reversed(controller.kinematics.tcp_pose(home)))
    # 2.2 rad about a tilted axis and 25 cm away: the two paths part by centimetres.
    goal = start_pose * pin.SE3(pin.exp3(np.array([1.5, 0.5, 1.5])),
                                np.array([0.0, 0.2, 0.15]))
    run = run_reach(controller, Target(goal.translation, goal.rotation), home,
                    ReachSettings(duration=6.0), _simulation(panda, controller.params.dt))
    poses = [pin.SE3(*reversed(controller.kinematics.tcp_pose(q))) for q in run.trace.q]
    return run, start_pose, goal, poses


def _off_geodesic(start, goal, poses):
    """Largest angle [rad] between log6(T0^-1 T(t)) and log6(T0^-1 T_goal) after 0.08 s.

    (The first 40 steps blend out of rest at the acceleration caps.)
    """
    xi = pin.log6(start.inverse() * goal).vector
    worst = 0.0
    for pose in poses[40:]:
        moved = pin.log6(start.inverse() * pose).vector
        cosine = moved @ xi / (np.linalg.norm(moved) * np.linalg.norm(xi))
        worst = max(worst, float(np.arccos(min(1.0, cosine))))
    return worst


def _off_line(start, goal, poses):
    """Largest distance [m] of the TCP point from the straight segment start -> goal."""
    a, b = start.translation, goal.translation
    direction = (b - a) / np.linalg.norm(b - a)
    return max(float(np.linalg.norm((p.translation - a) - ((p.translation - a) @ direction)
                                    * direction)) for p in poses)


def test_screw_follows_the_geodesic_and_straight_the_line(panda):
    screw, start, goal, screw_poses = _reach(panda, "screw")
    straight, _, _, straight_poses = _reach(panda, "straight")
    assert screw.end_reason == "reached" and straight.end_reason == "reached"
    # Each path holds its own shape (measured: 0.4 deg, 1.6 mm; the servos lag and the
    # acceleration caps blend the start) and leaves the other's (5.9 deg, 64 mm).
    assert _off_geodesic(start, goal, screw_poses) < np.radians(1.5)
    assert _off_geodesic(start, goal, straight_poses) > np.radians(4.0)
    assert _off_line(start, goal, straight_poses) < 0.004
    assert _off_line(start, goal, screw_poses) > 0.03
