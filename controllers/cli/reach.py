"""``rrc reach``: one headless reach in MuJoCo, optionally planned around obstacles."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rrc.cli.arguments import (
    EXIT_NOT_REACHED,
    EXIT_REACHED,
    add_robot_arguments,
    floats,
    number,
    robot_from,
    robot_inputs,
)
from rrc.common.errors import DataFileError, InvalidInput
from rrc.common.files import distinct_outputs, output_file, write_json_atomic

if TYPE_CHECKING:
    import numpy as np


def add_parser(commands: Any) -> None:
    """Register ``rrc reach`` on the ``rrc`` subcommands."""
    from rrc.control.names import CONTROLLER_NAMES
    from rrc.law.names import POLICY_NAMES, POSE_PATHS

    reach = commands.add_parser("reach", help="run one headless reach in MuJoCo")
    add_robot_arguments(reach)
    reach.add_argument("--target", nargs="+", metavar="X", help="TCP target x y z [m], world "
                       "frame (planar2: x y); default: the robot's demo target")
    reach.add_argument("--rpy", nargs="+", metavar="A", help="target roll pitch yaw [rad]; "
                       "with it the full pose is controlled")
    reach.add_argument("--start", nargs="+", metavar="Q", help="initial joint positions [rad]")
    reach.add_argument("--start-name", help="a named initial configuration (e.g. home)")
    reach.add_argument("--controller", default="guarded",
                       help=f"one of {', '.join(CONTROLLER_NAMES)} (default guarded)")
    reach.add_argument("--policy", help=f"inverse policy: {', '.join(POLICY_NAMES)}")
    reach.add_argument("--pose-path", help=f"with --rpy, how the TCP moves: "
                       f"{', '.join(POSE_PATHS)} (default straight: the TCP point on a line; "
                       f"screw: the SE(3) geodesic, as mink and pink)")
    reach.add_argument("--caps", nargs="+", metavar="V", help="joint velocity caps [rad/s]")
    reach.add_argument("--rate", type=number, help="control rate [Hz] (default 500)")
    reach.add_argument("--duration", type=number, help="timeout [s] (default: fitted to the "
                       "task, twice the distance at the speed limits + 3 s, within 5-60 s)")
    reach.add_argument("--json", metavar="PATH", help="write the result here (atomically)")
    reach.add_argument("--quiet", action="store_true", help="print nothing")
    reach.add_argument("--rerun", metavar="PATH", help="write a rerun recording (.rrd) of the "
                       "run here; view it with `rerun PATH`")
    reach.add_argument("--spawn", action="store_true", help="with --rerun: open the viewer "
                       "on the recording (needs DISPLAY or WAYLAND_DISPLAY)")
    reach.add_argument("--plan", choices=("visibility", "vcd", "prm"), help="plan around the "
                       "obstacles and follow the waypoints: visibility or vcd (TCP path in a "
                       "plane at the target's height), prm (joint-space roadmap)")
    reach.add_argument("--obstacles", metavar="FILE", help="obstacles (TOML [[obstacles]] "
                       "tables, e.g. scenes/obstacles/*.toml) placed in the scene; the file's "
                       "[task] gives the target and start when they are not given here (a "
                       "task for another robot: give --target)")
    reach.set_defaults(run=run)


def _target_position(robot_planar: bool, values: np.ndarray) -> np.ndarray:
    if robot_planar and values.size == 2:
        import numpy as np

        return np.append(values, 0.0)
    if values.size != 3:
        allowed = "2 or 3 numbers (x y [z]) [m]" if robot_planar else "3 numbers x y z [m]"
        raise InvalidInput("--target", f"needs {allowed} (got {values.size})")
    return values


def _obstacle_task(args: argparse.Namespace, robot: Any, task: Any) -> Any:
    """The obstacle file's ``[task]`` if it is for ``robot``, else None (its obstacles only).

    Obstacles are world geometry any arm may reach among; a task's start is joint positions
    of its own robot. With ``--target`` a task for another robot is left out; without it
    the reach would silently go elsewhere than the file's target, so it is refused.

    Raises:
        InvalidInput: The task is for another robot and ``--target`` is not given.
    """
    if task is None or task.robot == robot.name:
        return task
    if args.target is None:
        raise DataFileError(args.obstacles, None, "task.robot",
                            f"is {task.robot!r}, not --robot {robot.name}: its target and "
                            f"start are for {task.robot}; give --target to reach among its "
                            f"obstacles with {robot.name}")
    return None


def run(args: argparse.Namespace) -> int:
    """Run ``rrc reach``; returns the exit code."""
    import numpy as np

    from rrc.control.factory import make_controller
    from rrc.law.task import Target, task_mask
    from rrc.loop.closed_loop import ReachSettings, run_reach, start_configuration
    from rrc.loop.metrics import summarize

    robot = robot_from(args)
    if args.start is not None and args.start_name is not None:
        raise InvalidInput("--start-name", "give --start or --start-name, not both")
    task = None  # an obstacle file's own [task]: its target and start, unless given here
    if args.obstacles is not None:
        from rrc.scenes.obstacles import load_obstacle_file

        task = _obstacle_task(args, robot, load_obstacle_file(args.obstacles).task)
    target_values = floats("--target", args.target)
    if target_values is None and task is not None:
        target_values = np.array(task.target)
    position = (robot.demo_target if target_values is None
                else _target_position(robot.planar, target_values))
    rpy = floats("--rpy", args.rpy)
    target = Target.from_rpy(position, rpy, "--rpy")
    mask = task_mask(robot.planar, rpy is not None)
    if robot.planar and abs(position[2]) > 1e-12:
        raise InvalidInput("--target", f"{robot.name} moves in the plane z = 0 "
                                       f"(got z = {position[2]})")
    overrides: dict[str, object] = {}
    caps = floats("--caps", args.caps)
    if caps is not None:
        overrides["velocity_caps"] = caps
    from rrc.common.errors import UnknownName
    from rrc.law.names import POLICY_NAMES, POSE_PATHS

    if args.policy is not None:
        if args.policy not in POLICY_NAMES:  # named as the flag, not the parameter
            raise UnknownName("--policy", args.policy, POLICY_NAMES)
        overrides["policy"] = args.policy
    if args.pose_path is not None:
        if args.pose_path not in POSE_PATHS:
            raise UnknownName("--pose-path", args.pose_path, POSE_PATHS)
        if rpy is None:
            raise InvalidInput("--pose-path", "applies to a full-pose task only: give --rpy too")
        overrides["pose_path"] = args.pose_path
    if args.rate is not None:
        overrides["dt"] = _control_period(args.rate)
    start = floats("--start", args.start)
    start_name = args.start_name
    if start is None and start_name is None and task is not None and task.start is not None:
        if isinstance(task.start, str):
            start_name = task.start
        else:
            start = np.array(task.start)
    if start is None and start_name is not None:
        if start_name not in robot.named_configurations:
            raise UnknownName("--start-name", start_name, robot.named_configurations)
        start = robot.named_configurations[start_name]
    if start is not None:  # bad input before the controller (whose kernels may compile)
        start = start_configuration(robot, start)
    controller = make_controller(args.controller, robot, mask, **overrides)
    duration = args.duration
    if duration is None:  # fitted to the task: the distance at the speed limits
        from rrc.loop.reach_time import default_duration

        duration = default_duration(robot, start, target, controller.params)
    settings = ReachSettings(duration=duration)
    if controller.params.dt > settings.duration:  # the loop would run one period past it
        if args.rate is not None:
            raise InvalidInput("--rate", f"must be at least {1.0 / settings.duration:.4g} Hz: "
                                         f"one control period within the {settings.duration:g} s "
                                         f"timeout (got {args.rate:g})")
        raise InvalidInput("--duration", f"must be at least one control period, "
                                         f"{controller.params.dt:g} s (got {duration:g})")
    if args.json is not None:  # before the run: a path that cannot be written is bad input
        output_file("--json", args.json)
    distinct_outputs([("--json", args.json), ("--rerun", args.rerun)],
                     [*robot_inputs(robot), ("--obstacles file", args.obstacles)])
    if args.spawn and args.rerun is None:
        raise InvalidInput("--spawn", "needs --rerun PATH (the recording the viewer opens)")
    if args.plan is not None or args.obstacles is not None:
        return _planned_reach(args, robot, target, start, mask, overrides, settings)
    if args.rerun is not None:  # the recording is closed (footer written) whatever happens
        from rrc.recording.recording import record_reach, spawn_viewer

        run = record_reach(Path(args.rerun), controller, target, start, settings)
        if args.spawn:
            spawn_viewer(Path(args.rerun))
    else:
        run = run_reach(controller, target, start, settings)
    summary = summarize(run)
    if args.json is not None:
        write_json_atomic(Path(args.json), summary, "--json")
    if not args.quiet:
        _print_summary(summary)
        _print_too_few_joints(robot, mask, run.reached)
    return EXIT_REACHED if run.reached else EXIT_NOT_REACHED


def _control_period(rate: float) -> float:
    """The control period [s] of ``--rate`` [Hz]: a whole number of simulation timesteps.

    Raises:
        InvalidInput: ``--rate`` is not 1 / (k timesteps) for a whole k >= 1, or its
            period is longer than the longest timeout (`MAX_DURATION`).
    """
    from rrc.loop.closed_loop import MAX_DURATION
    from rrc.scenes.scene import TIMESTEP, control_substeps

    top = 1.0 / TIMESTEP
    allowed = (f"{top:g} Hz divided by a whole number ({top:g}, {top / 2:g}, {top / 3:.6g}... "
               f"Hz: the simulation steps every {TIMESTEP:g} s), in [{1.0 / MAX_DURATION:.4g}, "
               f"{top:g}] Hz")
    if not (1.0 / MAX_DURATION <= rate <= top):  # NaN too
        raise InvalidInput("--rate", f"must be {allowed} (got {rate:g})")
    try:
        control_substeps(1.0 / rate, "--rate")
    except InvalidInput:
        raise InvalidInput("--rate", f"must be {allowed} (got {rate:g})") from None
    return 1.0 / rate


def _print_too_few_joints(robot: Any, mask: str, reached: bool) -> None:
    """Say why an arm with fewer joints than task rows ends short (a 5-joint arm's pose)."""
    from rrc.law.names import TASK_ROWS

    rows = len(TASK_ROWS[mask])
    if not reached and robot.nq < rows:
        print(f"  {robot.name} has {robot.nq} joints for the {rows} rows of the {mask} task: "
              f"only some poses are reachable; it ends at the closest it can take (the "
              f"final errors above)")


def _planned_reach(args: argparse.Namespace, robot: Any, target: Any, start: np.ndarray | None,
                   mask: str, overrides: dict[str, object], settings: Any) -> int:
    """``rrc reach --plan/--obstacles``: plan around the obstacles, follow the waypoints."""
    if args.plan is not None and args.obstacles is None:  # every input checked by now
        print(f"rrc reach: warning: --plan {args.plan} without --obstacles plans in an empty "
              f"scene", file=sys.stderr)
    from rrc.loop.metrics import summarize
    from rrc.loop.planned_reach import plan_fields, plan_reach, run_plan
    from rrc.scenes.obstacles import load_obstacles

    obstacles = () if args.obstacles is None else load_obstacles(args.obstacles)
    plan = plan_reach(robot, target, start, obstacles, args.plan, mask=mask)
    planned = run_plan(plan, robot, start, obstacles, controller=args.controller,
                       overrides=overrides, settings=settings, mask=mask)
    if args.rerun is not None:  # the run, the obstacles, the plan and its roadmap
        from rrc.control.factory import make_controller
        from rrc.recording.plan_recording import record_planned_reach

        controller = planned.controller or make_controller(args.controller, robot, mask,
                                                           **overrides)
        record_planned_reach(Path(args.rerun), planned, controller, target, obstacles)
        if args.spawn:
            from rrc.recording.recording import spawn_viewer

            spawn_viewer(Path(args.rerun))
    if planned.run is not None:
        summary = {**summarize(planned.run), **plan_fields(planned)}
    else:  # no path: nothing was run
        summary = {"robot": robot.name, "controller": args.controller, "success": False,
                   "end_reason": "no_path", **plan_fields(planned)}
    if args.json is not None:
        write_json_atomic(Path(args.json), summary, "--json")
    if not args.quiet:
        if planned.run is not None:
            _print_summary(summary)
        else:
            print(f"{robot.name} / {args.controller}: NOT reached (no path: "
                  f"{summary['plan_reason']}; {summary['plan_detail']})")
        _print_plan(summary)
    return EXIT_REACHED if planned.reached else EXIT_NOT_REACHED


def _print_plan(summary: dict[str, Any]) -> None:
    if summary["planner"] in (None, "none"):
        print(f"  no plan: straight to the target among the obstacles; arm-obstacle contacts "
              f"{summary['arm_obstacle_contacts']} steps")
        return
    length = summary["path_length_m"]
    print(f"  plan {summary['planner']}: {summary['planning_time_s']:.3f} s, "
          + (f"TCP path {length:.3f} m" if length is not None else "no path")
          + f" (straight line {summary['straight_line_distance_m']:.3f} m), "
            f"{len(summary['waypoints'])} waypoints, {summary['segments_reached']} reached; "
            f"arm-obstacle contacts {summary['arm_obstacle_contacts']} steps")


def _print_summary(summary: dict[str, Any]) -> None:
    reached = "reached" if summary["success"] else f"NOT reached ({summary['end_reason']})"
    if summary.get("still_progressing"):
        reached = (f"NOT reached (timeout while still closing in at "
                   f"{1e3 * summary['closing_speed_m_s']:.1f} mm/s; "
                   f"try --duration {summary['suggested_duration_s']:g})")
    ttr = summary["time_to_reach_s"]
    changed = ", ".join(f"{key} {value}" for key, value in summary["params"].items())
    print(f"{summary['robot']} / {summary['controller']}"
          + (f" ({changed})" if changed else "") + f": {reached}"
          + (f" in {ttr:.3f} s" if ttr is not None else "")
          + f", {summary['steps']} steps ({summary['sim_time_s']:.3f} s sim, "
            f"{summary['wall_time_s']:.3f} s wall)")
    orientation = summary["final_orientation_error_rad"]
    print(f"  final error: {summary['final_position_error_m'] * 1e3:.3f} mm"
          + (f", {orientation:.4f} rad" if orientation is not None else ""))
    print(f"  peak |qdot|/cap: commanded {summary['peak_commanded_speed_ratio']:.3f}, "
          f"measured {summary['peak_measured_speed_ratio']:.3f}, "
          f"demanded {summary['peak_demanded_speed_ratio']:.3f}; "
          f"peak |qddot|/amax {summary['peak_accel_ratio']:.3f}")
    print(f"  min sigma {summary['min_sigma']:.3g}, max condition {summary['max_condition']:.3g}, "
          f"guard engaged {summary['guard_engaged_steps']} steps, "
          f"halted {summary['halted_steps']} steps")
    if summary["arm_contact_steps"] or summary["arm_contact_at_start"]:
        pairs = ", ".join(" / ".join(pair) for pair in summary["arm_contact_pairs"][:3])
        print(f"  arm contact: {summary['arm_contact_steps']} steps from "
              f"{summary['first_arm_contact_s']:.3f} s ({pairs}"
              + (", ..." if len(summary["arm_contact_pairs"]) > 3 else "") + ")")
    if summary["mujoco_warnings"]:
        from rrc.loop.closed_loop import describe_mujoco_warnings

        print(f"  {describe_mujoco_warnings(summary['mujoco_warnings'])}")
