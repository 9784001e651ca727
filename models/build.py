"""The two consumers of one robot description: a reduced Pinocchio model and a MuJoCo spec.

Both are built from the same `rrc.models.sources.Source` (the URDF text rewritten
once, or the MJCF file), and both keep exactly the robot's controlled joints,
in its order, with its limits:

- Pinocchio: every other joint is locked with `pin.buildReducedModel` at the
  robot's ``locked_values`` (0 or the nearest limit by default; free-floating,
  planar and ball joints at their neutral pose); the limits of the controlled
  joints are set to the robot's (so a ``limits`` override and the range given to
  continuous joints hold in both models).
- MuJoCo: every other joint is deleted, its child body kept and placed at the
  locked value (the joint's motion baked into the body's pose); the equalities
  (URDF ``<mimic>``) and tendons that involve a deleted joint, and an MJCF's own
  actuators, sensors and keyframes, are deleted; fixed-joint bodies are kept
  (``fusestatic`` off) so a TCP link or frame stays a body. COLLADA meshes are
  converted (`rrc.models.sources.dae_mesh`).
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypeVar

import numpy as np

from rrc.common.errors import ModelError
from rrc.models.sources import Source, SourceError, read_source

if TYPE_CHECKING:
    import mujoco
    import pinocchio as pin

T = TypeVar("T")
#: What MuJoCo's URDF parser warns for a joint whose range has lower = upper.
EQUAL_LIMITS_WARNING = "has equal lower and upper limits"


class Description(Protocol):
    """What the two builders read of a robot (`rrc.models.robot.Robot` has it all)."""

    source: Path
    package_dirs: tuple[Path, ...]
    joint_names: tuple[str, ...]
    locked_values: Mapping[str, float]
    lower: np.ndarray
    upper: np.ndarray
    tcp_frame: str

#: Pinocchio joint models of one degree of freedom the controller can drive.
REVOLUTE_KINDS = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
PRISMATIC_KINDS = ("JointModelPX", "JointModelPY", "JointModelPZ",
                   "JointModelPrismaticUnaligned")
UNBOUNDED_KINDS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
                   "JointModelRevoluteUnboundedUnaligned")


def joint_kind(model: pin.Model, joint_id: int) -> str:
    """``"revolute"``, ``"prismatic"``, ``"continuous"`` (unbounded revolute) or ``"other"``."""
    name = model.joints[joint_id].shortname()
    if name in REVOLUTE_KINDS:
        return "revolute"
    if name in PRISMATIC_KINDS:
        return "prismatic"
    if name in UNBOUNDED_KINDS:
        return "continuous"
    return "other"


def full_pinocchio_model(source: Source) -> pin.Model:
    """Pinocchio's model of the whole source, nothing locked.

    Raises:
        SourceError: Pinocchio cannot parse it (its message, first line).
    """
    import pinocchio as pin

    with native_stderr() as printed:
        try:
            if source.kind == "urdf":
                model = pin.buildModelFromXML(source.text)
            else:
                model = pin.buildModelFromMJCF(str(source.path))
            error = None
        except Exception as caught:  # Pinocchio raises ValueError/RuntimeError/IndexError
            error = caught
    if error is None:
        return model
    # urdfdom prints the reason ("Error:   Joint [j] is of type REVOLUTE but it does not
    # specify limits") on the process's stderr and raises a vaguer one.
    reasons = [line.strip().removeprefix("Error:").strip() for line in printed
               if line.strip().startswith("Error:")]
    reason = reasons[0] if reasons else _first_line(error)
    raise SourceError("source", f"Pinocchio cannot read {source.path.name}: {reason[:200]}")


@contextlib.contextmanager
def native_stderr() -> Iterator[list[str]]:
    """Capture what native code writes on file descriptor 2 (the lines, after the block).

    urdfdom, inside Pinocchio, prints its parse errors there: they would show as extra
    lines beside the one-line error the user gets.
    """
    sys.stderr.flush()
    lines: list[str] = []
    saved = os.dup(2)
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            capture.seek(0)
            lines.extend(capture.read().decode(errors="replace").splitlines())


def reference_configuration(model: pin.Model, values: Mapping[str, float]) -> np.ndarray:
    """The neutral configuration of `model` with some one-dof joints set to `values` [rad, m]."""
    import pinocchio as pin

    q = pin.neutral(model)
    for name, value in values.items():
        if not model.existJointName(name):
            continue
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 1:
            q[joint.idx_q] = value
        elif joint.nq == 2 and joint.nv == 1:  # unbounded revolute: (cos, sin)
            q[joint.idx_q:joint.idx_q + 2] = np.cos(value), np.sin(value)
    return q


def pinocchio_model(robot: Description) -> pin.Model:
    """A fresh Pinocchio model of `robot`: its joints only, in its order, with its limits.

    Raises:
        ModelError: The source does not hold the expected joints or TCP frame.
    """
    import pinocchio as pin

    source = _source(robot)
    full = _model_error(full_pinocchio_model, source)
    locked = [i for i in range(1, full.njoints) if full.names[i] not in robot.joint_names]
    model = full
    if locked:
        reference = reference_configuration(full, robot.locked_values)
        if source.kind == "mjcf":
            _mjcf_free_poses(full, source, reference)
        _rename_shadowing_joints(full, locked)
        model = pin.buildReducedModel(full, locked, reference)
    names = tuple(model.names[1:])
    if names != robot.joint_names:
        raise ModelError(f"{robot.source}: Pinocchio joints {names} != {robot.joint_names}")
    if model.nq != model.nv:
        raise ModelError(f"{robot.source}: a controlled joint has nq != nv in Pinocchio")
    if not model.existFrame(robot.tcp_frame):
        raise ModelError(f"{robot.source}: no frame {robot.tcp_frame!r}")
    model.lowerPositionLimit = np.array(robot.lower, dtype=float)
    model.upperPositionLimit = np.array(robot.upper, dtype=float)
    return model


def _mjcf_free_poses(model: pin.Model, source: Source, q: np.ndarray) -> None:
    """Set an MJCF's free and ball joints in `q` to MuJoCo's initial pose (its qpos0).

    Pinocchio places an MJCF free body by its free joint alone (neutral: the origin);
    MuJoCo, once the free joint is deleted, leaves the body where the file puts it.
    MuJoCo quaternions are (w, x, y, z), Pinocchio's (x, y, z, w).
    """
    for name, qpos0 in _mjcf_qpos0(source).items():
        if not model.existJointName(name):
            continue
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 7 and len(qpos0) == 7:
            q[joint.idx_q:joint.idx_q + 7] = [*qpos0[:3], *qpos0[4:7], qpos0[3]]
        elif joint.nq == 4 and len(qpos0) == 4:
            q[joint.idx_q:joint.idx_q + 4] = [*qpos0[1:4], qpos0[0]]


@functools.lru_cache(maxsize=32)
def _mjcf_qpos0(source: Source) -> dict[str, np.ndarray]:
    """MuJoCo's initial configuration of each free and ball joint of an MJCF source."""
    import mujoco

    model = raw_mujoco_spec(source).compile()
    poses = {}
    free, ball = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
    for joint in range(model.njnt):
        kind = int(model.jnt_type[joint])  # numpy ints are not `in` a tuple of mjtJoint
        if kind in (free, ball):
            size = 7 if kind == free else 4
            address = model.jnt_qposadr[joint]
            poses[model.joint(joint).name] = model.qpos0[address:address + size].copy()
    return poses


