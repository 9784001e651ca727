"""Suite task files: the TOML format, read and validated in full before anything runs.

A suite file names one robot, a start configuration, a controller and its
parameters, and a list of reaches, each with an expectation::

    description = "UR5: wrist, elbow and shoulder singularities"
    robot = "ur5"                 # a built-in name, a robot file (.toml) or a URDF/MJCF file,
                                  # relative to this file
    tcp = "tool0"                 # with a URDF/MJCF file only: its TCP frame
    controller = "guarded"        # any make_controller name; `rrc suite --controller` overrides
    start = "home"                # a robot.named_configurations name, or one number a joint [rad]
    obstacles = "../obstacles/ur5_wall.toml"   # optional: an obstacle file (scenes/obstacles.py),
                                  # relative to this file; every reach then runs among them

    [params]                      # ControllerParams fields (not policy, guarded: the controller)
    velocity_caps = [3.14, 3.14, 3.14, 3.14, 3.14, 3.14]   # [rad/s]
    sigma_guard = 0.05

    [settings]                    # ReachSettings fields, defaults for every reach
    duration = 3.0                # timeout [s]
    position_tolerance = 1e-3     # [m]

    [[reach]]
    name = "wrist-flip"           # letters, digits, '-', '_', '.'; unique in the file
    note = "crosses q5 = 0"       # free text
    target = [0.4, 0.3, 0.3]      # TCP position [m], world frame (planar2: x y)
    rpy = [3.1416, 0.0, 0.0]      # optional: the orientation is then controlled [rad]
    start = "wrist_singular"      # optional per-reach start
    duration = 2.0                # optional: ReachSettings fields override [settings]
    expect = "reach"              # "reach" (default), "closest" or "hold"
    sigma_below = 1e-6            # optional claim: the run's smallest sigma goes below this
    limit_within = 0.1            # optional claim: some joint comes this close to a limit [rad]
    plan = "prm"                  # optional, with `obstacles`: plan around them first
                                  # ("visibility", "vcd" or "prm"; expect = "reach" only)

Expectations:

- ``reach``: the target is reached and settled within the tolerances.
- ``closest``: the target is unreachable; the run ends ``stalled`` or ``timeout``
  with the position error within ``residual_tolerance`` [m] of ``residual`` [m]
  (the distance from the target to the closest reachable point) over the last
  ``stall_time`` of the run. ``residual`` is computed for planar arms (joint 1
  turns all the way round: the closest point to an outside target p is
  ``(l1 + l2) p/|p|``); spatial robots state it in the file.
- ``hold``: no target: the target is the TCP pose at the start (the full pose
  for spatial arms), which must be held within the tolerances at every step
  of ``duration``.

In a file with ``obstacles`` every reach runs in a scene holding them
(``rrc.loop.planned_reach.run_planned_reach``; without ``plan`` straight to the
target) and the control steps with an arm-obstacle contact are counted: any is a
violation (``rrc.suite.gate.obstacle_contacts``).

Every problem raises `TaskFileError` naming the file, the reach and the field.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from rrc.common.errors import InvalidInput, RobotFileError, TaskFileError
from rrc.common.toml_file import Fields, kind, read_toml, shown
from rrc.law.params import ControllerParams
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachSettings
from rrc.models import Kinematics, Robot, load_robot

EXPECTATIONS = ("reach", "closest", "hold")

FILE_KEYS = ("description", "robot", "tcp", "controller", "start", "obstacles", "params",
             "settings", "reach")
REACH_KEYS = ("name", "note", "target", "rpy", "start", "expect", "duration",
              "position_tolerance", "orientation_tolerance", "settle_time", "stall_time",
              "stall_progress", "residual", "residual_tolerance", "sigma_below",
              "limit_within", "plan")
#: What ``plan`` may name (``rrc.loop.planned_reach.PLANNER_NAMES``; a test keeps them equal).
PLAN_NAMES = ("visibility", "vcd", "prm")
SETTINGS_KEYS = tuple(f.name for f in fields(ReachSettings))
#: ControllerParams fields a file may not set: they are what the controller name chooses.
CONTROLLER_CHOSEN = ("policy", "guarded")
VECTOR_PARAMS = ("velocity_caps", "acceleration_caps", "posture")
#: ControllerParams switches (true or false), the rest are numbers.
BOOLEAN_PARAMS = tuple(f.name for f in fields(ControllerParams)
                       if f.type in (bool, "bool") and f.name not in CONTROLLER_CHOSEN)
#: ControllerParams fields that take a name (e.g. ``pose_path``).
NAME_PARAMS = tuple(f.name for f in fields(ControllerParams)
                    if f.type in (str, "str") and f.name not in CONTROLLER_CHOSEN)
PARAM_KEYS = tuple(f.name for f in fields(ControllerParams) if f.name not in CONTROLLER_CHOSEN)

DEFAULT_RESIDUAL_TOLERANCE = 1e-3  # [m]
#: Reach names (they key reports and baselines, and name the plot and recording files).
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")


@dataclass(frozen=True)
class ReachSpec:
    """One validated reach of a suite.

    Attributes:
        name: Unique in its file.
        note: Free text: what the reach exercises.
        expect: One of ``EXPECTATIONS``.
        mask: Task mask (``planar_xy``, ``position`` or ``pose``).
        target: TCP position [m], world frame; None for ``hold``.
        rpy: Target roll, pitch, yaw [rad], or None.
        start: Initial joint positions [rad].
        start_label: The start's name, or ``"vector"``.
        settings: End conditions (for ``hold``: ``settle_time == duration``).
        residual: ``closest``: expected final position error [m].
        residual_tolerance: ``closest``: allowed |error - residual| [m].
        sigma_below: Claim: the smallest singular value seen is below this.
        limit_within: Claim: some joint comes within this of a limit [rad].
        plan: Planner to plan around the file's obstacles with (``PLAN_NAMES``), or None.
    """

    name: str
    note: str
    expect: str
    mask: str
    target: tuple[float, float, float] | None
    rpy: tuple[float, float, float] | None
    start: tuple[float, ...]
    start_label: str
    settings: ReachSettings
    residual: float | None = None
    residual_tolerance: float = DEFAULT_RESIDUAL_TOLERANCE
    sigma_below: float | None = None
    limit_within: float | None = None
    plan: str | None = None


@dataclass(frozen=True)
class SuiteFile:
    """A validated suite file.

    Attributes:
        path: The file as the user named it.
        name: Its stem; reaches are keyed ``<name>/<reach name>`` in reports and baselines.
        description: Free text.
        robot: Robot name (the robot's own, for reports).
        robot_source: What `load_robot` takes: the built-in name, or the robot file's or
            URDF/MJCF's absolute path.
        tcp: The TCP frame given with a URDF/MJCF file, else None.
        controller: Controller name (after any command-line override).
        params: ``ControllerParams`` overrides; vectors as tuples.
        reaches: In file order.
        obstacles_file: The obstacle file as written in the suite (relative to it), or None.
        obstacles: Its obstacles (``rrc.scenes.obstacles``); empty without one.
    """

    path: str
    name: str
    description: str
    robot: str
    controller: str
    params: Mapping[str, Any]
    reaches: tuple[ReachSpec, ...]
    obstacles_file: str | None = None
    obstacles: tuple[Any, ...] = ()
    robot_source: str = ""
    tcp: str | None = None

    def load_robot(self) -> Robot:
        """The suite's robot (shared: the same object for every suite naming it)."""
        return load_robot(self.robot_source or self.robot, self.tcp)

    @property
    def has_obstacles(self) -> bool:
        """Whether the file names an obstacle file (its reaches run among the obstacles)."""
        return self.obstacles_file is not None

    def key(self, reach: ReachSpec) -> str:
        """The report and baseline key of one of this file's reaches."""
        return f"{self.name}/{reach.name}"



def load_suites(paths: Sequence[str | Path], controller: str | None = None
                ) -> list[SuiteFile]:
    """Read and validate every file; raise on the first problem, before anything runs.

    Args:
        paths: Suite files.
        controller: Overrides every file's controller when given.

    Raises:
        TaskFileError: A file is unreadable or malformed, or two files share a stem.
    """
    suites: list[SuiteFile] = []
    seen: dict[str, str] = {}
    for path in paths:
        suite = load_suite(path, controller)
        if suite.name in seen:
            raise TaskFileError(str(path), None, "file name",
                                f"{suite.name!r} is already used by {seen[suite.name]}; "
                                "suite file names must be unique (they key the baseline)")
        seen[suite.name] = suite.path
        suites.append(suite)
    return suites


def load_suite(path: str | Path, controller: str | None = None) -> SuiteFile:
    """Read and validate one suite file (see the module docstring for the format).

    Args:
        path: The TOML file.
        controller: Overrides the file's controller when given.

    Raises:
        TaskFileError: The file is unreadable or malformed.
    """
    data = read_toml(path, TaskFileError)
    return _suite(Fields(str(path), None, TaskFileError), data, controller)


def _suite(where: Fields, data: dict[str, Any], controller_override: str | None) -> SuiteFile:
    where.known_keys(data, FILE_KEYS, "")
    robot_source, tcp = _robot_source(where, data)
    try:
        robot = load_robot(robot_source, tcp, tcp_key="tcp")
    except RobotFileError as error:  # names the robot file and its key: kept whole
        raise where.error("robot", str(error)) from None
    except InvalidInput as error:
        raise where.wrap(error) from None
    controller = where.string("controller", data.get("controller", "guarded"))
    controller = controller_override or controller
    description = where.string("description", data.get("description", ""))
    start, start_label = _start(where, robot, data.get("start", "home"))
    obstacles_file, obstacles = _obstacles(where, data.get("obstacles"))
    params = _params(where, robot, data.get("params", {}))
    defaults = where.table("settings", data.get("settings", {}))
    where.known_keys(defaults, SETTINGS_KEYS, "settings.")
    for key, value in defaults.items():
        where.number(f"settings.{key}", value)

    raw_reaches = where.required(data, "reach")
    if not isinstance(raw_reaches, list) or not all(isinstance(r, dict) for r in raw_reaches):
        raise where.error("reach", "must be an array of tables ([[reach]] sections)")
    if not raw_reaches:
        raise where.error("reach", "needs at least one [[reach]] section")
    reaches: list[ReachSpec] = []
    names: set[str] = set()
    for index, raw in enumerate(raw_reaches, start=1):
        reach = _reach(where, robot, index, raw, defaults, start, start_label,
                       obstacles_file is not None)
        if reach.name in names:
            raise TaskFileError(where.path, reach.name, "name",
                                "is used twice; reach names must be unique in a file")
        names.add(reach.name)
        reaches.append(reach)

    _check_control_period(where, params, reaches)
    _check_settle_times(where, reaches)

    # The controller and its parameters must build, for every mask the file uses.
    from rrc.control.factory import make_controller

    for mask in sorted({reach.mask for reach in reaches}):
        try:
            make_controller(controller, robot, mask, **params_arrays(params))
        except InvalidInput as error:
            raise where.wrap(error, "params." if error.field in params else "") from None
    return SuiteFile(path=where.path, name=Path(where.path).stem, description=description,
                     robot=robot.name, controller=controller, params=params,
                     reaches=tuple(reaches), obstacles_file=obstacles_file,
                     obstacles=obstacles, robot_source=robot_source, tcp=tcp)


def _robot_source(where: Fields, data: dict[str, Any]) -> tuple[str, str | None]:
    """The file's ``robot`` as `load_robot` takes it (a path made absolute), and ``tcp``."""
    from rrc.models.names import MJCF_SUFFIXES, ROBOT_NAMES, URDF_SUFFIXES, is_robot_path

    written = where.string("robot", where.required(data, "robot"))
    tcp = None if "tcp" not in data else where.string("tcp", data["tcp"])
    if written in ROBOT_NAMES or not is_robot_path(written) or written.startswith(
            "example-robot-data:"):  # a name, or example-robot-data's own path
        source = written
    else:
        source = str((Path(where.path).parent / Path(written).expanduser()).resolve())
    bare = Path(written).suffix.lower() in (*URDF_SUFFIXES, *MJCF_SUFFIXES)
    if tcp is not None and not bare:
        raise where.error("tcp", "only with a URDF or MJCF robot (a built-in or a robot file "
                                 "names its TCP); leave it out")
    if tcp is None and bare:
        raise where.error("tcp", f"required with a URDF or MJCF robot ({shown(written)}): "
                                 f"the name of its TCP frame")
    return source, tcp


def _obstacles(where: Fields, value: object) -> tuple[str | None, tuple[Any, ...]]:
    """The file-level ``obstacles``: the path as written and the obstacles it holds."""
    if value is None:
        return None, ()
    written = where.string("obstacles", value)
    if not written:
        raise where.error("obstacles", "must name an obstacle file (relative to this file)")
    from rrc.scenes.obstacles import load_obstacle_file

    path = Path(where.path).parent / written
    try:
        loaded = load_obstacle_file(path)
    except InvalidInput as error:
        raise where.error("obstacles", " ".join(str(error).split())) from None
    return written, loaded.obstacles


def params_arrays(params: Mapping[str, Any]) -> dict[str, Any]:
    """``SuiteFile.params`` as ``make_controller`` overrides (vectors as arrays)."""
    return {key: np.array(value) if isinstance(value, tuple) else value
            for key, value in params.items()}


def _params(where: Fields, robot: Robot, raw: object) -> dict[str, Any]:
    table = where.table("params", raw)
    for key in table:
        if key in CONTROLLER_CHOSEN:
            raise where.error(f"params.{key}", "is chosen by the controller; set `controller` "
                                               "(or rrc suite --controller) instead")
    where.known_keys(table, PARAM_KEYS, "params.")
    params: dict[str, Any] = {}
    for key, value in table.items():
        field = f"params.{key}"
        if key in VECTOR_PARAMS:
            params[key] = where.numbers(field, value, (robot.nq,),
                                   f"(one per joint of {robot.name})")
        elif key in BOOLEAN_PARAMS:
            if not isinstance(value, bool):
                raise where.error(field, f"must be true or false (got {kind(value)} "
                                         f"{shown(value)})")
            params[key] = value
        elif key in NAME_PARAMS:
            if not isinstance(value, str):
                raise where.error(field, f"must be a name in quotes (got {kind(value)} "
                                         f"{shown(value)})")
            params[key] = value
        else:
            params[key] = where.number(field, value)
    if "dt" in params:  # the simulation steps whole timesteps per control period
        from rrc.scenes.scene import control_substeps

        try:
            control_substeps(params["dt"], "params.dt")
        except InvalidInput as error:
            raise where.wrap(error) from None
    return params


def _check_control_period(where: Fields, params: dict[str, Any],
                          reaches: list[ReachSpec]) -> None:
    """One control period (``params.dt`` [s]) fits in every reach's timeout [s].

    The loop runs whole periods: a longer one would run past the duration (and the
    600 s cap).
    """
    from rrc.law.params import ControllerParams

    dt = params.get("dt", ControllerParams.dt)
    for reach in reaches:
        duration = reach.settings.duration
        if dt <= duration:
            continue
        if "dt" in params:
            raise where.error("params.dt", f"must be at most the duration of reach "
                                           f"{reach.name!r}, {duration:g} s: one control "
                                           f"period within its timeout (got {dt:g})")
        raise TaskFileError(where.path, reach.name, "duration",
                            f"must be at least one control period, {dt:g} s (got {duration:g})")


def _check_settle_times(where: Fields, reaches: list[ReachSpec]) -> None:
    """Every reach's ``settle_time`` [s] fits in its ``duration`` [s]: else it can never pass.

    A reach is reached once it has stayed within the tolerances for ``settle_time``;
    a longer one than the timeout is never met (a hold has the two equal).
    """
    for reach in reaches:
        settle, duration = reach.settings.settle_time, reach.settings.duration
        if settle > duration:
            raise TaskFileError(where.path, reach.name, "settle_time",
                                f"must be at most the duration, {duration:g} s, or the reach "
                                f"can never pass: lower settle_time or raise duration "
                                f"(got {settle:g})")


def _reach(where: Fields, robot: Robot, index: int, raw: dict[str, Any],
           defaults: dict[str, Any], file_start: tuple[float, ...], file_label: str,
           has_obstacles: bool = False) -> ReachSpec:
    name = raw.get("name")
    here = where.at(name if isinstance(name, str) and 0 < len(name) <= 100 else f"#{index}")
    name = here.string("name", here.required(raw, "name"))
    if not NAME_PATTERN.fullmatch(name):
        raise here.error("name", f"must be 1-100 letters, digits, '-', '_' or '.', starting "
                                 f"with a letter or digit (got {shown(name)})")
    here.known_keys(raw, REACH_KEYS, "")
    note = here.string("note", raw.get("note", ""))
    expect = here.choice("expect", raw.get("expect", "reach"), EXPECTATIONS)

    plan = None
    if "plan" in raw:
        plan = here.choice("plan", raw["plan"], PLAN_NAMES)
        if not has_obstacles:
            raise here.error("plan", "plans around obstacles: set the file's `obstacles` "
                                     "(an obstacle file, relative to this file)")
        if expect != "reach":
            raise here.error("plan", f"only for expect = 'reach' (got {expect!r})")

    if "start" in raw:
        start, start_label = _start(here, robot, raw["start"])
    else:
        start, start_label = file_start, file_label

    target = rpy = None
    if expect == "hold":
        for key in ("target", "rpy"):
            if key in raw:
                raise here.error(key, "a hold keeps the start pose; leave target and rpy out")
        mask = "planar_xy" if robot.planar else "pose"
    else:
        target = _target(here, robot, here.required(raw, "target"))
        if "rpy" in raw:
            if robot.planar:
                raise here.error("rpy", f"{robot.name} controls x and y only; leave rpy out")
            rpy = here.numbers("rpy", raw["rpy"], (3,), "roll pitch yaw [rad]")
        mask = "planar_xy" if robot.planar else ("pose" if rpy is not None else "position")

    values = {**defaults, **{k: raw[k] for k in SETTINGS_KEYS if k in raw}}
    values = {key: here.number(key, value) for key, value in values.items()}
    if expect == "hold":  # held for the whole duration: settled only at its last step
        values["settle_time"] = values.get("duration", ReachSettings.duration)
    try:
        settings = ReachSettings(**values)
    except InvalidInput as error:
        raise here.wrap(error) from None

    residual = None
    residual_tolerance = DEFAULT_RESIDUAL_TOLERANCE
    if expect == "closest":
        residual_tolerance = here.number("residual_tolerance",
                                     raw.get("residual_tolerance", residual_tolerance),
                                     minimum=0.0, open_minimum=True)
        if "residual" in raw:
            residual = here.number("residual", raw["residual"], minimum=0.0)
        elif robot.planar:
            residual = planar_residual(robot, np.array(target))
            if residual <= 0.0:
                raise here.error("target", "is reachable by a planar arm; use expect = 'reach'")
        else:
            raise here.error("residual", f"required for expect = 'closest' on {robot.name}: the "
                                         "distance to the closest reachable point [m] (computed "
                                         "for planar arms only)")
    else:
        for key in ("residual", "residual_tolerance"):
            if key in raw:
                raise here.error(key, "only for expect = 'closest'")
    sigma_below = limit_within = None
    if "sigma_below" in raw:
        sigma_below = here.number("sigma_below", raw["sigma_below"], minimum=0.0,
                              open_minimum=True)
    if "limit_within" in raw:
        limit_within = here.number("limit_within", raw["limit_within"], minimum=0.0,
                               open_minimum=True)
    return ReachSpec(name=name, note=note, expect=expect, mask=mask, target=target, rpy=rpy,
                     start=start, start_label=start_label, settings=settings,
                     residual=residual, residual_tolerance=residual_tolerance,
                     sigma_below=sigma_below, limit_within=limit_within, plan=plan)


def planar_residual(robot: Robot, target: np.ndarray) -> float:
    """Distance from ``target`` [m] to the closest reachable point of a 2-link planar arm.

    With joint 1 free all the way round, the workspace is the annulus between the
    folded radius (joint 2 at its limit) and the stretched radius ``l1 + l2``; the
    closest point lies on the ray through the target. Returns 0 inside the annulus.
    """
    kinematics = Kinematics(robot)
    outer = float(np.linalg.norm(kinematics.tcp_pose(np.zeros(2))[0]))
    fold = min(abs(robot.lower[1]), abs(robot.upper[1]))
    inner = float(np.linalg.norm(kinematics.tcp_pose(np.array([0.0, fold]))[0]))
    radius = float(np.linalg.norm(target[:2]))
    return max(radius - outer, inner - radius, 0.0)


def _start(where: Fields, robot: Robot, value: object) -> tuple[tuple[float, ...], str]:
    if isinstance(value, str):
        if value not in robot.named_configurations:
            allowed = ", ".join(robot.named_configurations)
            raise where.error("start", f"unknown {shown(value)}; allowed: {allowed} or "
                                       f"{robot.nq} joint positions [rad]")
        return tuple(float(x) for x in robot.named_configurations[value]), value
    q = where.numbers("start", value, (robot.nq,), f"joint positions [rad] for {robot.name}",
                 also="a configuration name")
    if (outside := robot.limits_violation(q)) is not None:
        raise where.error("start", outside)
    return q, "vector"


def _target(where: Fields, robot: Robot, value: object) -> tuple[float, float, float]:
    if robot.planar:
        xyz = where.numbers("target", value, (2, 3), "x y [z = 0] [m]")
        if len(xyz) == 3 and xyz[2] != 0.0:
            raise where.error("target", f"{robot.name} moves in the plane z = 0 "
                                        f"(got z = {xyz[2]})")
        xyz = (xyz[0], xyz[1], 0.0)
    else:
        xyz = where.numbers("target", value, (3,), "x y z [m]")
    try:  # the bounds every Target has (rrc.law.task), checked before anything runs
        Target(np.array(xyz))
    except InvalidInput as error:
        raise where.wrap(error) from None
    return xyz
