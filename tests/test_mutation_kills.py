"""Tests that kill the law's mutants (issue 11 point 15, ``scripts/mutation_check.py``).

The law's property tests (caps, finiteness) pass for a law that moves away from its target,
and "|q_dot| <= cap" tests the law's final clip, not the guards before it. These pin each
guard to its own bound where that clip cannot mask it, and the law to its definition (the
command, every Solution field, its errors), on closed-form planar arms and the Panda: the
mutation check's survivors on the law (docs/testing.md) without them. Ported from the
issue-11 survey's guard-bound and law-output tests, plus one test per survivor that needed
one.

Guard bounds:

- the position-limit brake holds each speed toward a limit within sqrt(2 a_max d) (the
  joint box's discrete braking speed, docs/control-law.md), on the box and in the law, from a
  previous command within that bound;
- the previous command is clipped to the caps before the acceleration guard: the law
  gives the same command for any previous command as for that command clipped;
- the acceleration guard moves from the (clipped) previous command by at most a_max dt;
- the velocity cap keeps the command's direction, so the TCP keeps its path;
- the singularity guard holds the joint speed along each thin direction to singular_speed.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.law import guards
from rrc.law.guards import GUARD_NAMES
from rrc.law.joint_box import accelerate, braking_speed, joint_box, limit_speed
from rrc.law.names import POLICY_NAMES
from rrc.law.null_space import limit_avoidance_velocity, posture_velocity
from rrc.law.params import ControllerParams
from rrc.law.resolved_rate import Limits, resolved_rate_step
from rrc.law.task import Target
from tests.planar_kinematics import PlanarKinematics

TWO = PlanarKinematics((1.0, 1.0))
THREE = PlanarKinematics((1.0, 0.8, 0.5))
LOWER, UPPER = -3.0, 3.0
PROPERTY = settings(max_examples=200, deadline=None, derandomize=True, database=None)

coordinate = st.floats(-2.5, 2.5, allow_nan=False)
speed = st.floats(-50.0, 50.0, allow_nan=False)


def _limits(n: int, cap: float = 2.0, accel: float = 10.0) -> Limits:
    return Limits.create(lower=np.full(n, LOWER), upper=np.full(n, UPPER),
                         velocity=np.full(n, cap), acceleration=np.full(n, accel),
                         posture=np.zeros(n))


# -- the position-limit brake -----------------------------------------------------------------


@PROPERTY
@given(d=st.one_of(st.floats(0.0, 10.0), st.sampled_from([1e-12, 1e-6, 1e-4, 0.01, 0.1])),
       accel=st.floats(0.1, 1000.0), dt=st.sampled_from([0.001, 0.002, 0.01]))
def test_the_discrete_brake_never_exceeds_sqrt_2ad(d, accel, dt):
    """The joint box's speed toward a limit d away (``joint_box.braking_speed``, exact for
    the discrete loop) stays within the docs' bound sqrt(2 a_max d)."""
    assert braking_speed(d, accel, dt) <= np.sqrt(2.0 * accel * d) * (1 + 1e-12)


def test_the_brake_at_the_limit_stops_and_a_millimetre_before_it_allows_nearly_sqrt_2ad():
    a, dt, d = 10.0, 0.002, 1e-3
    assert braking_speed(0.0, a, dt) == 0.0
    assert np.sqrt(2 * a * d) - a * dt <= braking_speed(d, a, dt) <= np.sqrt(2 * a * d)
    low, high, _, _ = joint_box(np.array([UPPER, LOWER + d]), np.zeros(2), np.full(2, LOWER),
                                np.full(2, UPPER), np.full(2, 2.0), np.full(2, a), dt)
    assert high[0] == 0.0
    assert low[1] == pytest.approx(-min(limit_speed(d, a, dt), a * dt), rel=1e-12)


@PROPERTY
@given(d=st.one_of(st.floats(1e-9, 0.19), st.sampled_from([1e-6, 1e-4, 0.01, 0.1])),
       q2=st.floats(-2.0, 2.0), x=coordinate, y=coordinate, fraction=st.floats(0.0, 1.0),
       prev2=st.floats(-2.0, 2.0), side=st.sampled_from([1.0, -1.0]),
       policy=st.sampled_from(POLICY_NAMES))
def test_the_law_brakes_toward_a_limit_within_its_braking_distance(d, q2, x, y, fraction,
                                                                   prev2, side, policy):
    """Joint 1 is d from a limit (inside the braking distance cap^2 / (2 a) = 0.2 rad): its
    command toward that limit stays within sqrt(2 a d) whenever the previous one did."""
    lim = _limits(2)
    q = np.array([side * (UPPER - d), q2])
    bound = float(np.sqrt(2.0 * 10.0 * d))
    prev = np.array([side * fraction * bound, prev2])
    solution = resolved_rate_step(TWO, q, Target([x, y, 0.0]), prev, "planar_xy", lim,
                                  ControllerParams(policy=policy))
    toward = side * solution.qdot[0]
    assert toward <= bound * (1 + 1e-12) + 1e-300, (toward, bound, solution.binding)


# -- the previous command and the acceleration guard ----------------------------------------


@PROPERTY
@given(q=st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)),
       x=coordinate, y=coordinate, prev=st.tuples(speed, speed, speed),
       policy=st.sampled_from(POLICY_NAMES), cap=st.floats(0.1, 5.0))