def _rename_shadowing_joints(model: pin.Model, joints: Iterable[int]) -> None:
    """Rename the joints to lock whose name is also another frame's.

    so100 has a ``gripper`` joint and a ``gripper`` link: locked, the joint becomes a
    frame named like the link, and `pin.buildReducedModel` then fails with "Several
    frames match the filter".
    """
    import pinocchio as pin

    for joint in joints:
        name = model.names[joint]
        if sum(frame.name == name for frame in model.frames) < 2:
            continue
        renamed = f"{name}@locked"
        model.names[joint] = renamed
        for index, frame in enumerate(model.frames):
            if frame.name == name and frame.type == pin.FrameType.JOINT:
                frame.name = renamed
                model.frames[index] = frame


def raw_mujoco_spec(source: Source) -> mujoco.MjSpec:
    """MuJoCo's spec of the whole source (nothing deleted), meshes resolved and converted.

    Raises:
        SourceError: MuJoCo cannot parse it (its message, first line).
    """
    import mujoco

    warnings: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(warnings.append)
    try:
        if source.kind == "urdf":
            spec = mujoco.MjSpec.from_string(source.text)
        else:
            spec = mujoco.MjSpec.from_file(str(source.path))
    except Exception as error:
        raise SourceError("source", f"MuJoCo cannot read {source.path.name}: "
                                    f"{_first_line(error)}") from None
    finally:
        mujoco.set_mju_user_warning(previous)
    for warning in warnings:
        # A range with lower = upper is ours to handle (robot_file: such a joint is locked
        # unless the robot file names it and gives its range); anything else MuJoCo says
        # about the source still reaches the user, once, on stderr.
        if EQUAL_LIMITS_WARNING not in warning:
            print(f"MuJoCo: {source.path.name}: {warning}", file=sys.stderr)
    spec.compiler.fusestatic = False
    if source.kind == "urdf":
        from rrc.models.sources import dae_mesh

        repair_inertias(spec)

        for mesh in spec.meshes:
            if mesh.file.lower().endswith(".dae"):
                vertices, faces = dae_mesh(Path(mesh.file))
                mesh.file = ""
                mesh.uservert = vertices.ravel().tolist()
                mesh.userface = faces.ravel().tolist()
    return spec


