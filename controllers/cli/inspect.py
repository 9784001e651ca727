"""``rrc inspect``: the SVD of the TCP Jacobian at a configuration."""

from __future__ import annotations

import argparse
from typing import Any

from rrc.cli.arguments import floats
from rrc.common.errors import InvalidInput


def add_parser(commands: Any) -> None:
    """Register ``rrc inspect`` on the ``rrc`` subcommands."""
    from rrc.law.names import TASK_ROWS
    from rrc.models import ROBOT_NAMES

    inspect = commands.add_parser("inspect", help="print the Jacobian SVD at a configuration")
    inspect.add_argument("--robot", required=True, help=f"one of {', '.join(ROBOT_NAMES)}")
    inspect.add_argument("--q", nargs="+", required=True, metavar="Q",
                         help="joint positions [rad]")
    inspect.add_argument("--task", choices=tuple(TASK_ROWS), help="task rows (default: "
                         "planar_xy for planar arms, pose otherwise)")
    inspect.add_argument("--eps", type=float, default=1e-9,
                         help="singular values below this span the null space")
    inspect.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run ``rrc inspect``; returns the exit code."""
    from rrc.law.names import TASK_ROWS
    from rrc.law.svd import condition_number, jacobian_svd, manipulability, null_space_basis
    from rrc.models import Kinematics, load_robot

    robot = load_robot(args.robot)
    q = floats("--q", args.q)
    if q.shape != (robot.nq,):
        raise InvalidInput("--q", f"needs {robot.nq} joint positions [rad] for {robot.name} "
                                  f"(got {q.size})")
    mask = args.task or ("planar_xy" if robot.planar else "pose")
    kinematics = Kinematics(robot)
    position, rotation, jacobian_full = kinematics.update(q)
    jacobian = jacobian_full[list(TASK_ROWS[mask])]
    svd = jacobian_svd(jacobian)
    null = null_space_basis(svd, args.eps)
    import numpy as np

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