def test_the_previous_command_is_clipped_to_the_caps_first(q, x, y, prev, policy, cap):
    """A previous command beyond the caps (another controller's, a restored state) counts
    as that command clipped: the same output, to the bit."""
    lim = _limits(3, cap=cap)
    prev = np.array(prev)
    args = (THREE, np.array(q), Target([x, y, 0.0]))
    params = ControllerParams(policy=policy)
    raw = resolved_rate_step(*args, prev, "planar_xy", lim, params)
    clipped = resolved_rate_step(*args, np.clip(prev, -cap, cap), "planar_xy", lim, params)
    np.testing.assert_array_equal(raw.qdot, clipped.qdot)


@PROPERTY
@given(q=st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)),
       x=coordinate, y=coordinate, prev=st.tuples(speed, speed, speed),
       policy=st.sampled_from(POLICY_NAMES), accel=st.floats(0.5, 50.0))
def test_the_command_moves_from_the_clipped_previous_one_by_at_most_a_max_dt(q, x, y, prev,
                                                                           policy, accel):
    lim = _limits(3, accel=accel)
    prev = np.array(prev)
    params = ControllerParams(policy=policy)
    solution = resolved_rate_step(THREE, np.array(q), Target([x, y, 0.0]), prev, "planar_xy",
                                  lim, params)
    step = np.abs(solution.qdot - np.clip(prev, -2.0, 2.0))
    assert np.all(step <= accel * params.dt * (1 + 1e-12) + 1e-15), step


# -- the velocity cap keeps the direction: the TCP keeps its path ---------------------------


@PROPERTY
@given(q=st.tuples(st.floats(-2.0, 2.0), st.one_of(st.floats(0.3, 2.5), st.floats(-2.5, -0.3))),
       x=coordinate, y=coordinate, cap=st.floats(0.01, 0.5))
def test_the_velocity_cap_keeps_the_tcp_on_its_path(q, x, y, cap):
    """Far from singularities and limits, with an acceleration that never binds, only the
    velocity cap acts: the command is the demand scaled as one vector, so the TCP moves
    along the same direction (J q_dot parallel to J q_dot_demanded)."""
    lim = _limits(2, cap=cap, accel=1e9)
    solution = resolved_rate_step(TWO, np.array(q), Target([x, y, 0.0]),
                                  np.zeros(2), "planar_xy", lim, ControllerParams())
    assume(solution.binding == "velocity_cap")  # within the caps: nothing to check here
    scale = solution.scales[2]
    np.testing.assert_allclose(solution.qdot, scale * solution.qdot_demanded, rtol=1e-12,
                               atol=1e-15)
    jacobian = TWO.update(np.array(q))[2][:2]
    tip, demanded = jacobian @ solution.qdot, jacobian @ solution.qdot_demanded
    cross = tip[0] * demanded[1] - tip[1] * demanded[0]
    assert abs(cross) <= 1e-9 * np.linalg.norm(tip) * np.linalg.norm(demanded)
    assert np.max(np.abs(solution.qdot)) == pytest.approx(cap, rel=1e-12)


# -- the singularity guard ------------------------------------------------------------------


@PROPERTY
@given(q1=st.floats(-2.5, 2.5), q2=st.one_of(st.floats(-0.05, 0.05),
                                              st.sampled_from([0.0, 1e-6, -1e-4, 0.01])),
       x=coordinate, y=coordinate, policy=st.sampled_from(POLICY_NAMES),
       singular_speed=st.floats(0.05, 1.0))
def test_the_singularity_guard_holds_the_speed_along_a_thin_direction(q1, q2, x, y, policy,
                                                                     singular_speed):
    """Near the stretched singularity (q2 ~ 0): along each right singular vector whose
    sigma is below sigma_guard (and within the rank), the joint speed is at most
    singular_speed; with the acceleration and velocity guards unable to bind."""
    params = ControllerParams(policy=policy, singular_speed=singular_speed)
    lim = _limits(2, cap=100.0, accel=1e9)
    solution = resolved_rate_step(TWO, np.array([q1, q2]), Target([x, y, 0.0]), np.zeros(2),
                                  "planar_xy", lim, params)
    thin = [i for i, sigma in enumerate(solution.sigma)
            if params.pinv_eps <= sigma < params.sigma_guard]
    assume(thin)
    for i in thin:
        along = abs(float(solution.Vt[i] @ solution.qdot))
        assert along <= singular_speed * (1 + 1e-9), (i, solution.sigma[i], along)


# -- the guards' and policies' edges, exactly (mutation survivors of the first run) -----------


def test_the_singularity_cap_starts_strictly_below_the_threshold_and_ramps_only_on_approach():
    gains, sigma = np.array([1.0, 4.0, 4.0, 4.0]), np.array([1.0, 0.05, 0.01, 0.01])
    no = np.zeros(4, dtype=bool)
    errors, sensitivity = np.full(4, 1.0), np.full(4, np.inf)  # sensitivity unknown: ramp
    caps = guards.singularity_caps(sigma, gains, np.array([0.0, -1.0, 0.0, 0.5]), 0.05, 2.0,
                                   errors, sensitivity, no)
    assert caps[0] == np.inf and caps[1] == np.inf  # at the threshold: not thin
    assert caps[2] == 2.0 / 4.0  # not approaching (rate 0): full singular speed
    assert caps[3] == 2.0 / 4.0  # moving away: full singular speed
    approaching = guards.singularity_caps(sigma, gains, np.full(4, -1e-9), 0.05, 2.0, errors,
                                          sensitivity, no)
    assert approaching[2] == pytest.approx(2.0 * 0.01 / 0.05 / 4.0, rel=1e-15)


