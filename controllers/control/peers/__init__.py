"""Peer controllers: what other stacks do, on our loop and our measurements.

- ``mink``: ``mink.solve_ik`` (a QP: frame task, posture task, configuration and
  velocity limits, solved by daqp) on the MuJoCo model of the scene
  (``controllers/control/peers/mink_controller.py``).
- ``servo``: MoveIt Servo's singularity handling, reimplemented: undamped
  pseudo-inverse, condition-number deceleration and hard stop, one velocity-cap
  scale, position-limit halt (``controllers/control/peers/servo.py``).

Both have the ``Controller`` shape of ``controllers/control/controller.py`` and return a
``rrc.law.resolved_rate.Solution`` with every field filled, so
``rrc.loop.closed_loop.run_reach`` and ``rrc.loop.metrics.summarize`` treat
them like the resolved-rate controllers. Build them with
``rrc.control.controller.make_controller("mink" | "servo", robot, mask, **overrides)``.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import TYPE_CHECKING

import numpy as np

from rrc.common.errors import InvalidInput, NonFiniteInput, UnknownName
from rrc.law.params import ControllerParams
from rrc.law.task import TASK_ROWS, Target

if TYPE_CHECKING:
    from rrc.control.controller import Controller
    from rrc.law.resolved_rate import Limits
    from rrc.models import Robot

#: The peer controllers, by name (selectable with ``--controller``).
PEER_NAMES = ("mink", "servo")

#: The ``ControllerParams`` fields each peer reads; overriding any other one is an error.
USED_PARAMS: dict[str, tuple[str, ...]] = {
    "mink": ("dt", "gain", "max_linear_speed", "max_angular_speed", "pinv_eps", "null_gain",
             "velocity_caps", "acceleration_caps", "posture"),
    "servo": ("dt", "gain", "max_linear_speed", "max_angular_speed", "velocity_caps",
              "acceleration_caps"),
}


def make_peer(name: str, robot: Robot, mask: str, **overrides: object) -> Controller:
    """Build the peer controller ``name`` for ``robot``.

    Each override goes to the peer's own parameters (``MinkParams``, ``ServoParams``)
    when it names one of their fields, else to ``ControllerParams``.

    Args:
        name: One of ``PEER_NAMES``.
        robot: The robot.
        mask: Task mask name, a key of ``rrc.law.task.TASK_ROWS``.
        **overrides: Parameter fields to change.

    Raises:
        UnknownName: ``name``, ``mask`` or an override is not known.
        InvalidInput: An override is out of range, or is a ``ControllerParams``
            field this peer does not use (it would be silently ignored).
    """
    if name == "mink":
        from rrc.control.peers.mink_controller import MinkController, MinkParams

        controller_class, peer_class = MinkController, MinkParams
    elif name == "servo":
        from rrc.control.peers.servo import ServoController, ServoParams

        controller_class, peer_class = ServoController, ServoParams
    else:
        raise UnknownName("controller", name, PEER_NAMES)
    if mask not in TASK_ROWS:
        raise UnknownName("mask", mask, TASK_ROWS)

    peer_fields = tuple(f.name for f in fields(peer_class))
    used = USED_PARAMS[name]
    peer_overrides = {key: value for key, value in overrides.items() if key in peer_fields}
    law_overrides = {key: value for key, value in overrides.items() if key not in peer_fields}
    law_fields = tuple(f.name for f in fields(ControllerParams))
    for key in law_overrides:
        if key not in law_fields:
            raise UnknownName(f"{name} controller parameter", key, used + peer_fields)
        if key not in used:
            raise InvalidInput(key, f"is not used by the {name} controller "
                                    f"(it uses: {', '.join(used + peer_fields)})")
    params = ControllerParams().with_overrides(**law_overrides)
    return controller_class(robot, params, mask, peer_class(**peer_overrides))


def peer_limits(robot: Robot, params: ControllerParams) -> Limits:
    """The joint bounds exactly as the resolved-rate controllers bind them.

    The same defaults (the robot's caps and home) and the same shape checks, so a
    peer and the guarded law are measured against the same caps.

    Raises:
        InvalidInput: A cap or posture vector has the wrong length for ``robot``.
    """
    from rrc.control.controller import ResolvedRateController

    return ResolvedRateController("limits", robot, params, "position").limits


def check_step_inputs(q: np.ndarray, qdot_prev: np.ndarray, target: Target, mask: str,
                      n: int) -> None:
    """Validate one ``solve`` call's inputs.

    Args:
        q: Joint positions [rad], shape (n,).
        qdot_prev: Previous command [rad/s], shape (n,).
        target: The goal; a ``pose`` task needs its rotation.
        mask: Task mask name.
        n: Number of joints.

    Raises:
        NonFiniteInput: ``q`` or ``qdot_prev`` holds NaN or inf.
        InvalidInput: A wrong shape, or a pose task without a target orientation.
    """
    for name, values in (("q", q), ("qdot_prev", qdot_prev)):
        if values.shape != (n,):
            raise InvalidInput(name, f"needs {n} numbers (got shape {values.shape})")
        # A finite sum means finite entries (barring overflow, checked exactly then).
        if not math.isfinite(values.sum()) and not np.isfinite(values).all():
            raise NonFiniteInput(name)
    if mask == "pose" and target.rotation is None:
        raise InvalidInput("target", "the 'pose' task needs an orientation (rpy)")


__all__ = ["PEER_NAMES", "USED_PARAMS", "check_step_inputs", "make_peer", "peer_limits"]
