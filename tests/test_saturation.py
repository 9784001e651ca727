"""The joint box and the task re-solved in it: every bound on the law's output, before the clip."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rrc.law.guards import GUARD_NAMES
from rrc.law.joint_box import ACCELERATION, POSITION, braking_speed, joint_box
from rrc.law.names import POLICY_NAMES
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

