"""A robot as a file: a TOML robot file, or a bare URDF/MJCF path and a TCP frame name.

A robot file (every key but ``source`` and ``tcp`` optional)::

    name = "my_arm"                     # default: the file's stem
    source = "urdf/my_arm.urdf"         # relative to this file, or
                                        # "example-robot-data:ur_description/urdf/ur10_robot.urdf"
    package_dirs = ["../.."]            # folders holding the package://NAME/ folders
    tcp = "tool0"                       # a link, a frame (URDF joint), an MJCF body or site
    joints = ["j1", "j2", "j3"]         # default: the actuated joints root -> TCP, chain order
    locked = { gripper = 0.01 }         # other joints [rad, m]; default 0 or the nearest limit
    limits = { j6 = [-3.14, 3.14] }     # override the source's range (continuous: +-2 pi)
    velocity_caps = 3.14                # a number, a list (one per joint) or { j1 = 2.0 }
    acceleration_caps = [15, 15, 15]    # same forms; default velocity_caps / 0.2 s
    home = [0.0, -1.57, 1.57]           # a list or { j2 = -1.57 }; default: the MJCF keyframe
                                        # "home", else the middle of each joint's range
    srdf = "my_arm.srdf"                # disabled collision pairs (or "example-robot-data:...")
    named = { folded = [0.0, 0.0, 3.0], up = { j2 = 0.0 } }   # a table form starts from home
    planar = false                      # true: the arm moves in the plane z = 0 (planar_xy)
    demo_target = [0.4, 0.2, 0.3]       # default: derived (rrc.models.dimensions.demo_target)
    dimensions = { tool_radius = 0.1 }  # override a derived size (rrc.models.dimensions) [m]
    description = "free text"
    servo_tip = "link8"                 # MoveIt's move-group tip (the servo peer); default: tcp

Units: joint values, limits and caps are [rad], [rad/s], [rad/s^2] for revolute
joints and [m], [m/s], [m/s^2] for prismatic ones.

Every problem is one `RobotFileError` line naming the file and the key. The
bare form (`load_bare`) is the same with only ``source`` and ``tcp``.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np

from rrc.common.errors import InvalidInput, ModelError, RobotFileError
from rrc.common.toml_file import Fields, read_toml
from rrc.models.robot import Robot
from rrc.models.sources import (
    CONTINUOUS_RANGE,
    Source,
    SourceError,
    read_source,
    source_kind,
)

EXAMPLE_ROBOT_DATA = "example-robot-data:"
#: Default acceleration caps: each joint reaches its velocity cap in this time [s].
#: It reproduces the hand-written caps of the built-in arms: planar2 2/0.2 = 10
#: (its 10 rad/s^2), UR5 pi/0.2 = 15.7 (15), Panda 2.175/0.2 = 10.9 and 2.61/0.2
#: = 13.1 (Franka's datasheet: 7.5 to 20 rad/s^2).
ACCELERATION_RAMP_TIME = 0.2
KEYS = ("name", "source", "package_dirs", "tcp", "joints", "locked", "limits",
        "velocity_caps", "acceleration_caps", "home", "srdf", "named", "planar",
        "demo_target", "dimensions", "description", "servo_tip")
DIMENSION_KEYS = ("reach", "tool_radius", "base_radius", "floor_z")
#: How many frame names a "no such frame" error lists.
CLOSEST = 5
#: Fewest controlled joints an arm may have: the law and the singularity search work on a
#: Jacobian's singular values and null space, which one joint does not have.
MIN_JOINTS = 2
#: Joint limits lie within +- this [rad or m]: the law refuses joint positions beyond it
#: (`rrc.law.params.MAX_JOINT_POSITION`; this layer sits below the law, a test keeps them
#: equal). At 1e150 the law's products of ranges overflow.
MAX_LIMIT = 1e6
#: Velocity and acceleration caps lie in this range, as ``--caps`` and a suite's
#: ``[params]`` caps (`rrc.law.params.PARAM_RANGE`; a test keeps them equal).
CAP_RANGE = (1e-12, 1e12)
#: Sizes in ``dimensions`` (but ``floor_z``) lie in this range [m]; ``floor_z`` within +-100 m.
SIZE_RANGE = (1e-6, 100.0)


def _where(label: str) -> Fields:
    """The field checks of one robot file, errors `RobotFileError` lines naming it."""
    return Fields(label, None, RobotFileError)


def load_robot_file(path: str | Path) -> Robot:
    """The robot a TOML robot file describes (see the module docstring).

    Raises:
        RobotFileError: The file is missing, not TOML, or any key is bad.
    """
    path = Path(path)
    where = _where(str(path))
    table = read_toml(path, RobotFileError)
    return build_robot(table, where, path.resolve().parent, default_name=path.stem,
                       robot_file=path.resolve())


def load_bare(source: str | Path, tcp: str | None, *, tcp_key: str = "tcp") -> Robot:
    """The robot of a URDF or MJCF file alone, every other key at its default.

    Args:
        source: The ``.urdf`` or ``.xml`` file.
        tcp: The TCP frame's name (a link, a URDF joint, an MJCF body or site).
        tcp_key: How the TCP is named in errors (``--tcp`` on the command line).

    Raises:
        RobotFileError: As for a robot file; the key is `tcp_key` for the TCP.
    """
    source = Path(source)
    where = _where(str(source))
    if not tcp:
        raise where.error(tcp_key, "a URDF or MJCF robot needs the name of its TCP frame")
    return build_robot({"source": source.name, "tcp": tcp}, where, source.resolve().parent,
                       default_name=source.stem, tcp_key=tcp_key)


def build_robot(table: Mapping[str, Any], where: Fields, base: Path, *, default_name: str,
                robot_file: Path | None = None, tcp_key: str = "tcp") -> Robot:
    """The robot of a parsed robot-file table, its paths relative to `base`.

    Raises:
        RobotFileError: Any key is bad (the message names it).
    """
    unknown = [key for key in table if key not in KEYS]
    if unknown:
        raise where.error(unknown[0], f"unknown key; allowed: {', '.join(KEYS)}")
    name = _name(where, _string(where, table, "name", default_name))
    if not isinstance(table.get("description", ""), str):
        raise where.error("description", f"must be a string of free text (got "
                                         f"{table['description']!r})")
    source_path = _data_path(where, "source", _string(where, table, "source", None), base)
    package_dirs = _package_dirs(where, table.get("package_dirs"), base, source_path)
    try:
        source = read_source(source_path, package_dirs)
    except SourceError as error:
        raise where.error(error.key, str(error)) from None
    from rrc.models.build import full_pinocchio_model, raw_mujoco_spec

    try:
        full = full_pinocchio_model(source)
        raw = raw_mujoco_spec(source)
    except SourceError as error:
        raise where.error(error.key, str(error)) from None
    tcp = _tcp(where, tcp_key, _string(where, table, "tcp", None), source, full, raw)
    chain = _chain(full, tcp)
    mimic = set(source.mimic) | _mjcf_mimic(raw)
    joints = _joints(where, table.get("joints"), full, chain, mimic)
    n = len(joints)
    ids = [full.getJointId(j) for j in joints]
    kinds, lower, upper = _limits(where, table.get("limits"), full, ids, joints, source, raw)
    locked = _locked(where, table.get("locked"), full, joints)
    velocity = _caps(where, "velocity_caps", table.get("velocity_caps"), joints,
                     _default_velocity_caps(where, full, ids, joints, source, raw))
    acceleration = _caps(where, "acceleration_caps", table.get("acceleration_caps"), joints,
                         velocity / ACCELERATION_RAMP_TIME)
    home = _configuration(where, "home", table.get("home"), joints, lower, upper,
                          _default_home(raw, joints, lower, upper))
    named = {}
    named_table = table.get("named", {})
    if not isinstance(named_table, Mapping):
        raise where.error("named", "must be a table of configurations (name = [...])")
    for label, value in named_table.items():
        if label == "home":
            raise where.error("named.home", "is the home key; name it something else")
        named[label] = _configuration(where, f"named.{label}", value, joints, lower, upper, home)
    planar = table.get("planar", False)
    if not isinstance(planar, bool):
        raise where.error("planar", "must be true or false")
    srdf = table.get("srdf")
    disabled = () if srdf is None else _srdf_pairs(
        where, _data_path(where, "srdf", _string(where, table, "srdf", None), base))
    dimensions = _dimensions(where, table.get("dimensions"))
    servo_tip = table.get("servo_tip")
    if servo_tip is not None:
        servo_tip = _tcp(where, "servo_tip", _string(where, table, "servo_tip", None), source,
                         full, raw)
    home_tcp = _tcp_position(full, joints, locked, tcp, home)
    try:
        robot = Robot(
            name=name, source=source_path, joint_names=joints, tcp_frame=tcp, home=home,
            lower=lower, upper=upper, velocity_caps=velocity, acceleration_caps=acceleration,
            planar=planar, demo_target=home_tcp, named_configurations=named,
            locked_values=locked, package_dirs=package_dirs, disabled_collisions=disabled,
            joint_kinds=kinds, robot_file=robot_file, dimensions=dimensions,
            servo_tip=servo_tip)
    except InvalidInput as error:  # already checked above; kept as a one-line backstop
        raise where.error(error.field, str(error).split(": ", 1)[-1]) from None
    fixed_range = "" if "joints" in table else _fixed_range_note(full, chain, mimic)
    if n == 0:
        raise where.error(tcp_key, f"no actuated joint between the root and {tcp!r}"
                                   + fixed_range)
    if n < MIN_JOINTS:
        field = "joints" if "joints" in table else tcp_key
        raise where.error(field, f"needs at least {MIN_JOINTS} controlled joints; got {n} "
                                 f"({', '.join(joints)}) on the chain from the root to "
                                 f"{tcp!r}" + fixed_range)
    _check_models(where, robot)
    if planar:
        _check_planar(where, robot)
    demo = table.get("demo_target")
    if demo is None:
        from rrc.models.dimensions import demo_target

        target = demo_target(robot)
    else:
        target = _vector(where, "demo_target", demo, 3)
    return dataclasses.replace(robot, demo_target=target)


# --- keys ---------------------------------------------------------------------------


def _string(where: Fields, table: Mapping[str, Any], key: str, default: str | None) -> str:
    value = table.get(key, default)
    if value is None:
        raise where.error(key, "is required")
    if not isinstance(value, str) or not value.strip():
        raise where.error(key, f"must be a non-empty string (got {value!r})")
    return value


def _name(where: Fields, name: str) -> str:
    """The robot's ``name``: one printable line (it heads summaries, reports and reach ids)."""
    if not name.isprintable():
        raise where.error("name", f"must be printable, without newlines or control characters "
                                  f"(got {name!r})")
    return name


