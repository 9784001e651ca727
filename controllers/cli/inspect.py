"""``rrc inspect``: a robot as loaded, the Jacobian SVD at a configuration, its singularities."""

from __future__ import annotations

import argparse
import time
from typing import Any

from rrc.cli.arguments import (
    add_robot_arguments,
    floats,
    integer,
    positive,
    robot_from,
    seed,
)
from rrc.common.errors import InvalidInput

#: Most starts ``--singularities`` takes (each is one bounded minimisation).
MAX_STARTS = 10_000
#: ``--starts`` and ``--eps`` when not given.
DEFAULT_STARTS, DEFAULT_EPS = 32, 1e-9


def add_parser(commands: Any) -> None:
    """Register ``rrc inspect`` on the ``rrc`` subcommands."""
    from rrc.law.names import TASK_ROWS

    inspect = commands.add_parser(
        "inspect", help="print a robot as loaded, the Jacobian SVD at a configuration "
                        "(--q), or the singular configurations found (--singularities)")
    add_robot_arguments(inspect)
    what = inspect.add_mutually_exclusive_group()
    what.add_argument("--q", nargs="+", metavar="Q", help="joint positions [rad]: print the "
                      "TCP pose and the Jacobian's SVD there")
    what.add_argument("--singularities", action="store_true", help="search the joint space "
                      "for singular configurations (seeded multi-start minimisation of the "
                      "smallest singular value, clustered) and print each")
    inspect.add_argument("--task", "--mask", dest="task", choices=tuple(TASK_ROWS),
                         help="task rows (default: planar_xy for planar arms, pose otherwise)")
    inspect.add_argument("--starts", type=integer, help="--singularities: seeded "
                         f"starting configurations (default {DEFAULT_STARTS})")
    inspect.add_argument("--seed", type=integer,
                         help="--singularities: seed of the starts (default 0)")
    inspect.add_argument("--eps", help="--q: singular values below this "
                         f"span the null space (a finite number > 0; default {DEFAULT_EPS:g})")
    inspect.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run ``rrc inspect``; returns the exit code."""
    _refuse_unused(args)
    starts = DEFAULT_STARTS if args.starts is None else args.starts
    start_seed = 0 if args.seed is None else seed(args.seed)
    eps = DEFAULT_EPS if args.eps is None else positive("--eps", args.eps)
    robot = robot_from(args)
    mask = args.task or ("planar_xy" if robot.planar else "pose")
    if args.singularities:
        return _singularities(robot, mask, starts, start_seed)
    if args.q is None:
        return _describe(robot, mask)
    return _svd(robot, floats("--q", args.q), mask, eps)


def _refuse_unused(args: argparse.Namespace) -> None:
    """Refuse ``--starts``/``--seed`` without ``--singularities`` and ``--eps`` without ``--q``.

    Raises:
        InvalidInput: One was given where it does nothing, naming it and what it goes with.
    """
    if not args.singularities:
        for option, value in (("--starts", args.starts), ("--seed", args.seed)):
            if value is not None:
                raise InvalidInput(option, "applies to --singularities only: "
                                           "give --singularities too")
    if args.q is None and args.eps is not None:
        raise InvalidInput("--eps", "applies to --q only (the null space at a configuration): "
                                    "give --q too")


def _svd(robot: Any, q: Any, mask: str, eps: float) -> int:
    import numpy as np

    from rrc.law.names import TASK_ROWS
    from rrc.law.params import MAX_JOINT_POSITION
    from rrc.law.svd import condition_number, jacobian_svd, manipulability, null_space_basis
    from rrc.models import Kinematics

    if q.shape != (robot.nq,):
        raise InvalidInput("--q", f"needs {robot.nq} joint positions [rad] for {robot.name} "
                                  f"(got {q.size})")
    if np.abs(q).max() > MAX_JOINT_POSITION:
        raise InvalidInput("--q", f"every entry must be within +-{MAX_JOINT_POSITION:g} rad "
                                  f"(got {q[np.argmax(np.abs(q))]:g})")
    kinematics = Kinematics(robot)
    position, rotation, jacobian_full = kinematics.update(q)
    jacobian = jacobian_full[list(TASK_ROWS[mask])]
    svd = jacobian_svd(jacobian)
    null = null_space_basis(svd, eps)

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
        print(f"null-space basis (columns, sigma < {eps:g}) =\n{null}")
    return 0


def _home_sigma(robot: Any, mask: str) -> float:
    from rrc.models import Kinematics
    from rrc.models.singularities import MASK_ROWS, sigma_values

    rows = MASK_ROWS[mask]
    return float(sigma_values(Kinematics(robot), robot.home, rows)[min(len(rows), robot.nq) - 1])


def _describe(robot: Any, mask: str) -> int:
    """The robot as loaded: source, joints, caps, home, named configurations, sizes."""
    from rrc.models.dimensions import dimensions, plane_clearance, plane_reach, table_box

    def numbers(values: Any) -> str:
        return "[" + ", ".join(f"{x:.4g}" for x in values) + "]"

    print(f"robot {robot.name}: {robot.source}" + (f" (robot file {robot.robot_file})"
                                                    if robot.robot_file else ""))
    print(f"  TCP frame {robot.tcp_frame}; {robot.nq} joints"
          + (", planar (x, y only)" if robot.planar else ""))
    for i, name in enumerate(robot.joint_names):
        unit = "m" if robot.joint_kinds[i] == "prismatic" else "rad"
        print(f"  {i + 1}. {name} ({robot.joint_kinds[i]}): [{robot.lower[i]:.4g}, "
              f"{robot.upper[i]:.4g}] {unit}, caps {robot.velocity_caps[i]:.4g} {unit}/s, "
              f"{robot.acceleration_caps[i]:.4g} {unit}/s^2")
    if robot.locked_joints:
        print("  locked: " + ", ".join(f"{k} = {v:.4g}" for k, v in robot.locked_values.items()))
    for label, q in robot.named_configurations.items():
        print(f"  {label}: {numbers(q)}")
    from rrc.planners.prm import CollisionChecker

    touching = CollisionChecker(robot, clearance=0.0).why_not_free(robot.home)
    print(f"  sigma_min at home ({mask}): {_home_sigma(robot, mask):.4g}"
          + (f"; warning: home {touching} (give the robot file a home)" if touching else ""))
    size = dimensions(robot)
    inner, outer = plane_reach(robot)
    print(f"  reach {size.reach:.3g} m, tool radius {size.tool_radius:.3f} m, base radius "
          f"{size.base_radius:.3f} m; demo target {numbers(robot.demo_target)} m")
    if not robot.planar:
        center, half = table_box(robot)
        print(f"  table centre {numbers(center)}, half sizes {numbers(half)} m")
    print(f"  plane planners: clearance {plane_clearance(robot):.2f} m, ring "
          f"[{inner:.2f}, {outer:.2f}] m")
    return 0


def _singularities(robot: Any, mask: str, starts: int, seed: int) -> int:
    from rrc.models.singularities import find_singularities

    if not 1 <= starts <= MAX_STARTS:
        raise InvalidInput("--starts", f"must be 1 to {MAX_STARTS} (got {starts})")
    began = time.perf_counter()
    found = find_singularities(robot, mask, starts=starts, seed=seed)
    elapsed = time.perf_counter() - began
    hits = sum(s.hits for s in found)
    print(f"robot {robot.name}, TCP frame {robot.tcp_frame}, task rows {mask}: "
          f"sigma_min at home {_home_sigma(robot, mask):.4g}")
    print(f"{starts} starts (seed {seed}), {hits} ended singular (sigma_min < 1e-6): "
          f"{len(found)} distinct configurations in "
          f"{len({s.family for s in found})} families, {elapsed:.1f} s")
    family = None
    for singularity in found:
        if singularity.family != family:
            family = singularity.family
            members = [s for s in found if s.family == family]
            joints = sorted({j for s in members for j in s.joints},
                            key=robot.joint_names.index)
            hits = sum(s.hits for s in members)
            print(f"family {family}: {len(members)} configuration{'s' * (len(members) != 1)}, "
                  f"{hits} hit{'s' * (hits != 1)}; joints {', '.join(joints)}")
        print(f"  {singularity.describe().split(': ', 1)[1]}")  # less its "family N: "
    return 0