def repair_inertias(spec: mujoco.MjSpec) -> list[str]:
    """Make every URDF inertia one MuJoCo accepts; returns the bodies changed.

    MuJoCo refuses an inertia matrix that is not positive definite (tiago's
    ``base_antenna_left_link``: ixy > ixx) or breaks the triangle inequality of its
    principal moments; Pinocchio takes them (its kinematics do not use them).
    Such a matrix is replaced by the nearest one with principal moments at least
    1e-6 of the largest (and 1e-12 kg m^2) that satisfy the triangle inequality.
    Only the simulated dynamics of those links change, which are tiny in practice.
    """
    changed = []
    for body in spec.bodies:
        values = np.array(body.fullinertia, dtype=float)
        if body is spec.worldbody or not np.all(np.isfinite(values)):
            continue
        xx, yy, zz, xy, xz, yz = values
        matrix = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        moments, axes = np.linalg.eigh(matrix)
        floor = max(1e-12, 1e-6 * float(np.abs(moments).max(initial=0.0)))
        fixed = np.maximum(moments, floor)
        for i in range(3):  # triangle inequality: each moment <= the sum of the others
            others = fixed.sum() - fixed[i]
            fixed[i] = min(fixed[i], others)
        if np.allclose(fixed, moments, rtol=0.0, atol=0.0):
            continue
        repaired = axes @ np.diag(fixed) @ axes.T
        body.fullinertia = [repaired[0, 0], repaired[1, 1], repaired[2, 2], repaired[0, 1],
                            repaired[0, 2], repaired[1, 2]]
        changed.append(body.name)
    return changed


def mujoco_spec(robot: Description) -> mujoco.MjSpec:
    """A fresh MuJoCo spec of `robot` alone: its joints only (no floor, no actuators).

    Raises:
        ModelError: The source does not hold the expected joints or TCP.
    """
    source = _source(robot)
    spec = _model_error(raw_mujoco_spec, source)
    for key in list(spec.keys):
        spec.delete(key)
    for element in [*spec.actuators, *spec.sensors]:
        spec.delete(element)
    keep = set(robot.joint_names)
    deleted = {joint.name for joint in spec.joints if joint.name not in keep}
    _lock_joints(spec, deleted, robot.locked_values)
    for equality in list(spec.equalities):
        if {equality.name1, equality.name2} & deleted:
            spec.delete(equality)
    for tendon in list(spec.tendons):
        if _tendon_joints(tendon) & deleted:
            spec.delete(tendon)
    names = tuple(joint.name for joint in spec.joints)
    if names != robot.joint_names:
        raise ModelError(f"{robot.source}: MuJoCo joints {names} != {robot.joint_names}")
    import mujoco

    for joint, low, high in zip(spec.joints, robot.lower, robot.upper, strict=True):
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        unit = 180.0 / np.pi if (spec.compiler.degree  # an MJCF in degrees (its default)
                                 and joint.type == mujoco.mjtJoint.mjJNT_HINGE) else 1.0
        joint.range = [float(low) * unit, float(high) * unit]
    if tcp_placement(spec, robot.tcp_frame) is None:
        raise ModelError(f"{robot.source}: no body or site {robot.tcp_frame!r}")
    return spec


