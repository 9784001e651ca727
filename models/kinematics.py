"""TCP forward kinematics and Jacobians of one robot, computed by Pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from rrc.models.build import tcp_frame_id
from rrc.models.robot import Robot

WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class Kinematics:
    """Pinocchio forward kinematics and TCP Jacobian for one robot (owns a pin.Data scratch).

    Jacobians are ``LOCAL_WORLD_ALIGNED``: they map joint velocities [rad/s] to
    the TCP twist ``[v; w]`` — the TCP origin's linear velocity [m/s] and the
    angular velocity [rad/s], both in world axes. Every returned array is a fresh
    copy the caller may keep. Not thread-safe: one instance per thread.

    Attributes:
        robot: The robot described.
        model: Its Pinocchio model (joints in ``robot.joint_names`` order).
        data: The Pinocchio scratch data the calls overwrite.
        frame_id: Pinocchio id of ``robot.tcp_frame``.
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        self.model = robot.pinocchio_model()
        self.data = self.model.createData()
        self.frame_id = tcp_frame_id(self.model, robot.tcp_frame)
        # The TCP's placement in ``data.oMf``, which Pinocchio updates in place: a reference
        # to the element, not a copy (indexing the vector each step cost ~0.3 us).
        self._tcp_placement = self.data.oMf[self.frame_id]

    def tcp_pose(self, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) [m] and rotation (3, 3) in the world frame at `q` [rad]."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        placement = pin.updateFramePlacement(self.model, self.data, self.frame_id)
        return placement.translation.copy(), placement.rotation.copy()

    def tcp_jacobian(self, q: ArrayLike) -> np.ndarray:
        """TCP Jacobian (6, n) at `q` [rad], rows ``[v; w]``, world-aligned."""
        q = np.asarray(q, dtype=float)
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id, WORLD_ALIGNED)

    def update(self, q: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TCP position (3,) [m], rotation (3, 3) and Jacobian (6, n) at `q` [rad], one pass."""
        placement, jacobian = self.placement_and_jacobian(np.asarray(q, dtype=float))
        return placement[:3, 3].copy(), placement[:3, :3].copy(), jacobian

    def placement_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP placement (4, 4) homogeneous [m] and Jacobian (6, n) at float `q` [rad].

        One `pin.computeFrameJacobian` pass, which also places the TCP frame
        (its placement is then read from ``data.oMf``); this measured faster
        than `pin.computeJointJacobians` + `pin.updateFramePlacement` +
        `pin.getFrameJacobian` (1.4 against 2.3 us on panda). The law's hot path.
        """
        jacobian = pin.computeFrameJacobian(self.model, self.data, q, self.frame_id,
                                            WORLD_ALIGNED)
        return self._tcp_placement.homogeneous, jacobian

    def jacobian_time_variation(self, q: ArrayLike, qdot: ArrayLike) -> np.ndarray:
        """Time derivative (6, n) of `tcp_jacobian` along `qdot` [rad/s] at `q` [rad].

        Units: [m/s per rad/s] per second for the ``v`` rows, [1/s] for the ``w`` rows.
        """
        q = np.asarray(q, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, qdot)
        pin.updateFramePlacement(self.model, self.data, self.frame_id)
        return pin.getFrameJacobianTimeVariation(
            self.model, self.data, self.frame_id, WORLD_ALIGNED
        )