def not_a_regular_file(path: Path) -> str:
    """Why `path`, which exists but is not a regular file, cannot be read (a robot, a source)."""
    return f"is not a regular file (a folder, a device or a pipe: {path})"


def _data_path(where: Fields, key: str, value: str, base: Path) -> Path:
    """A file named relative to `base`, or ``example-robot-data:<path in its robots/>``."""
    if value.startswith(EXAMPLE_ROBOT_DATA):
        from rrc.models import example_robot_data

        relative = value.removeprefix(EXAMPLE_ROBOT_DATA).lstrip("/")
        try:
            return example_robot_data.robot_file(relative)
        except ModelError as error:
            raise where.error(key, str(error)) from None
    path = Path(value)
    path = path if path.is_absolute() else base / path
    if not path.is_file():
        raise where.error(key, f"{value}: " + (not_a_regular_file(path) if path.exists()
                                               else f"no such file (looked for {path})"))
    if key == "source":
        try:
            source_kind(path)
        except SourceError as error:
            raise where.error(key, str(error)) from None
    return path.resolve()


def _package_dirs(where: Fields, value: Any, base: Path, source: Path) -> tuple[Path, ...]:
    """The given folders, then every folder above the source, then example-robot-data's."""
    given = []
    if value is not None:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise where.error("package_dirs", "must be a list of folder paths")
        for entry in value:
            folder = Path(entry) if Path(entry).is_absolute() else base / entry
            if not folder.is_dir():
                raise where.error("package_dirs", f"{entry}: no such folder")
            given.append(folder.resolve())
    defaults = list(source.parents)
    try:
        from rrc.models import example_robot_data

        defaults.append(example_robot_data.share_dir())
    except ModelError:
        pass
    folders: list[Path] = []
    for folder in [*given, *defaults]:
        if folder not in folders:
            folders.append(folder)
    return tuple(folders)


