"""``make_controller``: any controller by name, bound to a robot and a task mask."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields

import numpy as np

from rrc.common.errors import InvalidInput, UnknownName
from rrc.control.controller import Controller, ResolvedRateController
from rrc.control.names import CONTROLLER_NAMES, PEER_NAMES, PRESETS
from rrc.law.names import TASK_ROWS
from rrc.law.params import ControllerParams
from rrc.models import Robot
from rrc.scenes.obstacles import SceneObstacle

#: The ``ControllerParams`` fields each peer reads; overriding any other one is an error.
USED_PARAMS: dict[str, tuple[str, ...]] = {
    "mink": ("dt", "gain", "max_linear_speed", "max_angular_speed", "pinv_eps", "null_gain",
             "velocity_caps", "acceleration_caps", "posture"),
    "pink": ("dt", "gain", "max_linear_speed", "max_angular_speed", "pinv_eps", "null_gain",
             "velocity_caps", "acceleration_caps", "posture"),
    "servo": ("dt", "gain", "max_linear_speed", "max_angular_speed", "velocity_caps",
              "acceleration_caps"),
}


def make_controller(name: str, robot: Robot, mask: str | None = None, *,
                    table: bool | None = None, obstacles: Sequence[SceneObstacle] | None = None,
                    **overrides: object) -> Controller:
    """Build a named controller for ``robot``.

    Args:
        name: One of ``CONTROLLER_NAMES``.
        robot: The robot.
        mask: Task mask name, a key of ``TASK_ROWS``: ``planar_xy``, ``position`` or
            ``pose`` (the TCP's orientation too: targets need a rotation). Default:
            ``planar_xy`` for a planar arm, else ``position``.
        table: The world's table, as ``rrc.scenes.scene.build_scene`` (None: the
            robot's default), for the guarded law's collision dampers.
        obstacles: The world's declared obstacles, for the same.
        **overrides: ``ControllerParams`` fields to change (e.g. ``velocity_caps``);
            for a peer also its own parameters (see ``make_peer``).

    Raises:
        UnknownName: ``name`` or an override is not known.
        InvalidInput: An override is out of range.
    """
    if mask is None:
        mask = "planar_xy" if robot.planar else "position"
    if name in PEER_NAMES:
        return make_peer(name, robot, mask, **overrides)
    if name not in PRESETS:
        raise UnknownName("controller", name, CONTROLLER_NAMES)
    for key, chosen in PRESETS[name].items():  # what the name means cannot be overridden
        if key in overrides and overrides[key] != chosen:
            if key == "policy" and name == "guarded":
                continue  # the guarded law takes any inverse policy
            raise InvalidInput(key, f"the {name!r} controller is {key} = {chosen!r} by definition "
                               f"(got {overrides[key]!r}); for another inverse policy with "
                               f"the guards use the 'guarded' controller")
    params = ControllerParams().with_overrides(**{**PRESETS[name], **overrides})
    return ResolvedRateController(name, robot, params, mask, table=table, obstacles=obstacles)


def make_peer(name: str, robot: Robot, mask: str, **overrides: object) -> Controller:
    """Build the peer controller ``name`` for ``robot``.

    Each override goes to the peer's own parameters (``MinkParams``, ``PinkParams``,
    ``ServoParams``) when it names one of their fields, else to ``ControllerParams``.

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
    elif name == "pink":
        from rrc.control.peers.pink_controller import PinkController, PinkParams

        controller_class, peer_class = PinkController, PinkParams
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


def non_default_params(name: str, params: ControllerParams) -> dict[str, object]:
    """The law parameters that differ from what controller ``name`` has by default.

    JSON-ready (vectors as lists): what a run's result records, so that two runs under
    one controller name can be told apart.
    """
    base = ControllerParams().with_overrides(**PRESETS.get(name, {}))
    changed: dict[str, object] = {}
    for field in fields(ControllerParams):
        value, default = getattr(params, field.name), getattr(base, field.name)
        if isinstance(value, np.ndarray) or isinstance(default, np.ndarray):
            if value is None or default is None or not np.array_equal(value, default):
                changed[field.name] = None if value is None else value.tolist()
        elif value != default:
            changed[field.name] = value
    return changed
