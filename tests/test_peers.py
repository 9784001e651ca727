"""Peer controllers (mink's and pink's QPs, MoveIt Servo's law) on our loop and our measurements."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rrc.common.errors import InvalidInput, NonFiniteInput, UnknownName
from rrc.control.factory import make_controller
from rrc.control.names import CONTROLLER_NAMES
from rrc.control.peers.servo import (
    ServoParams,
    acceleration_limited,
    singularity_scale,
)
from rrc.law.guards import GUARD_NAMES
from rrc.law.names import TASK_ROWS
from rrc.law.svd import jacobian_svd
from rrc.law.task import Target, task_error
from rrc.loop.closed_loop import ReachSettings, run_reach
from rrc.loop.metrics import summarize
from rrc.models import Kinematics, load_robot

PEERS = ("mink", "pink", "servo")
PLANAR_UPPER_Q2 = 2.9  # planar2's joint2 limit [rad] (models/planar2.xml)


def _mask(robot):
    return "planar_xy" if robot.planar else "position"


def _condition(kinematics, q, rows):
    sigma = np.linalg.svd(kinematics.update(q)[2][rows], compute_uv=False)
    return sigma[0] / sigma[-1]


@pytest.fixture(scope="module")
def planar():
    robot = load_robot("planar2")
    return robot, Kinematics(robot)


@pytest.fixture(scope="module")
def planar_servo(planar):
    # The law alone: MoveIt's smoothing stage is tested on its own below.
    return make_controller("servo", planar[0], "planar_xy", smoothing=False)


@pytest.fixture(scope="module")
def planar_mink(planar):
    return make_controller("mink", planar[0], "planar_xy")


# --- Both peers, closed loop --------------------------------------------------------------

@pytest.mark.parametrize("robot_name", ["planar2", "panda", "ur5"])
@pytest.mark.parametrize("name", PEERS)
def test_peer_reaches_demo_target_within_caps(name, robot_name):
    robot = load_robot(robot_name)
    run = run_reach(make_controller(name, robot, _mask(robot)), Target(robot.demo_target))
    summary = summarize(run)
    assert summary["controller"] == name
    assert summary["success"] and summary["end_reason"] == "reached"
    assert summary["final_position_error_m"] <= 1e-3
    assert summary["halted_steps"] == 0
    assert np.all(np.isfinite(run.trace.qdot))
    # mink: VelocityLimit is a QP constraint, held to the solver's tolerance;
    # servo: one scale factor brings the worst joint exactly to its cap.
    tolerance = 1e-6 if name == "mink" else 1e-12
    assert summary["peak_commanded_speed_ratio"] <= 1.0 + tolerance
    # The recorded sigma is that of the masked Jacobian, as for every controller.
    kinematics = Kinematics(robot)
    rows = list(TASK_ROWS[_mask(robot)])
    expected = jacobian_svd(kinematics.update(run.trace.q[-1])[2][rows]).sigma
    np.testing.assert_allclose(run.trace.sigma[-1], expected, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", PEERS)
def test_peer_reaches_a_pose(name):
    robot = load_robot("panda")
    target = Target.from_rpy(robot.demo_target, np.array([np.pi, 0.0, 0.0]))
    summary = summarize(run_reach(make_controller(name, robot, "pose"), target))
    assert summary["success"]
    assert summary["final_orientation_error_rad"] <= 0.01
    assert summary["peak_commanded_speed_ratio"] <= 1.0 + 1e-6


@pytest.mark.parametrize("name", PEERS)
def test_peer_rejects_non_finite_inputs(name, planar):
    robot, _ = planar
    controller = make_controller(name, robot, "planar_xy")
    target = Target(robot.demo_target)
    with pytest.raises(NonFiniteInput):
        controller.solve(np.array([np.nan, 0.5]), target, np.zeros(2))
    with pytest.raises(NonFiniteInput):
        controller.solve(np.array([0.4, 1.2]), target, np.array([0.0, np.inf]))


@pytest.mark.parametrize("name", PEERS)
@settings(max_examples=60, deadline=None, derandomize=True)
@given(q1=st.floats(-3.1, 3.1), q2=st.one_of(st.floats(-2.85, 2.85), st.just(0.0),
                                             st.floats(-1e-3, 1e-3)),
       x=st.floats(-2.5, 2.5), y=st.floats(-2.5, 2.5))
def test_peer_never_returns_nan(name, q1, q2, x, y):
    robot = load_robot("planar2")
    controller = _cached(name)
    solution = controller.solve(np.array([q1, q2]), Target([x, y, 0.0]), np.zeros(2))
    for field in (solution.qdot, solution.qdot_demanded, solution.sigma, solution.twist):
        assert np.all(np.isfinite(field))
    assert np.all(np.abs(solution.qdot) <= robot.velocity_caps * (1.0 + 1e-6))
    assert len(solution.scales) == len(GUARD_NAMES)


_CONTROLLERS: dict[str, object] = {}


def _cached(name):
    if name not in _CONTROLLERS:
        _CONTROLLERS[name] = make_controller(name, load_robot("planar2"), "planar_xy")
    return _CONTROLLERS[name]


# --- Selection and parameters -------------------------------------------------------------

def test_peers_are_selectable_and_check_their_overrides():
    robot = load_robot("planar2")
    assert set(PEERS) <= set(CONTROLLER_NAMES)
    servo = make_controller("servo", robot, "planar_xy", lower_singularity_threshold=10.0,
                            velocity_caps=np.array([1.0, 1.0]))
    assert servo.servo_params.lower_singularity_threshold == 10.0
    assert servo.limits.velocity.tolist() == [1.0, 1.0]
    mink_controller = make_controller("mink", robot, "planar_xy", posture_cost=0.02)
    assert mink_controller.mink_params.posture_cost == 0.02
    with pytest.raises(InvalidInput, match="policy"):  # a law field the peer would ignore
        make_controller("servo", robot, "planar_xy", policy="dls")
    with pytest.raises(UnknownName):
        make_controller("mink", robot, "planar_xy", no_such_field=1.0)
    with pytest.raises(InvalidInput, match="hard_stop"):
        make_controller("servo", robot, "planar_xy", hard_stop_singularity_threshold=10.0)
    with pytest.raises(InvalidInput, match="planar"):
        make_controller("mink", load_robot("panda"), "planar_xy")
    with pytest.raises(InvalidInput, match="gain"):  # mink's per-step gain must stay <= 1
        make_controller("mink", robot, "planar_xy", gain=600.0)
    with pytest.raises(UnknownName):
        make_controller("servo", robot, "elbow")


def test_pose_task_needs_an_orientation():
    robot = load_robot("panda")
    for name in PEERS:
        with pytest.raises(InvalidInput, match="orientation"):
            make_controller(name, robot, "pose").solve(robot.home, Target(robot.demo_target),
                                                       np.zeros(7))


# --- servo: MoveIt Servo's documented behaviour -------------------------------------------

def test_servo_far_from_singularities_is_the_undamped_pseudo_inverse():
    for robot_name in ("planar2", "panda", "ur5"):
        robot = load_robot(robot_name)
        for mask in (("planar_xy",) if robot.planar else ("position", "pose")):
            kinematics = Kinematics(robot)
            position, rotation, jacobian = kinematics.update(robot.home)
            target = Target(position + np.array([0.01, -0.02, 0.0 if robot.planar else 0.015]),
                            None if mask != "pose" else rotation)
            controller = make_controller("servo", robot, mask, smoothing=False)
            solution = controller.solve(np.array(robot.home), target, np.zeros(robot.nq))
            rows = list(TASK_ROWS[mask])
            expected = np.linalg.pinv(jacobian[rows]) @ (
                controller.params.gain * task_error(position, rotation, target)[rows])
            assert solution.condition < 17.0
            assert solution.binding == "none" and solution.scales == (1.0,) * len(GUARD_NAMES)
            np.testing.assert_allclose(solution.qdot, expected, rtol=1e-9, atol=1e-12)
            np.testing.assert_array_equal(solution.qdot, solution.qdot_demanded)
            assert solution.damping == 0.0 and solution.leak == 0.0


def test_servo_decelerates_approaching_and_less_when_leaving(planar, planar_servo):
    _, kinematics = planar
    q = np.array([0.0, 0.2])  # k ~ 25: inside the band (17, 30)
    tip = kinematics.update(q)[0]
    outward = Target(tip * 1.002)  # radially outward: toward the stretched singularity
    inward = Target(tip * 0.998)  # radially inward: away from it
    params = planar_servo.servo_params
    approaching = planar_servo.solve(q, outward, np.zeros(2))
    leaving = planar_servo.solve(q, inward, np.zeros(2))
    k = approaching.condition
    assert 17.0 < k < 30.0
    # The probe's verdict, checked from outside: the command's first-order effect on k.
    rows = [0, 1]
    eps = 1e-4
    assert _condition(kinematics, q + eps * approaching.qdot_demanded, rows) > k
    assert _condition(kinematics, q + eps * leaving.qdot_demanded, rows) < k
    assert approaching.scales[0] == pytest.approx(1.0 - (k - 17.0) / (30.0 - 17.0), rel=1e-12)
    assert leaving.scales[0] == pytest.approx(1.0 - (k - 17.0) / (43.0 - 17.0), rel=1e-12)
    assert params.leaving_upper_threshold == 43.0
    for solution in (approaching, leaving):
        assert solution.binding == "singularity"
        np.testing.assert_allclose(solution.qdot, solution.scales[0] * solution.qdot_demanded,
                                   rtol=1e-12)


def test_servo_halts_at_the_hard_stop_even_moving_away(planar, planar_servo):
    robot, kinematics = planar
    q = np.array([0.0, 0.05])  # k ~ 100 >= 30
    away = Target(kinematics.update(q)[0] * 0.8)  # radially inward
    solution = planar_servo.solve(q, away, np.zeros(2))
    assert solution.condition >= 30.0
    # The pseudo-inverse command would lower k (back out of the singularity)...
    assert _condition(kinematics, q + 1e-4 * solution.qdot_demanded, [0, 1]) < solution.condition
    # ...but MoveIt halts whatever the direction: the documented trap.
    assert np.all(solution.qdot == 0.0)
    assert np.max(np.abs(solution.qdot_demanded)) > 1e-3
    assert solution.scales[0] == 0.0 and solution.binding == "singularity"
    # In the closed loop the arm never moves: stalled, halted every step.
    run = run_reach(planar_servo, away, q, ReachSettings(duration=1.0))
    summary = summarize(run)
    assert run.end_reason == "stalled"
    assert summary["halted_steps"] == run.steps
    np.testing.assert_allclose(run.trace.q[-1], q, atol=1e-9)


def test_servo_at_an_exact_singularity_halts_without_nan(planar_servo):
    solution = planar_servo.solve(np.zeros(2), Target([1.0, 1.0, 0.0]), np.zeros(2))
    assert np.all(solution.qdot == 0.0)
    assert np.all(np.isfinite(solution.qdot_demanded))
    assert solution.binding == "singularity"


def test_singularity_scale_matches_moveit():
    params = ServoParams()
    assert singularity_scale(10.0, True, params) == 1.0
    assert singularity_scale(17.0, True, params) == 1.0
    assert singularity_scale(23.5, True, params) == pytest.approx(0.5)
    assert singularity_scale(30.0, False, params) == 0.0  # hard stop, whatever the direction
    assert singularity_scale(29.999, False, params) == pytest.approx(1.0 - 12.999 / 26.0)
    assert singularity_scale(np.inf, False, params) == 0.0
    assert singularity_scale(np.nan, False, params) == 0.0


def test_servo_velocity_cap_is_one_direction_keeping_scale(planar):
    robot, _ = planar
    caps = np.array([0.05, 0.1])
    servo = make_controller("servo", robot, "planar_xy", velocity_caps=caps, smoothing=False)
    solution = servo.solve(np.array(robot.home), Target(robot.demo_target), np.zeros(2))
    assert solution.binding == "velocity_cap"
    ratio = np.abs(solution.qdot) / caps
    assert ratio.max() == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(solution.qdot, solution.scales[2] * solution.qdot_demanded,
                               rtol=1e-12)


@pytest.mark.parametrize("halt_all", [True, False])
def test_servo_halts_joints_moving_into_the_limit_margin(planar, halt_all):
    robot, kinematics = planar
    q = np.array([0.3, PLANAR_UPPER_Q2 - 0.05])  # inside the 0.1 rad margin of joint2
    # A target that needs joint2 to fold further (and joint1 to turn).
    target = Target(kinematics.update(np.array([0.5, PLANAR_UPPER_Q2 + 0.1]))[0])
    servo = make_controller("servo", robot, "planar_xy", smoothing=False,
                            halt_all_joints_in_cartesian_mode=halt_all)
    solution = servo.solve(q, target, np.zeros(2))
    assert solution.qdot_demanded[1] > 0.0  # joint2 would move outward
    assert solution.qdot[1] == 0.0
    assert solution.scales[1] == 0.0 and solution.binding == "position_limit"
    if halt_all:
        assert solution.qdot[0] == 0.0
    else:
        assert solution.qdot[0] == solution.qdot_demanded[0] * solution.scales[0] != 0.0
    # Moving back out of the margin is not halted.
    back = Target(kinematics.update(np.array([0.3, 2.5]))[0])
    assert servo.solve(q, back, np.zeros(2)).scales[1] == 1.0


# --- mink ---------------------------------------------------------------------------------

def test_mink_respects_the_configuration_limit(planar, planar_mink):
    _, kinematics = planar
    dt = planar_mink.params.dt
    gain = planar_mink.mink_params.configuration_limit_gain
    # The target needs joint2 beyond its limit: mink drives it into the limit.
    target = Target(kinematics.update(np.array([0.3, PLANAR_UPPER_Q2 + 0.15]))[0])
    for gap in (0.05, 1e-2, 1e-3):
        q = np.array([0.0, PLANAR_UPPER_Q2 - gap])
        solution = planar_mink.solve(q, target, np.zeros(2))
        step = solution.qdot[1] * dt
        assert step <= gain * gap + 1e-9  # dq <= 0.95 (q_max - q)
        assert abs(solution.qdot[1]) <= planar_mink.limits.velocity[1] * (1.0 + 1e-6)
    assert step >= 0.99 * gain * gap  # at 1 mm the limit is what binds
    # Closed loop: every command keeps the limit, whatever the plant did.
    run = run_reach(planar_mink, target, np.array([0.0, 2.5]), ReachSettings(duration=2.0))
    q2, qdot2 = run.trace.q[:, 1], run.trace.qdot[:, 1]
    assert np.all(qdot2 * dt <= gain * (PLANAR_UPPER_Q2 - q2) + 1e-9)
    assert q2.max() > PLANAR_UPPER_Q2 - 1e-3  # it did press into the limit
    assert q2.max() <= PLANAR_UPPER_Q2 + 1e-3  # MuJoCo's servo overshoots by ~1e-4 rad only
    assert not run.reached


def test_mink_infeasible_qp_halts(planar_mink):
    # Far outside joint2's range, the configuration limit asks for more than the
    # velocity limit allows: no feasible step.
    solution = planar_mink.solve(np.array([0.0, PLANAR_UPPER_Q2 + 0.1]),
                                 Target([1.0, 1.0, 0.0]), np.zeros(2))
    assert np.all(solution.qdot == 0.0)
    assert np.max(np.abs(solution.qdot_demanded)) > 1e-3  # what pinv would ask
    assert solution.scales == (1.0,) * len(GUARD_NAMES) and solution.binding == "none"


def test_mink_measurements_match_the_pinv_baseline(planar):
    robot, _ = planar
    q, target = np.array([0.4, 1.2]), Target(robot.demo_target)
    mink_solution = make_controller("mink", robot, "planar_xy").solve(q, target, np.zeros(2))
    pinv_solution = make_controller("pinv", robot, "planar_xy").solve(q, target, np.zeros(2))
    np.testing.assert_array_equal(mink_solution.qdot_demanded, pinv_solution.qdot)
    np.testing.assert_array_equal(mink_solution.sigma, pinv_solution.sigma)
    assert mink_solution.position_error == pinv_solution.position_error
    assert mink_solution.damping == pytest.approx(np.sqrt(1e-6 + 1e-6))
    # Far from limits and singularities, mink moves the TCP along the error, like the law.
    _, _, jacobian = Kinematics(robot).update(q)
    produced = jacobian[:2] @ mink_solution.qdot
    demanded = jacobian[:2] @ pinv_solution.qdot
    cosine = produced @ demanded / (np.linalg.norm(produced) * np.linalg.norm(demanded))
    assert cosine > 0.999


# --- servo: MoveIt's smoothing stage and its 6-row condition number ------------------------

def test_acceleration_limited_keeps_the_direction_within_a_max():
    caps, dt = np.array([10.0, 10.0]), 0.002
    previous = np.array([0.0, 0.0])
    qdot, scale = acceleration_limited(np.array([1.0, -0.5]), previous, caps, dt)
    # From rest, the largest s with |s qdot| <= a dt: the first joint binds.
    assert scale == pytest.approx(0.02)
    np.testing.assert_allclose(qdot, [0.02, -0.01])
    # Within reach of the last command: passed through.
    qdot, scale = acceleration_limited(np.array([0.03, -0.01]), np.array([0.02, -0.01]), caps,
                                       dt)
    assert scale == 1.0 and np.allclose(qdot, [0.03, -0.01])
    # A reversal no point of the segment reaches: decelerate the last command at a_max.
    qdot, scale = acceleration_limited(np.array([-1.0, 0.0]), np.array([1.0, 0.5]), caps, dt)
    assert scale == 0.0
    np.testing.assert_allclose(qdot, [0.98, 0.49])
    # Tiny step and tiny change: the last command is repeated.
    qdot, scale = acceleration_limited(np.array([1e-3, 0.0]), np.array([1.01e-3, 0.0]), caps, dt)
    assert scale == 1.0 and qdot[0] == 1.01e-3


@pytest.mark.parametrize("robot_name", ["panda", "ur5"])
def test_servo_with_smoothing_keeps_the_acceleration_cap(robot_name):
    robot = load_robot(robot_name)
    controller = make_controller("servo", robot, "position")
    run = run_reach(controller, Target(robot.demo_target), None, ReachSettings(duration=4.0))
    summary = summarize(run)
    assert summary["success"]
    assert summary["peak_accel_ratio"] <= 1.0 + 1e-9
    assert summary["peak_commanded_speed_ratio"] <= 1.0 + 1e-12


def test_servo_condition_is_the_6_row_tip_jacobians():
    import pinocchio as pin

    robot = load_robot("panda")
    controller = make_controller("servo", robot, "position", smoothing=False)
    model = robot.pinocchio_model()
    data = model.createData()
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(robot.lower, robot.upper)
        jacobian = pin.computeFrameJacobian(model, data, q, model.getFrameId("panda_link8"),
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        sigma = np.linalg.svd(jacobian, compute_uv=False)
        solution = controller.solve(q, Target(robot.demo_target), np.zeros(7))
        assert solution.condition == pytest.approx(sigma[0] / sigma[-1], rel=1e-9)
        # The masked position rows still give the recorded singular values.
        masked = np.linalg.svd(Kinematics(robot).update(q)[2][:3], compute_uv=False)
        np.testing.assert_allclose(solution.sigma, masked, rtol=1e-9)
        if sigma[0] / sigma[-1] >= 30.0:
            assert np.all(solution.qdot == 0.0) and solution.binding == "singularity"


# --- pink ---------------------------------------------------------------------------------

def test_pink_keeps_the_configuration_limit_and_caps(planar):
    _, kinematics = planar
    controller = make_controller("pink", load_robot("planar2"), "planar_xy")
    gain = controller.pink_params.configuration_limit_gain
    target = Target(kinematics.update(np.array([0.3, PLANAR_UPPER_Q2 + 0.15]))[0])
    for gap in (0.05, 1e-2, 1e-3):
        q = np.array([0.0, PLANAR_UPPER_Q2 - gap])
        solution = controller.solve(q, target, np.zeros(2))
        assert solution.qdot[1] * controller.params.dt <= gain * gap + 1e-9
        assert np.all(np.abs(solution.qdot) <= controller.limits.velocity * (1 + 1e-6))
    # A measured q a little past the limit (servo overshoot) is no error: pushed back.
    solution = controller.solve(np.array([0.0, PLANAR_UPPER_Q2 + 1e-4]), target, np.zeros(2))
    assert solution.qdot[1] <= 0.0


def test_pink_moves_the_tcp_along_the_error():
    # pink's frame task follows the SE(3) log (its Jacobian couples the position rows with
    # the rotation by half the error's cross product), so not exactly the straight line.
    robot = load_robot("panda")
    q, target = np.array(robot.home), Target(robot.demo_target)
    solution = make_controller("pink", robot, "position").solve(q, target, np.zeros(7))
    position, _, jacobian = Kinematics(robot).update(q)
    produced, wanted = jacobian[:3] @ solution.qdot, target.position - position
    assert produced @ wanted / (np.linalg.norm(produced) * np.linalg.norm(wanted)) > 0.95


def test_pink_acceleration_limit_bounds_each_step_s_change():
    # pink's own AccelerationLimit at our caps, told the previous command: from rest the
    # command grows by at most a_max dt per step (the QP's primal tolerance on dq = q_dot dt,
    # 1e-6 rad, allowed); without it pink starts the reach at full speed.
    robot = load_robot("panda")
    target = Target(robot.demo_target)
    settings = ReachSettings(duration=0.2)
    peaks = {}
    for on in (False, True):
        controller = make_controller("pink", robot, "position", acceleration_limit=on)
        trace = run_reach(controller, target, np.array(robot.home), settings).trace
        steps = np.diff(np.vstack([np.zeros(7), trace.qdot]), axis=0)
        allowed = controller.limits.acceleration * controller.params.dt
        peaks[on] = np.max(np.abs(steps) / allowed)
        if on:
            assert np.all(np.abs(steps) <= allowed + 1e-6 / controller.params.dt)
    assert peaks[True] <= 1.0 + 1e-3 and peaks[False] > 5.0


def test_pink_acceleration_limit_must_be_a_boolean():
    with pytest.raises(InvalidInput, match="acceleration_limit: must be true or false"):
        make_controller("pink", load_robot("panda"), "position", acceleration_limit=1)


def test_pink_tracks_the_law_s_tcp_where_its_name_is_ambiguous():
    # z1's URDF names a fixed joint and its link gripperStator: Pinocchio's name lookup
    # (pink's) cannot choose, so pink gets a frame of its own at the link the law uses.
    from rrc.control.peers.pink_controller import UNIQUE_TCP_FRAME

    robot = load_robot("z1")
    controller = make_controller("pink", robot, "pose")
    assert controller.frame_task.frame == UNIQUE_TCP_FRAME
    assert make_controller("pink", load_robot("panda"), "pose").frame_task.frame == \
        load_robot("panda").tcp_frame  # an unambiguous name is used as it is
    kinematics = Kinematics(robot)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = rng.uniform(robot.lower, robot.upper)
        controller.configuration.update(q)
        placement = controller.configuration.get_transform_frame_to_world(UNIQUE_TCP_FRAME)
        position, rotation = kinematics.tcp_pose(q)
        np.testing.assert_allclose(placement.translation, position, atol=1e-12)
        np.testing.assert_allclose(placement.rotation, rotation, atol=1e-12)
    # and it reaches a pose there, within the caps
    goal = rng.uniform(robot.lower, robot.upper) * 0.3 + 0.7 * np.array(robot.home)
    position, rotation = kinematics.tcp_pose(goal)
    run = run_reach(controller, Target(position, rotation), settings=ReachSettings(duration=6.0))
    assert run.end_reason == "reached"
    assert summarize(run)["peak_commanded_speed_ratio"] <= 1.0 + 1e-3