def _tcp(where: Fields, key: str, name: str, source: Source, full: Any, raw: Any) -> str:
    """The TCP's name as both models know it (a URDF joint is replaced by its child link)."""
    import pinocchio as pin

    bodies = {b.name for b in raw.bodies}
    sites = {s.name for s in raw.sites}
    children = dict(source.joint_child)
    if name in children and name not in bodies:
        name = children[name]
    if full.existFrame(name) and (name in bodies or name in sites):
        return name
    frames = [f.name for f in full.frames if f.name != "universe"
              and f.type in (pin.FrameType.BODY, pin.FrameType.OP_FRAME,
                             pin.FrameType.FIXED_JOINT)]
    candidates = list(dict.fromkeys([*frames, *sorted(sites)]))
    closest = difflib.get_close_matches(name, candidates, n=CLOSEST, cutoff=0.3)
    shown = closest or candidates[-CLOSEST:]
    label = "closest" if closest else "some frames"
    raise where.error(key, f"no frame {name!r} in {source.path.name}; {label}: "
                           f"{', '.join(shown)}")


def _chain(full: Any, tcp: str) -> list[int]:
    """Pinocchio joint ids from the root to the TCP frame's joint."""
    from rrc.models.build import tcp_frame_id

    joint = full.frames[tcp_frame_id(full, tcp)].parentJoint
    chain = []
    while joint > 0:
        chain.append(joint)
        joint = full.parents[joint]
    return chain[::-1]


