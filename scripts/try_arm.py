"""Try an arm given by nothing but a URDF/MJCF path (or robot file) and a TCP frame name.

Loads it (timed), compares Pinocchio's FK and TCP Jacobian with MuJoCo's at seeded
configurations, reaches its derived demo target in the closed loop (guarded
controller, position and pose), and searches its singularities.

    python scripts/try_arm.py example-robot-data:kinova_description/robots/kinova.urdf \
        j2s6s200_end_effector
"""

from __future__ import annotations

import time

import numpy as np

from rrc.cli.arguments import Parser, positive_integer, positive_number
from rrc.control.factory import make_controller
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachSettings, run_reach
from rrc.models import Kinematics, example_robot_data, load_robot
from rrc.models.dimensions import dimensions, plane_clearance, plane_reach, table_box
from rrc.models.robot_file import EXAMPLE_ROBOT_DATA
from rrc.models.singularities import find_singularities
from rrc.scenes import Simulation


def main() -> None:
    parser = Parser(description=__doc__)
    parser.add_argument("source")
    parser.add_argument("tcp", nargs="?")
    parser.add_argument("--starts", type=positive_integer, default=24)
    parser.add_argument("--duration", type=positive_number, default=4.0)
    args = parser.parse_args()
    source = args.source
    if source.startswith(EXAMPLE_ROBOT_DATA):
        source = str(example_robot_data.robot_file(source.removeprefix(EXAMPLE_ROBOT_DATA)))
    began = time.perf_counter()
    robot = load_robot(source, args.tcp)
    loaded = time.perf_counter() - began
    print(f"{robot.name}: loaded in {loaded:.2f} s; joints {', '.join(robot.joint_names)} "
          f"({', '.join(robot.joint_kinds)}); locked {len(robot.locked_values)}: "
          f"{', '.join(robot.locked_values)}")
    print(f"  caps v {np.round(robot.velocity_caps, 3)}, a {np.round(robot.acceleration_caps, 2)}")
    home_sigma = np.linalg.svd(Kinematics(robot).tcp_jacobian(robot.home)[
        [0, 1] if robot.planar else slice(None)], compute_uv=False)[-1]
    print(f"  home {np.round(robot.home, 3)} (sigma_min {home_sigma:.3g}); demo target "
          f"{robot.demo_target}")
    size = dimensions(robot)
    print(f"  reach {size.reach:.2f} m, tool radius {size.tool_radius:.3f}, base radius "
          f"{size.base_radius:.3f}; table {table_box(robot)}; plane clearance "
          f"{plane_clearance(robot)}, ring {plane_reach(robot)}")

    kinematics = Kinematics(robot)
    simulation = Simulation(robot)
    worst_position = worst_jacobian = 0.0
    for q in np.random.default_rng(7).uniform(robot.lower, robot.upper, (50, robot.nq)):
        simulation.reset(q)
        position, rotation, jacobian = kinematics.update(q)
        worst_position = max(worst_position, float(np.abs(simulation.tcp_pose()[0]
                                                          - position).max()))
        worst_jacobian = max(worst_jacobian, float(np.abs(simulation.tcp_jacobian()
                                                          - jacobian).max()))
    print(f"  Pinocchio vs MuJoCo at 50 configurations: TCP {worst_position:.1e} m, "
          f"Jacobian {worst_jacobian:.1e}")
    simulation.reset(robot.home)
    print(f"  contacts at home: {simulation.arm_contacts()}")

    settings = ReachSettings(duration=args.duration)
    mask = "planar_xy" if robot.planar else "position"
    targets = [(mask, Target(robot.demo_target))]
    if not robot.planar:
        _, rotation = kinematics.tcp_pose(robot.home)
        targets.append(("pose", Target(robot.demo_target, rotation)))
    for label, target in targets:
        controller = make_controller("guarded", robot, label)
        began = time.perf_counter()
        run = run_reach(controller, target, settings=settings)
        error = float(run.trace.position_error[-1])
        turn = float(run.trace.orientation_error[-1])
        peak = float(np.max(np.abs(run.trace.qdot) / robot.velocity_caps))
        print(f"  reach {label}: {run.end_reason}, {run.steps} steps "
              f"({time.perf_counter() - began:.1f} s wall), final error {error:.2e} m "
              f"{turn:.2e} rad, "
              f"peak |qdot|/cap {peak:.3f}, finite {bool(np.all(np.isfinite(run.trace.qdot)))}")

    began = time.perf_counter()
    mask = "planar_xy" if robot.planar else "pose"
    found = find_singularities(robot, mask, starts=args.starts, seed=0)
    families = sorted({s.family for s in found})
    print(f"  singularities ({mask}, {args.starts} starts, {time.perf_counter() - began:.1f} s): "
          f"{len(found)} configurations in {len(families)} families")
    for family in families:
        members = [s for s in found if s.family == family]
        best = min(members, key=lambda s: s.sigma_min)
        joints = sorted({j for s in members for j in s.joints},
                        key=robot.joint_names.index)
        print(f"    family {family}: {len(members)} configurations, "
              f"{sum(s.hits for s in members)} hits, joints {', '.join(joints)}; "
              f"best: {best.describe()}")


if __name__ == "__main__":
    main()