def test_cap_coefficients_scale_is_one_when_nothing_binds():
    clipped, scale = guards.cap_coefficients(np.array([0.3, -0.2]), np.full(2, np.inf),
                                             np.array([0.3, -0.2]))
    assert scale == 1.0 and clipped.tolist() == [0.3, -0.2]


@pytest.mark.parametrize("worst", [1.0 + 1e-12, 1.5, 2.0])
def test_the_cap_and_the_acceleration_step_act_as_soon_as_the_bound_is_passed(worst):
    scaled, scale = guards.velocity_cap(np.array([worst, 0.5]), np.array([1.0, 2.0]))
    assert scale == pytest.approx(1.0 / worst, rel=1e-15) and scaled[0] == pytest.approx(1.0)
    big = np.full(2, 10.0)
    qdot, fraction = accelerate(np.array([worst * 0.02, 0.0]), np.zeros(2), -big, big, big,
                                big, 0.002)
    assert fraction == pytest.approx(1.0 / worst, rel=1e-12)
    assert qdot[0] == pytest.approx(0.02, rel=1e-12)
    _, whole = accelerate(np.array([0.02, 0.0]), np.zeros(2), -big, big, big, big, 0.002)
    assert whole == 1.0


def test_limit_avoidance_pushes_away_linearly_inside_the_margin_only():
    q = np.array([-2.9, 0.0, 2.95, -2.99])
    push = limit_avoidance_velocity(q, np.full(4, -3.0), np.full(4, 3.0), 0.2, 5.0)
    np.testing.assert_allclose(push, [5.0 * (0.2 - 0.1), 0.0, -5.0 * (0.2 - 0.05),
                                      5.0 * (0.2 - 0.01)], rtol=1e-12, atol=1e-15)


def test_posture_pulls_toward_the_nearest_equivalent_angle_on_multi_turn_joints():
    lower, upper = np.array([-3.0, -2 * np.pi, -2 * np.pi]), np.array([3.0, 2 * np.pi, 2 * np.pi])
    # Joint 1 spans less than a turn: the reference as it is. Joint 2 sits near the
    # reference plus a turn: the pull is toward that equivalent angle, not a whole turn
    # back. Joint 3's nearest equivalent (0.1 + 2 pi) lies inside the upper margin: the
    # one a turn down.
    q = np.array([1.0, 2 * np.pi - 1.0, 2 * np.pi - 0.5])
    z = posture_velocity(q, np.array([0.5, 4.0 - 2 * np.pi, 0.1]), 3.0, lower, upper, 0.15)
    np.testing.assert_allclose(z, [3.0 * (0.5 - 1.0), 3.0 * (4.0 - q[1]), 3.0 * (0.1 - q[2])],
                               rtol=1e-12)


def test_damped_gains_truncate_exactly_below_eps_without_damping():
    from rrc.law.inverse_policies import damped_gains

    gains = damped_gains(np.array([1e-9, 1e-6, 1e-9, 2.0]), np.array([0.0, 0.0, 0.5, 0.0]),
                         1e-6)
    assert gains[0] == 0.0  # undamped and below eps: truncated
    assert gains[1] == 1e6  # at eps: kept
    assert gains[2] == pytest.approx(1e-9 / (1e-18 + 0.25), rel=1e-12)  # damped: kept
    assert gains[3] == 0.5


def test_the_damping_ramp_and_the_adaptive_policy_read_the_smallest_sigma():
    from rrc.law.inverse_policies import ADAPTIVE, damping_ramp, inverse_gains

    assert damping_ramp(0.5, 1.0) == pytest.approx(0.75 ** 2, rel=1e-15)
    assert damping_ramp(0.0, 1.0) == 1.0 and damping_ramp(2.0, 1.0) == 0.0
    _, lam = inverse_gains(np.array([1.0, 0.5, 0.01]), ADAPTIVE, 1e-6, 0.0, 0.1, 0.04)
    assert lam == pytest.approx(0.1 * damping_ramp(0.01, 0.04), rel=1e-15)


# -- what the law computes: the command, the Solution, its errors ---------------------------


def _loose_limits(n: int, cap: float = 100.0, accel: float = 1e9, posture=None) -> Limits:
    return Limits.create(np.full(n, -3.0), np.full(n, 3.0), np.full(n, cap), np.full(n, accel),
                         np.zeros(n) if posture is None else np.asarray(posture, float))


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


UNGUARDED = ControllerParams(policy="pinv", guarded=False)


@pytest.mark.parametrize("params", [UNGUARDED, ControllerParams(policy="pinv", null_gain=0.0)])
@pytest.mark.parametrize("q,offset", [((0.3, 1.2), (0.05, -0.03)), ((-1.0, -2.0), (-0.02, 0.04)),
                                      ((2.0, 0.7), (0.0, 0.06))])
