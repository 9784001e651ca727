"""One robot arm: its source description, its limits, and the two models built from it.

Both the Pinocchio model and the MuJoCo spec are built from the same file
(`Robot.source`, a URDF or an MJCF), so they share the joint order, the joint
limits and the TCP frame by construction.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from rrc.common.errors import InvalidInput, NonFiniteInput

if TYPE_CHECKING:
    import mujoco
    import pinocchio as pin


@dataclass(frozen=True, eq=False)
class Robot:
    """A fixed-base serial arm and everything a controller needs to know about it.

    Arrays are stored read-only; `load_robot` shares one instance per name.

    Attributes:
        name: The robot's name (a built-in's, the robot file's ``name`` or its stem).
        source: The URDF or MJCF file both models are built from.
        joint_names: Controlled joints, in model order.
        tcp_frame: Name of the tool centre point frame (a Pinocchio frame, and a
            MuJoCo body or MJCF site, of the source).
        home: Non-singular home configuration inside the limits, shape (n,) [rad].
        lower: Lower joint position limits read from the source, shape (n,) [rad].
        upper: Upper joint position limits read from the source, shape (n,) [rad].
        velocity_caps: Joint speed caps, shape (n,) [rad/s].
        acceleration_caps: Joint acceleration caps, shape (n,) [rad/s^2].
        planar: True when the task is the TCP's world x, y only.
        demo_target: A reachable, non-trivial TCP target in the world frame
            (base at the origin), shape (3,) [m].
        named_configurations: ``"home"`` plus named (mostly singular)
            configurations, each shape (n,) [rad].
        locked_values: The source's joints that are not controlled, each with the
            value it is locked at [rad or m] (one-dof joints; free-floating, planar
            and ball joints are locked at their neutral pose, listed with 0). They
            are locked in Pinocchio and deleted (bodies kept) in MuJoCo.
        package_dirs: Folders that ``package://<package>/...`` mesh URIs resolve
            against (``DIR/<package>/...``), tried in order.
        disabled_collisions: Link pairs whose mutual collisions are not checked
            (the maker's SRDF collision matrix, as MoveIt uses it); MuJoCo
            already skips parent and child.
        joint_kinds: ``"revolute"``, ``"continuous"`` (a revolute joint without
            limits in the source, given `rrc.models.sources.CONTINUOUS_RANGE`) or
            ``"prismatic"`` (then its limits are [m] and its caps [m/s], [m/s^2])
            per controlled joint; empty means all revolute.
        robot_file: The robot file (TOML) this robot was loaded from, if any.
        dimensions: Sizes given in the robot file instead of derived from the
            model (`rrc.models.dimensions`), e.g. ``{"tool_radius": 0.1}`` [m].
        servo_tip: The frame MoveIt's move group for this arm ends at (the servo
            peer's 6-row Jacobian), when it is not the TCP; None: the TCP.
    """

    name: str
    source: Path
    joint_names: tuple[str, ...]
    tcp_frame: str
    home: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity_caps: np.ndarray
    acceleration_caps: np.ndarray
    planar: bool
    demo_target: np.ndarray
    named_configurations: Mapping[str, np.ndarray]
    locked_values: Mapping[str, float] = field(default_factory=dict)
    package_dirs: tuple[Path, ...] = ()
    disabled_collisions: tuple[tuple[str, str], ...] = ()
    joint_kinds: tuple[str, ...] = ()
    robot_file: Path | None = None
    dimensions: Mapping[str, float] = field(default_factory=dict)
    servo_tip: str | None = None

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        for name in ("home", "lower", "upper", "velocity_caps", "acceleration_caps"):
            object.__setattr__(self, name, _frozen_vector(getattr(self, name), n, name))
        object.__setattr__(self, "demo_target", _frozen_vector(self.demo_target, 3, "demo_target"))
        if not np.all(self.lower < self.upper):
            raise InvalidInput("lower", f"must be below upper for every joint of {self.name}")
        for name in ("velocity_caps", "acceleration_caps"):
            if not np.all(getattr(self, name) > 0.0):
                raise InvalidInput(name, "must be positive for every joint")
        configurations = {"home": self.home}
        for key, values in self.named_configurations.items():
            label = f"named_configurations[{key!r}]"
            q = _frozen_vector(values, n, label)
            if not np.all((self.lower <= q) & (q <= self.upper)):
                raise InvalidInput(label, "must be within the joint limits")
            configurations[key] = q
        object.__setattr__(self, "named_configurations", MappingProxyType(configurations))
        object.__setattr__(self, "locked_values", MappingProxyType(
            {str(k): float(v) for k, v in self.locked_values.items()}))
        object.__setattr__(self, "dimensions", MappingProxyType(
            {str(k): float(v) for k, v in self.dimensions.items()}))
        kinds = tuple(self.joint_kinds) or ("revolute",) * n
        if len(kinds) != n or not set(kinds) <= {"revolute", "continuous", "prismatic"}:
            raise InvalidInput("joint_kinds", f"needs {n} of revolute, continuous, prismatic")
        object.__setattr__(self, "joint_kinds", kinds)
        object.__setattr__(self, "package_dirs", tuple(Path(p) for p in self.package_dirs))

    @property
    def nq(self) -> int:
        """Number of controlled joints."""
        return len(self.joint_names)

    def limits_violation(self, q: np.ndarray) -> str | None:
        """Why ``q`` [rad] lies outside the joint limits (its first joint that does), or None."""
        for i, (x, low, high) in enumerate(zip(q, self.lower, self.upper, strict=True)):
            if not low <= x <= high:
                return (f"joint {i + 1} ({self.joint_names[i]}) = {x:.6g} rad is outside its "
                        f"limits [{low:.4f}, {high:.4f}]")
        return None

    @property
    def locked_joints(self) -> tuple[str, ...]:
        """The source's joints that are not controlled (locked at `locked_values`)."""
        return tuple(self.locked_values)

    def pinocchio_model(self) -> pin.Model:
        """A fresh Pinocchio model: joints in `joint_names` order, the others locked.

        Raises:
            ModelError: The source does not hold the expected joints or TCP frame.
        """
        from rrc.models.build import pinocchio_model

        return pinocchio_model(self)

    def mujoco_spec(self) -> mujoco.MjSpec:
        """A fresh MuJoCo spec of the robot alone (no floor, no actuators).

        Fixed-joint bodies are kept (``fusestatic`` off) so the TCP frame stays a
        body; mesh files point at real files (COLLADA converted); locked joints and
        the equalities that involve them are deleted, their bodies kept at the
        locked values (`rrc.models.build.mujoco_spec`).

        Raises:
            ModelError: The source does not hold the expected joints or TCP body.
        """
        from rrc.models.build import mujoco_spec

        return mujoco_spec(self)


def _frozen_vector(values: object, size: int, name: str) -> np.ndarray:
    """A read-only float copy of `values`, checked to be finite with shape (size,)."""
    array = np.array(values, dtype=float)
    if array.shape != (size,):
        raise InvalidInput(name, f"must have shape ({size},), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise NonFiniteInput(name)
    array.setflags(write=False)
    return array