def _fixed_range_note(full: Any, chain: list[int], mimic: set[str]) -> str:
    """Why one-axis joints on the chain were left out for a range with lower = upper, or ''.

    The default joint list skips them as locked (a URDF ``<limit lower="0" upper="0">``
    on a revolute joint: the double pendulum of example-robot-data); a user who means
    them to move names them and gives their range.
    """
    locked = [j for j in chain if _one_axis(full, j, mimic) and _fixed_range(full, j)]
    if not locked:
        return ""
    equal = [full.names[j] for j in locked]
    value = float(full.lowerPositionLimit[full.joints[locked[0]].idx_q])
    return (f" ({', '.join(equal)}: lower = upper = {value:g} in the source, taken as locked; "
            f"to move them, a robot file with joints = [{', '.join(repr(j) for j in equal)}] "
            f"and limits.<joint> = [lower, upper])").replace("'", '"')


def _one_axis(full: Any, j: int, mimic: set[str]) -> bool:
    """Joint ``j`` moves on one axis of its own (revolute, continuous, prismatic; no mimic)."""
    from rrc.models.build import joint_kind

    return joint_kind(full, j) != "other" and full.names[j] not in mimic


def _fixed_range(full: Any, j: int) -> bool:
    """Joint ``j``'s range in the source has lower = upper (taken as locked by default)."""
    q = full.joints[j].idx_q
    return bool(full.lowerPositionLimit[q] == full.upperPositionLimit[q])


def _mjcf_mimic(raw: Any) -> set[str]:
    """Joints an MJCF couples to another by a joint equality (``joint1`` follows ``joint2``)."""
    import mujoco

    return {eq.name1 for eq in raw.equalities
            if eq.type == mujoco.mjtEq.mjEQ_JOINT and eq.name2}