def test_the_command_is_the_pseudo_inverse_of_gain_times_the_error(params, q, offset):
    q = np.array(q)
    position, _, jacobian = TWO.update(q)
    target = position + np.array([*offset, 0.0])
    solution = resolved_rate_step(TWO, q, Target(target), np.zeros(2), "planar_xy",
                                  _loose_limits(2), params)
    twist = params.gain * (target - position)[:2]
    np.testing.assert_allclose(jacobian[:2] @ solution.qdot, twist, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(solution.qdot, np.linalg.pinv(jacobian[:2]) @ twist, rtol=1e-9)
    np.testing.assert_allclose(solution.twist, twist, rtol=1e-12)
    assert solution.position_error == pytest.approx(np.linalg.norm(offset), rel=1e-12)
    assert solution.orientation_error == 0.0
    assert solution.scales == (1.0,) * len(GUARD_NAMES) and solution.binding == "none"


def test_the_pose_command_serves_position_and_yaw():
    q = np.array([0.2, 0.5, -0.4])
    position, rotation, jacobian = THREE.update(q)
    target = Target(position + np.array([0.03, -0.02, 0.0]), _yaw(0.05) @ rotation)
    solution = resolved_rate_step(THREE, q, target, np.zeros(3), "pose", _loose_limits(3),
                                  UNGUARDED)
    expected = UNGUARDED.gain * np.array([0.03, -0.02, 0.0, 0.0, 0.0, 0.05])
    np.testing.assert_allclose(solution.twist, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(jacobian @ solution.qdot, expected, rtol=1e-9, atol=1e-12)
    assert solution.orientation_error == pytest.approx(0.05, rel=1e-9)


def test_a_far_target_moves_at_the_linear_speed_limit_toward_it():
    q = np.array([0.3, 1.2])
    position, _, jacobian = TWO.update(q)
    target = position + np.array([0.6, -0.8, 0.0])  # 1 m away: gain * error = 5 m/s
    params = ControllerParams(policy="pinv", guarded=False, max_linear_speed=0.2)
    solution = resolved_rate_step(TWO, q, Target(target), np.zeros(2), "planar_xy",
                                  _loose_limits(2), params)
    np.testing.assert_allclose(jacobian[:2] @ solution.qdot, [0.12, -0.16], rtol=1e-9)


def test_the_angular_speed_limit_reads_only_the_angular_rows():
    """On the Panda (a spatial arm): a pure rotation about x, far, runs at max_angular."""
    from rrc.models import Kinematics, load_robot

    robot = load_robot("panda")
    kinematics = Kinematics(robot)
    q = robot.home
    position, rotation, jacobian = kinematics.update(q)
    roll = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(0.8), -np.sin(0.8)],
                     [0.0, np.sin(0.8), np.cos(0.8)]])
    params = ControllerParams(policy="pinv", guarded=False, max_angular_speed=0.3)
    solution = resolved_rate_step(kinematics, q, Target(position, roll @ rotation),
                                  np.zeros(robot.nq), "pose",
                                  Limits.create(
                                      robot.lower, robot.upper, np.full(robot.nq, 100.0),
                                      np.full(robot.nq, 1e9), robot.home), params)
    produced = jacobian @ solution.qdot
    assert np.linalg.norm(produced[3:]) == pytest.approx(0.3, rel=1e-6)
    assert np.linalg.norm(produced[:3]) < 1e-9
    assert produced[3] / np.linalg.norm(produced[3:]) == pytest.approx(1.0, abs=1e-3)


def test_the_solution_reports_the_svd_metrics_and_the_policy_damping():
    q = np.array([0.4, 0.9, -0.6])
    _, _, jacobian = THREE.update(q)
    sigma = np.linalg.svd(jacobian[:2], compute_uv=False)
    params = ControllerParams(policy="dls", damping=0.07, guarded=False)
    solution = resolved_rate_step(THREE, q, Target([1.0, 1.0, 0.0]), np.zeros(3), "planar_xy",
                                  _loose_limits(3), params)
    np.testing.assert_allclose(solution.sigma, sigma, rtol=1e-12)
    assert solution.manipulability == pytest.approx(np.prod(sigma), rel=1e-12)
    assert solution.condition == pytest.approx(sigma[0] / sigma[-1], rel=1e-12)
    assert solution.damping == 0.07
    exact = resolved_rate_step(TWO, np.zeros(2), Target([1.0, 1.0, 0.0]), np.zeros(2),
                               "planar_xy", _loose_limits(2), UNGUARDED)
    assert exact.condition == pytest.approx(exact.sigma[0] / 1e-12, rel=1e-12)


def test_the_null_space_carries_posture_and_limit_avoidance_and_adds_to_the_task():
    q = np.array([0.2, 0.4, 2.9])  # joint 3 within limit_margin (0.15) of its upper limit
    _, _, jacobian = THREE.update(q)
    params = ControllerParams(policy="pinv", null_gain=2.0, limit_gain=3.0)
    posture = np.array([0.5, -0.5, 0.0])
    solution = resolved_rate_step(THREE, q, Target([1.0, 1.2, 0.0]), np.zeros(3), "planar_xy",
                                  _loose_limits(3, posture=posture), params)
    z = 2.0 * (posture - q) + 3.0 * np.array([0.0, 0.0, -(0.15 - 0.1)])
    rows = np.linalg.svd(jacobian[:2])[2][:2]
    projected = z - rows.T @ (rows @ z)
    np.testing.assert_allclose(solution.qdot_null, projected, rtol=1e-9, atol=1e-12)
    task = np.linalg.pinv(jacobian[:2]) @ (jacobian[:2] @ solution.qdot_demanded)
    np.testing.assert_allclose(solution.qdot_demanded - solution.qdot_null, task, rtol=1e-9,
                               atol=1e-12)
    assert solution.leak < 1e-12
    assert solution.scales[1] == 1.0  # 0.1 rad from the limit at 0 speed: no brake


