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

from rrc.common.errors import InvalidInput, ModelError, NonFiniteInput

if TYPE_CHECKING:
    import mujoco
    import pinocchio as pin

PACKAGE_SCHEME = "package://"


@dataclass(frozen=True, eq=False)
class Robot:
    """A fixed-base serial arm and everything a controller needs to know about it.

    Arrays are stored read-only; `load_robot` shares one instance per name.

    Attributes:
        name: Registry name (``"planar2"``, ``"panda"``, ``"ur5"``).
        source: The URDF or MJCF file both models are built from.
        joint_names: Controlled joints, in model order.
        tcp_frame: Name of the tool centre point frame (a Pinocchio frame and a
            MuJoCo body of the source).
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
        locked_joints: Joints of the source that are not controlled; they are
            locked at 0 in Pinocchio and deleted (bodies kept) in MuJoCo.
        package_dir: Folder that ``package://<package>/...`` mesh URIs resolve
            against, or None when the source has no such URIs.
        disabled_collisions: Link pairs whose mutual collisions are not checked
            (the maker's SRDF collision matrix, as MoveIt uses it); MuJoCo
            already skips parent and child.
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
    locked_joints: tuple[str, ...] = ()
    package_dir: Path | None = field(default=None)
    disabled_collisions: tuple[tuple[str, str], ...] = ()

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

    def pinocchio_model(self) -> pin.Model:
        """A fresh Pinocchio model: joints in `joint_names` order, locked joints at 0.

        Raises:
            ModelError: The source does not hold the expected joints or TCP frame.
        """
        model = load_pinocchio_model(self.source, self.locked_joints)
        names = tuple(model.names[1:])
        if names != self.joint_names:
            raise ModelError(f"{self.source}: Pinocchio joints {names} != {self.joint_names}")
        if not model.existFrame(self.tcp_frame):
            raise ModelError(f"{self.source}: no frame {self.tcp_frame!r}")
        return model

    def mujoco_spec(self) -> mujoco.MjSpec:
        """A fresh MuJoCo spec of the robot alone (no floor, no actuators).

        Fixed-joint bodies are kept (``fusestatic`` off) so the TCP frame stays a
        body; ``package://`` mesh URIs point at real files; locked joints and the
        equalities that involve them are deleted, their bodies kept.

        Raises:
            ModelError: The source does not hold the expected joints or TCP body.
        """
        import mujoco

        spec = mujoco.MjSpec.from_file(str(self.source))
        spec.compiler.fusestatic = False
        for mesh in spec.meshes:
            mesh.file = self._resolve_uri(mesh.file)
        for equality in list(spec.equalities):
            if {equality.name1, equality.name2} & set(self.locked_joints):
                spec.delete(equality)
        for name in self.locked_joints:
            spec.delete(spec.joint(name))
        names = tuple(joint.name for joint in spec.joints)
        if names != self.joint_names:
            raise ModelError(f"{self.source}: MuJoCo joints {names} != {self.joint_names}")
        if spec.body(self.tcp_frame) is None:
            raise ModelError(f"{self.source}: no body {self.tcp_frame!r}")
        return spec

    def _resolve_uri(self, uri: str) -> str:
        """A mesh file path with a ``package://`` prefix replaced by `package_dir`."""
        if not uri.startswith(PACKAGE_SCHEME):
            return uri
        if self.package_dir is None:
            raise ModelError(f"{self.source}: {uri} needs a package_dir")
        return str(self.package_dir / uri.removeprefix(PACKAGE_SCHEME))


def load_pinocchio_model(source: Path, locked_joints: tuple[str, ...] = ()) -> pin.Model:
    """Parse a URDF or MJCF file into a Pinocchio model, locking some joints at 0.

    Args:
        source: A ``.urdf`` or ``.xml`` (MJCF) file.
        locked_joints: Joint names to remove with `pin.buildReducedModel`, locked
            at the neutral configuration (0 for revolute and prismatic joints).

    Raises:
        ModelError: The file type is unknown or a locked joint does not exist.
    """
    import pinocchio as pin

    if source.suffix == ".urdf":
        model = pin.buildModelFromUrdf(str(source))
    elif source.suffix == ".xml":
        model = pin.buildModelFromMJCF(str(source))
    else:
        raise ModelError(f"{source}: expected a .urdf or an MJCF .xml file")
    if not locked_joints:
        return model
    missing = [name for name in locked_joints if not model.existJointName(name)]
    if missing:
        raise ModelError(f"{source}: no joints {missing} to lock")
    ids = [model.getJointId(name) for name in locked_joints]
    return pin.buildReducedModel(model, ids, pin.neutral(model))


def _frozen_vector(values: object, size: int, name: str) -> np.ndarray:
    """A read-only float copy of `values`, checked to be finite with shape (size,)."""
    array = np.array(values, dtype=float)
    if array.shape != (size,):
        raise InvalidInput(name, f"must have shape ({size},), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise NonFiniteInput(name)
    array.setflags(write=False)
    return array
