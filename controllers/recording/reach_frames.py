"""3D frames of a reach, recomputed from the recorded joint positions at a decimated rate.

What the recording's 3D view draws, per frame (world frame, [m]):

- the joint origins and the TCP (forward kinematics of the Pinocchio model at
  the recorded ``q``, all frames at once: ``controllers/recording/batch_kinematics.py``;
  the arm's geometry itself is ``controllers/recording/arm_geometry.py``'s);
- the translational manipulability ellipsoid at the TCP: the SVD of the
  linear rows of the task mask (``TASK_ROWS[mask]`` rows 0-2; a planar arm's
  2 rows are padded to 3-D with a thin z axis), axes from ``U`` with
  ``det(U) = +1``, half-lengths ``ELLIPSOID_JOINT_STEP * sigma_i``: where the TCP
  goes for a joint step of norm ``ELLIPSOID_JOINT_STEP`` along each ``v_i``;
- the null-space motion: at every joint origin, its displacement over
  ``ARROW_HORIZON`` under ``q_dot_null`` (the self-motion; ~0 at the TCP), and at
  the TCP the displacement the null-space objective would cause if it were not
  projected (``J z``, ``z`` the posture + limit-avoidance velocity).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from rrc.law.names import TASK_ROWS
from rrc.law.null_space import limit_avoidance_velocity, posture_velocity
from rrc.law.params import ControllerParams
from rrc.law.resolved_rate import Limits
from rrc.loop.closed_loop import ReachRun
from rrc.models import Kinematics
from rrc.recording.batch_kinematics import BatchKinematics

#: Joint-space step [rad] whose image the ellipsoid shows: half-lengths = this * sigma.
ELLIPSOID_JOINT_STEP = 0.2
#: Half-length of a planar arm's ellipsoid along z [m] (a flat disc).
PLANAR_THICKNESS = 0.005
#: Null-space arrows show the displacement over this long [s].
ARROW_HORIZON = 0.5


class ReachFrames(NamedTuple):
    """Decimated 3D frames, ``F`` of them, for ``n`` joints.

    Attributes:
        steps: (F,) control step of each frame.
        points: (F, n + 2, 3) skeleton: base, joint origins, TCP [m].
        tcp: (F, 3) TCP position [m].
        ellipsoid_half_sizes: (F, 3) [m].
        ellipsoid_quaternions: (F, 4) ellipsoid orientation, ``xyzw``.
        self_motion: (F, n, 3) displacement of each joint origin over ``ARROW_HORIZON``
            under ``q_dot_null`` [m].
        unprojected: (F, 3) TCP displacement over ``ARROW_HORIZON`` that the
            null-space objective would cause unprojected [m] (0 for unguarded laws).
    """

    steps: np.ndarray
    points: np.ndarray
    tcp: np.ndarray
    ellipsoid_half_sizes: np.ndarray
    ellipsoid_quaternions: np.ndarray
    self_motion: np.ndarray
    unprojected: np.ndarray


def frame_steps(steps: int, every: int) -> np.ndarray:
    """Steps ``0, every, 2 every, ...`` and always the last one."""
    if every < 1:
        raise ValueError(f"every must be >= 1 (got {every})")
    indices = np.arange(0, steps, every)
    return indices if indices[-1] == steps - 1 else np.append(indices, steps - 1)


def ellipsoid_axes(jacobian_linear: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ellipsoid axes and padded singular values of a stack of 2- or 3-row linear Jacobians.

    Args:
        jacobian_linear: (F, m, n) linear rows of the Jacobian, m in {2, 3} [m/rad].

    Returns:
        (F, 3, 3) rotations with ``det = +1`` whose columns are ``U``'s (padded
        with z for m = 2), and (F, 3) singular values (0 for a padded axis).
    """
    count, m, _ = jacobian_linear.shape
    u, sigma, _ = np.linalg.svd(jacobian_linear)
    rotations = np.tile(np.eye(3), (count, 1, 1))
    rotations[:, :m, :m] = u
    padded = np.zeros((count, 3))
    padded[:, :sigma.shape[1]] = sigma
    # A reflection: flip the last axis (the ellipsoid is the same).
    rotations[np.linalg.det(rotations) < 0.0, :, m - 1] *= -1.0
    return rotations, padded


