"""Planning time, path length and contacts of each planner on the committed obstacle scenes."""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

import numpy as np

from rrc.cli.arguments import Parser, positive_integer
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachSettings
from rrc.loop.metrics import summarize
from rrc.loop.planned_reach import PLANNER_NAMES, plan_reach, prm_settings_for, run_plan
from rrc.models import load_robot
from rrc.scenes.obstacles import load_obstacle_file

ROOT = Path(__file__).resolve().parents[1]
OBSTACLES = ROOT / "scenes" / "obstacles"


def main(argv: list[str] | None = None) -> int:
    """Print one markdown row per (scene, planner): plan, then run it in MuJoCo."""
    parser = Parser(description=__doc__)
    parser.add_argument("files", nargs="*", type=Path, help="obstacle files with a [task] "
                        "table (default: scenes/obstacles/*.toml)")
    parser.add_argument("--repeats", type=positive_integer, default=5,
                        help="plannings per case; the median time is printed")
    parser.add_argument("--samples", type=positive_integer, default=None,
                        help="PRM samples per batch (default: PrmSettings)")
    parser.add_argument("--planners", nargs="+", choices=PLANNER_NAMES, default=PLANNER_NAMES)
    parser.add_argument("--no-run", action="store_true", help="plan only, do not execute")
    args = parser.parse_args(argv)
    files = args.files or sorted(OBSTACLES.glob("*.toml"))

    print("| scene | planner | planning time [ms] | TCP path [m] | straight line [m] "
          "| joint path [rad] | reached | arm-obstacle contact steps |")
    print("|---|---|---:|---:|---:|---:|---|---:|")
    for path in files:
        scene = load_obstacle_file(path)
        if scene.task is None:
            print(f"{path}: no [task] table, skipped", file=sys.stderr)
            continue
        robot = load_robot(scene.task.robot)
        start = (robot.named_configurations[scene.task.start]
                 if isinstance(scene.task.start, str)
                 else None if scene.task.start is None else np.array(scene.task.start))
        target = Target(np.array(scene.task.target))
        changes = {} if args.samples is None else {"samples": args.samples}
        for planner in args.planners:
            # Plan `repeats` times (same seed, same path) for a median planning time.
            plans = [plan_reach(robot, target, start, scene.obstacles, planner,
                                prm_settings=prm_settings_for(robot, **changes))
                     for _ in range(max(1, args.repeats))]
            plan = plans[0]
            time_ms = statistics.median(p.planning_time_s for p in plans) * 1e3
            reached, contacts = "-", "-"
            if plan.success and not args.no_run:
                # Follow the waypoints with the guarded controller; count the contacts.
                planned = run_plan(plan, robot, start, scene.obstacles,
                                   settings=ReachSettings(duration=10.0))
                summary = summarize(planned.run)
                reached = "yes" if planned.reached else f"no ({summary['end_reason']})"
                contacts = str(planned.arm_obstacle_contacts)
            length = f"{plan.path_length:.3f}" if plan.success else f"no path ({plan.reason})"
            joint = "" if plan.joint_path_length is None else f"{plan.joint_path_length:.2f}"
            print(f"| {path.stem} | {planner} | {time_ms:.1f} | {length} | "
                  f"{plan.straight_line_distance:.3f} | {joint} | {reached} | {contacts} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