def _joints(where: Fields, value: Any, full: Any, chain: list[int], mimic: set[str]
            ) -> tuple[str, ...]:
    from rrc.models.build import joint_kind

    def actuated(j: int) -> bool:
        return _one_axis(full, j, mimic) and not _fixed_range(full, j)

    chain_names = [full.names[j] for j in chain]
    for j in chain:
        if full.joints[j].shortname() == "JointModelComposite":
            raise where.error("source", f"{full.names[j]!r}: a body with several joints on "
                                        f"the chain to the TCP is not supported (Pinocchio "
                                        f"makes them one composite joint)")
    if value is None:
        return tuple(full.names[j] for j in chain if actuated(j))
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise where.error("joints", "must be a non-empty list of joint names")
    if len(set(value)) != len(value):
        raise where.error("joints", "lists a joint twice")
    names = list(full.names[1:])
    for joint in value:
        if joint not in names:
            close = difflib.get_close_matches(joint, names, n=CLOSEST, cutoff=0.3)
            raise where.error("joints", f"no joint {joint!r} in the source; closest: "
                                        f"{', '.join(close) or ', '.join(names[:CLOSEST])}")
        if joint not in chain_names:
            raise where.error("joints", f"{joint!r} is not on the chain from the root to the "
                                        f"TCP ({', '.join(chain_names)})")
        if joint_kind(full, full.getJointId(joint)) == "other":
            raise where.error("joints", f"{joint!r} is not a one-axis joint (revolute, "
                                        f"continuous or prismatic)")
    order = [j for j in chain_names if j in value]
    if order != value:
        raise where.error("joints", f"list them in chain order: {', '.join(order)}")
    return tuple(value)


def _limits(where: Fields, value: Any, full: Any, ids: list[int], joints: tuple[str, ...],
            source: Source, raw: Any) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """Joint kinds and position limits of the controlled joints."""
    from rrc.models.build import joint_kind

    overrides = _per_joint_table(where, "limits", value, joints)
    kinds, lower, upper = [], [], []
    for joint, j in zip(joints, ids, strict=True):
        q = full.joints[j].idx_q
        low, high = float(full.lowerPositionLimit[q]), float(full.upperPositionLimit[q])
        kind = joint_kind(full, j)
        if kind == "revolute" and (joint in source.continuous
                                   or not (math.isfinite(low) and math.isfinite(high))):
            kind = "continuous"
            if not (math.isfinite(low) and math.isfinite(high)):
                low, high = -CONTINUOUS_RANGE, CONTINUOUS_RANGE
        if joint in overrides:
            pair = overrides[joint]
            if (not isinstance(pair, list) or len(pair) != 2
                    or not all(_is_number(x) for x in pair)):
                raise where.error(f"limits.{joint}", "must be [lower, upper]")
            low, high = float(pair[0]), float(pair[1])
        elif not (math.isfinite(low) and math.isfinite(high)):
            raise where.error(f"limits.{joint}", f"{joint} has no limits in the source; "
                                                 f"give limits.{joint} = [lower, upper]")
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise where.error(f"limits.{joint}", f"[{low:g}, {high:g}] is not a range "
                                                 f"(lower < upper, both finite)")
        if max(abs(low), abs(high)) > MAX_LIMIT:
            raise where.error(f"limits.{joint}", f"must lie within +-{MAX_LIMIT:g} rad (m "
                                                 f"for a prismatic joint) (got [{low:g}, "
                                                 f"{high:g}])")
        kinds.append("continuous" if kind == "continuous" else kind)
        lower.append(low)
        upper.append(high)
    _check_mujoco_limits(where, raw, joints, kinds, lower, upper, overrides)
    return tuple(kinds), np.array(lower), np.array(upper)


