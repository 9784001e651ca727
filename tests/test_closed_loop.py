"""The closed loop in MuJoCo: reaches, the closest point, bounds in command and plant."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rrc.control.factory import make_controller
from rrc.law.guards import GUARD_NAMES
from rrc.law.task import Target
from rrc.loop.closed_loop import ReachSettings, run_reach
from rrc.loop.metrics import summarize
from rrc.models import load_robot
from tests.failing_controller import FailAt, HugeCommandAt

MEASURED_TOLERANCE = 0.05  # MuJoCo's qvel may exceed the commanded cap by 5% (servo lag)


@pytest.mark.parametrize("robot_name", ["planar2", "panda", "ur5"])
def test_demo_reach_succeeds_within_bounds(robot_name):
    robot = load_robot(robot_name)
    mask = "planar_xy" if robot.planar else "position"
    run = run_reach(make_controller("guarded", robot, mask), Target(robot.demo_target))
    summary = summarize(run)
    assert summary["success"] and summary["end_reason"] == "reached"
    assert summary["final_position_error_m"] <= 1e-3
    assert summary["peak_commanded_speed_ratio"] <= 1.0
    assert summary["peak_measured_speed_ratio"] <= 1.0 + MEASURED_TOLERANCE
    assert summary["peak_accel_ratio"] <= 1.0 + 1e-9
    assert summary["max_null_leak"] < 1e-9


@pytest.mark.parametrize("robot_name,start,rpy", [
    ("ur5", "wrist_singular", (np.pi, 0.0, 0.0)),
    ("ur5", "elbow_stretched", (np.pi, 0.0, 0.0)),
    ("ur5", "shoulder_singular", (np.pi, 0.0, 0.0)),
    ("panda", "stretched_elbow", (np.pi, 0.0, 0.0)),
    ("planar2", "stretched", None),
])
def test_reach_from_exact_singularity(robot_name, start, rpy):
    robot = load_robot(robot_name)
    target = Target.from_rpy(robot.demo_target, None if rpy is None else np.array(rpy))
    mask = "planar_xy" if robot.planar else ("pose" if rpy is not None else "position")
    run = run_reach(make_controller("guarded", robot, mask), target,
                    robot.named_configurations[start])
    summary = summarize(run)
    assert summary["min_sigma"] < 1e-9  # it did start singular
    assert summary["success"]
    assert summary["peak_commanded_speed_ratio"] <= 1.0
    assert summary["peak_measured_speed_ratio"] <= 1.0 + MEASURED_TOLERANCE
    assert summary["halted_steps"] == 0  # never trapped


def test_unreachable_target_converges_to_closest_point_without_oscillating():
    robot = load_robot("planar2")
    target = Target([3.0, 0.5, 0.0])
    run = run_reach(make_controller("guarded", robot, "planar_xy"), target,
                    settings=ReachSettings(duration=10.0))
    closest = 2.0 * target.position / np.linalg.norm(target.position)
    gap = np.linalg.norm(run.trace.tcp_position - closest, axis=1)
    assert not run.reached and run.end_reason == "stalled"
    assert gap[-1] < 1e-4
    assert summarize(run)["final_position_error_m"] == pytest.approx(
        np.linalg.norm(target.position) - 2.0, abs=1e-4)
    # No oscillation: once close, the distance to the target never grows back.
    error = run.trace.position_error
    settled = np.argmax(gap < 1e-2)
    assert np.all(np.diff(error[settled:]) <= 1e-6)
    assert summarize(run)["peak_commanded_speed_ratio"] <= 1.0


def _z1_closest(name):
    """Run z1's committed closest-point reach ``name``: the robot, controller, run and the
    last 0.5 s of commands over the caps."""
    from pathlib import Path

    from rrc.suite.runner import _target
    from rrc.suite.task_file import load_suite

    suite = load_suite(Path(__file__).resolve().parents[1] / "scenes" / "suites"
                       / "gauntlet_z1.toml")
    robot = suite.load_robot()
    (reach,) = [r for r in suite.reaches if r.name == name]
    start = np.array(reach.start)
    controller = make_controller("guarded", robot, reach.mask)
    run = run_reach(controller, _target(robot, reach, start), start, reach.settings)
    tail = run.trace.qdot[-round(0.5 / run.dt):] / controller.limits.velocity
    return robot, controller, run, tail


def _at_rest(tail):
    """Below 1 % of every cap, and no joint reversing while it moves (above 0.1 %)."""
    moving = np.abs(tail) > 1e-3
    reversing = (np.sign(tail[1:]) * np.sign(tail[:-1]) < 0) & moving[1:] & moving[:-1]
    return np.abs(tail).max() < 0.01 and not reversing.any()


def test_at_its_closest_point_with_a_joint_on_its_limit_the_arm_comes_to_rest():
    """z1's committed outside-1: the closest point has joint 3 on its lower limit. When
    the brake let a joint step onto its limit, the lagging servo pressed into MuJoCo's
    soft limit and sprang back, and the commands cycled at 1.5 % of the caps (3 Hz) to
    the timeout. Now: in the last 0.5 s every joint below 1 % of its cap, none reversing
    while it moves (above 0.1 % of its cap), and the run ends stalled at joint 3's limit
    (the descent measure counts the thin direction only as far as the singularity guard
    lets it move; counting its demand, it found 1.1 mm/s, over the stall rule's 1 mm/s,
    and the run timed out at rest)."""
    robot, _, run, tail = _z1_closest("outside-1")
    assert run.end_reason == "stalled"
    assert run.stall_reason == "joint limit 3 (joint3)"
    assert _at_rest(tail)
    assert np.min(run.trace.q[-1] - robot.lower) < 1e-3  # joint 3 on its limit indeed


def test_at_a_closest_point_on_a_wrist_singularity_the_posture_comes_to_rest():
    """z1's committed outside-2: the closest point has joint 5 at 0 (a wrist singularity,
    sigma_min 0.0056 = 0.11 sigma_guard) and joint 2 on its limit. There the null space turns
    with every step and the posture's motion through it moved the task at second order: with
    the secondary bound shrinking as 4 t^2 it rode that bound (3.5 % of the caps), joint 5
    reversing every ~60 ms, to the timeout. With t (4 t)^3: below 1 % of every cap in the
    last 0.5 s, no joint reversing while it moves."""
    _, controller, run, tail = _z1_closest("outside-2")
    assert abs(run.trace.q[-1][4]) < 1e-2  # joint 5 at the wrist singularity indeed
    assert run.trace.sigma[-1].min() < 0.25 * controller.params.sigma_guard
    assert _at_rest(tail)


def test_pinv_through_singularity_spikes_guarded_does_not():
    robot = load_robot("planar2")
    target = Target([1.0, 1.0, 0.0])
    start = robot.named_configurations["stretched"]
    pinv = summarize(run_reach(make_controller("pinv", robot, "planar_xy"), target, start))
    guarded = summarize(run_reach(make_controller("guarded", robot, "planar_xy"), target, start))
    assert pinv["peak_commanded_speed_ratio"] > 10.0
    assert guarded["peak_commanded_speed_ratio"] <= 1.0
    assert guarded["guard_engaged_steps"] > 0


def test_same_reach_twice_gives_the_same_numbers():
    robot = load_robot("panda")
    controller = make_controller("guarded", robot, "pose")
    target = Target.from_rpy(robot.demo_target, np.array([np.pi, 0.0, 0.3]))
    first = run_reach(controller, target)
    second = run_reach(controller, target)
    for a, b in zip(first.trace, second.trace, strict=True):
        assert np.array_equal(a, b)
    one, two = summarize(first), summarize(second)
    one.pop("wall_time_s"), two.pop("wall_time_s")
    assert one == two


@pytest.mark.parametrize("controller_name", ["guarded", "servo"])
def test_trace_columns_are_the_solutions_fields_step_by_step(controller_name):
    # The loop keeps packed rows (guarded: the kernel's; a peer: pack(solve())) and cuts
    # the trace's columns out afterwards; solving again at the recorded states must give
    # the same fields, exactly.
    robot = load_robot("ur5")
    controller = make_controller(controller_name, robot, "pose")
    target = Target.from_rpy(robot.demo_target, np.array([np.pi, 0.0, 0.3]))
    run = run_reach(controller, target, robot.named_configurations["wrist_singular"])
    assert run.params is controller.params
    trace = run.trace
    previous = np.vstack([np.zeros(robot.nq), trace.qdot[:-1]])
    for i in range(0, run.steps, 7):
        solution = controller.solve(trace.q[i], target, previous[i])
        assert np.array_equal(solution.qdot, trace.qdot[i])
        assert np.array_equal(solution.qdot_demanded, trace.qdot_demanded[i])
        assert np.array_equal(solution.qdot_null, trace.qdot_null[i])
        assert np.array_equal(solution.sigma, trace.sigma[i])
        assert np.array_equal(solution.tcp_position, trace.tcp_position[i])
        assert solution.scales == tuple(trace.scales[i])
        assert (solution.leak, solution.damping, solution.manipulability, solution.condition,
                solution.position_error, solution.orientation_error) == (
            trace.leak[i], trace.damping[i], trace.manipulability[i], trace.condition[i],
            trace.position_error[i], trace.orientation_error[i])
        binding = trace.binding[i]
        assert solution.binding == ("none" if binding < 0 else GUARD_NAMES[binding])


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), robot_name=st.sampled_from(["panda", "ur5"]),
       pose=st.booleans())
def test_guarded_loop_never_exceeds_caps_from_random_starts(seed, robot_name, pose):
    robot = load_robot(robot_name)
    rng = np.random.default_rng(seed)
    start = rng.uniform(np.maximum(robot.lower, -np.pi), np.minimum(robot.upper, np.pi))
    target = Target.from_rpy(rng.uniform([-0.8, -0.8, 0.0], [0.8, 0.8, 1.0]),
                             rng.uniform(-np.pi, np.pi, 3) if pose else None)
    controller = make_controller("guarded", robot, "pose" if pose else "position")
    run = run_reach(controller, target, start, ReachSettings(duration=0.6))
    ratios = np.abs(run.trace.qdot) / run.velocity_caps
    assert np.all(np.isfinite(run.trace.qdot))
    assert ratios.max() <= 1.0


def test_target_behind_a_joint_limit_brakes_at_the_limit():
    # (0.1, 0.05) needs the elbow folded past its 2.9 rad limit: the arm must stop there.
    robot = load_robot("planar2")
    run = run_reach(make_controller("guarded", robot, "planar_xy"), Target([0.1, 0.05, 0.0]),
                    settings=ReachSettings(duration=6.0))
    summary = summarize(run)
    assert not run.reached and run.end_reason == "stalled"
    assert summary["guard_steps"]["position_limit"] > 0
    assert np.max(run.trace.q[:, 1]) <= robot.upper[1] + 1e-4  # MuJoCo's servo lag only
    assert summary["peak_commanded_speed_ratio"] <= 1.0
    assert summary["peak_accel_ratio"] <= 1.0 + 1e-9


def test_braking_from_where_the_servo_is_heading_keeps_the_measured_speed_within_the_cap():
    # Seed 31337's ur5-max_reach-019: joint 1 brakes toward its -2 pi limit. Braked from the
    # measured q, the servo's reference (clamped to the joint range, scenes/arm.py) reaches the
    # limit 0.02 s x speed early; the clamp throws wrist 2 to 1.057 x its cap for a step. With
    # the servos' lag (kv / kp = 0.02 s) as tracking_lag the brake counts from where the
    # servo is heading, and every measured speed stays within 1.05 x its cap.
    robot = load_robot("ur5")
    start = np.array([-4.661836996672018, -1.2374395719396176, -1.493029501691421,
                      -0.5162504485591786, 2.213222912611365, 4.645524496343261])
    target = Target([-0.20504113845575603, 0.38951916011821647, 0.898822004181059])
    peak = {}
    for lag in (0.0, 0.02):
        run = run_reach(make_controller("guarded", robot, "position", tracking_lag=lag), target,
                        start, ReachSettings(duration=2.0))
        peak[lag] = summarize(run)["peak_measured_speed_ratio"]
        assert summarize(run)["peak_commanded_speed_ratio"] <= 1.0
    assert peak[0.0] > 1.05 > peak[0.02]


def _planar2_failing_at(step: int, error: type[BaseException]) -> FailAt:
    return FailAt(make_controller("guarded", load_robot("planar2"), "planar_xy"), step, error)


def test_an_exception_in_the_loop_carries_the_steps_run():
    controller = _planar2_failing_at(40, RuntimeError)
    with pytest.raises(RuntimeError, match="at step 40") as caught:
        run_reach(controller, Target([1.2, 0.9, 0.0]))
    run = caught.value.reach_run
    assert run.end_reason == "failed" and not run.reached and run.steps == 40
    assert np.all(np.isfinite(run.trace.qdot)) and np.abs(run.trace.qdot).max() > 0


def test_a_run_stopped_before_its_first_step_has_one_neutral_row():
    robot = load_robot("planar2")
    run = run_reach(_planar2_failing_at(0, KeyboardInterrupt), Target([1.2, 0.9, 0.0]))
    assert run.end_reason == "interrupted" and run.steps == 1
    assert np.array_equal(run.trace.q[0], robot.home)
    assert np.all(run.trace.qdot == 0) and np.all(run.trace.scales == 1)
    assert run.trace.binding[0] == -1


def test_a_mujoco_warning_in_the_run_is_reported_and_fails_the_gate(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to ./MUJOCO_LOG.TXT
    from rrc.suite.gate import Bounds, check_bounds
    from rrc.suite.task_file import ReachSpec

    robot = load_robot("planar2")
    law = make_controller("guarded", robot, "planar_xy")
    target = Target([1.2, 0.8, 0.0])
    settings = ReachSettings(duration=0.2)
    clean = run_reach(law, target, settings=settings)
    assert clean.mujoco_warnings == () and summarize(clean)["mujoco_warnings"] == []
    # MuJoCo zeroes a control beyond 1e10 and warns (mjWARN_BADCTRL); the run must say so.
    run = run_reach(HugeCommandAt(law, 5), target, settings=settings)
    assert run.mujoco_warnings == ("mjWARN_BADCTRL",)
    assert summarize(run)["mujoco_warnings"] == ["mjWARN_BADCTRL"]
    spec = ReachSpec(name="huge", note="", expect="reach", mask="planar_xy",
                     target=(1.2, 0.8, 0.0), rpy=None, start=tuple(robot.home),
                     start_label="home", settings=settings)
    violations = check_bounds(run, spec, robot, Bounds())
    simulation = [v for v in violations if v.bound == "simulation"]
    assert len(simulation) == 1 and "mjWARN_BADCTRL" in simulation[0].message
    assert not [v for v in check_bounds(clean, spec, robot, Bounds()) if v.bound == "simulation"]


def test_a_simulation_of_another_robot_or_rate_is_refused():
    from rrc.common.errors import InvalidInput
    from rrc.scenes.simulation import Simulation

    law = make_controller("guarded", load_robot("panda"), "position")
    target = Target([0.4, 0.2, 0.4])
    with pytest.raises(InvalidInput, match="simulation: simulates ur5; the controller drives "
                                           "panda"):
        run_reach(law, target, simulation=Simulation(load_robot("ur5")))
    # 4 ms a control step under a 2 ms law: the acceleration cap and the trace's times lie.
    with pytest.raises(InvalidInput, match="steps 0.004 s per control step; the controller's "
                                           "dt is 0.002 s"):
        run_reach(law, target, simulation=Simulation(load_robot("panda"), control_dt=0.004))