def _thin_speed(solution) -> float:
    return abs(float(solution.Vt[-1] @ solution.qdot))


@pytest.mark.parametrize("singular_speed", [0.5, None])
def test_the_singularity_guard_slows_the_approach_and_lets_the_escape_run(singular_speed):
    """Near the stretched singularity (q2 = 0.02): a target beyond reach drives into it,
    a target near the base drives out of it."""
    q = np.array([0.3, 0.02])
    params = ControllerParams(singular_speed=singular_speed)
    lim = Limits.create(np.full(2, -3.0), np.full(2, 3.0), np.array([3.0, 2.0]),
                        np.full(2, 1e9), np.zeros(2))
    position = TWO.update(q)[0]
    out = resolved_rate_step(TWO, q, Target(1.5 * position), np.zeros(2), "planar_xy", lim,
                             params)
    back = resolved_rate_step(TWO, q, Target(0.5 * position), np.zeros(2), "planar_xy", lim,
                              params)
    speed = 2.0 if singular_speed is None else singular_speed  # default: the smallest cap
    sigma = out.sigma[-1]
    assert sigma < params.sigma_guard
    assert _thin_speed(out) <= speed * sigma / params.sigma_guard * (1 + 1e-9)
    assert back.scales[2] == 1.0
    assert _thin_speed(back) == pytest.approx(speed, rel=1e-6)
    assert out.scales[0] < back.scales[0] < 1.0


def test_the_law_names_a_bad_mask_and_a_pose_without_orientation():
    with pytest.raises(InvalidInput) as caught:
        resolved_rate_step(TWO, np.zeros(2), Target([1.0, 1.0, 0.0]), np.zeros(2), "xy",
                           _loose_limits(2), UNGUARDED)
    assert str(caught.value) == "mask: unknown 'xy'; allowed: planar_xy, position, pose"
    with pytest.raises(InvalidInput) as caught:
        resolved_rate_step(THREE, np.zeros(3), Target([1.0, 1.0, 0.0]), np.zeros(3), "pose",
                           _loose_limits(3), UNGUARDED)
    assert str(caught.value) == "target: the 'pose' task needs an orientation (rpy)"
    # A position task needs none (three rows).
    resolved_rate_step(THREE, np.array([0.1, 0.2, 0.3]), Target([1.0, 1.0, 0.0]), np.zeros(3),
                       "position", _loose_limits(3), UNGUARDED)


def test_lists_and_integer_arrays_are_the_same_command_as_floats():
    reference = resolved_rate_step(TWO, np.array([1.0, 2.0]), Target([0.5, 1.0, 0.0]),
                                   np.array([0.0, 1.0]), "planar_xy", _loose_limits(2, 2.0, 10.0),
                                   ControllerParams())
    for q, prev in (([1, 2], [0, 1]), (np.array([1, 2]), np.array([0, 1])),
                    (np.array([1.0, 2.0]), [0, 1]), ([1.0, 2.0], np.array([0.0, 1.0]))):
        solution = resolved_rate_step(TWO, q, Target([0.5, 1.0, 0.0]), prev, "planar_xy",
                                      _loose_limits(2, 2.0, 10.0), ControllerParams())
        np.testing.assert_array_equal(solution.qdot, reference.qdot)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_previous_command_is_named(bad):
    with pytest.raises(NonFiniteInput) as caught:
        resolved_rate_step(TWO, np.zeros(2), Target([1.0, 1.0, 0.0]), np.array([0.0, bad]),
                           "planar_xy", _loose_limits(2), ControllerParams())
    assert caught.value.field == "qdot_prev"


def test_limits_derive_the_braking_distance_and_stack_the_table():
    lim = Limits.create([-1, -2], [1, 2], [2, 3], [10, 4], [0, 0.5])
    np.testing.assert_array_equal(lim.brake_distance, [4 / 20, 9 / 8])
    np.testing.assert_array_equal(lim.table, [[-1, -2], [1, 2], [2, 3], [10, 4], [0, 0.5],
                                              [0.2, 1.125]])
    assert lim.table.dtype == float and lim.table.flags.c_contiguous


def test_a_position_task_reports_no_orientation_error():
    q = np.array([0.1, 0.2, 0.3])
    solution = resolved_rate_step(THREE, q, Target([1.0, 1.0, 0.0]), np.zeros(3), "position",
                                  _loose_limits(3), UNGUARDED)
    assert solution.orientation_error == 0.0