def tcp_placement(spec: mujoco.MjSpec, name: str
                  ) -> tuple[mujoco.MjsBody, list[float], list[float]] | None:
    """The body the TCP is fixed to and its pose there (pos, quat wxyz), or None.

    The TCP is a body (a URDF link) or an MJCF site.
    """
    body = spec.body(name)
    if body is not None:
        return body, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]
    site = spec.site(name)
    if site is not None:
        if site.alt.type != _quat_orientation():
            raise ModelError(f"site {name!r}: give its orientation as a quat to use it as TCP")
        return site.parent, list(site.pos), list(site.quat)
    return None


def tcp_frame_id(model: pin.Model, name: str) -> int:
    """Pinocchio's id of the TCP frame `name`: a body (link) first, then an MJCF site.

    A URDF fixed joint and its child link may share a name (z1's ``gripperStator``);
    the link is the frame MuJoCo has as a body.
    """
    import pinocchio as pin

    for kind in (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT,
                 pin.FrameType.JOINT):
        if model.existFrame(name, kind):
            return model.getFrameId(name, kind)
    raise ModelError(f"no frame {name!r}")


def _lock_joints(spec: mujoco.MjSpec, names: Iterable[str], values: Mapping[str, float]
                 ) -> None:
    """Delete joints `names`, baking a non-zero locked value into the child body's pose."""
    import mujoco

    for name in names:
        joint = spec.joint(name)
        value = float(values.get(name, 0.0))
        if value != 0.0 and joint.type in (mujoco.mjtJoint.mjJNT_HINGE,
                                           mujoco.mjtJoint.mjJNT_SLIDE):
            _bake(joint, value)
        spec.delete(joint)


def _bake(joint: mujoco.MjsJoint, value: float) -> None:
    """Move the joint's body as the joint would at `value` [rad or m] (then it is deleted)."""
    import mujoco

    body = joint.parent
    if body.alt.type != _quat_orientation():
        raise ModelError(f"joint {joint.name!r}: locking it at {value} needs its body's "
                         f"orientation as a quat")
    axis = np.array(joint.axis, dtype=float)
    axis /= np.linalg.norm(axis)
    pos, quat = np.array(body.pos, dtype=float), np.array(body.quat, dtype=float)
    quat /= np.linalg.norm(quat)
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, quat)
    rotation = rotation.reshape(3, 3)
    if joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
        body.pos = pos + rotation @ (axis * value)
        return
    turn = np.zeros(4)
    mujoco.mju_axisAngle2Quat(turn, axis, value - joint.ref)
    turn_matrix = np.zeros(9)
    mujoco.mju_quat2Mat(turn_matrix, turn)
    anchor = np.array(joint.pos, dtype=float)
    body.pos = pos + rotation @ (anchor - turn_matrix.reshape(3, 3) @ anchor)
    new_quat = np.zeros(4)
    mujoco.mju_mulQuat(new_quat, quat, turn)
    body.quat = new_quat


def _tendon_joints(tendon: mujoco.MjsTendon) -> set[str]:
    """Names of the joints (and other named targets) a tendon's path goes through."""
    names = set()
    for wrap in tendon.path:
        target = wrap.target
        if target is not None and getattr(target, "name", ""):
            names.add(target.name)
    return names


def _quat_orientation() -> object:
    import mujoco

    return mujoco.mjtOrientation.mjORIENTATION_QUAT


def _source(robot: Description) -> Source:
    try:
        return read_source(robot.source, tuple(robot.package_dirs))
    except SourceError as error:
        raise ModelError(f"{robot.source}: {error}") from None


def _model_error(build: Callable[[Source], T], source: Source) -> T:
    """``build(source)``, a SourceError turned into a ModelError (an installation problem)."""
    try:
        return build(source)
    except SourceError as error:
        raise ModelError(f"{source.path}: {error}") from None


def _first_line(error: BaseException) -> str:
    """The first non-empty line of an exception's message, at most 200 characters."""
    for line in str(error).splitlines():
        if line.strip():
            return line.strip()[:200]
    return type(error).__name__
