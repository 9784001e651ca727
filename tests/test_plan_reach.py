"""Reaches around obstacles: planned, followed by the guarded controller, zero arm contacts.

Each task's straight-line reach (no planner) runs into the obstacles: that is what
makes the planned reach's zero contacts meaningful.
"""

from __future__ import annotations

import functools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrc.cli import main
from rrc.common.errors import InvalidInput
from rrc.control.factory import make_controller
from rrc.law.task import Target
from rrc.loop import planned_reach as execution
from rrc.loop.closed_loop import ReachSettings, run_reach
from rrc.loop.metrics import summarize
from rrc.loop.planned_reach import (
    WAYPOINT_TOLERANCE,
    plan_fields,
    plan_reach,
    resample_path,
    run_plan,
    run_planned_reach,
)
from rrc.models import load_robot
from rrc.planners.path import NoPathReason
from rrc.scenes.obstacles import load_obstacle_file
from rrc.scenes.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
OBSTACLES = ROOT / "scenes" / "obstacles"
SETTINGS = ReachSettings(duration=10.0)

TASKS = [
    ("planar2_post", "visibility"),
    ("planar2_post", "vcd"),
    ("panda_table_wall", "visibility"),
    ("panda_table_wall", "vcd"),
    ("panda_table_wall", "prm"),
    ("panda_wall", "prm"),
    ("ur5_wall", "prm"),
    ("planar2_post", "prm"),
]


@functools.cache
def _task(scene: str):
    loaded = load_obstacle_file(OBSTACLES / f"{scene}.toml")
    robot = load_robot(loaded.task.robot)
    start = loaded.task.start
    start = robot.named_configurations[start] if isinstance(start, str) else np.array(start)
    return robot, start, Target(np.array(loaded.task.target)), loaded.obstacles


@functools.cache
def _straight(scene: str):
    robot, start, target, obstacles = _task(scene)
    # Without the collision dampers, which would keep it off the obstacle.
    return run_planned_reach(robot, target, start, obstacles, None,
                             overrides={"collision": False},
                             settings=ReachSettings(duration=3.0))


@pytest.mark.parametrize("scene,planner", TASKS, ids=[f"{s}-{p}" for s, p in TASKS])
def test_reach_around_obstacles_without_touching_them(scene, planner):
    robot, start, target, obstacles = _task(scene)
    assert planner in load_obstacle_file(OBSTACLES / f"{scene}.toml").task.planners

    straight = _straight(scene)
    assert straight.arm_obstacle_contacts > 0 and not straight.reached

    planned = run_planned_reach(robot, target, start, obstacles, planner, settings=SETTINGS)
    summary = summarize(planned.run)
    assert planned.plan.success, planned.plan.reason
    assert planned.reached and summary["end_reason"] == "reached"
    assert summary["final_position_error_m"] <= 1e-3
    assert planned.arm_obstacle_contacts == 0 and planned.arm_obstacle_pairs == ()
    assert planned.arm_other_contacts == 0  # no table, floor or self contact either
    assert summary["peak_commanded_speed_ratio"] <= 1.0
    assert summary["peak_accel_ratio"] <= 1.0 + 1e-9  # across the waypoint switches too
    assert planned.segments_reached == len(planned.plan.waypoints)
    assert planned.plan.path_length >= planned.plan.straight_line_distance - 1e-9
    # The joined trace is continuous in time and ends at the target.
    assert np.allclose(np.diff(planned.run.trace.t), planned.run.dt)
    assert np.allclose(summary["target_position_m"], target.position)


def test_plane_path_keeps_the_inflated_clearance():
    robot, start, target, obstacles = _task("panda_table_wall")
    plan = plan_reach(robot, target, start, obstacles, "visibility")
    footprint = obstacles[0].footprint()
    from shapely.geometry import LineString

    line = LineString(plan.tcp_path[:, :2])
    assert line.distance(footprint) >= plan.clearance - 1e-9
    # Run: the TCP stays within the intermediate tolerance of the planned polyline
    # (plus a little overshoot at the corners).
    planned = run_planned_reach(robot, target, start, obstacles, "visibility", settings=SETTINGS)
    from shapely.geometry import Point

    deviation = max(line.distance(Point(p[:2])) for p in planned.run.trace.tcp_position)
    assert deviation < WAYPOINT_TOLERANCE + 0.02


def test_prm_waypoints_are_the_planned_configurations():
    robot, start, target, obstacles = _task("ur5_wall")
    plan = plan_reach(robot, target, start, obstacles, "prm")
    dense = resample_path(plan.roadmap.waypoints, 0.1)
    postures = np.array([w.posture for w in plan.waypoints[:-1]])
    assert np.allclose(postures, dense[1:-1])
    assert np.allclose(plan.waypoints[-1].posture, plan.goal_configuration)
    assert all(w.target.rotation is not None for w in plan.waypoints[:-1])  # pose waypoints
    assert plan.waypoints[-1].target.rotation is None  # the user's position target