def test_near_a_singularity_the_secondary_motion_stays_in_the_null_space_and_shrinks():
    """Near the stretched singularity of the 3-link arm (q2 = q3 = 0.02), with a posture to
    move to: the guard caps the task part; the secondary motion stays in the null space
    of the whole command and within null_fraction of the caps times sigma_min / sigma_guard
    (the null space turns fast there)."""
    q = np.array([0.3, 0.02, 0.02])
    params = ControllerParams(null_gain=2.0, singular_speed=0.5)
    posture = np.array([0.3, 1.0, -1.0])
    position = THREE.update(q)[0]
    solution = resolved_rate_step(THREE, q, Target(1.5 * position), np.zeros(3), "planar_xy",
                                  _loose_limits(3, posture=posture), params)
    assert solution.scales[0] < 1.0 and solution.scales[2:] == (1.0,) * (len(GUARD_NAMES) - 2)
    bound = params.null_fraction * 100.0 * solution.sigma[-1] / params.sigma_guard
    assert 0.0 < np.abs(solution.qdot_null).max() <= bound * (1 + 1e-12)
    rows = solution.Vt[:2]
    null_part = solution.qdot - rows.T @ (rows @ solution.qdot)
    np.testing.assert_allclose(null_part, solution.qdot_null, rtol=1e-9, atol=1e-12)


# -- survivors of the first mutation run on this law (docs/testing.md) ----------------------


def test_the_leak_is_the_task_speed_the_null_space_motion_makes():
    """``leak = |J q_dot_null|``; a direction truncated by pinv_eps makes it non-zero (a
    leak of ~1e-16 leaves its square and its cube both zero: ``_law__mutmut_200``)."""
    q = np.array([0.4, 0.02, 0.3])  # sigma = 2.66, 0.13: the second truncated by pinv_eps
    params = ControllerParams(policy="pinv", pinv_eps=0.5, null_gain=2.0)
    position, _, jacobian = THREE.update(q)
    limits = Limits.create(np.full(3, -3.0), np.full(3, 3.0), np.full(3, 100.0),
                           np.full(3, 1e9), np.array([1.0, -1.0, 0.5]))
    solution = resolved_rate_step(THREE, q, Target(position + [0.1, 0.0, 0.0]), np.zeros(3),
                                  "planar_xy", limits, params)
    leak = np.linalg.norm(jacobian[:2] @ solution.qdot_null)
    assert leak > 1e-4 and solution.sigma[-1] < params.pinv_eps
    assert solution.leak == pytest.approx(leak, rel=1e-9)


def _sigma_min(kinematics: PlanarKinematics, q: np.ndarray) -> float:
    return float(np.linalg.svd(kinematics.update(q)[2][:2], compute_uv=False)[-1])


@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(q1=st.floats(-3.0, 3.0), q2=st.floats(-0.04, 0.04).filter(lambda v: abs(v) > 2e-3),
       x=st.floats(-2.0, 2.0), y=st.floats(-2.0, 2.0))
@example(q1=0.09494532, q2=-0.02898145, x=1.86472167358242, y=1.7903491528196485)
@example(q1=0.00938409, q2=-0.01804025, x=-1.1863973157771732, y=1.6279979525529669)
def test_the_singularity_guard_reads_the_sign_of_d_sigma_dt(q1, q2, x, y):
    """The thin direction's cap follows the sign of d sigma_min / dt along the direction the
    command moves on it (sign(u_min^T x_dot) v_min), as finite differences give it: moving
    away, the demand up to singular_speed, untouched; approaching, at most singular_speed
    (decelerated, or inverted exactly when the error can go before sigma reaches 0)."""
    q = np.array([q1, q2])
    speed = 0.5
    # No task-speed limit: it would rescale the capped command as a whole.
    params = ControllerParams(policy="pinv", null_gain=0.0, singular_speed=speed,
                              max_linear_speed=1e6)
    limits = Limits.create(np.full(2, -10.0), np.full(2, 10.0), np.full(2, 1e3),
                           np.full(2, 1e9), np.zeros(2))
    solution = resolved_rate_step(TWO, q, Target([x, y, 0.0]), np.zeros(2), "planar_xy",
                                  limits, params)
    sigma = solution.sigma[-1]
    assume(params.pinv_eps < sigma < params.sigma_guard)
    v = solution.Vt[-1] * np.sign(solution.U[:, -1] @ solution.twist)
    h = 1e-7
    rate = (_sigma_min(TWO, q + h * v) - _sigma_min(TWO, q - h * v)) / (2 * h)
    assume(abs(rate) > 1e-6)
    thin = abs(solution.Vt[-1] @ solution.qdot)
    demanded_thin = abs(solution.Vt[-1] @ solution.qdot_demanded)
    if rate < 0:  # approaching
        assert thin <= speed * (1 + 1e-6) + 1e-12
    else:
        assert thin == pytest.approx(min(demanded_thin, speed), rel=1e-6, abs=1e-12)


@pytest.mark.parametrize("mask,target,field,words", [
    ("nope", Target([1.0, 0.0, 0.0]), "mask", ("'nope'", "planar_xy, position, pose")),
    ("pose", Target([1.0, 0.0, 0.0]), "target", ("'pose'", "needs an orientation (rpy)"))])
def test_a_bad_mask_or_a_pose_without_rotation_names_the_field_and_says_why(mask, target, field,
                                                                            words):
    with pytest.raises(InvalidInput) as raised:
        resolved_rate_step(THREE, np.zeros(3), target, np.zeros(3), mask, _loose_limits(3),
                           UNGUARDED)
    assert raised.value.field == field
    assert all(word in str(raised.value) for word in words), str(raised.value)


FAST = ControllerParams(policy="adaptive", gain=10.0, max_linear_speed=1e3)


