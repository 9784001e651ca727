"""Task space: which twist rows are controlled, the task error and the desired twist.

Twists are ordered ``[v_x, v_y, v_z, w_x, w_y, w_z]`` in the world frame
(Pinocchio's LOCAL_WORLD_ALIGNED convention at the TCP).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.law.kernel_cache import kernel
from rrc.law.names import TASK_ROWS

#: A target with a coordinate farther than this from the base (the world origin) is bad
#: input [m]: no arm here reaches 2 m, and an error near 1e308 m would overflow the law.
MAX_TARGET_DISTANCE = 100.0


@dataclass(frozen=True)
class Target:
    """A TCP goal in the world frame.

    Attributes:
        position: Target TCP position [m], shape (3,).
        rotation: Target TCP orientation (3x3 rotation matrix), or ``None`` when
            only the position is controlled.
        vector: (12,) read-only ``[position, rotation row by row]`` as the compiled
            law reads them (the identity stands in for a missing rotation).
    """

    position: np.ndarray
    rotation: np.ndarray | None = None
    vector: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Own read-only copies: a target cannot change under a running reach, and the
        # compiled law always sees the same array type.
        position = np.array(self.position, dtype=float).reshape(-1)
        position.setflags(write=False)
        if position.shape != (3,):
            raise InvalidInput("target", f"needs 3 numbers x y z [m] (got {position.size})")
        if not np.all(np.isfinite(position)):
            raise NonFiniteInput("target")
        farthest = float(np.max(np.abs(position)))
        if farthest > MAX_TARGET_DISTANCE:  # far beyond any arm; its error would overflow
            raise InvalidInput("target", f"every coordinate must be within "
                                         f"+-{MAX_TARGET_DISTANCE:g} m of the base at the origin "
                                         f"(got {farthest:.3g} m)")
        object.__setattr__(self, "position", position)
        if self.rotation is not None:
            rotation = np.array(self.rotation, dtype=float)
            rotation.setflags(write=False)
            if rotation.shape != (3, 3) or not np.all(np.isfinite(rotation)):
                raise InvalidInput("rotation", "must be a finite 3x3 rotation matrix")
            if (not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6)
                    or np.linalg.det(rotation) < 0.0):
                raise InvalidInput("rotation", "must be a rotation matrix: orthonormal, det +1")
            object.__setattr__(self, "rotation", rotation)
        vector = np.concatenate((position, (np.eye(3) if self.rotation is None
                                            else self.rotation).reshape(-1)))
        vector.setflags(write=False)
        object.__setattr__(self, "vector", vector)

    @staticmethod
    def from_rpy(position: np.ndarray, rpy: np.ndarray | None, field: str = "rpy") -> Target:
        """Build a target from a position [m] and optional roll, pitch, yaw [rad].

        ``field`` names the angles in errors (the CLI passes ``--rpy``).
        """
        if rpy is None:
            return Target(position)
        rpy = np.asarray(rpy, dtype=float).reshape(-1)
        if rpy.shape != (3,):
            raise InvalidInput(field, f"needs 3 numbers roll pitch yaw [rad] (got {rpy.size})")
        if not np.all(np.isfinite(rpy)):
            raise NonFiniteInput(field)
        return Target(position, pin.rpy.rpyToMatrix(rpy))


def task_mask(planar: bool, orientation: bool) -> str:
    """Name the task mask for a robot kind and a target kind."""
    if planar:
        if orientation:
            raise InvalidInput("--rpy", "a planar arm controls x and y only; leave --rpy out")
        return "planar_xy"
    return "pose" if orientation else "position"


@kernel
def rotation_error(target_rotation: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``log3(R_target R^T)``: the world-frame rotation vector from ``rotation`` to the target.

    Args:
        target_rotation: (3, 3) target rotation matrix.
        rotation: (3, 3) current rotation matrix.

    Returns:
        (3,) axis * angle [rad], angle in [0, pi]; equal to Pinocchio's ``log3``.
    """
    R = np.empty((3, 3))  # target_rotation @ rotation.T, as loops (numba's '@' is slow to compile)
    for i in range(3):
        for j in range(3):
            R[i, j] = (target_rotation[i, 0] * rotation[j, 0]
                       + target_rotation[i, 1] * rotation[j, 1]
                       + target_rotation[i, 2] * rotation[j, 2])
    cos_angle = min(max(0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0), -1.0), 1.0)
    angle = math.acos(cos_angle)
    skew = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # 2 sin(a) axis
    if angle < 1e-4:  # small angle: angle / (2 sin angle) = 1/2 (1 + angle^2 / 6) + ...
        return 0.5 * (1.0 + angle * angle / 6.0) * skew
    if angle < math.pi - 1e-4:
        return angle / (2.0 * math.sin(angle)) * skew
    # Near pi sin(angle) vanishes: the axis comes from the symmetric part,
    # (R + R^T) / 2 = cos(a) I + (1 - cos(a)) axis axis^T; the skew part gives the sign.
    symmetric = 0.5 * (R + R.T)
    k = int(np.argmax(np.diag(symmetric)))
    axis = symmetric[:, k] - cos_angle * np.eye(3)[:, k]
    axis /= np.sqrt(np.sum(axis * axis))
    if np.sum(axis * skew) < 0.0:
        axis = -axis
    return angle * axis