def _deviation(q: np.ndarray, path: np.ndarray) -> float:
    """Largest distance [rad] from an executed configuration to the polyline ``path``."""
    a, d = path[:-1], np.diff(path, axis=0)  # segments (s, n)
    offsets = q[:, None, :] - a[None]  # (steps, s, n)
    t = np.clip(np.einsum("ksn,sn->ks", offsets, d) / np.maximum((d * d).sum(1), 1e-18), 0, 1)
    gaps = np.linalg.norm(offsets - t[..., None] * d[None], axis=2)
    return float(gaps.min(axis=1).max())


@pytest.mark.parametrize("scene", ["panda_wall", "ur5_wall"])
def test_waypoint_tracking_gain_shortens_prm_reaches_and_tracks_closer(scene, monkeypatch):
    robot, start, target, obstacles = _task(scene)
    plan = plan_reach(robot, target, start, obstacles, "prm")
    path = np.vstack([start] + [w.posture for w in plan.waypoints])
    tracked = run_plan(plan, robot, start, obstacles, settings=SETTINGS)
    monkeypatch.setattr(execution, "WAYPOINT_GAIN_FACTOR", 1.0)
    plain = run_plan(plan, robot, start, obstacles, settings=SETTINGS)
    assert tracked.run.reached and plain.run.reached
    assert tracked.arm_obstacle_contacts == plain.arm_obstacle_contacts == 0
    assert tracked.run.time_to_reach_s < 0.6 * plain.run.time_to_reach_s
    assert _deviation(tracked.run.trace.q, path) <= _deviation(plain.run.trace.q, path)
    peak = np.abs(tracked.run.trace.qdot / tracked.run.velocity_caps).max()
    assert peak <= 1.0  # the guards bound the faster tracking as ever


def test_same_seed_same_plan():
    robot, start, target, obstacles = _task("panda_wall")
    first = plan_reach(robot, target, start, obstacles, "prm")
    again = plan_reach(robot, target, start, obstacles, "prm")
    assert np.array_equal(first.tcp_path, again.tcp_path)


def test_no_path_is_named_and_runs_nothing():
    robot, start, target, obstacles = _task("ur5_wall")
    planned = run_planned_reach(robot, target, start, obstacles, "visibility")
    assert planned.run is None and not planned.reached
    # The UR5's derived plane clearance (0.19 m: its wrist_1 link sits 0.155 m from the tool
    # axis) puts the home TCP, 0.17 m from the wall, inside the inflated footprint.
    assert planned.plan.reason == NoPathReason.START_IN_COLLISION
    robot, start, _, obstacles = _task("panda_wall")
    inside = Target(np.array([0.45, 0.17, 0.3]))  # the wall's centre
    for planner in ("visibility", "vcd", "prm"):
        plan = plan_reach(robot, inside, start, obstacles, planner)
        assert plan.reason == NoPathReason.GOAL_IN_COLLISION, planner


def test_unreachable_target_is_named():
    robot = load_robot("planar2")
    plan = plan_reach(robot, Target(np.array([3.0, 0.0, 0.0])), None, (), "prm")
    assert not plan.success and plan.reason.startswith("goal unreachable")


def test_unknown_planner_lists_the_names():
    with pytest.raises(InvalidInput, match="visibility, vcd, prm"):
        plan_reach(load_robot("planar2"), Target(np.array([1.0, 1.0, 0.0])), None, (), "rrt")


def test_run_reach_continues_without_reset():
    robot = load_robot("planar2")
    simulation = Simulation(robot)
    controller = make_controller("guarded", robot, "planar_xy")
    first = run_reach(controller, Target(np.array([1.2, 0.9, 0.0])),
                      settings=ReachSettings(duration=0.2), simulation=simulation)
    q, command = simulation.q, simulation.velocity_command
    assert np.any(command != 0)  # stopped at the timeout while moving
    second = run_reach(controller, Target(np.array([1.2, 0.9, 0.0])), simulation=simulation,
                       reset=False)
    assert np.array_equal(second.start, q) and np.array_equal(second.trace.q[0], q)
    # The acceleration cap holds across the seam: the first command continues the last one.
    step = np.abs(second.trace.qdot[0] - first.trace.qdot[-1])
    assert np.all(step <= robot.acceleration_caps * controller.params.dt + 1e-12)
    with pytest.raises(InvalidInput, match="start"):
        run_reach(controller, Target(np.array([1.2, 0.9, 0.0])), robot.home,
                  simulation=simulation, reset=False)
    with pytest.raises(InvalidInput, match="reset"):
        run_reach(controller, Target(np.array([1.2, 0.9, 0.0])), reset=False)


def test_cli_plan_writes_the_plan_fields(tmp_path, capsys):
    out = tmp_path / "reach.json"
    code = main(["reach", "--robot", "ur5", "--target", "0.35", "0.5", "0.2", "--plan", "prm",
                 "--obstacles", str(OBSTACLES / "ur5_wall.toml"), "--duration", "10",
                 "--json", str(out)])
    assert code == 0
    result = json.loads(out.read_text())
    assert result["success"] and result["planner"] == "prm"
    assert result["arm_obstacle_contacts"] == 0
    assert result["planning_time_s"] > 0 and result["path_length_m"] > 0
    assert len(result["waypoints"]) == result["segments_reached"]
    assert "plan prm" in capsys.readouterr().out