@pytest.mark.parametrize("lower", [0.5, -0.5])
def test_the_law_brakes_toward_a_lower_limit_of_either_sign(lower):
    """Every registry robot's lower limits are < 0, where ``q + lower`` is below ``q -
    lower`` and a clearance computed with it only runs the brake more often; a positive
    lower limit 0.05 rad away must brake too (``_law__mutmut_166``)."""
    limits = Limits.create(np.full(2, lower), np.full(2, lower + 4.0), np.full(2, 2.0),
                           np.full(2, 10.0), np.full(2, lower + 2.0))
    q = np.array([lower + 0.05, lower + 1.0])
    bound = float(np.sqrt(2.0 * 10.0 * 0.05))  # 1 rad/s, within the braking distance 0.2
    position, _, _ = TWO.update(q)
    beyond = 0  # demands beyond the bound (no task-speed limit): the brake is what holds it
    for goal in ([0.0, -2.0, 0.0], [2.0, 0.0, 0.0], [-1.0, 1.0, 0.0], [0.5, -1.5, 0.0]):
        solution = resolved_rate_step(TWO, q, Target(goal), np.array([-bound, 0.0]),
                                      "planar_xy", limits, FAST)
        assert -solution.qdot[0] <= bound * (1 + 1e-12), (goal, solution.qdot)
        beyond += bool(-solution.qdot_demanded[0] > 1.1 * bound)
    assert beyond >= 2


def test_the_collision_guard_scale_is_the_smallest_allowed_over_demanded_approach():
    from rrc.law.resolved_rate import _damper_scale

    rows = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    first = np.array([-0.4, -0.1])  # approaches along all three rows: 0.4, 0.1, 0.5
    # Allowed approaches 0.2, 0.3 (not broken), 0.1: scales 0.5 and 0.2, the smaller kept.
    bounds = np.array([-0.2, -0.3, -0.1])
    assert _damper_scale(rows, bounds, first, first) == pytest.approx(0.2)
    bounds = np.array([-0.2, -0.3, -0.4])
    assert _damper_scale(rows, bounds, first, first) == pytest.approx(0.5)
    # A pair that must separate allows no approach: 0; none broken: 1.
    assert _damper_scale(rows, np.array([0.1, -1.0, -1.0]), first, first) == 0.0
    assert _damper_scale(rows, np.full(3, -1.0), first, first) == 1.0
    assert _damper_scale(rows[:0], np.zeros(0), first, first) == 1.0
    # Exactly at the allowed speed: not broken.
    assert _damper_scale(rows[:1], np.array([-0.4]), first, first) == 1.0


def test_descent_splits_the_error_gradient_between_free_and_blocked_joints():
    from rrc.law.resolved_rate import _descent

    jacobian = np.array([[1.0, 0.0, 2.0], [0.0, -1.0, 0.0]])
    twist = np.array([3.0, 4.0])  # gradient J^T x = (3, -4, 6), |x| = 5
    norm = 5.0  # |x|
    velocity = np.array([1.0, 2.0, 0.5])
    rates = velocity * np.array([3.0, 4.0, 6.0]) / 5.0  # 0.6, 1.6, 0.6
    low, high = np.full(3, -1.0), np.full(3, 1.0)
    assert _descent(jacobian, twist, norm, low, high, velocity) == pytest.approx(
        (rates.sum(), 0.0, -1.0))
    # Joint 1 (gradient < 0) pinned at its low side, joint 2 (> 0) with under 1 % of its
    # speed left on its high side: both blocked, joint 1 the larger.
    low[1], high[2] = 0.0, 0.004
    free, blocked, blocker = _descent(jacobian, twist, norm, low, high, velocity)
    assert free == pytest.approx(0.6) and blocked == pytest.approx(2.2) and blocker == 1.0
    # Room exactly 1 % of the speed: free again; on the other side of the box: free.
    high[2], low[1] = 0.005, -0.02
    free, blocked, blocker = _descent(jacobian, twist, norm, low, high, velocity)
    assert free == pytest.approx(rates.sum()) and blocked == 0.0 and blocker == -1.0
    high[1] = -5.0  # joint 1 cannot go up, but the gradient wants it down
    assert _descent(jacobian, twist, norm, low, high, velocity)[1] == 0.0
    assert _descent(jacobian, np.zeros(2), 0.0, low, high, velocity) == (0.0, 0.0, -1.0)


def test_box_scales_take_each_kinds_smallest_ratio_over_the_saturated_joints():
    from rrc.law.guards import box_scales
    from rrc.law.joint_box import ACCELERATION, POSITION, VELOCITY

    # j0 free (ignored); j1 at high (POSITION) cut 2 -> 0.5: 0.25; j2 at low
    # (ACCELERATION) cut -0.6 -> -0.3: 0.5; j3 reversed by braking: 0; j4 with no demand: 0.
    qdot = np.array([0.1, 0.5, -0.3, -0.2, 0.2])
    first = np.array([1.0, 2.0, -0.6, 1.0, 0.0])
    free = np.array([True, False, False, False, False])
    low = np.array([-1.0, -1.0, -0.3, -0.2, 0.2])
    high = np.array([0.1, 0.5, 1.0, 1.0, 1.0])
    low_kind = np.array([VELOCITY, VELOCITY, ACCELERATION, POSITION, VELOCITY])
    high_kind = np.array([VELOCITY, POSITION, VELOCITY, VELOCITY, POSITION])
    scales = box_scales(qdot, first, free, low, high, low_kind, high_kind)
    assert scales.shape == (3,)
    assert scales[VELOCITY] == 0.0 and scales[POSITION] == 0.0
    assert scales[ACCELERATION] == 0.5
    # Without the no-demand and the reversed joint: 1 for velocity, 0.25 for position.
    free[3:] = True
    scales = box_scales(qdot, first, free, low, high, low_kind, high_kind)
    np.testing.assert_array_equal(scales[[VELOCITY, POSITION, ACCELERATION]], [1.0, 0.25, 0.5])