@kernel
def screw_position_error(position_error: np.ndarray, rotation_error: np.ndarray) -> np.ndarray:
    """The linear part of the SE(3) error, world-aligned at the TCP: ``V^-1(w) e_p``.

    With ``T`` the TCP pose and ``T_t`` the target, the body twist
    ``xi = log6(T^-1 T_t)`` moves the frame along the SE(3) geodesic to the target
    (``T exp(s xi)``, ``s`` from 0 to 1: one turn about one fixed screw axis). Its
    linear part in world axes is ``R v_b = V^-1(w) (p_t - p)``, ``w`` the world-frame
    rotation error (``rotation_error``) and ``V^-1(w) = I - [w]/2 + c [w]^2``,
    ``c = (1 - (a/2) cot(a/2)) / a^2``, ``a = |w|`` (Lynch and Park, *Modern Robotics*,
    eq. 3.92; Pinocchio's ``log6``). It equals ``position_error`` when the frame has no
    turning left to do.

    Args:
        position_error: (3,) ``p_t - p`` [m].
        rotation_error: (3,) ``w`` [rad], angle in [0, pi].

    Returns:
        (3,) [m].
    """
    w, e = rotation_error, position_error
    angle = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if angle < 1e-3:  # (a/2) cot(a/2) = 1 - a^2/12 - a^4/720 - ...
        c = 1.0 / 12.0 + angle * angle / 720.0
    else:
        half = 0.5 * angle
        c = (1.0 - half * math.cos(half) / math.sin(half)) / (angle * angle)
    we = np.array([w[1] * e[2] - w[2] * e[1], w[2] * e[0] - w[0] * e[2],
                   w[0] * e[1] - w[1] * e[0]])
    wwe = np.array([w[1] * we[2] - w[2] * we[1], w[2] * we[0] - w[0] * we[2],
                    w[0] * we[1] - w[1] * we[0]])
    return e - 0.5 * we + c * wwe


def task_error(position: np.ndarray, rotation: np.ndarray, target: Target) -> np.ndarray:
    """Full 6-D task error in the world frame.

    Args:
        position: Current TCP position [m].
        rotation: Current TCP rotation matrix.
        target: The goal.

    Returns:
        ``[target - position [m], rotation_error(R_target, R) [rad]]``; the angular part is
        zero when the target has no orientation.
    """
    error = np.zeros(6)
    error[:3] = target.position - position
    if target.rotation is not None:
        error[3:] = rotation_error(target.rotation, np.asarray(rotation, dtype=float))
    return error


def speed_limit_scale(twist: np.ndarray, mask: str, max_linear: float, max_angular: float
                      ) -> float:
    """``twist_speed_scale`` for a twist with the rows of task mask ``mask``."""
    return twist_speed_scale(np.ascontiguousarray(twist, dtype=float),
                             min(len(TASK_ROWS[mask]), 3), max_linear, max_angular)


@kernel
def twist_speed_scale(twist: np.ndarray, n_linear: int, max_linear: float, max_angular: float
                      ) -> float:
    """Scale that brings a masked twist within the task-space speed limits.

    Applied to the twist the command will actually produce (``J q_dot``), not to
    the demand: a component the arm cannot produce near a singularity then
    does not slow the components it can.

    Args:
        twist: Masked twist: ``n_linear`` linear rows [m/s], then any angular rows [rad/s].
        n_linear: Number of linear rows (2 or 3).
        max_linear: Linear speed limit [m/s].
        max_angular: Angular speed limit [rad/s].

    Returns:
        ``min(1, max_linear / |v|, max_angular / |w|)``: one scale, direction kept.
    """
    linear = 0.0
    for i in range(n_linear):
        linear += twist[i] * twist[i]
    angular = 0.0
    for i in range(n_linear, twist.shape[0]):
        angular += twist[i] * twist[i]
    scale = 1.0
    if linear > max_linear * max_linear:
        scale = max_linear / math.sqrt(linear)
    if angular * scale * scale > max_angular * max_angular:
        scale = max_angular / math.sqrt(angular)
    return scale