def _check_mujoco_limits(where: Fields, raw: Any, joints: tuple[str, ...], kinds: list[str],
                         lower: list[float], upper: list[float], overrides: Mapping) -> None:
    """The limits MuJoCo reads from the source agree with Pinocchio's (one description)."""
    import mujoco

    for joint, kind, low, high in zip(joints, kinds, lower, upper, strict=True):
        element = raw.joint(joint)
        if element is None:
            raise where.error("source", f"MuJoCo does not see joint {joint!r} of the source")
        if joint in overrides or kind == "continuous":
            continue
        if element.limited == mujoco.mjtLimited.mjLIMITED_FALSE:
            continue
        mj_low, mj_high = (float(x) for x in element.range)
        if raw.compiler.degree and element.type == mujoco.mjtJoint.mjJNT_HINGE:
            mj_low, mj_high = math.radians(mj_low), math.radians(mj_high)  # MJCF's default unit
        if abs(mj_low - low) > 1e-9 or abs(mj_high - high) > 1e-9:
            raise where.error("source", f"MuJoCo reads joint {joint}'s range as "
                                        f"[{mj_low:g}, {mj_high:g}], Pinocchio as "
                                        f"[{low:g}, {high:g}]")


def _locked(where: Fields, value: Any, full: Any, joints: tuple[str, ...]) -> dict[str, float]:
    """Every joint of the source that is not controlled, with the value it is locked at."""
    given = {} if value is None else value
    if not isinstance(given, Mapping):
        raise where.error("locked", "must be a table: joint = value")
    names = list(full.names[1:])
    for joint, x in given.items():
        if joint not in names:
            close = difflib.get_close_matches(joint, names, n=CLOSEST, cutoff=0.3)
            raise where.error(f"locked.{joint}", f"no such joint; "
                                                 f"{_closest(close, names)}")
        if joint in joints:
            raise where.error(f"locked.{joint}", "is a controlled joint (in joints)")
        if not _is_number(x):
            raise where.error(f"locked.{joint}", f"must be a number (got {x!r})")
        if full.joints[full.getJointId(joint)].nv != 1:
            raise where.error(f"locked.{joint}", "only one-axis joints can be locked at a "
                                                 "value (the others lock at their neutral)")
    locked = {}
    for j in range(1, full.njoints):
        joint = full.names[j]
        if joint in joints:
            continue
        model_joint = full.joints[j]
        if model_joint.nv != 1:
            locked[joint] = 0.0
            continue
        q = model_joint.idx_q
        low, high = float(full.lowerPositionLimit[q]), float(full.upperPositionLimit[q])
        if joint in given:
            x = float(given[joint])
            if model_joint.nq == 1 and math.isfinite(low) and not low <= x <= high:
                raise where.error(f"locked.{joint}", f"{x:g} is outside its limits "
                                                     f"[{low:g}, {high:g}]")
            locked[joint] = x
        elif model_joint.nq == 1:
            locked[joint] = float(np.clip(0.0, low, high)) if low <= high else 0.0
        else:
            locked[joint] = 0.0
    return locked


def _default_velocity_caps(where: Fields, full: Any, ids: list[int], joints: tuple[str, ...],
                           source: Source, raw: Any) -> list[float | None]:
    """The source's velocity limit per joint, None where it gives none.

    A URDF's ``<limit velocity>``; an MJCF's velocity (or intvelocity) actuator's
    control range on the joint.
    """
    import mujoco

    caps: list[float | None] = []
    mjcf_caps = {}
    if source.kind == "mjcf":
        for actuator in raw.actuators:
            if actuator.ctrllimited == mujoco.mjtLimited.mjLIMITED_FALSE:
                continue
            velocity = (actuator.dyntype == mujoco.mjtDyn.mjDYN_INTEGRATOR
                        or (actuator.biasprm[1] == 0.0 and actuator.gainprm[0] != 0.0
                            and actuator.biasprm[2] == -actuator.gainprm[0]))
            if velocity and actuator.target:
                low, high = actuator.ctrlrange
                mjcf_caps[actuator.target] = min(abs(low), abs(high))
    for joint, j in zip(joints, ids, strict=True):
        value = float(full.velocityLimit[full.joints[j].idx_v])
        if source.kind == "mjcf":
            value = mjcf_caps.get(joint, math.inf)
        caps.append(value if math.isfinite(value) and value > 0.0 else None)
    return caps


