"""Plans turned into controller waypoints, followed by the resolved-rate controller in MuJoCo.

A reach around obstacles is planned by one of three planners and then run
waypoint by waypoint on one ``Simulation``: each waypoint is a ``run_reach`` that
continues from where the previous one stopped (``reset=False``), the
intermediate ones with higher tracking gains (``WAYPOINT_GAIN_FACTOR``) to a looser
tolerance (``WAYPOINT_TOLERANCE``, 1 cm), the last with the controller's own gains
to the usual ``ReachSettings`` (1 mm). The segment traces are joined into one
``ReachRun``, so ``rrc.loop.metrics.summarize`` reports the whole reach; the
contacts between the arm and the obstacles are counted at every control step.

What each planner guarantees:

- ``visibility`` and ``vcd`` plan the TCP in a horizontal plane at the target's
  height (planar2: its own plane z = 0): the shortest path among the obstacles'
  footprints, or the path through the cells of a vertical cell decomposition.
  The footprints of the obstacles that reach into the plane (top above
  ``plane - PLANE_BAND_BELOW``) are inflated by the robot's plane clearance,
  the radius of the tool and wrist around the TCP axis plus a margin, so the
  TCP's tool clears them; a disc around the base and the outside of a reach
  circle are kept out too (`models.dimensions.plane_reach`). Nothing is guaranteed for the links
  above or behind the tool: these planners suit obstacles that sit below the arm's
  links (only the tool dips into their height), or planar2 tasks whose
  obstacles lie outside the disc its links sweep. A spatial arm first moves
  its TCP straight up or down from the start into the plane.
- ``prm`` plans in joint space with MuJoCo collision checking of the whole arm
  (``rrc.planners.prm``): the goal configuration comes from an inverse-kinematics
  solve (seeded at the start, then at random configurations) that is collision
  free; the path is resampled to joint steps of at most ``PRM_WAYPOINT_STEP``
  and each configuration becomes a waypoint: its TCP pose (position only for
  planar2) as the target and the configuration itself as the controller's
  null-space posture. The checked path is collision free at the stated
  resolution with ``CLEARANCE``; the executed motion follows it through the TCP
  waypoints, not exactly (on the committed Panda scene up to 0.2 rad from the
  checked joint path, 0.1 rad at single joints: more than the clearance covers in
  general). The contact count, taken at every control step, measures it.

In every case the run reports the arm-obstacle contacts it actually had.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import mujoco
import numpy as np
import pinocchio as pin
import shapely
from numpy.typing import ArrayLike
from shapely.geometry import Point, Polygon
from shapely.geometry import box as shapely_box

from rrc.common.errors import InvalidInput, UnknownName
from rrc.control.controller import Controller
from rrc.control.factory import USED_PARAMS, make_controller
from rrc.control.names import PRESETS
from rrc.law.names import TASK_ROWS
from rrc.law.solution import Solution
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachRun, ReachSettings, ReachTrace, run_reach
from rrc.models import Kinematics, Robot
from rrc.models.dimensions import dimensions, plane_clearance, plane_reach
from rrc.planners.path import NoPathReason, PlanResult
from rrc.planners.prm import CLEARANCE, CollisionChecker, PrmResult, PrmSettings, Roadmap
from rrc.planners.vertical_cell_decomposition import plan_vcd
from rrc.planners.visibility_graph import plan_visibility
from rrc.planners.world2d import Obstacle, World2D
from rrc.scenes.contacts import ArmContacts
from rrc.scenes.obstacles import SceneObstacle, obstacle_geoms
from rrc.scenes.scene import PREFIX
from rrc.scenes.simulation import Simulation

#: The planners, by name (``rrc reach --plan``).
PLANNER_NAMES = ("visibility", "vcd", "prm")
#: Intermediate waypoints count as reached within this distance [m] ...
WAYPOINT_TOLERANCE = 0.01
#: ... and, for pose waypoints, this angle [rad].
WAYPOINT_ORIENTATION_TOLERANCE = 0.05
#: Intermediate waypoints are tracked with this many times the controller's task gain
#: (and null-space gain, where it has them). The proportional law slows to
#: ``gain * WAYPOINT_TOLERANCE`` at every waypoint, so a dense PRM path crawled; on the
#: committed obstacle suites 3x made the reaches 1.2-2.6x shorter, with the executed
#: joint path closer to the checked one and still no contact. The guards bound the
#: rates and accelerations as ever; the final waypoint keeps the controller's gains.
WAYPOINT_GAIN_FACTOR = 3.0
#: A PRM path is resampled so consecutive waypoints differ by at most this per joint [rad].
PRM_WAYPOINT_STEP = 0.1
#: PRM configurations whose TCP Jacobian (pose rows; planar2: x, y) has a smaller
#: singular value than this are not free: the path never crosses a singularity.
PRM_MIN_SIGMA = 0.02
#: ``reason`` of a plan whose target no inverse-kinematics solve reached.
GOAL_UNREACHABLE = "goal unreachable (no inverse-kinematics solution)"
# Footprint inflation for the plane planners [m]: `models.dimensions.plane_clearance`, the
# radius of the tool and wrist around the tool axis (measured on the arm's geometry:
# planar2 its capsule, 0.04 m; panda the hand, 0.104 m; ur5 the wrist links, 0.155 m)
# plus 0.03 m, rounded up to 1 cm: 0.07, 0.14, 0.19 m.
#: Obstacles whose top is above ``plane - PLANE_BAND_BELOW`` reach into the plane [m]
#: (the panda's fingertips are 0.01 m below its TCP; planar2's capsules 0.04 m).
PLANE_BAND_BELOW = 0.05
# Keep-out radii around the base axis in the plane [m]: inside ``inner`` and outside
# ``outer`` the TCP is not sent (base and links / beyond a comfortable reach):
# `models.dimensions.plane_reach`, from the base radius, the smallest reach and the
# reach less the clearance, to 5 cm: planar2 (0.3, 1.95), panda (0.3, 0.8), ur5 (0.3, 0.75).
#: Plane-path waypoints closer than this to the previous one are dropped [m].
MIN_WAYPOINT_SPACING = 1e-3
#: Margin around start, goal and footprints that the plane world's box adds [m].
PLANE_MARGIN = 0.3
#: Inverse kinematics: tolerances [m], [rad], iterations, random restarts.
IK_POSITION_TOLERANCE = 1e-5
IK_ORIENTATION_TOLERANCE = 1e-4
IK_ITERATIONS = 200
IK_ATTEMPTS = 40
IK_CANDIDATES = 5


@dataclass(frozen=True)
class Waypoint:
    """One target of a planned reach.

    Attributes:
        target: TCP goal, world frame.
        posture: Null-space posture reference for this segment [rad], or None (the
            controller's default).
        final: True for the last waypoint (the user's target, usual tolerance).
    """

    target: Target
    posture: np.ndarray | None = None
    final: bool = False


@dataclass(frozen=True, eq=False)
class ReachPlan:
    """A planned reach: waypoints for the controller, or why there are none.

    Attributes:
        planner: ``visibility``, ``vcd``, ``prm`` or ``none`` (straight to the target).
        success: Whether a plan was found.
        reason: Why not (a ``NoPathReason`` value or ``goal unreachable``), None on success.
        detail: One line on what the planner did.
        planning_time_s: Wall-clock time of planning, goal configuration included [s].
        path_length: Length of the planned TCP polyline [m] (PRM: of the TCP's path
            along the joint-space path); ``inf`` on failure.
        joint_path_length: PRM: joint-space length of the path [rad]; None otherwise.
        straight_line_distance: Distance from the start TCP to the target [m].
        waypoints: The controller's targets, start excluded, target last.
        tcp_path: ``(k, 3)`` the planned TCP polyline, start first [m].
        clearance: Obstacle inflation the plan used [m].
        roadmap: The planner's own result (``PlanResult`` or ``PrmResult``), or None.
        goal_configuration: PRM: the goal configuration planned to [rad].
    """

    planner: str
    success: bool
    reason: str | None
    detail: str
    planning_time_s: float
    path_length: float
    joint_path_length: float | None
    straight_line_distance: float
    waypoints: tuple[Waypoint, ...]
    tcp_path: np.ndarray
    clearance: float
    roadmap: PlanResult | PrmResult | None = None
    goal_configuration: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class PlannedRun:
    """A planned reach as run in MuJoCo.

    Attributes:
        plan: The plan followed.
        run: The segments joined into one run (None when there was no plan).
        segments_reached: Waypoints reached, in order.
        arm_obstacle_contacts: Control steps with at least one contact between a robot
            geom and an obstacle geom.
        arm_obstacle_pairs: The (robot body, obstacle geom) pairs seen in contact.
        arm_other_contacts: Control steps with an arm contact not involving an obstacle
            (table, floor, self).
        controller: The last segment's controller (None when nothing was run).
    """

    plan: ReachPlan
    run: ReachRun | None
    segments_reached: int = 0
    arm_obstacle_contacts: int = 0
    arm_obstacle_pairs: tuple[tuple[str, str], ...] = field(default_factory=tuple)
    arm_other_contacts: int = 0
    controller: Controller | None = None

    @property
    def reached(self) -> bool:
        """Planned and reached the target."""
        return self.run is not None and self.run.reached


def plan_reach(robot: Robot, target: Target, start: ArrayLike | None = None,
               obstacles: Sequence[SceneObstacle] = (), planner: str | None = "prm", *,
               table: bool | None = None, prm_settings: PrmSettings | None = None,
               clearance: float | None = None, mask: str | None = None) -> ReachPlan:
    """Plan a reach of ``robot`` from ``start`` to ``target`` around ``obstacles``.

    Args:
        robot: The arm.
        target: TCP goal, world frame (orientation optional).
        start: Initial joint positions [rad]; default: home.
        obstacles: Scene obstacles.
        planner: One of ``PLANNER_NAMES``, or None for no planning (one waypoint:
            the target; the straight-line reach).
        table: Passed to the scene (None: the robot's default).
        prm_settings: PRM settings (``prm`` only).
        clearance: Obstacle inflation [m]; default the robot's
            `rrc.models.dimensions.plane_clearance` for the plane planners,
            ``rrc.planners.prm.CLEARANCE`` for PRM.
        mask: Task mask of the final waypoint; default from the robot and target.

    Returns:
        The plan (``success`` False with a reason when there is none).

    Raises:
        UnknownName: ``planner`` is not known.
        InvalidInput: A malformed start, or a planar target off the plane.
    """
    if planner is not None and planner not in PLANNER_NAMES:
        raise UnknownName("--plan", planner, PLANNER_NAMES)
    start_q = _start(robot, start)
    kinematics = Kinematics(robot)
    start_tcp, _ = kinematics.tcp_pose(start_q)
    mask = mask or _default_mask(robot, target)
    final = Waypoint(target=target, final=True)
    distance = float(np.linalg.norm(target.position - start_tcp))
    if planner is None:
        return ReachPlan(planner="none", success=True, reason=None, detail="straight to target",
                         planning_time_s=0.0, path_length=distance, joint_path_length=None,
                         straight_line_distance=distance, waypoints=(final,),
                         tcp_path=np.array([start_tcp, target.position]), clearance=0.0)
    if planner == "prm":
        return _plan_prm(robot, kinematics, target, start_q, start_tcp, obstacles, table,
                         prm_settings, CLEARANCE if clearance is None else clearance, mask)
    return _plan_plane(robot, target, start_tcp, obstacles, planner,
                       plane_clearance(robot) if clearance is None else clearance)


def run_plan(plan: ReachPlan, robot: Robot, start: ArrayLike | None = None,
             obstacles: Sequence[SceneObstacle] = (), *, controller: str = "guarded",
             overrides: dict[str, object] | None = None, settings: ReachSettings | None = None,
             table: bool | None = None, mask: str | None = None) -> PlannedRun:
    """Follow ``plan``'s waypoints with a controller, on one MuJoCo simulation.

    Each waypoint is a ``run_reach`` continuing from the previous state; the
    intermediate ones are tracked with ``WAYPOINT_GAIN_FACTOR`` times the gains (and,
    for the law, the whole caps for the posture: it is the plan's joint path) and
    end within ``WAYPOINT_TOLERANCE`` (no settling), the final one by ``settings``.
    Every segment has ``settings.duration`` as its timeout. The run stops at the
    first waypoint not reached.

    Args:
        plan: A successful plan (a failed one gives a ``PlannedRun`` without run).
        robot: The arm.
        start: Initial joint positions [rad]; default: home.
        obstacles: The obstacles the plan was made for (placed in the scene).
        controller: Controller name (``rrc.control.factory.make_controller``).
        overrides: Controller parameter overrides; a waypoint's posture replaces
            ``posture`` where the controller takes one.
        settings: End conditions of the final waypoint; default ``ReachSettings()``.
        table: Passed to the scene.
        mask: Task mask of the final waypoint; default from the robot and target.

    Returns:
        The joined run and the contact counts.
    """
    if not plan.success:
        return PlannedRun(plan=plan, run=None)
    overrides = dict(overrides or {})
    settings = settings or ReachSettings()
    start_q = _start(robot, start)
    final_mask = mask or _default_mask(robot, plan.waypoints[-1].target)
    used = USED_PARAMS.get(controller, ())
    takes_posture = controller in PRESETS or "posture" in used
    probe = make_controller(controller, robot, final_mask, **overrides)
    tracking = {name: getattr(probe.params, name) * WAYPOINT_GAIN_FACTOR
                for name in ("gain", "null_gain") if controller in PRESETS or name in used}
    if controller in PRESETS:  # the posture is the plan's joint path: let it be followed
        tracking["null_fraction"] = 1.0
    dt = probe.params.dt
    simulation = Simulation(robot, control_dt=dt, table=table, obstacles=tuple(obstacles))
    watch = _ContactWatch(simulation)
    intermediate = replace(settings, position_tolerance=max(WAYPOINT_TOLERANCE,
                                                            settings.position_tolerance),
                           orientation_tolerance=max(WAYPOINT_ORIENTATION_TOLERANCE,
                                                     settings.orientation_tolerance),
                           settle_time=dt)
    runs: list[ReachRun] = []
    for k, waypoint in enumerate(plan.waypoints):
        segment_mask = final_mask if waypoint.final else _default_mask(robot, waypoint.target)
        segment_overrides = dict(overrides)
        if waypoint.posture is not None and takes_posture:
            segment_overrides["posture"] = waypoint.posture
        if not waypoint.final:
            segment_overrides.update(tracking)
        segment = make_controller(controller, robot, segment_mask, table=table,
                                  obstacles=tuple(obstacles), **segment_overrides)
        run = run_reach(watch.wrap(segment), waypoint.target,
                        start_q if k == 0 else None,
                        settings if waypoint.final else intermediate, simulation,
                        reset=k == 0)
        watch.count()  # the state after the last step
        runs.append(run)
        if not run.reached:
            break
    joined = _join(runs, start_q, settings, plan.waypoints[-1].target)
    return PlannedRun(plan=plan, run=joined,
                      segments_reached=sum(run.reached for run in runs),
                      arm_obstacle_contacts=watch.obstacle_steps,
                      arm_obstacle_pairs=tuple(sorted(watch.pairs)),
                      arm_other_contacts=watch.other_steps, controller=segment)


def run_planned_reach(robot: Robot, target: Target, start: ArrayLike | None = None,
                      obstacles: Sequence[SceneObstacle] = (), planner: str | None = "prm", *,
                      controller: str = "guarded", overrides: dict[str, object] | None = None,
                      settings: ReachSettings | None = None, table: bool | None = None,
                      prm_settings: PrmSettings | None = None, clearance: float | None = None,
                      mask: str | None = None) -> PlannedRun:
    """``plan_reach`` then ``run_plan`` (same arguments); ``planner=None`` runs straight."""
    plan = plan_reach(robot, target, start, obstacles, planner, table=table,
                      prm_settings=prm_settings, clearance=clearance, mask=mask)
    return run_plan(plan, robot, start, obstacles, controller=controller, overrides=overrides,
                    settings=settings, table=table, mask=mask)


def plan_fields(planned: PlannedRun) -> dict[str, Any]:
    """The plan's JSON fields, merged into ``rrc.loop.metrics.summarize``'s output.

    ``planner``, ``plan_success``, ``plan_reason``, ``plan_detail``,
    ``planning_time_s`` [s], ``path_length_m`` (planned TCP path [m], null without a
    plan), ``joint_path_length_rad`` (PRM), ``straight_line_distance_m`` [m],
    ``clearance_m`` [m], ``waypoints`` (the TCP targets [m], in order),
    ``segments_reached``, ``arm_obstacle_contacts`` (control steps with an
    arm-obstacle contact), ``arm_obstacle_contact_pairs`` and ``arm_other_contacts``.
    """
    plan = planned.plan
    return {
        "planner": plan.planner,
        "plan_success": plan.success,
        "plan_reason": None if plan.reason is None else str(plan.reason),
        "plan_detail": plan.detail,
        "planning_time_s": plan.planning_time_s,
        "path_length_m": plan.path_length if math.isfinite(plan.path_length) else None,
        "joint_path_length_rad": plan.joint_path_length,
        "straight_line_distance_m": plan.straight_line_distance,
        "clearance_m": plan.clearance,
        "waypoints": [w.target.position.tolist() for w in plan.waypoints],
        "segments_reached": planned.segments_reached,
        "arm_obstacle_contacts": planned.arm_obstacle_contacts,
        "arm_obstacle_contact_pairs": [list(pair) for pair in planned.arm_obstacle_pairs],
        "arm_other_contacts": planned.arm_other_contacts,
    }


def goal_configurations(robot: Robot, target: Target, start: np.ndarray,
                        checker: CollisionChecker, rng: np.random.Generator, mask: str,
                        lower: np.ndarray | None = None, upper: np.ndarray | None = None
                        ) -> tuple[list[np.ndarray], str]:
    """Free configurations whose TCP is at ``target``, the likeliest to plan to first.

    Damped least squares on the task rows of ``mask``, from ``start`` first, then
    (half the attempts) from ``start`` plus Gaussian noise of a growing spread
    (up to 1.5 rad: other solutions on the start's branch), then from uniform
    random configurations in ``[lower, upper]`` (default: the joint limits; the
    iterates stay in that box), until ``IK_CANDIDATES`` free solutions
    (``checker.is_free``) are found or ``IK_ATTEMPTS`` solves are spent.

    Args:
        robot: The arm.
        target: TCP goal.
        start: Start configuration [rad].
        checker: Collision checker of the scene.
        rng: Source of the random restarts.
        mask: Task rows to solve for.
        lower: Lower corner of the restart box [rad].
        upper: Upper corner of the restart box [rad].

    Returns:
        ``(candidates, "")``: the solution from ``start`` first when it is free, the
        others by joint-space distance to ``start`` [rad]; or ``([], reason)``: the
        goal is in collision (solutions exist, none free) or unreachable (no solve
        converged).
    """
    kinematics = Kinematics(robot)
    rows = list(TASK_ROWS[mask])
    lower = robot.lower if lower is None else np.maximum(lower, robot.lower)
    upper = robot.upper if upper is None else np.minimum(upper, robot.upper)
    first: list[np.ndarray] = []
    free: list[np.ndarray] = []
    blocked = 0
    for attempt in range(IK_ATTEMPTS):
        if attempt == 0:
            seed = start
        elif attempt < IK_ATTEMPTS // 2:  # near the start first: same branch, other redundancy
            seed = start + rng.normal(0.0, 1.5 * attempt / IK_ATTEMPTS * 2, robot.nq)
        else:
            seed = rng.uniform(lower, upper)
        seed = np.clip(seed, lower, upper)
        q = _solve_ik(kinematics, target, seed, rows, lower, upper)
        if q is None:
            continue
        if not checker.is_free(q):
            blocked += 1
            continue
        if any(np.allclose(q, other, atol=1e-3) for other in first + free):
            continue
        (first if attempt == 0 else free).append(q)
        if len(first) + len(free) >= IK_CANDIDATES:
            break
    free.sort(key=lambda q: float(np.linalg.norm(q - start)))
    if first or free:
        return first + free, ""
    if blocked:
        return [], NoPathReason.GOAL_IN_COLLISION
    return [], GOAL_UNREACHABLE


def _solve_ik(kinematics: Kinematics, target: Target, seed: np.ndarray, rows: list[int],
              lower: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
    """Damped least squares from ``seed`` in the box; the configuration [rad] or None."""
    q = np.array(seed, dtype=float)
    damping = 1e-3
    for _ in range(IK_ITERATIONS):
        position, rotation, jacobian = kinematics.update(q)
        error = np.zeros(6)
        error[:3] = target.position - position
        if target.rotation is not None:
            error[3:] = pin.log3(target.rotation @ rotation.T)
        e = error[rows]
        linear = np.linalg.norm(e[: min(3, len(rows))])
        angular = np.linalg.norm(e[3:]) if len(rows) > 3 else 0.0
        if linear < IK_POSITION_TOLERANCE and angular < IK_ORIENTATION_TOLERANCE:
            return q
        j = jacobian[rows]
        step = j.T @ np.linalg.solve(j @ j.T + damping**2 * np.eye(len(rows)), e)
        largest = np.max(np.abs(step))
        if largest > 0.2:
            step *= 0.2 / largest
        q = np.clip(q + step, lower, upper)
    return None


def _plan_prm(robot: Robot, kinematics: Kinematics, target: Target, start_q: np.ndarray,
              start_tcp: np.ndarray, obstacles: Sequence[SceneObstacle], table: bool | None,
              settings: PrmSettings | None, clearance: float, mask: str) -> ReachPlan:
    began = time.perf_counter()
    settings = settings or prm_settings_for(robot)
    distance = float(np.linalg.norm(target.position - start_tcp))
    checker = CollisionChecker(robot, obstacles, table=table, clearance=clearance,
                               min_sigma=PRM_MIN_SIGMA,
                               task_rows=TASK_ROWS["planar_xy" if robot.planar else "pose"])
    roadmap = Roadmap(checker, settings)

    def failed(reason: str, detail: str, result: PrmResult | None = None) -> ReachPlan:
        return ReachPlan(planner="prm", success=False, reason=reason, detail=detail,
                         planning_time_s=time.perf_counter() - began, path_length=math.inf,
                         joint_path_length=None, straight_line_distance=distance,
                         waypoints=(), tcp_path=np.zeros((0, 3)), clearance=clearance,
                         roadmap=result)

    if np.any(start_q < robot.lower) or np.any(start_q > robot.upper):
        return failed(NoPathReason.START_OUTSIDE_BOUNDS, "start outside the joint limits")
    why = checker.why_not_free(start_q)
    if why:
        return failed(NoPathReason.START_IN_COLLISION, f"start {why}")
    rng = np.random.default_rng(settings.seed + 1)
    candidates, why = goal_configurations(robot, target, start_q, checker, rng, mask,
                                          settings.lower, settings.upper)
    if not candidates:
        return failed(why, f"no free inverse-kinematics solution in {IK_ATTEMPTS} attempts"
                      if why == NoPathReason.GOAL_IN_COLLISION
                      else f"inverse kinematics did not converge in {IK_ATTEMPTS} attempts")
    # One roadmap, one query per goal candidate, until one connects.
    for goal_q in candidates:
        result = roadmap.query(start_q, goal_q)
        if result.success:
            break
    else:
        return failed(result.reason, f"{len(candidates)} goal configurations tried; "
                                     f"{result.detail}", result)
    dense = resample_path(result.waypoints, PRM_WAYPOINT_STEP)
    waypoints = []
    for q in dense[1:-1]:
        position, rotation = kinematics.tcp_pose(q)
        waypoints.append(Waypoint(target=Target(position, None if robot.planar else rotation),
                                  posture=q))
    waypoints.append(Waypoint(target=target, posture=goal_q, final=True))
    fine = resample_path(result.waypoints, settings.resolution)
    tcp_fine = np.array([kinematics.tcp_pose(q)[0] for q in fine])
    tcp_path = np.array([start_tcp] + [w.target.position for w in waypoints])
    return ReachPlan(
        planner="prm", success=True, reason=None,
        detail=f"{result.detail}; {len(result.waypoints)} configurations after shortcutting, "
               f"{result.collision_checks} collision checks",
        planning_time_s=time.perf_counter() - began,
        path_length=float(np.sum(np.linalg.norm(np.diff(tcp_fine, axis=0), axis=1))),
        joint_path_length=result.length, straight_line_distance=distance,
        waypoints=tuple(waypoints), tcp_path=tcp_path, clearance=clearance, roadmap=result,
        goal_configuration=goal_q)


def prm_settings_for(robot: Robot, **changes: object) -> PrmSettings:
    """PRM settings for planning a reach: samples within the joint limits clipped to +-pi.

    A revolute range wider than one turn (the UR5's +-2 pi) holds every arm shape
    twice; one turn loses no reachable shape and halves the volume per joint.
    """
    lower = np.maximum(robot.lower, -math.pi)
    upper = np.minimum(robot.upper, math.pi)
    return PrmSettings(**{"lower": lower, "upper": upper, **changes})


def resample_path(path: ArrayLike, step: float) -> np.ndarray:
    """The polyline ``path`` ``(k, n)`` with points inserted so no joint moves more than ``step``.

    The original points are kept; each segment is cut into equal parts.
    """
    points = np.asarray(path, dtype=float)
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        parts = max(1, math.ceil(float(np.max(np.abs(b - a))) / step))
        out.extend(a + (b - a) * (i / parts) for i in range(1, parts + 1))
    return np.array(out)


def plane_world(robot: Robot, obstacles: Sequence[SceneObstacle], plane_z: float,
                points: Sequence[np.ndarray], clearance: float) -> World2D:
    """The 2-D world the plane planners see at height ``plane_z`` [m].

    The footprints of the obstacles reaching into the plane (top above
    ``plane_z - PLANE_BAND_BELOW``; for a planar arm also bottom below
    ``plane_z + PLANE_BAND_BELOW``, while a spatial arm's links rise above its tool),
    inflated by ``clearance`` [m] (mitred corners), plus the keep-out regions of
    `models.dimensions.plane_reach` (a disc around the base axis and the outside of the reach
    circle), in a box holding ``points`` (x, y [m]) and the footprints with
    ``PLANE_MARGIN`` around them.
    """
    # A planar arm lies in its plane; a spatial arm's links rise above its tool.
    ceiling = plane_z + PLANE_BAND_BELOW if robot.planar else math.inf
    inflated = []
    for obstacle in obstacles:
        bottom, top = obstacle.z_range
        if top > plane_z - PLANE_BAND_BELOW and bottom < ceiling:
            inflated.append(obstacle.footprint().buffer(clearance, join_style="mitre",
                                                        mitre_limit=2.0))
    xy = np.array([p[:2] for p in points])
    boxes = [shapely_box(*xy.min(axis=0), *xy.max(axis=0))] + inflated
    xmin, ymin, xmax, ymax = shapely.unary_union(boxes).bounds
    inner, outer = plane_reach(robot)
    box = shapely_box(xmin - PLANE_MARGIN, ymin - PLANE_MARGIN, xmax + PLANE_MARGIN,
                      ymax + PLANE_MARGIN)
    axis = Point(*dimensions(robot).base_origin[:2])  # the first joint's vertical line
    keep_out = [axis.buffer(inner, quad_segs=4),
                box.difference(axis.buffer(outer, quad_segs=16))]
    parts = []
    for region in [*inflated, *keep_out]:
        clipped = region.intersection(box)
        parts.extend(p for p in shapely.get_parts(clipped)
                     if isinstance(p, Polygon) and p.area > 1e-9)
    return World2D(bounds=box.bounds, obstacles=tuple(Obstacle(polygon=p) for p in parts))


def _plan_plane(robot: Robot, target: Target, start_tcp: np.ndarray,
                obstacles: Sequence[SceneObstacle], planner: str, clearance: float
                ) -> ReachPlan:
    began = time.perf_counter()
    plane_z = float(target.position[2])
    distance = float(np.linalg.norm(target.position - start_tcp))
    world = plane_world(robot, obstacles, plane_z, [start_tcp, target.position], clearance)
    plan = (plan_visibility if planner == "visibility" else plan_vcd)(
        world, start_tcp[:2], target.position[:2])
    if not plan.success:
        return ReachPlan(planner=planner, success=False, reason=plan.reason,
                         detail=f"in the plane z = {plane_z:.3f} m, obstacles inflated by "
                                f"{clearance:.3f} m", planning_time_s=time.perf_counter() - began,
                         path_length=math.inf, joint_path_length=None,
                         straight_line_distance=distance, waypoints=(),
                         tcp_path=np.zeros((0, 3)), clearance=clearance, roadmap=plan)
    points = [np.array([x, y, plane_z]) for x, y in plan.waypoints]
    tcp_path = [start_tcp]
    if abs(start_tcp[2] - plane_z) > MIN_WAYPOINT_SPACING:  # into the plane: up or down
        tcp_path.append(np.array([start_tcp[0], start_tcp[1], plane_z]))
    for point in points[1:]:
        if np.linalg.norm(point - tcp_path[-1]) > MIN_WAYPOINT_SPACING or point is points[-1]:
            tcp_path.append(point)
    waypoints = [Waypoint(target=Target(p)) for p in tcp_path[1:-1]]
    waypoints.append(Waypoint(target=target, final=True))
    tcp_path[-1] = target.position
    polyline = np.array(tcp_path)
    return ReachPlan(
        planner=planner, success=True, reason=None,
        detail=f"{len(plan.waypoints)} plane waypoints at z = {plane_z:.3f} m, "
               f"{len(world.obstacles)} regions kept out (footprints inflated by "
               f"{clearance:.3f} m)",
        planning_time_s=time.perf_counter() - began,
        path_length=float(np.sum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))),
        joint_path_length=None, straight_line_distance=distance, waypoints=tuple(waypoints),
        tcp_path=polyline, clearance=clearance, roadmap=plan)


def _start(robot: Robot, start: ArrayLike | None) -> np.ndarray:
    q = np.array(robot.home if start is None else start, dtype=float).reshape(-1)
    if q.shape != (robot.nq,) or not np.all(np.isfinite(q)):
        raise InvalidInput("start", f"needs {robot.nq} finite joint positions [rad] for "
                                    f"{robot.name} (got {q.size})")
    return q


def _default_mask(robot: Robot, target: Target) -> str:
    if robot.planar:
        return "planar_xy"
    return "position" if target.rotation is None else "pose"


class _ContactWatch:
    """Counts, at every control step, the arm's contacts in a simulation.

    ``wrap`` returns a controller that counts the current state's contacts
    before each solve (after ``Simulation.step`` the contacts belong to the
    state the controller reads); ``count`` does it once more after a segment.
    """

    def __init__(self, simulation: Simulation):
        self.simulation = simulation
        model = simulation.model
        self._obstacle = obstacle_geoms(model)
        self._robot = np.array([model.body(b).name.startswith(PREFIX)
                                for b in model.geom_bodyid])
        self.obstacle_steps = 0
        self.other_steps = 0
        self.pairs: set[tuple[str, str]] = set()

    def wrap(self, controller: Controller) -> Controller:
        return _Watched(controller, self)

    def count(self) -> None:
        model, data = self.simulation.model, self.simulation.data
        geoms = data.contact.geom[: data.ncon]
        if not len(geoms):
            return
        robot = self._robot[geoms]
        obstacle = self._obstacle[geoms]
        hits = (robot[:, 0] & obstacle[:, 1]) | (robot[:, 1] & obstacle[:, 0])
        others = robot.any(axis=1) & ~hits
        if hits.any():
            self.obstacle_steps += 1
            for g1, g2 in geoms[hits]:
                arm, obstacle_geom = (g1, g2) if self._robot[g1] else (g2, g1)
                self.pairs.add((model.body(model.geom_bodyid[arm]).name,
                                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM,
                                                  obstacle_geom) or ""))
        if others.any():
            self.other_steps += 1


class _Watched:
    """A controller that lets a ``_ContactWatch`` count before every solve."""

    def __init__(self, controller: Controller, watch: _ContactWatch):
        self._controller = controller
        self._watch = watch
        self.name = controller.name
        self.robot = controller.robot
        self.limits = controller.limits
        self.params = controller.params
        self.mask = controller.mask

    def solve(self, q: np.ndarray, target: Target, qdot_prev: np.ndarray) -> Solution:
        self._watch.count()
        return self._controller.solve(q, target, qdot_prev)


def _join(runs: list[ReachRun], start: np.ndarray, settings: ReachSettings, target: Target
          ) -> ReachRun:
    """The segment runs as one run: traces end to end, times shifted, the plan's target."""
    offsets = np.cumsum([0] + [run.steps for run in runs[:-1]])
    dt = runs[0].dt
    width = min(run.trace.sigma.shape[1] for run in runs)
    arrays = {}
    for name in ReachTrace._fields:
        parts = [getattr(run.trace, name) for run in runs]
        if name == "t":
            parts = [part + offset * dt for part, offset in zip(parts, offsets, strict=True)]
        elif name == "sigma":  # masks differ: keep each segment's smallest singular values
            parts = [part[:, part.shape[1] - width:] for part in parts]
        arrays[name] = np.concatenate(parts)
    last = runs[-1]
    return ReachRun(
        controller=last.controller, robot=last.robot, mask=last.mask, target=target,
        start=start, settings=settings, trace=ReachTrace(**arrays), reached=last.reached,
        end_reason=last.end_reason,
        time_to_reach_s=None if last.time_to_reach_s is None
        else float(offsets[-1] * dt + last.time_to_reach_s),
        dt=dt, velocity_caps=last.velocity_caps, acceleration_caps=last.acceleration_caps,
        wall_time_s=float(sum(run.wall_time_s for run in runs)), params=last.params,
        mujoco_warnings=tuple(dict.fromkeys(name for run in runs for name in run.mujoco_warnings)),
        arm_contacts=ArmContacts.joined([run.arm_contacts for run in runs], offsets.tolist()))
