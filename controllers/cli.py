"""``rrc``: the command line.

``rrc reach`` runs one headless reach in MuJoCo (optionally planned around obstacles:
``--plan``, ``--obstacles``) and writes its JSON result;
``rrc inspect`` prints the SVD of the TCP Jacobian at a configuration.
Exit codes: 0 reached, 1 not reached, 2 bad input (one line on stderr), 130
interrupted (Ctrl-C outside a reach's loop, or during a suite; one line on stderr).
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from models.exceptions import InvalidInput, RrcError

EXIT_REACHED, EXIT_NOT_REACHED, EXIT_BAD_INPUT = 0, 1, 2
#: Ctrl-C outside a reach's loop (or during a suite): one line on stderr, 128 + SIGINT.
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit 2."""

    def error(self, message: str) -> NoReturn:
        """Print one line and exit with the bad-input code."""
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def output_file(option: str, path: str | Path) -> Path:
    """``path`` checked before any work is done: an output that cannot be written is bad input.

    Its folders are created; it must not be a folder itself, and a temporary file
    must be creatable next to it (what ``write_text_atomic`` renames into place).

    Raises:
        InvalidInput: It cannot be written (field ``option``).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "it is a folder")
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as error:
        raise InvalidInput(option, f"cannot write {path} ({error.strerror or error})") from None
    return path


def write_json_atomic(path: Path, payload: dict[str, Any], option: str = "output") -> None:
    """Write ``payload`` to ``path`` atomically: a temporary file, then a rename.

    NaN or inf anywhere in the payload raises instead of writing invalid JSON.
    """
    write_text_atomic(path, json.dumps(payload, indent=2, allow_nan=False) + "\n", option)


def write_text_atomic(path: Path, text: str, option: str = "output") -> None:
    """Write ``text`` to ``path`` atomically, UTF-8: a temporary file, then a rename.

    Raises:
        InvalidInput: ``path`` cannot be written (field ``option``); nothing is left behind.
    """
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, path)  # onto a folder: IsADirectoryError
    except BaseException as error:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(error, OSError):
            raise InvalidInput(option, f"cannot write {path} "
                                       f"({error.strerror or error})") from None
        raise


def _floats(field: str, values: Sequence[str] | None) -> np.ndarray | None:
    if values is None:
        return None
    try:
        array = np.array([float(v) for v in values])
    except ValueError:
        raise InvalidInput(field, f"must be numbers (got {' '.join(values)})") from None
    if not np.all(np.isfinite(array)):
        raise InvalidInput(field, "must be finite numbers (got NaN or inf)")
    return array


def _target_position(robot_planar: bool, values: np.ndarray) -> np.ndarray:
    if robot_planar and values.size == 2:
        return np.append(values, 0.0)
    if values.size != 3:
        allowed = "2 or 3 numbers (x y [z]) [m]" if robot_planar else "3 numbers x y z [m]"
        raise InvalidInput("--target", f"needs {allowed} (got {values.size})")
    return values


def _reach(args: argparse.Namespace) -> int:
    from controllers.closed_loop import ReachSettings, run_reach
    from controllers.controller import make_controller
    from controllers.metrics import summarize
    from controllers.task import Target, task_mask
    from models import get_robot

    robot = get_robot(args.robot)
    target_values = _floats("--target", args.target)
    position = (robot.demo_target if target_values is None
                else _target_position(robot.planar, target_values))
    rpy = _floats("--rpy", args.rpy)
    target = Target.from_rpy(position, rpy)
    mask = task_mask(robot.planar, rpy is not None)
    if robot.planar and abs(position[2]) > 1e-12:
        raise InvalidInput("--target", f"{robot.name} moves in the plane z = 0 "
                                       f"(got z = {position[2]})")
    overrides: dict[str, object] = {}
    caps = _floats("--caps", args.caps)
    if caps is not None:
        overrides["velocity_caps"] = caps
    if args.policy is not None:
        overrides["policy"] = args.policy
    if args.rate is not None:
        if not args.rate > 0 or not np.isfinite(args.rate):
            raise InvalidInput("--rate", f"must be > 0 [Hz] (got {args.rate})")
        overrides["dt"] = 1.0 / args.rate
    controller = make_controller(args.controller, robot, mask, **overrides)
    start = _floats("--start", args.start)
    if start is None and args.start_name is not None:
        if args.start_name not in robot.named_configurations:
            from models.exceptions import UnknownName

            raise UnknownName("--start-name", args.start_name, robot.named_configurations)
        start = robot.named_configurations[args.start_name]
    settings = ReachSettings(duration=args.duration)
    if args.json is not None:  # before the run: a path that cannot be written is bad input
        output_file("--json", args.json)
    if args.spawn and args.rerun is None:
        raise InvalidInput("--spawn", "needs --rerun PATH (the recording the viewer opens)")
    if args.plan is not None or args.obstacles is not None:
        return _planned_reach(args, robot, target, start, mask, overrides, settings)
    if args.rerun is not None:  # the recording is closed (footer written) whatever happens
        from controllers.recording import record_reach, spawn_viewer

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
    return EXIT_REACHED if run.reached else EXIT_NOT_REACHED


def _planned_reach(args: argparse.Namespace, robot: Any, target: Any, start: np.ndarray | None,
                   mask: str, overrides: dict[str, object], settings: Any) -> int:
    """``rrc reach --plan/--obstacles``: plan around the obstacles, follow the waypoints."""
    from controllers.metrics import summarize
    from planners.execution import plan_fields, plan_reach, run_plan
    from scenes.obstacles import load_obstacles

    obstacles = () if args.obstacles is None else load_obstacles(args.obstacles)
    plan = plan_reach(robot, target, start, obstacles, args.plan, mask=mask)
    planned = run_plan(plan, robot, start, obstacles, controller=args.controller,
                       overrides=overrides, settings=settings, mask=mask)
    if args.rerun is not None:  # the run, the obstacles, the plan and its roadmap
        from controllers.controller import make_controller
        from planners.plan_recording import record_planned_reach

        controller = planned.controller or make_controller(args.controller, robot, mask,
                                                           **overrides)
        record_planned_reach(Path(args.rerun), planned, controller, target, obstacles)
        if args.spawn:
            from controllers.recording import spawn_viewer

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
    length = summary["path_length_m"]
    print(f"  plan {summary['planner']}: {summary['planning_time_s']:.3f} s, "
          + (f"TCP path {length:.3f} m" if length is not None else "no path")
          + f" (straight line {summary['straight_line_distance_m']:.3f} m), "
            f"{len(summary['waypoints'])} waypoints, {summary['segments_reached']} reached; "
            f"arm-obstacle contacts {summary['arm_obstacle_contacts']} steps")


def _print_summary(summary: dict[str, Any]) -> None:
    reached = "reached" if summary["success"] else f"NOT reached ({summary['end_reason']})"
    ttr = summary["time_to_reach_s"]
    print(f"{summary['robot']} / {summary['controller']}: {reached}"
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
    if summary["mujoco_warnings"]:
        from controllers.closed_loop import describe_mujoco_warnings

        print(f"  {describe_mujoco_warnings(summary['mujoco_warnings'])}")


def _inspect(args: argparse.Namespace) -> int:
    from controllers.svd import condition_number, jacobian_svd, manipulability, null_space_basis
    from controllers.task import TASK_ROWS
    from models import Kinematics, get_robot

    robot = get_robot(args.robot)
    q = _floats("--q", args.q)
    if q.shape != (robot.nq,):
        raise InvalidInput("--q", f"needs {robot.nq} joint positions [rad] for {robot.name} "
                                  f"(got {q.size})")
    mask = args.task or ("planar_xy" if robot.planar else "pose")
    kinematics = Kinematics(robot)
    position, rotation, jacobian_full = kinematics.update(q)
    jacobian = jacobian_full[list(TASK_ROWS[mask])]
    svd = jacobian_svd(jacobian)
    null = null_space_basis(svd, args.eps)
    with np.printoptions(precision=6, suppress=True, linewidth=120):
        print(f"robot {robot.name}, TCP frame {robot.tcp_frame}, task rows {mask} "
              f"{list(TASK_ROWS[mask])}")
        print(f"q [rad] = {q}")
        print(f"TCP position [m] = {position}")
        print(f"TCP rotation =\n{rotation}")
        print(f"J ({mask}) =\n{jacobian}")
        print(f"U =\n{svd.U}")
        print(f"S = {svd.sigma}")
        print(f"V^T =\n{svd.Vt}")
        print(f"manipulability = {manipulability(svd.sigma):.6g}")
        print(f"condition number = {condition_number(svd.sigma):.6g}")
        print(f"null-space basis (columns, sigma < {args.eps:g}) =\n{null}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``rrc`` argument parser."""
    from controllers.controller import CONTROLLER_NAMES
    from controllers.params import POLICY_NAMES
    from controllers.task import TASK_ROWS
    from models import ROBOT_NAMES

    parser = _Parser(prog="rrc", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    reach = commands.add_parser("reach", help="run one headless reach in MuJoCo")
    reach.add_argument("--robot", required=True, help=f"one of {', '.join(ROBOT_NAMES)}")
    reach.add_argument("--target", nargs="+", metavar="X", help="TCP target x y z [m], world "
                       "frame (planar2: x y); default: the robot's demo target")
    reach.add_argument("--rpy", nargs="+", metavar="A", help="target roll pitch yaw [rad]; "
                       "with it the full pose is controlled")
    reach.add_argument("--start", nargs="+", metavar="Q", help="initial joint positions [rad]")
    reach.add_argument("--start-name", help="a named initial configuration (e.g. home)")
    reach.add_argument("--controller", default="guarded",
                       help=f"one of {', '.join(CONTROLLER_NAMES)} (default guarded)")
    reach.add_argument("--policy", help=f"inverse policy: {', '.join(POLICY_NAMES)}")
    reach.add_argument("--caps", nargs="+", metavar="V", help="joint velocity caps [rad/s]")
    reach.add_argument("--rate", type=float, help="control rate [Hz] (default 500)")
    reach.add_argument("--duration", type=float, default=5.0, help="timeout [s] (default 5)")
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
                       "tables, e.g. scenes/obstacles/*.toml) placed in the scene")
    reach.set_defaults(run=_reach)

    inspect = commands.add_parser("inspect", help="print the Jacobian SVD at a configuration")
    inspect.add_argument("--robot", required=True, help=f"one of {', '.join(ROBOT_NAMES)}")
    inspect.add_argument("--q", nargs="+", required=True, metavar="Q",
                         help="joint positions [rad]")
    inspect.add_argument("--task", choices=tuple(TASK_ROWS), help="task rows (default: "
                         "planar_xy for planar arms, pose otherwise)")
    inspect.add_argument("--eps", type=float, default=1e-9,
                         help="singular values below this span the null space")
    inspect.set_defaults(run=_inspect)
    from controllers.suite import add_parser as add_suite_parser  # rrc suite: the CI gate

    add_suite_parser(commands)
    from controllers.bench import add_parser as add_bench_parser  # rrc bench: speed

    add_bench_parser(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rrc``; returns the exit code."""
    name = "rrc"
    try:
        parser = build_parser()  # imports the commands (~1 s): Ctrl-C may come here too
        args = parser.parse_args(argv)
        name = f"rrc {args.command}"
        return args.run(args)
    except RrcError as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as error:  # a reach's own loop keeps its steps (run_reach)
        print(f"{name}: {str(error) or 'interrupted (Ctrl-C)'}", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