def test_cli_no_path_exits_1_with_the_reason(tmp_path, capsys):
    out = tmp_path / "reach.json"
    code = main(["reach", "--robot", "ur5", "--target", "0.35", "0.5", "0.2", "--plan", "vcd",
                 "--obstacles", str(OBSTACLES / "ur5_wall.toml"), "--json", str(out)])
    assert code == 1
    result = json.loads(out.read_text())
    assert not result["success"] and result["end_reason"] == "no_path"
    assert result["plan_reason"] == "start in collision"  # see test_no_path_is_named...
    assert "no path" in capsys.readouterr().out


def test_cli_obstacles_without_plan_counts_the_contacts(tmp_path):
    # dls has no collision dampers: straight into the post.
    out = tmp_path / "reach.json"
    code = main(["reach", "--robot", "planar2", "--target", "1.75", "0.5", "--start",
                 "-0.7058", "0.855", "--obstacles", str(OBSTACLES / "planar2_post.toml"),
                 "--controller", "dls", "--duration", "2", "--quiet", "--json", str(out)])
    result = json.loads(out.read_text())
    assert code == 1 and result["planner"] == "none" and result["arm_obstacle_contacts"] > 0


@pytest.mark.parametrize("scene", ["planar2_post", "panda_table_wall", "ur5_wall"])
def test_the_collision_dampers_keep_a_straight_reach_off_the_obstacles(scene):
    # The same straight reaches that touch the obstacles without the dampers (above).
    robot, start, target, obstacles = _task(scene)
    assert _straight(scene).arm_obstacle_contacts > 0
    guarded = run_planned_reach(robot, target, start, obstacles, None,
                                settings=ReachSettings(duration=3.0))
    assert guarded.arm_obstacle_contacts == 0 and guarded.arm_other_contacts == 0
    summary = summarize(guarded.run)
    assert summary["peak_commanded_speed_ratio"] <= 1.0
    assert summary["peak_accel_ratio"] <= 1.0 + 1e-9
    assert summary["guard_steps"]["collision"] > 0


def test_plan_fields_are_json(tmp_path):
    robot, start, target, obstacles = _task("planar2_post")
    planned = run_planned_reach(robot, target, start, obstacles, "vcd", settings=SETTINGS)
    fields = plan_fields(planned)
    json.dumps({**summarize(planned.run), **fields}, allow_nan=False)
    assert fields["waypoints"][-1] == target.position.tolist()


def test_bench_planners_script_runs_tiny():
    process = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "bench_planners.py"),
         str(OBSTACLES / "planar2_post.toml"), "--repeats", "1", "--samples", "50",
         "--planners", "visibility", "prm"],
        capture_output=True, text=True, timeout=120, check=False, cwd=ROOT)
    assert process.returncode == 0, process.stderr
    rows = [line for line in process.stdout.splitlines() if line.startswith("| planar2_post")]
    assert len(rows) == 2 and all("| yes | 0 |" in row for row in rows)


@pytest.mark.parametrize("planner", ["prm", "visibility", "vcd"])
def test_rerun_recording_holds_the_run_and_the_plan(tmp_path, planner):
    import rerun as rr
    from rerun.chunk import RrdReader

    from rrc.recording import blueprint as paths
    from rrc.recording import plan_recording

    out = tmp_path / "plan.rrd"
    previous = rr.strict_mode()
    rr.set_strict_mode(True)  # bad input to rerun raises instead of warning
    try:
        code = main(["reach", "--robot", "planar2", "--target", "1.75", "0.5", "--start",
                     "-0.7058", "0.855", "--plan", planner, "--obstacles",
                     str(OBSTACLES / "planar2_post.toml"), "--duration", "10", "--quiet",
                     "--rerun", str(out)])
    finally:
        rr.set_strict_mode(previous)
    assert code == 0
    chunks = list(RrdReader(out).stream())
    static = {chunk.entity_path for chunk in chunks if chunk.is_static}
    temporal = {chunk.entity_path for chunk in chunks if not chunk.is_static}
    assert {plan_recording.OBSTACLES, plan_recording.TCP_PATH, plan_recording.WAYPOINTS,
            plan_recording.ROADMAP_NODES, plan_recording.ROADMAP_EDGES} <= static
    assert (plan_recording.ROADMAP_CELLS in static) == (planner == "vcd")  # VCD's 2-cells
    assert {paths.QDOT, paths.JOINTS} <= temporal


def test_rerun_recording_of_a_failed_plan_still_has_the_obstacles(tmp_path):
    from rerun.chunk import RrdReader

    from rrc.recording import plan_recording

    out = tmp_path / "none.rrd"
    code = main(["reach", "--robot", "ur5", "--target", "0.35", "0.5", "0.2", "--plan", "vcd",
                 "--obstacles", str(OBSTACLES / "ur5_wall.toml"), "--quiet", "--rerun",
                 str(out)])
    assert code == 1
    static = {chunk.entity_path for chunk in RrdReader(out).stream() if chunk.is_static}
    assert plan_recording.OBSTACLES in static and plan_recording.TCP_PATH not in static
