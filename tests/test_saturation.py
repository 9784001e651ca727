"""The joint box and the task re-solved in it: every bound on the law's output, before the clip."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rrc.law import guards
from rrc.law.guards import GUARD_NAMES
from rrc.law.joint_box import ACCELERATION, POSITION, accelerate, braking_speed, joint_box
from rrc.law.names import POLICY_NAMES
from rrc.law.null_space import limit_avoidance_velocity, posture_velocity
from rrc.law.params import ControllerParams
from rrc.law.resolved_rate import Limits, resolved_rate_step
from rrc.law.task import Target
from tests.planar_kinematics import PlanarKinematics

THREE = PlanarKinematics((1.0, 0.8, 0.5))
LOWER, UPPER = np.array([-3.0, -2.5, -2.0]), np.array([3.0, 2.5, 2.0])
ROUNDING = 1e-12  # [-] what the final clip may remove, over the caps

angles = st.floats(-3.2, 3.2, allow_nan=False)  # a little beyond the limits too
singular_angle = st.sampled_from([0.0, np.pi, -np.pi, 1e-12, -1e-9, 2.5, -2.5, 2.0])
speed = st.floats(-20.0, 20.0, allow_nan=False)


def _yaw(angle: float) -> np.ndarray:
    return np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                     [0, 0, 1]])


def _braking(distance: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
    return np.array([braking_speed(d, a, dt) for d, a in zip(distance, accel, strict=True)])


@settings(max_examples=400, deadline=None, derandomize=True)
@given(q=st.tuples(angles, st.one_of(angles, singular_angle), st.one_of(angles, singular_angle)),
       x=st.floats(-3.0, 3.0), y=st.floats(-3.0, 3.0), yaw=st.floats(-4.0, 4.0),
       prev=st.tuples(speed, speed, speed), policy=st.sampled_from(POLICY_NAMES),
       caps=st.tuples(*[st.floats(0.05, 5.0)] * 3), accel=st.tuples(*[st.floats(0.5, 50.0)] * 3),
       mask=st.sampled_from(["planar_xy", "pose"]),
       null_gain=st.sampled_from([0.0, 0.5, 1.0, 5.0]))
def test_every_bound_holds_before_the_final_clip(q, x, y, yaw, prev, policy, caps, accel, mask,
                                                 null_gain):
    """Velocity caps, braking, acceleration: each holds on the re-solved command itself.

    The clip at the end of the law moves the command by rounding only (``clipped``),
    so every bound below holds for the command the re-solve produced.
    """
    caps, accel, q, prev = np.array(caps), np.array(accel), np.array(q), np.array(prev)
    params = ControllerParams(policy=policy, null_gain=null_gain)
    limits = Limits.create(LOWER, UPPER, caps, accel, np.zeros(3))
    solution = resolved_rate_step(THREE, q, Target([x, y, 0.0], _yaw(yaw)), prev, mask,
                                  limits, params)
    qdot, dt = solution.qdot, params.dt
    assert np.all(np.isfinite(qdot))
    assert solution.clipped <= ROUNDING
    slack = ROUNDING * caps
    # Velocity caps.
    assert np.all(np.abs(qdot) <= caps)
    # Acceleration: from the previous command taken within the caps.
    held = np.clip(prev, -caps, caps)
    assert np.all(np.abs(qdot - held) <= accel * dt + slack)
    # Braking toward each limit, unless the joint is braking as hard as a_max allows.
    up, down = _braking(UPPER - q, accel, dt), _braking(q - LOWER, accel, dt)
    assert np.all(qdot <= np.maximum(up, held - accel * dt) + slack)
    assert np.all(qdot >= np.minimum(-down, held + accel * dt) - slack)
    # Secondary motion: in the null space, within its fraction of the caps, never toward
    # a limit inside the margin.
    null = solution.qdot_null
    assert np.all(np.abs(null) <= params.null_fraction * caps + slack)
    inside_upper = q > UPPER - params.limit_margin
    inside_lower = q < LOWER + params.limit_margin
    assert np.all(null[inside_upper] <= slack[inside_upper])
    assert np.all(null[inside_lower] >= -slack[inside_lower])
    assert 0.0 <= solution.task_scale <= 1.0


@settings(max_examples=200, deadline=None, derandomize=True)
@given(q=st.tuples(angles, angles, angles), x=st.floats(-2.0, 2.0), y=st.floats(-2.0, 2.0))
def test_inside_the_box_the_command_is_the_unconstrained_one(q, x, y):
    # Caps and accelerations far above any demand: nothing saturates, the task is whole
    # (away from singularities: near one, the singularity guard caps the thin direction
    # before the box, e.g. at q = (0, 0, 6e-5), sigma_min = 2.5e-5).
    big = np.full(3, 1e4)
    limits = Limits.create(np.full(3, -50.0), np.full(3, 50.0), big, big * 1e3, np.array(q))
    solution = resolved_rate_step(THREE, np.array(q), Target([x, y, 0.0]), np.zeros(3),
                                  "planar_xy", limits, ControllerParams(policy="pinv"))
    assume(solution.scales[GUARD_NAMES.index("singularity")] == 1.0)
    assert solution.saturated == () and solution.task_scale == 1.0
    np.testing.assert_allclose(solution.qdot, solution.qdot_demanded, atol=1e-12)


def test_a_saturated_joint_is_re_solved_not_clipped():
    # The 3-link arm on an xy task, its first joint at the lower limit while the task
    # asks it to go further: the other two joints take over and the tip still moves
    # as asked (a clip would have bent the path).
    q = np.array([LOWER[0], 1.0, 0.8])
    limits = Limits.create(LOWER, UPPER, np.full(3, 5.0), np.full(3, 1e5), q)
    _, _, jacobian = THREE.update(q)
    params = ControllerParams(policy="pinv", gain=1.0)
    tip = THREE.update(q)[0][:2]
    # A target the unconstrained solution reaches by turning joint 1 down.
    unconstrained = np.linalg.pinv(jacobian[:2])
    target = tip - 0.05 * jacobian[:2, 0] / np.linalg.norm(jacobian[:2, 0])
    assert (unconstrained @ (target - tip))[0] < 0.0
    solution = resolved_rate_step(THREE, q, Target([*target, 0.0]), np.zeros(3), "planar_xy",
                                  limits, params)
    assert solution.saturated == (0,) and solution.qdot[0] == 0.0
    np.testing.assert_allclose(jacobian[:2] @ solution.qdot, solution.twist, atol=1e-12)
    assert solution.task_scale == 1.0


def test_joint_box_bounds_the_change_by_the_acceleration_cap():
    low, high, low_kind, high_kind = joint_box(np.zeros(2), np.array([0.5, 0.0]),
                                               np.full(2, -3.0), np.full(2, 3.0),
                                               np.full(2, 2.0), np.full(2, 10.0), 0.002)
    np.testing.assert_allclose(low, [0.48, -0.02])
    np.testing.assert_allclose(high, [0.52, 0.02])
    assert (low_kind == ACCELERATION).all() and (high_kind == ACCELERATION).all()


def test_joint_box_brakes_at_a_limit_and_lets_go_back():
    q = np.array([2.999999, 0.0])
    low, high, _, high_kind = joint_box(q, np.zeros(2), np.full(2, -3.0), np.full(2, 3.0),
                                        np.full(2, 1.0), np.full(2, 1e6), 0.002)
    assert high[0] < 0.01 and high_kind[0] == POSITION  # toward the limit: nearly stopped
    assert low[0] == -1.0 and high[1] == 1.0  # back, and the other joint: the caps


def test_joint_box_lets_acceleration_win_over_braking():
    # 1 rad/s toward a limit 1 mm away: braking cannot stop it; the box is the hardest
    # braking a_max allows, not a jump to the braking bound.
    low, high, _, _ = joint_box(np.array([0.999]), np.array([1.0]), np.array([-1.0]),
                                np.array([1.0]), np.array([2.0]), np.array([10.0]), 0.002)
    assert low[0] == high[0] == pytest.approx(1.0 - 10.0 * 0.002)


def test_braking_speed_stops_exactly_at_the_limit_in_the_discrete_loop():
    # At the bound every step: the joint stops on the limit, never asking for more than a dt.
    a, dt, q, upper = 10.0, 0.002, 0.0, 0.3
    speed = braking_speed(upper - q, a, dt)
    assert speed == pytest.approx(np.sqrt(2 * a * upper), rel=0.01)
    for _ in range(1000):
        bound = braking_speed(upper - q, a, dt)
        assert bound >= speed - a * dt - 1e-12
        speed = bound
        q += speed * dt
    assert q <= upper + 1e-12 and upper - q < 1e-6 and speed < 1e-3


# -- each guard's own bound, where the final clip cannot mask it (issue 11 point 15) ----------
# The law ends with a clip to the joint box (for rounding); a property "|q_dot| <= cap"
# would test that clip. test_every_bound_holds_before_the_final_clip checks the box itself;
# these check the promises the docs state for each guard, and the guards' edges exactly.

TWO = PlanarKinematics((1.0, 1.0))
SPEED = settings(max_examples=200, deadline=None, derandomize=True, database=None)


def _box_limits(n: int, cap: float = 2.0, accel: float = 10.0) -> Limits:
    return Limits.create(np.full(n, -3.0), np.full(n, 3.0), np.full(n, cap), np.full(n, accel),
                         np.zeros(n))


@SPEED
@given(d=st.one_of(st.floats(0.0, 10.0), st.sampled_from([1e-12, 1e-6, 1e-4, 0.01, 0.1])),
       accel=st.floats(0.1, 1000.0), dt=st.sampled_from([0.001, 0.002, 0.01]))
def test_the_discrete_brake_never_exceeds_sqrt_2ad(d, accel, dt):
    # The docs' bound on the speed toward a limit d away (control-law.md, step 7).
    assert braking_speed(d, accel, dt) <= np.sqrt(2.0 * accel * d) * (1 + 1e-12)


@SPEED
@given(d=st.one_of(st.floats(1e-9, 0.19), st.sampled_from([1e-6, 1e-4, 0.01, 0.1])),
       q2=st.floats(-2.0, 2.0), x=st.floats(-2.5, 2.5), y=st.floats(-2.5, 2.5),
       fraction=st.floats(0.0, 1.0), prev2=st.floats(-2.0, 2.0),
       side=st.sampled_from([1.0, -1.0]), policy=st.sampled_from(POLICY_NAMES))
def test_the_law_brakes_toward_a_limit_within_sqrt_2ad(d, q2, x, y, fraction, prev2, side,
                                                       policy):
    # Joint 1 is d from a limit, inside the braking distance cap^2 / (2 a) = 0.2 rad: its
    # command toward the limit stays within sqrt(2 a d) whenever the previous one did.
    q = np.array([side * (3.0 - d), q2])
    bound = float(np.sqrt(2.0 * 10.0 * d))
    prev = np.array([side * fraction * bound, prev2])
    solution = resolved_rate_step(TWO, q, Target([x, y, 0.0]), prev, "planar_xy",
                                  _box_limits(2), ControllerParams(policy=policy))
    assert side * solution.qdot[0] <= bound * (1 + 1e-12) + 1e-300


@SPEED
@given(q=st.tuples(*[st.floats(-2.5, 2.5)] * 3), x=st.floats(-2.5, 2.5),
       y=st.floats(-2.5, 2.5), prev=st.tuples(speed, speed, speed),
       policy=st.sampled_from(POLICY_NAMES), cap=st.floats(0.1, 5.0))
def test_the_previous_command_counts_as_clipped_to_the_caps(q, x, y, prev, policy, cap):
    # A previous command beyond the caps (another controller's, a restored state) gives
    # the same command, to the bit, as that command clipped.
    lim, prev = _box_limits(3, cap=cap), np.array(prev)
    args = (THREE, np.array(q), Target([x, y, 0.0]))
    params = ControllerParams(policy=policy)
    raw = resolved_rate_step(*args, prev, "planar_xy", lim, params)
    clipped = resolved_rate_step(*args, np.clip(prev, -cap, cap), "planar_xy", lim, params)
    np.testing.assert_array_equal(raw.qdot, clipped.qdot)


@SPEED
@given(q=st.tuples(st.floats(-2.0, 2.0), st.one_of(st.floats(0.3, 2.5), st.floats(-2.5, -0.3))),
       x=st.floats(-2.5, 2.5), y=st.floats(-2.5, 2.5), cap=st.floats(0.01, 0.5))
def test_the_caps_keep_the_tcp_on_its_path(q, x, y, cap):
    # Far from singularities and limits, with an acceleration that never binds, only the
    # caps act: the task is re-solved or scaled, its direction kept (J q_dot parallel to
    # the guarded twist), and the fastest joint runs at its cap.
    solution = resolved_rate_step(TWO, np.array(q), Target([x, y, 0.0]), np.zeros(2),
                                  "planar_xy", _box_limits(2, cap=cap, accel=1e9),
                                  ControllerParams())
    assume(solution.binding == "velocity_cap")  # within the caps: nothing to check here
    tip = TWO.update(np.array(q))[2][:2] @ solution.qdot
    twist = solution.twist
    assert abs(tip[0] * twist[1] - tip[1] * twist[0]) <= 1e-9 * np.linalg.norm(tip) * \
        np.linalg.norm(twist)
    assert tip @ twist > 0.0
    assert np.max(np.abs(solution.qdot)) == pytest.approx(cap, rel=1e-12)


@SPEED
@given(q1=st.floats(-2.5, 2.5), q2=st.one_of(st.floats(-0.05, 0.05),
                                              st.sampled_from([0.0, 1e-6, -1e-4, 0.01])),
       x=st.floats(-2.5, 2.5), y=st.floats(-2.5, 2.5), policy=st.sampled_from(POLICY_NAMES),
       singular_speed=st.floats(0.05, 1.0))
def test_the_singularity_guard_holds_the_speed_along_a_thin_direction(q1, q2, x, y, policy,
                                                                     singular_speed):
    # Near the stretched singularity (q2 ~ 0), caps and accelerations out of reach: along
    # each right singular vector whose sigma is thin (and within the rank), the joint
    # speed is at most singular_speed.
    params = ControllerParams(policy=policy, singular_speed=singular_speed)
    solution = resolved_rate_step(TWO, np.array([q1, q2]), Target([x, y, 0.0]), np.zeros(2),
                                  "planar_xy", _box_limits(2, cap=100.0, accel=1e9), params)
    thin = [i for i, sigma in enumerate(solution.sigma)
            if params.pinv_eps <= sigma < params.sigma_guard]
    assume(thin)
    for i in thin:
        assert abs(float(solution.Vt[i] @ solution.qdot)) <= singular_speed * (1 + 1e-9)


def test_the_singularity_cap_starts_strictly_below_the_threshold():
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