def test_posture_is_the_equivalent_angle_inside_the_limits_at_each_edge():
    from rrc.law.null_space import TWO_PI, posture_velocity

    def reference(q, posture, lower, upper, margin):
        out = posture_velocity(np.array([q]), np.array([posture]), 2.0, np.array([lower]),
                               np.array([upper]), margin)
        return out[0] / 2.0 + q

    pi = np.pi
    # A range of exactly 2 pi is not multi-turn: the posture itself, even at the far end.
    assert reference(3.0, -pi, -pi, pi, 0.0) == pytest.approx(-pi)
    # Exactly the margin inside: kept, at either edge.
    assert reference(4.0, 4.5, -5.0, 5.0, 0.5) == pytest.approx(4.5)
    assert reference(-4.0, -4.5, -5.0, 5.0, 0.5) == pytest.approx(-4.5)
    # Inside the margin: the turn below (or above) when it is within the limits ...
    assert reference(-4.5, -4.8, -5.0, 5.0, 0.5) == pytest.approx(-4.8 + TWO_PI)
    assert reference(4.5, 4.8, -5.0, 5.0, 0.5) == pytest.approx(4.8 - TWO_PI)
    # ... also when that turn lands exactly on the limit ...
    assert reference(5.5, 5.9, 5.9 - TWO_PI, 6.3, 0.5) == pytest.approx(5.9 - TWO_PI)
    assert reference(-5.5, -5.9, -6.3, -5.9 + TWO_PI, 0.5) == pytest.approx(-5.9 + TWO_PI)
    # ... else the posture stays, never beyond a limit.
    assert reference(5.5, 5.9, -0.3, 6.3, 0.5) == pytest.approx(5.9)
    assert reference(-5.5, -5.9, -6.3, 0.3, 0.5) == pytest.approx(-5.9)


def test_secondary_bounds_brake_at_the_margins_edge_from_either_side():
    from rrc.law.null_space import secondary_bounds

    lower, upper, margin = np.full(3, -2.0), np.full(3, 2.0), 0.2
    caps, acceleration, dt = np.ones(3), np.full(3, 10.0), 0.002
    q = np.array([1.79, -1.79, 1.9])  # near the upper edge, the lower one, inside the upper
    low, high = secondary_bounds(q, lower, upper, margin, caps, 0.5, acceleration, dt)
    edge = braking_speed(2.0 - 0.2 - 1.79, 10.0, dt)
    assert edge < 0.5
    np.testing.assert_allclose(high, [edge, 0.5, 0.0])
    np.testing.assert_allclose(low, [-0.5, -edge, -0.5])


def test_velocity_cap_divides_by_each_cap_and_leaves_a_command_within_them():
    scaled, scale = guards.velocity_cap(np.array([3.0, -1.0]), np.array([2.0, 0.5]))
    assert scale == 0.5 and scaled.tolist() == [1.5, -0.5]  # joint 1 at twice its cap
    qdot = np.array([0.5, -0.25])
    scaled, scale = guards.velocity_cap(qdot, np.array([2.0, 0.5]))
    assert scale == 1.0 and scaled.tolist() == qdot.tolist()


def test_singularity_caps_with_small_gains_and_no_error_left():
    # Direction 1: thin, damped to a gain below 1, leaving: capped at speed / gain.
    # Direction 2: thin, approaching, no error along it: the plain sigma / sigma_guard.
    sigma = np.array([1.0, 0.01, 0.02])
    caps = guards.singularity_caps(sigma, np.array([1.0, 0.5, 50.0]),
                                   np.array([0.0, 0.1, -1.0]), 0.05, 0.2,
                                   np.zeros(3), np.ones(3), np.zeros(3, dtype=np.bool_))
    assert caps[0] == np.inf
    assert caps[1] == pytest.approx(0.2 / 0.5)
    assert caps[2] == pytest.approx(0.2 * (0.02 / 0.05) / 50.0)


def test_descent_names_the_first_largest_blocked_joint_at_any_speed():
    from rrc.law.resolved_rate import _descent

    jacobian = np.array([[0.5, 0.0, 0.3], [0.0, 0.3, 0.0]])
    twist = np.array([1.0, 0.0])  # gradient (0.5, 0, 0.3): all within (0, 1]
    norm = 1.0  # |x|
    velocity = np.array([0.2, 0.2, 0.2])
    low, high = np.full(3, -1.0), np.array([0.0, 1.0, 0.0])  # joints 0 and 2 pinned up
    free, blocked, blocker = _descent(jacobian, twist, norm, low, high, velocity)
    assert blocked == pytest.approx(0.2 * 0.8) and free == 0.0 and blocker == 0.0
    jacobian[0, 2] = 0.5  # equal rates: the first one named
    assert _descent(jacobian, twist, norm, low, high, velocity)[2] == 0.0