def _caps(where: Fields, key: str, value: Any, joints: tuple[str, ...],
          defaults: Sequence[float | None] | np.ndarray) -> np.ndarray:
    """Caps from a number, a list (one per joint) or a table by joint; defaults elsewhere."""
    n = len(joints)
    if _is_number(value):
        caps = [float(value)] * n
    elif isinstance(value, list):
        if len(value) != n or not all(_is_number(x) for x in value):
            raise where.error(key, f"needs {n} numbers, one per joint ({', '.join(joints)})")
        caps = [float(x) for x in value]
    else:
        table = _per_joint_table(where, key, value, joints)
        caps = []
        for joint, default in zip(joints, defaults, strict=True):
            x = table.get(joint, default)
            if x is None:
                raise where.error(key, f"joint {joint} has no velocity limit in the source "
                                       f"(<limit velocity> missing or 0); give {key}")
            if not _is_number(x):
                raise where.error(f"{key}.{joint}", f"must be a number (got {x!r})")
            caps.append(float(x))
    low, high = CAP_RANGE
    for joint, x in zip(joints, caps, strict=True):
        if not (math.isfinite(x) and low <= x <= high):
            raise where.error(f"{key}.{joint}" if n > 1 else key,
                              f"must be a positive number in [{low:g}, {high:g}] (got {x:g})")
    return np.array(caps)


def _per_joint_table(where: Fields, key: str, value: Any, joints: tuple[str, ...]
                     ) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise where.error(key, "must be a number, a list or a table: joint = value")
    for joint in value:
        if joint not in joints:
            raise where.error(f"{key}.{joint}", f"not a controlled joint "
                                                f"({', '.join(joints)})")
    return dict(value)


def _default_home(raw: Any, joints: tuple[str, ...], lower: np.ndarray, upper: np.ndarray
                  ) -> np.ndarray:
    """An MJCF keyframe ``home`` (its values of the controlled joints), else mid-range."""
    middle = (lower + upper) / 2.0
    key = raw.key("home") if hasattr(raw, "key") else None
    if key is None or len(key.qpos) == 0:
        return middle
    try:
        model = raw.copy().compile()
    except Exception:  # the full check comes later (_check_models)
        return middle
    qpos = np.array(key.qpos, dtype=float)
    if qpos.shape != (model.nq,):
        return middle
    home = middle.copy()
    for i, joint in enumerate(joints):
        home[i] = qpos[model.jnt_qposadr[model.joint(joint).id]]
    return home


def _configuration(where: Fields, key: str, value: Any, joints: tuple[str, ...],
                   lower: np.ndarray, upper: np.ndarray, default: np.ndarray) -> np.ndarray:
    n = len(joints)
    if value is None:
        q = np.array(default, dtype=float)
    elif isinstance(value, list):
        q = _vector(where, key, value, n)
    elif isinstance(value, Mapping):
        q = np.array(default, dtype=float)
        for joint, x in _per_joint_table(where, key, value, joints).items():
            if not _is_number(x):
                raise where.error(f"{key}.{joint}", f"must be a number (got {x!r})")
            q[joints.index(joint)] = float(x)
    else:
        raise where.error(key, f"must be a list of {n} numbers or a table: joint = value")
    for joint, x, low, high in zip(joints, q, lower, upper, strict=True):
        if not low <= x <= high:
            raise where.error(key, f"{joint} = {x:.6g} is outside its limits "
                                   f"[{low:.6g}, {high:.6g}]")
    return q


def _vector(where: Fields, key: str, value: Any, size: int) -> np.ndarray:
    if not isinstance(value, list) or len(value) != size or not all(_is_number(x)
                                                                     for x in value):
        raise where.error(key, f"must be a list of {size} numbers")
    array = np.array(value, dtype=float)
    if not np.all(np.isfinite(array)):
        raise where.error(key, "must be finite numbers")
    return array


