"""Forward kinematics of many configurations at once, in numpy, from a Pinocchio model.

The recorder draws the arm at hundreds of recorded configurations; calling
Pinocchio per configuration costs ~5-30 us in Python overhead alone, while one
vectorized pass over all of them costs about as much as one call. Only 1-DOF
revolute and prismatic joints are handled (every robot of this project); the
results match Pinocchio to rounding (``tests/test_recording_frames.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from rrc.common.errors import ModelError

_REVOLUTE = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
             "JointModelRZ": (0.0, 0.0, 1.0)}
_PRISMATIC = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0),
              "JointModelPZ": (0.0, 0.0, 1.0)}


class ChainPoses(NamedTuple):
    """World placements of every joint and of one frame, for F configurations.

    Attributes:
        joint_rotations: (F, n, 3, 3) joint frame orientations.
        joint_positions: (F, n, 3) joint origins [m].
        joint_axes: (F, n, 3) joint axes, world frame (unit).
        frame_position: (F, 3) position of the frame [m].
    """

    joint_rotations: np.ndarray
    joint_positions: np.ndarray
    joint_axes: np.ndarray
    frame_position: np.ndarray


class BatchKinematics:
    """Vectorized forward kinematics and linear Jacobians of one Pinocchio model.

    Args:
        model: A Pinocchio model of 1-DOF revolute or prismatic joints.
        frame_id: The frame whose position and Jacobian are wanted (the TCP).

    Raises:
        ModelError: A joint is of another type.
    """

    def __init__(self, model: pin.Model, frame_id: int):
        self.n = model.njoints - 1
        self.parents = [int(model.parents[j]) - 1 for j in range(1, model.njoints)]
        self.placement_rotations = np.array([model.jointPlacements[j].rotation
                                             for j in range(1, model.njoints)])
        self.placement_translations = np.array([model.jointPlacements[j].translation
                                                for j in range(1, model.njoints)])
        axes, revolute = [], []
        for j in range(1, model.njoints):
            kind = model.joints[j].shortname()
            if kind == "JointModelRevoluteUnaligned":
                axes.append(np.asarray(model.joints[j].axis, dtype=float))
                revolute.append(True)
            elif kind in _REVOLUTE or kind in _PRISMATIC:
                axes.append(np.array(_REVOLUTE.get(kind) or _PRISMATIC[kind]))
                revolute.append(kind in _REVOLUTE)
            else:
                raise ModelError(f"batch kinematics handles 1-DOF revolute and prismatic joints "
                                 f"(joint {model.names[j]!r} is {kind})")
        self.local_axes = np.array(axes)
        self.revolute = np.array(revolute)
        frame = model.frames[frame_id]
        self.frame_joint = int(frame.parentJoint) - 1
        self.frame_translation = np.array(frame.placement.translation)
        # ancestors[i, j]: joint j moves joint i's origin (j is i or supports it).
        self.ancestors = np.zeros((self.n, self.n), dtype=bool)
        for i in range(self.n):
            j = i
            while j >= 0:
                self.ancestors[i, j] = True
                j = self.parents[j]

    def poses(self, q: np.ndarray) -> ChainPoses:
        """Joint and frame placements at each row of ``q`` (F, n) [rad or m]."""
        count = q.shape[0]
        rotations = np.zeros((count, self.n, 3, 3))
        positions = np.zeros((count, self.n, 3))
        for j in range(self.n):
            parent = self.parents[j]
            if parent < 0:
                base_rotation = np.broadcast_to(np.eye(3), (count, 3, 3))
                base_position = np.zeros((count, 3))
            else:
                base_rotation, base_position = rotations[:, parent], positions[:, parent]
            rotation = base_rotation @ self.placement_rotations[j]
            position = base_position + base_rotation @ self.placement_translations[j]
            axis = self.local_axes[j]
            if self.revolute[j]:
                rotation = rotation @ _axis_rotations(axis, q[:, j])
            else:
                position = position + (rotation @ axis) * q[:, j, None]
            rotations[:, j], positions[:, j] = rotation, position
        axes = np.einsum("fnij,nj->fni", rotations, self.local_axes)
        frame_position = (positions[:, self.frame_joint]
                          + rotations[:, self.frame_joint] @ self.frame_translation)
        return ChainPoses(rotations, positions, axes, frame_position)

    def point_jacobians(self, poses: ChainPoses, points: np.ndarray) -> np.ndarray:
        """Linear Jacobians (F, P, 3, n) of points rigidly attached to joints.

        Args:
            poses: From ``poses``.
            points: (F, P, 3) world points; point ``p`` rides on joint ``p``
                (``P <= n``) or, for ``p == n``, on the frame's joint.

        Returns:
            ``d point / d q`` [m/rad] (revolute: ``axis_j x (point - origin_j)``;
            prismatic: ``axis_j``), zero for joints that do not move the point.
        """
        count, num_points = points.shape[:2]
        carriers = [p if p < self.n else self.frame_joint for p in range(num_points)]
        lever = points[:, :, None, :] - poses.joint_positions[:, None, :, :]  # (F, P, n, 3)
        axes = np.broadcast_to(poses.joint_axes[:, None], lever.shape)
        columns = np.where(self.revolute[None, None, :, None], np.cross(axes, lever), axes)
        columns = columns * self.ancestors[carriers][None, :, :, None]
        return np.swapaxes(columns, 2, 3).reshape(count, num_points, 3, self.n)


def _axis_rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations about one unit ``axis`` by each of ``angles`` [rad] (Rodrigues)."""
    x, y, z = axis
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    sin, cos = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + sin * skew + (1.0 - cos) * (skew @ skew)