def quaternions_xyzw(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions ``xyzw`` of a stack of rotation matrices (F, 3, 3), det = +1.

    The method scipy's ``Rotation.from_matrix`` uses (from the largest of the
    trace and the diagonal: no cancellation), vectorised without its set-up cost.
    """
    count = rotations.shape[0]
    diagonal = np.einsum("fii->fi", rotations)
    decision = np.concatenate([diagonal, diagonal.sum(axis=1, keepdims=True)], axis=1)
    choice = decision.argmax(axis=1)
    quaternions = np.empty((count, 4))
    rows = np.arange(count)
    axis = choice < 3  # a diagonal entry is the largest: start from that axis
    i = choice[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    r = rotations[axis]
    f = rows[axis]
    sub = np.arange(f.shape[0])
    quaternions[f, i] = 1.0 - decision[f, 3] + 2.0 * r[sub, i, i]
    quaternions[f, j] = r[sub, j, i] + r[sub, i, j]
    quaternions[f, k] = r[sub, k, i] + r[sub, i, k]
    quaternions[f, 3] = r[sub, k, j] - r[sub, j, k]
    r = rotations[~axis]  # the trace is the largest
    quaternions[~axis] = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0],
                                   r[:, 1, 0] - r[:, 0, 1], 1.0 + decision[~axis, 3]], axis=1)
    return quaternions / np.linalg.norm(quaternions, axis=1, keepdims=True)


def compute_frames(run: ReachRun, kinematics: Kinematics, every: int = 10,
                   limits: Limits | None = None, params: ControllerParams | None = None
                   ) -> ReachFrames:
    """The 3D frames of ``run`` every ``every`` steps (see the module docstring).

    Args:
        run: The reach.
        kinematics: Kinematics of the run's robot (only its model and TCP frame are used:
            the frames are computed for all configurations at once, ``BatchKinematics``).
        every: Decimation [steps].
        limits: The controller's limits and ...
        params: ... its parameters, to rebuild the null-space objective ``z`` of a
            guarded law; without them (or unguarded) no unprojected arrow is drawn.

    Returns:
        The frames.
    """
    trace = run.trace
    batch = BatchKinematics(kinematics.model, kinematics.frame_id)
    n = batch.n
    linear_rows = [row for row in TASK_ROWS[run.mask] if row < 3]
    steps = frame_steps(trace.q.shape[0], every)
    q = trace.q[steps]

    # Skeleton: base, joint origins, TCP; the Jacobian of each of those points.
    poses = batch.poses(q)
    points = np.concatenate([np.zeros((steps.shape[0], 1, 3)), poses.joint_positions,
                             poses.frame_position[:, None]], axis=1)
    jacobians = batch.point_jacobians(poses, points[:, 1:])  # (F, n + 1, 3, n)
    tcp_jacobian = jacobians[:, n]

    # Ellipsoid from the linear task rows; null-space arrows.
    rotations, sigma = ellipsoid_axes(tcp_jacobian[:, linear_rows])
    half_sizes = ELLIPSOID_JOINT_STEP * sigma
    if len(linear_rows) == 2:
        half_sizes[:, 2] = PLANAR_THICKNESS
    quaternions = quaternions_xyzw(rotations)
    self_motion = np.einsum("fpij,fj->fpi", jacobians[:, :n], trace.qdot_null[steps])
    self_motion *= ARROW_HORIZON
    unprojected = np.zeros((steps.shape[0], 3))
    if limits is not None and params is not None and params.guarded:
        # All frames at once: the numpy source of the (numba-compiled) law functions.
        z = np.array([posture_velocity(at, limits.posture, params.null_gain, limits.lower,
                                       limits.upper, params.limit_margin) for at in q])
        z = z + _numpy(limit_avoidance_velocity)(q, limits.lower, limits.upper,
                                                 params.limit_margin, params.limit_gain)
        unprojected = np.einsum("fij,fj->fi", tcp_jacobian, z) * ARROW_HORIZON
    return ReachFrames(steps=steps, points=points, tcp=poses.frame_position,
                       ellipsoid_half_sizes=half_sizes, ellipsoid_quaternions=quaternions,
                       self_motion=self_motion, unprojected=unprojected)


def _numpy(function: Callable) -> Callable:
    """The plain Python/numpy function behind a numba dispatcher (itself otherwise)."""
    return getattr(function, "py_func", function)