def _dimensions(where: Fields, value: Any) -> dict[str, float]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise where.error("dimensions", f"must be a table with keys {', '.join(DIMENSION_KEYS)}")
    result = {}
    for key, x in value.items():
        if key not in DIMENSION_KEYS:
            raise where.error(f"dimensions.{key}", f"unknown; allowed: "
                                                   f"{', '.join(DIMENSION_KEYS)}")
        if key == "floor_z":
            if not _is_number(x) or not (math.isfinite(x) and abs(x) <= 100):
                raise where.error(f"dimensions.{key}", f"must be a height within +-100 m "
                                                       f"(got {x!r})")
        elif not _is_number(x) or not (math.isfinite(x)
                                       and SIZE_RANGE[0] <= x <= SIZE_RANGE[1]):
            raise where.error(f"dimensions.{key}", f"must be a positive number in "
                                                   f"[{SIZE_RANGE[0]:g}, {SIZE_RANGE[1]:g}] m "
                                                   f"(got {x!r})")
        result[key] = float(x)
    return result


def _srdf_pairs(where: Fields, path: Path) -> tuple[tuple[str, str], ...]:
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError as error:
        raise where.error("srdf", f"{path.name} is not valid XML: {error}") from None
    return tuple((element.get("link1", ""), element.get("link2", ""))
                 for element in root.iter("disable_collisions"))


def _closest(close: Sequence[str], names: Sequence[str]) -> str:
    """``closest: ...`` the close matches, or ``joints: ...`` some names when none is close."""
    if close:
        return f"closest: {', '.join(close)}"
    return f"joints: {', '.join(names[:CLOSEST])}" if names else "the source has no joints"


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


# --- checks on the built robot -------------------------------------------------------


def _tcp_position(full: Any, joints: tuple[str, ...], locked: Mapping[str, float], tcp: str,
                  q: np.ndarray) -> np.ndarray:
    """TCP position [m] at `q` from the full model (the locked joints at their values)."""
    import pinocchio as pin

    from rrc.models.build import reference_configuration

    values = {**locked, **dict(zip(joints, (float(x) for x in q), strict=True))}
    configuration = reference_configuration(full, values)
    data = full.createData()
    pin.framesForwardKinematics(full, data, configuration)
    from rrc.models.build import tcp_frame_id

    return data.oMf[tcp_frame_id(full, tcp)].translation.copy()


def _check_models(where: Fields, robot: Robot) -> None:
    """Both models build and the MuJoCo one compiles (meshes, masses...)."""
    try:
        robot.pinocchio_model()
        spec = robot.mujoco_spec()
    except ModelError as error:
        raise where.error("source", str(error)) from None
    try:
        spec.compile()
    except Exception as error:  # mujoco raises ValueError with the compiler's message
        message = " ".join(str(error).split())
        raise where.error("source", f"MuJoCo cannot compile {robot.source.name}: "
                                    f"{message[:300]}") from None


def _check_planar(where: Fields, robot: Robot) -> None:
    """A planar arm keeps its TCP in the plane z = 0 (checked at home and seeded samples)."""
    from rrc.models.kinematics import Kinematics

    kinematics = Kinematics(robot)
    rng = np.random.default_rng(0)
    for q in [robot.home, *rng.uniform(robot.lower, robot.upper, (8, robot.nq))]:
        position, _, jacobian = kinematics.update(q)
        if abs(position[2]) > 1e-9 or np.abs(jacobian[2]).max() > 1e-9:
            raise where.error("planar", f"the TCP of {robot.name} leaves the plane z = 0 "
                                        f"(z = {position[2]:.3g} m at q = {np.round(q, 3)})")


@functools.lru_cache(maxsize=32)
def cached_robot_file(path: Path) -> Robot:
    """`load_robot_file`, one shared instance per resolved path and process."""
    return load_robot_file(path)


@functools.lru_cache(maxsize=32)
def cached_bare(path: Path, tcp: str, tcp_key: str = "tcp") -> Robot:
    """`load_bare`, one shared instance per resolved path, TCP and process."""
    return load_bare(path, tcp, tcp_key=tcp_key)
