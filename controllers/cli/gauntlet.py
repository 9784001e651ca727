"""``rrc gauntlet``: write a suite for any arm, generated from its model (`rrc.suite.gauntlet`)."""

from __future__ import annotations

import argparse
import os
import shlex
import time
from pathlib import Path
from typing import Any

from rrc.cli.arguments import (
    add_robot_arguments,
    integer,
    robot_from,
    robot_inputs,
    seed,
)
from rrc.common.files import distinct_outputs, output_file, write_text_atomic

#: ``rrc.suite.gauntlet``'s defaults, here so that parsing imports nothing heavy (a test
#: keeps them equal).
DEFAULT_COUNT, DEFAULT_STARTS = 12, 32


def add_parser(commands: Any) -> None:
    """Register ``rrc gauntlet`` on the ``rrc`` subcommands."""
    gauntlet = commands.add_parser(
        "gauntlet", help="write a suite for an arm: reachable, singular, unreachable and hold "
                         "reaches from its model (run it with rrc suite)",
        description=__doc__.splitlines()[0])
    add_robot_arguments(gauntlet)
    gauntlet.add_argument("--mask", choices=("position", "pose"), help="task of the reaches "
                          "and the singularities searched (default: pose with 6 joints or "
                          "more, else position; planar arms: planar_xy)")
    gauntlet.add_argument("--count", type=integer, default=DEFAULT_COUNT,
                          help=f"number of reaches (default {DEFAULT_COUNT})")
    gauntlet.add_argument("--seed", type=integer, default=0, help="seed of every draw (default 0)")
    gauntlet.add_argument("--starts", type=integer, default=DEFAULT_STARTS, help="starts of the "
                          f"singularity search (default {DEFAULT_STARTS})")
    gauntlet.add_argument("--out", required=True, metavar="FILE.toml",
                          help="the suite file to write (atomically)")
    gauntlet.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run ``rrc gauntlet``; returns the exit code."""
    from rrc.common.errors import InvalidInput
    from rrc.models.names import ROBOT_NAMES
    from rrc.suite.gauntlet import gauntlet_toml, generate_gauntlet

    if not args.out.endswith(".toml"):
        raise InvalidInput("--out", f"must name a .toml file (got {args.out})")
    seed(args.seed)
    out = output_file("--out", args.out)  # before the work: an unwritable path is bad input
    robot = robot_from(args)
    distinct_outputs([("--out", out)], robot_inputs(robot))
    mask = args.mask
    if robot.planar and mask is not None:
        raise InvalidInput("--mask", f"{robot.name} moves in a plane: its task is planar_xy; "
                                     f"leave --mask out")
    began = time.perf_counter()
    gauntlet = generate_gauntlet(robot, mask, args.count, args.seed, args.starts)
    if args.robot in ROBOT_NAMES:
        robot_line, tcp = args.robot, None
    else:
        robot_line = _robot_line(Path(robot.robot_file or robot.source), out.resolve().parent)
        tcp = None if robot.robot_file else robot.tcp_frame
    command = " ".join(["rrc gauntlet", *(shlex.quote(a) for a in _argv(args, robot_line))])
    write_text_atomic(out, gauntlet_toml(gauntlet, robot_line, tcp, command), "--out")
    kinds: dict[str, int] = {}
    for reach in gauntlet.reaches:
        kinds[reach.kind] = kinds.get(reach.kind, 0) + 1
    families = len({s.family for s in gauntlet.singularities})
    count = len(gauntlet.reaches)
    print(f"{out}: {count} reach{'es' if count != 1 else ''} for {robot.name} ({gauntlet.mask}): "
          + ", ".join(f"{count} {kind}" for kind, count in kinds.items())
          + f"; {len(gauntlet.singularities)} singular configurations in {families} "
            f"famil{'y' if families == 1 else 'ies'}; {time.perf_counter() - began:.1f} s")
    if gauntlet.skipped:
        print("  short of candidates, made up with reachable targets: "
              + ", ".join(f"{kind} {count}" for kind, count in gauntlet.skipped.items()))
    if len(gauntlet.reaches) < gauntlet.count:
        from rrc.suite.gauntlet import rejections

        print(f"  {len(gauntlet.reaches)} of the {gauntlet.count} reaches asked for passed the "
              f"checks; candidates rejected: {rejections(gauntlet)}")
    if not gauntlet.home_free:
        print(f"  warning: {robot.name}'s home configuration touches the table, the floor or "
              f"itself (give the robot file a home)")
    if gauntlet.start is not None:
        print("  the reaches start at a configuration near home, not at home: "
              + "[" + ", ".join(f"{x:.3f}" for x in gauntlet.start) + "]")
    print(f"  run it: rrc suite {shlex.quote(str(out))}")
    return 0


def _robot_line(source: Path, folder: Path) -> str:
    """How the suite names its robot file or URDF/MJCF.

    ``example-robot-data:<path>`` for one of its files, else relative to the suite's
    folder (as rrc suite reads it) when they share more than the root, else absolute.
    """
    from rrc.common.errors import ModelError
    from rrc.models import example_robot_data

    try:
        robots = (example_robot_data.share_dir() / example_robot_data.PACKAGE / "robots").resolve()
    except ModelError:
        robots = None
    if robots is not None and source.is_relative_to(robots):
        return "example-robot-data:" + source.relative_to(robots).as_posix()
    if os.path.commonpath([source, folder]) == folder.anchor:
        return source.as_posix()
    return Path(os.path.relpath(source, folder)).as_posix()


def _argv(args: argparse.Namespace, robot_line: str) -> list[str]:
    """The options that made the file, for its header (the robot as the file names it)."""
    words = ["--robot", robot_line]
    if args.tcp is not None:
        words += ["--tcp", args.tcp]
    if args.mask is not None:
        words += ["--mask", args.mask]
    words += ["--count", str(args.count), "--seed", str(args.seed)]
    if args.starts != DEFAULT_STARTS:
        words += ["--starts", str(args.starts)]
    return [*words, "--out", Path(args.out).name]
