"""The input checks every peer's ``solve`` makes, with the resolved-rate law's messages."""

from __future__ import annotations

import math

import numpy as np

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.law.params import MAX_JOINT_POSITION
from rrc.law.task import Target


def step_inputs(q: np.ndarray, qdot_prev: np.ndarray, target: Target, mask: str, n: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """One ``solve`` call's ``q`` and ``qdot_prev`` as float arrays, validated.

    Args:
        q: Joint positions [rad], shape (n,).
        qdot_prev: Previous command [rad/s], shape (n,).
        target: The goal; a ``pose`` task needs its rotation.
        mask: Task mask name.
        n: Number of joints.

    Raises:
        NonFiniteInput: ``q`` or ``qdot_prev`` holds NaN or inf.
        InvalidInput: A wrong shape, a ``q`` entry beyond ``MAX_JOINT_POSITION`` (1e6
            rad) from 0, or a pose task without a target orientation.
    """
    q = np.asarray(q, dtype=float)
    qdot_prev = np.asarray(qdot_prev, dtype=float)
    for name, values in (("q", q), ("qdot_prev", qdot_prev)):
        if values.shape != (n,):
            raise InvalidInput(name, f"needs {n} numbers (got shape {values.shape})")
        # A finite sum means finite entries (barring overflow, checked exactly then).
        if not math.isfinite(values.sum()) and not np.isfinite(values).all():
            raise NonFiniteInput(name)
    if np.abs(q).max() > MAX_JOINT_POSITION:
        raise InvalidInput("q", f"every entry must be within +-{MAX_JOINT_POSITION:g} rad "
                                f"(got {q[np.argmax(np.abs(q))]:g})")
    if mask == "pose" and target.rotation is None:
        raise InvalidInput("target", "the 'pose' task needs an orientation (rpy)")
    return q, qdot_prev
