"""Closed-form kinematics of an n-link planar arm (links along x, hinges about z).

An independent reference for the control law's tests: no Pinocchio involved.
"""

from __future__ import annotations

import numpy as np


class PlanarKinematics:
    """FK and Jacobian of a planar arm with the given link lengths [m]."""

    def __init__(self, lengths: tuple[float, ...] = (1.0, 1.0)):
        self.lengths = np.asarray(lengths, dtype=float)

    def update(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        angles = np.cumsum(q)
        with np.errstate(invalid="ignore"):  # the law is asked to reject non-finite q
            c, s = np.cos(angles), np.sin(angles)
        position = np.array([np.sum(self.lengths * c), np.sum(self.lengths * s), 0.0])
        rotation = np.array([[c[-1], -s[-1], 0.0], [s[-1], c[-1], 0.0], [0.0, 0.0, 1.0]])
        n = len(q)
        jacobian = np.zeros((6, n))
        for j in range(n):
            jacobian[0, j] = -np.sum(self.lengths[j:] * s[j:])
            jacobian[1, j] = np.sum(self.lengths[j:] * c[j:])
            jacobian[5, j] = 1.0
        return position, rotation, jacobian

    def placement_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        position, rotation, jacobian = self.update(q)
        placement = np.eye(4)
        placement[:3, :3] = rotation
        placement[:3, 3] = position
        return placement, jacobian

    def jacobian_time_variation(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        rates = np.cumsum(qdot)
        angles = np.cumsum(q)
        c, s = np.cos(angles), np.sin(angles)
        n = len(q)
        jdot = np.zeros((6, n))
        for j in range(n):
            jdot[0, j] = -np.sum(self.lengths[j:] * c[j:] * rates[j:])
            jdot[1, j] = -np.sum(self.lengths[j:] * s[j:] * rates[j:])
        return jdot
