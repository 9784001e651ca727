"""What the recording draws and flags: batched kinematics, the ellipsoid, event detection."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from rrc.control.factory import make_controller
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachTrace, run_reach
from rrc.loop.events import detect_events, episodes
from rrc.models import Kinematics, load_robot
from rrc.recording.batch_kinematics import BatchKinematics
from rrc.recording.reach_frames import (
    ELLIPSOID_JOINT_STEP,
    PLANAR_THICKNESS,
    compute_frames,
    ellipsoid_axes,
    frame_steps,
    quaternions_xyzw,
)

WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.mark.parametrize("name", ["planar2", "panda", "ur5"])
def test_batch_kinematics_matches_pinocchio(name):
    robot = load_robot(name)
    kinematics = Kinematics(robot)
    model, data = kinematics.model, kinematics.data
    rng = np.random.default_rng(7)
    q = rng.uniform(robot.lower, robot.upper, size=(20, robot.nq))
    qdot = rng.normal(size=(20, robot.nq))
    batch = BatchKinematics(model, kinematics.frame_id)
    poses = batch.poses(q)
    points = np.concatenate([poses.joint_positions, poses.frame_position[:, None]], axis=1)
    jacobians = batch.point_jacobians(poses, points)
    for f in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[f], qdot[f])
        for j in range(1, robot.nq + 1):
            np.testing.assert_allclose(poses.joint_positions[f, j - 1], data.oMi[j].translation,
                                       atol=1e-12)
            np.testing.assert_allclose(poses.joint_rotations[f, j - 1], data.oMi[j].rotation,
                                       atol=1e-12)
            velocity = pin.getVelocity(model, data, j, WORLD_ALIGNED).linear
            np.testing.assert_allclose(jacobians[f, j - 1] @ qdot[f], velocity, atol=1e-12)
        tcp_jacobian = pin.computeFrameJacobian(model, data, q[f], kinematics.frame_id,
                                                WORLD_ALIGNED)
        np.testing.assert_allclose(jacobians[f, -1], tcp_jacobian[:3], atol=1e-12)
        position, _ = kinematics.tcp_pose(q[f])
        np.testing.assert_allclose(poses.frame_position[f], position, atol=1e-12)


@pytest.mark.parametrize("rows", [2, 3])
def test_ellipsoid_axes_are_a_rotation_and_reproduce_the_jacobian(rows):
    rng = np.random.default_rng(rows)
    jacobians = rng.normal(size=(50, rows, 4))
    rotations, sigma = ellipsoid_axes(jacobians)
    assert np.allclose(np.linalg.det(rotations), 1.0)
    assert np.allclose(rotations @ np.swapaxes(rotations, 1, 2), np.eye(3))
    for f in range(50):  # J J^T = U S^2 U^T on the task rows
        u = rotations[f, :rows, :rows]
        np.testing.assert_allclose(u @ np.diag(sigma[f, :rows] ** 2) @ u.T,
                                   jacobians[f] @ jacobians[f].T, atol=1e-10)
    if rows == 2:
        assert np.all(sigma[:, 2] == 0.0) and np.allclose(rotations[:, 2, 2], 1.0)


def test_frames_of_a_planar_reach_use_the_recorded_sigma():
    robot = load_robot("planar2")
    law = make_controller("guarded", robot, "planar_xy")
    run = run_reach(law, Target(np.array([1.0, 1.0, 0.0])), robot.named_configurations["stretched"])
    frames = compute_frames(run, law.kinematics, 10, law.limits, law.params)
    steps = frame_steps(run.steps, 10)
    assert np.array_equal(frames.steps, steps) and steps[-1] == run.steps - 1
    np.testing.assert_allclose(frames.ellipsoid_half_sizes[:, :2] / ELLIPSOID_JOINT_STEP,
                               run.trace.sigma[steps], atol=1e-12)
    assert np.all(frames.ellipsoid_half_sizes[:, 2] == PLANAR_THICKNESS)
    np.testing.assert_allclose(frames.tcp, run.trace.tcp_position[steps], atol=1e-12)
    # 2 joints, 2 task rows: the null space is empty away from the singularity.
    assert np.allclose(frames.self_motion[-1], 0.0)


def test_frame_steps_keep_the_last_step():
    assert frame_steps(25, 10).tolist() == [0, 10, 20, 24]
    assert frame_steps(21, 10).tolist() == [0, 10, 20]
    assert frame_steps(1, 10).tolist() == [0]


def test_episodes():
    flags = np.array([0, 1, 1, 0, 1, 0, 0, 1], dtype=bool)
    assert episodes(flags) == [(1, 2), (4, 4), (7, 7)]
    assert episodes(np.zeros(3, dtype=bool)) == []


def _trace(qdot, demanded, sigma, scale) -> ReachTrace:
    steps = len(qdot)
    trace = ReachTrace.allocate(steps, 1, 1)
    trace.t[:] = np.arange(steps) * 0.002
    trace.qdot[:, 0], trace.qdot_demanded[:, 0] = qdot, demanded
    trace.sigma[:, 0], trace.scales[:, 0] = sigma, scale
    return trace


def test_detect_events_on_a_made_up_trace():
    trace = _trace(qdot=[0.1, 3.0, 1.0, 1.0, 0.0], demanded=[0.1, 3.0, 4.0, 1.0, 0.5],
                   sigma=[1.0, 0.01, 0.01, 1.0, 1.0], scale=[1.0, 1.0, 0.5, 1.0, 1.0])
    events = detect_events(trace, np.array([2.0]), 0.05, ("j",), "timeout")
    assert [(e.step, e.kind) for e in events] == [
        (1, "spike"), (1, "sigma_below"), (2, "spike_prevented"), (2, "guard_engaged"),
        (3, "guard_released"), (3, "sigma_above"), (4, "halt"), (4, "end")]
    spike, prevented = events[0], events[2]
    # Each marker sits at the joint's speed / cap: commanded for a spike, demanded if prevented.
    assert "1.5x its cap" in spike.text and spike.value == 1.5
    assert "2x its cap" in prevented.text and prevented.value == 2.0


def test_quaternions_equal_scipys():
    rotations = np.concatenate([Rotation.random(500, random_state=3).as_matrix(),
                                np.eye(3)[None], np.diag([1.0, -1.0, -1.0])[None],
                                np.diag([-1.0, 1.0, -1.0])[None], np.diag([-1.0, -1.0, 1.0])[None]])
    np.testing.assert_allclose(quaternions_xyzw(rotations),
                               Rotation.from_matrix(rotations).as_quat(), atol=1e-15)
