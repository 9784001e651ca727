"""``rrc bench``: speed of every controller, measured side by side in one run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rrc.cli.arguments import integer, robot_from, robot_inputs, seed
from rrc.common.errors import InvalidInput
from rrc.common.files import distinct_outputs, output_file, write_json_atomic, write_text_atomic


def add_parser(commands: Any) -> None:
    """Register ``rrc bench`` on the ``rrc`` sub-command parser."""
    bench = commands.add_parser("bench", help="controller and closed-loop speed, side by side")
    bench.add_argument("--repeats", type=integer, default=15, help="timed batches per controller")
    bench.add_argument("--configurations", type=integer, default=None,
                       help="reach configurations per batch (default: every step of the "
                            "timed reach, in the loop's order; fewer: evenly spaced)")
    bench.add_argument("--jobs", type=integer, default=2, help="worker processes for the suites")
    bench.add_argument("--no-gauntlet", action="store_true",
                       help="skip the suite wall time and the behaviour table")
    bench.add_argument("--random-reaches", action="store_true",
                       help="also the seeded random-reach benchmark: 460 reaches, every "
                            "controller (about 40 min with --jobs 2 on 2 cores; "
                            "scripts/random_bench.py runs parts of it)")
    bench.add_argument("--seed", type=integer, default=None,
                       help="seed of the random reaches (default: the benchmark's, 20261218)")
    bench.add_argument("--robot", help="time this arm's steps and loop instead of planar2, ur5 "
                       "and panda's (a built-in name, a robot file, or a URDF/MJCF with --tcp); "
                       "with --random-reaches, that arm's random reaches (a shipped arm or a "
                       "robot file)")
    bench.add_argument("--tcp", metavar="FRAME", help="with a URDF/MJCF --robot: its TCP frame")
    bench.add_argument("--json", metavar="PATH", help="write the figures here (atomically)")
    bench.add_argument("--markdown", metavar="PATH", help="write the tables here (atomically)")
    bench.set_defaults(run=run)


def run(args: Any) -> int:
    """Run ``rrc bench``; returns the exit code."""
    from rrc.bench.bench import CONFIGURATIONS, markdown, run_bench
    from rrc.cli.progress import Progress

    for name in ("repeats", "configurations", "jobs"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise InvalidInput(f"--{name}", f"must be >= 1 (got {getattr(args, name)})")
    if args.seed is not None:
        if not args.random_reaches:
            raise InvalidInput("--seed", "seeds the random reaches: give --random-reaches too")
        seed(args.seed)
    for option, file in (("--json", args.json), ("--markdown", args.markdown)):
        if file:  # before the minutes of timing, not after
            output_file(option, file)
    robot = None
    if args.robot is not None:
        robot = robot_from(args)
    elif args.tcp is not None:
        raise InvalidInput("--tcp", "goes with --robot (a URDF or MJCF file)")
    distinct_outputs([("--json", args.json), ("--markdown", args.markdown)],
                     [] if robot is None else robot_inputs(robot))
    if args.random_reaches and robot is not None:
        from rrc.bench.bench import random_reach_robot

        random_reach_robot(robot)  # a shipped arm or a robot file: before the timing
    progress = Progress("rrc bench")
    try:
        result = run_bench(args.repeats, args.configurations or CONFIGURATIONS, args.jobs,
                           not args.no_gauntlet, args.random_reaches, args.seed, progress,
                           robot)
    finally:
        progress.close()
    text = markdown(result)
    print(text, end="")
    if args.json:
        write_json_atomic(Path(args.json), result, "--json")
    if args.markdown:
        write_text_atomic(Path(args.markdown), text, "--markdown")
    return 0
