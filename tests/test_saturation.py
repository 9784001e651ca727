"""The joint box and the task re-solved in it: every bound on the law's output, before the clip."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from rrc.law.guards import GUARD_NAMES
from rrc.law.inverse_policies import POLICY_CODES, inverse_gains
from rrc.law.joint_box import (
    ACCELERATION,
    LIMIT_APPROACH_TIME,
    POSITION,
    VELOCITY,
    braking_speed,
    final_approach,
    joint_box,
    limit_speed,
)
from rrc.law.names import POLICY_NAMES
from rrc.law.params import ControllerParams
from rrc.law.resolved_rate import Limits, resolved_rate_step
from rrc.law.saturation import (
    NO_CONSTRAINT,
    _ratio,
    _task_scale,
    brake_for_rows,
    solve_in_box,
)
from rrc.law.svd import decompose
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
@example(q=(0.0, -2.5, 0.0), x=0.0, y=0.0, yaw=0.0, prev=(0.0, 0.0625, 0.0), policy="pinv",
         caps=(1.0, 1.0, 0.0625), accel=(19.0, 32.0, 23.0), mask="planar_xy",
         null_gain=0.0)  # joint 2 on its limit, moving away: commanded back, -0.001 rad/s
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
    # Braking toward each limit, unless the joint is braking as hard as a_max allows: the
    # servo's reference (where it is heading, q + lag qdot_prev, params.tracking_lag) can
    # still stop before the limit, or the joint is on its final line from q. (From q alone,
    # a joint on its limit but moving away may be commanded back toward it: its reference
    # lies lag x speed inside. A survey of 8 x the examples found that: 0.001 rad/s.)
    lag = params.tracking_lag
    heading = q + lag * held
    up = np.maximum(_braking(UPPER - heading, accel, dt),
                    [final_approach(d, a, lag) for d, a in zip(UPPER - q, accel, strict=True)])
    down = np.maximum(_braking(heading - LOWER, accel, dt),
                      [final_approach(d, a, lag) for d, a in zip(q - LOWER, accel, strict=True)])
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



# The re-solve itself (``saturation.solve_in_box``), against independent computations.

def _solve(jacobian, twist, low, high, rows=None, bounds=None, kind=VELOCITY, z=None,
           null=0.0):
    m, n = jacobian.shape
    rows = np.zeros((0, n)) if rows is None else np.atleast_2d(rows).astype(float)
    bounds = np.zeros(0) if bounds is None else np.atleast_1d(bounds).astype(float)
    U, sigma, Vt = decompose(jacobian)
    gains, _ = inverse_gains(sigma, POLICY_CODES["pinv"], 1e-6, 0.0, 0.0, 0.0)
    kinds = np.full(n, kind, dtype=np.int64)
    z = np.zeros(n) if z is None else z
    return solve_in_box(jacobian, twist, low, high, kinds, kinds, rows, bounds, z,
                        np.full(n, -null), np.full(n, null), U, sigma, Vt, gains,
                        POLICY_CODES["pinv"], 1e-6, 0.0, 0.0, 0.0)


def _random_task(seed, m=2, n=4):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((m, n)), rng.standard_normal(m)


@pytest.mark.parametrize("seed", range(8))
def test_a_joint_past_its_cap_is_fixed_there_and_the_others_do_the_task_exactly(seed):
    jacobian, twist = _random_task(seed)
    free_solution = np.linalg.pinv(jacobian) @ twist
    j = int(np.argmax(np.abs(free_solution)))
    cap = 0.5 * abs(free_solution[j])
    low, high = np.full(4, -1e3), np.full(4, 1e3)
    low[j], high[j] = -cap, cap
    # Independently: joint j at its bound, the rest by the pseudo-inverse of their columns.
    fixed = np.sign(free_solution[j]) * cap
    others = np.delete(np.arange(4), j)
    expected = np.zeros(4)
    expected[j] = fixed
    expected[others] = np.linalg.pinv(jacobian[:, others]) @ (twist - jacobian[:, j] * fixed)
    qdot, scale, free, active, critical, first, null, _ = _solve(jacobian, twist, low, high)
    np.testing.assert_allclose(first, free_solution, atol=1e-12)
    np.testing.assert_allclose(qdot, expected, atol=1e-12)
    np.testing.assert_allclose(jacobian @ qdot, twist, atol=1e-12)
    assert scale == 1.0 and critical == NO_CONSTRAINT and active.shape == (0,)
    assert list(free) == [k != j for k in range(4)]
    np.testing.assert_array_equal(null, 0.0)


@pytest.mark.parametrize("seed", range(8))
def test_without_an_in_box_solution_the_task_is_scaled_keeping_its_direction(seed):
    jacobian, twist = _random_task(seed, m=2, n=3)
    caps = np.full(3, 0.05 * np.abs(np.linalg.pinv(jacobian) @ twist).max())
    qdot, scale, free, _, critical, _, _, _ = _solve(jacobian, 10 * twist, -caps, caps)
    assert 0.0 < scale < 1.0
    np.testing.assert_allclose(jacobian @ qdot, scale * 10 * twist, atol=1e-12)
    assert np.all(np.abs(qdot) <= caps * (1 + 1e-12))
    assert not free.all() and 0 <= critical < 3
    # The largest such scale: a linear program over (q_dot, s), solved independently.
    from scipy.optimize import linprog

    cost = np.zeros(4)
    cost[3] = -1.0
    equal = np.hstack((jacobian, -(10 * twist)[:, None]))
    best = linprog(cost, A_eq=equal, b_eq=np.zeros(2),
                   bounds=[(-c, c) for c in caps] + [(0.0, 1.0)], method="highs")
    assert best.status == 0
    assert scale == pytest.approx(best.x[3], rel=1e-6)


@pytest.mark.parametrize("seed", range(8))
def test_a_broken_row_is_met_exactly_with_the_task_min_norm(seed):
    jacobian, twist = _random_task(seed)
    free_solution = np.linalg.pinv(jacobian) @ twist
    row = np.random.default_rng(100 + seed).standard_normal(4)
    bound = row @ free_solution + 0.5  # the unconstrained command breaks it
    big = np.full(4, 1e3)
    qdot, scale, free, active, critical, _, _, _ = _solve(jacobian, twist, -big, big, row,
                                                          bound)
    # Task and row as equalities: the minimum-norm solution of the stacked system.
    expected = np.linalg.pinv(np.vstack((jacobian, row))) @ np.append(twist, bound)
    np.testing.assert_allclose(qdot, expected, atol=1e-10)
    assert row @ qdot == pytest.approx(bound, abs=1e-10)
    assert scale == 1.0 and free.all() and list(active) == [True]
    # A row the command already meets stays inactive and changes nothing.
    qdot, _, _, active, _, _, _, _ = _solve(jacobian, twist, -big, big, row, bound - 1.0)
    np.testing.assert_allclose(qdot, free_solution, atol=1e-12)
    assert list(active) == [False]


def test_a_row_and_a_cap_together_are_both_met():
    jacobian, twist = _random_task(3, m=2, n=4)
    free_solution = np.linalg.pinv(jacobian) @ twist
    row = np.array([1.0, -0.5, 0.25, 0.3])
    bound = row @ free_solution + 0.2
    caps = np.full(4, 1e3)
    caps[0] = 0.5 * abs(free_solution[0])
    qdot, scale, free, active, _, _, _, _ = _solve(jacobian, twist, -caps, caps, row, bound)
    assert row @ qdot >= bound - 1e-10
    assert np.all(np.abs(qdot) <= caps * (1 + 1e-12))
    np.testing.assert_allclose(jacobian @ qdot, scale * twist, atol=1e-10)
    assert scale > 0.0


def test_secondary_motion_rides_in_the_null_space_within_its_bounds():
    jacobian, twist = _random_task(5, m=2, n=4)
    z = np.array([1.0, -2.0, 0.5, 3.0])
    big = np.full(4, 1e3)
    qdot, scale, _, _, _, _, null, null_scale = _solve(jacobian, twist, -big, big, z=z,
                                                       null=0.1)
    np.testing.assert_allclose(jacobian @ null, 0.0, atol=1e-12)
    assert np.abs(null).max() == pytest.approx(0.1, rel=1e-12)  # scaled onto its bound
    projected = (np.eye(4) - np.linalg.pinv(jacobian) @ jacobian) @ z
    np.testing.assert_allclose(null, null_scale * projected, atol=1e-12)
    np.testing.assert_allclose(qdot, np.linalg.pinv(jacobian) @ twist + null, atol=1e-12)
    assert scale == 1.0 and 0.0 < null_scale < 1.0


def test_a_position_limit_keeps_the_task_moving_in_the_remaining_joints():
    # A joint at a position limit (a lasting bound) blocking the task's direction:
    # instead of scaling the task to ~0, the remaining joints do its least-squares part.
    jacobian = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    twist = np.array([1.0, 1.0])
    low, high = np.array([-1.0, -1.0, -1.0]), np.array([0.0, 1.0, 1.0])
    qdot, scale, free, _, _, first, _, _ = _solve(jacobian, twist, low, high, kind=POSITION)
    np.testing.assert_allclose(qdot, [0.0, 0.5, 0.5], atol=1e-12)
    full = twist @ jacobian @ first
    assert scale == pytest.approx(twist @ jacobian @ qdot / full)
    assert scale == pytest.approx(0.5)
    assert not free[0]
    # The same bound as a velocity cap (transient): the task is scaled, direction kept.
    qdot, scale, _, _, _, _, _, _ = _solve(jacobian, twist, low, high, kind=VELOCITY)
    np.testing.assert_allclose(qdot, 0.0, atol=1e-12)
    assert scale == 0.0


def test_brake_for_rows_sends_each_joint_along_the_broken_rows():
    rows = np.array([[1.0, -2.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                     [0.0, 0.0, 0.0, 1.0]])
    qdot = np.array([0.5, 0.2, 0.0, 0.9])
    bounds = np.array([5.0, -10.0, 1e-12, 0.0])  # broken; held; met to the tolerance
    low, high = np.full(4, -1.0), np.array([1.0, 1.0, 0.25, 0.5])
    out = brake_for_rows(qdot, rows, bounds, low, high)
    np.testing.assert_array_equal(out, [1.0, -1.0, 0.0, 0.5])  # along row 0; the rest clipped
    # Two broken rows pulling one joint both ways: their sum decides.
    pull = np.array([[3.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]])
    out = brake_for_rows(np.zeros(4), pull, np.array([1.0, 1.0]), low, high)
    np.testing.assert_array_equal(out, [1.0, 0.0, 0.0, 0.0])
    qdot[2] = 0.3
    bounds[3] = 2.0  # row 3 broken too
    bounds[0] = 0.0  # row 0 held now
    out = brake_for_rows(qdot, rows, bounds, low, high)
    np.testing.assert_array_equal(out, [0.5, 0.2, 0.25, 0.5])
    low[3], high[3] = 0.6, 0.8  # joint 3 below the box, on no broken row: clipped up
    out = brake_for_rows(np.array([0.5, 0.2, 0.3, -0.9]), rows[2:3], np.array([1.0]), low,
                         high)
    np.testing.assert_array_equal(out, [0.5, 0.2, 0.25, 0.6])


def _scale(p, t, low, high, free=None, rows=None, bounds=None, active=None):
    n = len(p)
    rows = np.zeros((0, n)) if rows is None else np.atleast_2d(rows).astype(float)
    bounds = np.zeros(0) if bounds is None else np.atleast_1d(bounds).astype(float)
    free = np.ones(n, dtype=np.bool_) if free is None else np.array(free)
    active = np.zeros(rows.shape[0], dtype=np.bool_) if active is None else np.array(active)
    return _task_scale(np.array(p, float), np.array(t, float), np.array(low, float),
                       np.array(high, float), free, rows, bounds, active)


def test_task_scale_is_the_first_bound_met_along_the_task_and_names_it():
    low, high = [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]
    assert _scale([0.0, 0.0, 0.0], [2.0, -1.0, 0.5], low, high) == (0.5, 0, 1)
    assert _scale([0.0, 0.0, 0.0], [2.0, -4.0, 0.5], low, high) == (0.25, 1, -1)
    assert _scale([0.5, 0.0, 0.0], [1.0, 0.0, 0.0], low, high) == (0.5, 0, 1)
    assert _scale([0.0, 0.5, 0.0], [0.0, -3.0, 0.0], low, high) == (0.5, 1, -1)
    # Nothing reached within s <= 1: scale 1, the joint that would be met first named.
    assert _scale([0.0, 0.0, 0.0], [0.5, -0.25, 0.0], low, high) == (1.0, 0, 1)
    # A fixed joint is not looked at; a still joint inside the box neither.
    assert _scale([0.0, 0.0, 0.0], [2.0, -1.0, 0.0], low, high,
                  free=[False, True, True]) == (1.0, 1, -1)
    assert _scale([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], low, high) == (1.0, NO_CONSTRAINT, 0)
    # Rows: one the task runs into caps the scale; one it moves away from does not.
    rows = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert _scale([0.0, 0.0, 0.0], [-0.5, 0.5, 0.0], low, high, rows=rows,
                  bounds=[-0.3, -0.1]) == (pytest.approx(0.6), 3, 0)
    # An active row is not a limit any more.
    assert _scale([0.0, 0.0, 0.0], [-0.5, 0.5, 0.0], low, high, rows=rows,
                  bounds=[-0.3, -0.1], active=[True, False]) == (1.0, 0, -1)
    # A broken row the task repairs from s = 0.4 on: feasible from there, scale 1.
    assert _scale([0.0, 0.0, 0.0], [0.5, 0.0, 0.0], low, high, rows=rows[:1],
                  bounds=[0.2]) == (1.0, 0, 1)


def test_task_scale_when_no_scale_is_feasible_names_what_lies_furthest_out():
    low, high = [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]
    # A still joint outside the box: out whatever s; the furthest out at s = 1 is named.
    assert _scale([1.5, 0.0, 0.0], [0.0, 0.0, 0.0], low, high) == (-1.0, 0, 1)
    assert _scale([-1.2, 0.0, 1.1], [0.0, 0.0, 0.5], low, high) == (-1.0, 2, 1)
    assert _scale([-1.5, 0.0, 1.1], [0.0, 0.0, 0.0], low, high) == (-1.0, 0, -1)
    # Out of the box at s = 0 and moving further out.
    assert _scale([0.0, -1.1, 0.0], [0.0, -0.5, 0.0], low, high) == (-1.0, 1, -1)
    # A row a still task cannot repair, then one repaired only beyond s = 1.
    rows = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert _scale([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], low, high, rows=rows,
                  bounds=[-1.0, 0.5]) == (-1.0, 4, 0)
    assert _scale([0.0, 0.0, 0.0], [0.0, 0.2, 0.0], low, high, rows=rows,
                  bounds=[-1.0, 0.5]) == (-1.0, 4, 0)
    # Both a joint out and a row broken: the joint comes first.
    assert _scale([0.0, 1.3, 0.0], [0.0, 0.0, 0.0], low, high, rows=rows,
                  bounds=[0.5, -1.0]) == (-1.0, 1, 1)
    # The most violated of two broken rows.
    assert _scale([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], low, high, rows=rows,
                  bounds=[0.2, 0.5]) == (-1.0, 4, 0)
    assert _scale([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], low, high, rows=rows,
                  bounds=[0.7, 0.5]) == (-1.0, 3, 0)


@pytest.mark.parametrize("seed", range(9))
def test_two_broken_rows_are_both_met_with_the_task(seed):
    jacobian, twist = _random_task(seed)
    free_solution = np.linalg.pinv(jacobian) @ twist
    rows = np.random.default_rng(200 + seed).standard_normal((2, 4))
    bounds = rows @ free_solution + 0.5
    big = np.full(4, 1e3)
    qdot, scale, free, active, _, _, _, _ = _solve(jacobian, twist, -big, big, rows, bounds)
    # Four equations in four unknowns: the stacked system's solution.
    expected = np.linalg.solve(np.vstack((jacobian, rows)), np.concatenate((twist, bounds)))
    np.testing.assert_allclose(qdot, expected, atol=1e-10)
    assert scale == 1.0 and free.all() and active.all()


def test_the_task_scale_ratio():
    assert _ratio(0.25, 0.5) == 0.5
    assert _ratio(0.7, 0.5) == 1.0 and _ratio(-0.1, 0.5) == 0.0
    assert _ratio(0.0, 0.0) == 1.0 and _ratio(0.3, -1.0) == 1.0  # the task asked nothing


def test_an_active_row_is_a_lasting_bound_the_task_goes_on_beside():
    # A damper row blocking half the task (q_dot_0 <= 0): the other half still moves at
    # full speed, rather than the whole task scaled to 0 for as long as the row holds.
    jacobian, twist = np.eye(2), np.array([1.0, 1.0])
    big = np.full(2, 1e3)
    qdot, scale, _, active, _, _, _, _ = _solve(jacobian, twist, -big, big,
                                                np.array([[-1.0, 0.0]]), np.array([0.0]))
    np.testing.assert_allclose(qdot, [0.0, 1.0], atol=1e-12)
    assert list(active) == [True] and scale == pytest.approx(0.5)


def _intervals(p, t, low, high, free, rows, bounds, active):
    """Independently: each constraint's interval of s, as (start, end, critical, side)."""
    out = []
    for j in range(len(p)):
        if not free[j]:
            continue
        if t[j] != 0.0:
            ends = sorted(((low[j] - p[j]) / t[j], (high[j] - p[j]) / t[j]))
            out.append((ends[0], ends[1], j, 1 if t[j] > 0.0 else -1))
        elif not low[j] <= p[j] <= high[j]:
            out.append((np.inf, -np.inf, j, 1 if p[j] > high[j] else -1))
    for k in range(len(bounds)):
        if active[k]:
            continue
        a, c = rows[k] @ t, rows[k] @ p - bounds[k]
        if a < 0.0:
            out.append((-np.inf, -c / a, len(p) + k, 0))
        elif a > 0.0:
            out.append((-c / a, np.inf, len(p) + k, 0))
        elif c < 0.0:
            out.append((np.inf, -np.inf, len(p) + k, 0))
    return out


@pytest.mark.parametrize("seed", range(60))
def test_task_scale_against_the_intervals_of_each_constraint(seed):
    rng = np.random.default_rng(seed)
    n, r = 4, 3
    p, t = rng.uniform(-1.0, 1.0, n), rng.uniform(-2.0, 2.0, n)
    low, high = -rng.uniform(0.2, 1.5, n), rng.uniform(0.2, 1.5, n)
    t[rng.integers(n)] = 0.0  # a still joint, in or out of the box
    free = rng.random(n) < 0.8
    rows, bounds = rng.standard_normal((r, n)), rng.uniform(-1.5, 0.5, r)
    active = rng.random(r) < 0.3
    if seed % 2:  # p inside the box and the rows mostly held: a feasible scale, mostly
        p, bounds = 0.5 * rng.uniform(low, high), bounds - 1.0
    scale, critical, side = _scale(p, t, low, high, free, rows, bounds, active)
    intervals = _intervals(p, t, low, high, free, rows, bounds, active)
    start = max([0.0] + [i[0] for i in intervals])
    end = min([np.inf] + [i[1] for i in intervals])
    if start <= min(end, 1.0) and end >= 0.0:
        assert scale == pytest.approx(min(end, 1.0), rel=1e-12)
        limiting = min(intervals, key=lambda i: i[1], default=None)
        if limiting is None or limiting[1] == np.inf:
            assert critical == NO_CONSTRAINT
        else:
            assert (critical, side) == limiting[2:]
        return
    assert scale == -1.0
    # The joint furthest out of the box at s = 1, else the most violated row.
    value = p + t
    outside = np.where(free, np.maximum(value - high, low - value), 0.0)
    if outside.max() > 0.0:
        j = int(np.argmax(outside))
        assert (critical, side) == (j, 1 if value[j] > high[j] else -1)
    else:
        short = np.where(active, 0.0, bounds - rows @ value)
        assert short.max() > 0.0 and (critical, side) == (n + int(np.argmax(short)), 0)


def test_task_scale_at_the_tolerance_edges():
    low, high = [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]
    # A still joint exactly on a side of the box is in it.
    assert _scale([-1.0, 0.0, 0.0], [0.0, 0.5, 0.0], low, high) == (1.0, 1, 1)
    assert _scale([1.0, 0.0, 0.0], [0.0, 0.5, 0.0], low, high) == (1.0, 1, 1)
    # A row the task does not move, met exactly or to within the tolerance, holds.
    row = np.array([[0.0, 0.0, 1.0]])
    assert _scale([0.0, 0.0, 0.0], [0.5, 0.0, 0.0], low, high, rows=row,
                  bounds=[0.0]) == (1.0, 0, 1)
    assert _scale([0.0, 0.0, 0.0], [0.5, 0.0, 0.0], low, high, rows=row,
                  bounds=[5e-13]) == (1.0, 0, 1)


def test_the_re_solve_inverts_the_remaining_joints_with_the_policys_damping():
    jacobian, twist = _random_task(4, m=2, n=3)
    free_solution = np.linalg.pinv(jacobian) @ twist
    j = int(np.argmax(np.abs(free_solution)))
    caps = np.full(3, 1e3)
    caps[j] = 0.5 * abs(free_solution[j])
    U, sigma, Vt = decompose(jacobian)
    damping = 0.3
    gains, _ = inverse_gains(sigma, POLICY_CODES["dls"], 1e-6, damping, 0.0, 0.0)
    kinds = np.full(3, VELOCITY, dtype=np.int64)
    qdot = solve_in_box(jacobian, twist, -caps, caps, kinds, kinds, np.zeros((0, 3)),
                        np.zeros(0), np.zeros(3), np.zeros(3), np.zeros(3), U, sigma, Vt,
                        gains, POLICY_CODES["dls"], 1e-6, damping, 0.0, 0.0)[0]
    # Damped first: whether joint j saturates is read from the damped command.
    first = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping**2 * np.eye(2), twist)
    assert abs(first[j]) > caps[j]
    fixed = np.sign(first[j]) * caps[j]
    others = np.delete(np.arange(3), j)
    rest = jacobian[:, others]
    expected = np.zeros(3)
    expected[j] = fixed
    expected[others] = rest.T @ np.linalg.solve(rest @ rest.T + damping**2 * np.eye(2),
                                                twist - jacobian[:, j] * fixed)
    np.testing.assert_allclose(qdot, expected, atol=1e-12)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(distance=st.one_of(st.floats(-1.0, 10.0), st.sampled_from([0.0, 1e-9, 1e-4, 0.0125])),
       a=st.floats(0.1, 1000.0), dt=st.sampled_from([0.001, 0.002, 0.01]))
def test_the_limit_speed_is_the_brake_or_slower_and_linear_near_the_limit(distance, a, dt):
    tau = LIMIT_APPROACH_TIME
    speed = limit_speed(distance, a, dt)
    assert 0.0 <= speed <= braking_speed(distance, a, dt) * (1 + 1e-12)
    assert speed <= max(distance, 0.0) / tau * (1 + 1e-12)
    if distance <= a * tau * tau:
        assert speed == pytest.approx(max(distance, 0.0) / tau, rel=1e-12)
    else:  # never slower than the brake toward a point a tau^2 / 2 before the limit
        assert speed >= np.sqrt(2 * a * (distance - 0.5 * a * tau * tau)) - a * dt - 1e-12


@pytest.mark.parametrize("a", [0.5, 10.0, 50.0])
def test_the_limit_speed_at_the_end_of_its_line_is_still_the_line(a):
    """At exactly a_max T^2 from the limit the bound is the line's a_max T (the brake
    toward a_max T^2 / 2 before the limit would give its discrete value, ~2 % less)."""
    tau = LIMIT_APPROACH_TIME
    assert limit_speed(a * tau * tau, a, 0.002) == pytest.approx(a * tau, rel=1e-12)
    assert braking_speed(0.5 * a * tau * tau, a, 0.002) < 0.99 * a * tau


@pytest.mark.parametrize("a", [0.5, 10.0, 50.0, 1000.0])
@pytest.mark.parametrize("room", [0.003, 0.5])
def test_at_the_limit_speed_every_step_a_joint_closes_in_exponentially_within_a_max(a, room):
    """Following the bound from it, a joint never asks for more than a_max dt, never
    passes its limit, and closes in on it as exp(-t / LIMIT_APPROACH_TIME) at the end."""
    dt, q, upper = 0.002, 0.0, room
    speed = limit_speed(upper - q, a, dt)
    for _ in range(round(3.0 / dt)):
        bound = limit_speed(upper - q, a, dt)
        assert bound >= speed - a * dt * (1 + 1e-9)
        speed = bound
        q += speed * dt
        assert q <= upper
    left = upper - q
    assert 0.0 < left < 1e-6
    # the last steps: the gap shrinks by (1 - dt / tau) a step
    assert limit_speed(left, a, dt) == pytest.approx(left / LIMIT_APPROACH_TIME, rel=1e-12)


@pytest.mark.parametrize("distance", [1e-7, 3e-5, 0.01, 0.3, 2.0])
def test_braking_speed_inverts_the_discrete_stopping_distance(distance):
    a, dt = 10.0, 0.002
    u = a * dt
    v = braking_speed(distance, a, dt)
    k = np.floor(v / u)
    assert dt * ((k + 1) * v - u * k * (k + 1) / 2) == pytest.approx(distance, rel=1e-9)


def test_limit_box_brakes_from_q_without_a_lag_and_from_the_heading_with_one():
    from rrc.law.joint_box import limit_box, limit_speed

    args = (np.array([-1.0]), np.array([1.0]), np.array([2.0]), np.array([10.0]), 0.002)
    q, prev = np.array([0.8]), np.array([1.0])
    _, high, _, kind = limit_box(q, prev, *args)  # no lag given: braked from q itself
    assert high[0] == limit_speed(1.0 - 0.8, 10.0, 0.002) and kind[0] == POSITION
    _, lagged, _, _ = limit_box(q, prev, *args, 0.05)  # heading 0.8 + 0.05 x 1.0
    assert lagged[0] == limit_speed(1.0 - (0.8 + 0.05 * 1.0), 10.0, 0.002)
    low, _, _, _ = limit_box(-q, -prev, *args, 0.05)  # toward the lower limit the same
    assert low[0] == -lagged[0]


def test_limit_box_counts_the_final_approach_from_q_with_a_lag():
    # 5 mm from the upper limit at 0.1 rad/s: from the heading 0.02 x 0.1 rad nearer, the
    # final line would allow (0.005 - 0.002) / 0.05 = 0.06 rad/s; it counts from q, 0.1.
    # A servo on that line leads its joint by 0.02 x 0.1 = 0.002 rad, short of the limit.
    from rrc.law.joint_box import LIMIT_APPROACH_TIME, final_approach, limit_box, limit_speed

    args = (np.array([-1.0]), np.array([1.0]), np.array([2.0]), np.array([10.0]), 0.002)
    q, prev = np.array([0.995]), np.array([0.1])
    assert limit_speed(0.005 - 0.002, 10.0, 0.002) == pytest.approx(0.06)
    _, high, _, kind = limit_box(q, prev, *args, 0.02)
    assert high[0] == pytest.approx(0.005 / LIMIT_APPROACH_TIME) and kind[0] == POSITION
    low, _, _, _ = limit_box(-q, -prev, *args, 0.02)
    assert low[0] == -high[0]
    # A lag over half the approach time slows the line: the servo leads by at most d / 2.
    assert final_approach(0.005, 10.0, 0.04) == pytest.approx(0.005 / 0.08)
    assert 0.04 * final_approach(0.005, 10.0, 0.04) <= 0.005 / 2
    # Without a lag the box is limit_speed alone: just beyond the line (d = 1.01 a T^2) the
    # discrete braking speed lies below the line's end a T, and is the bound.
    d = 1.01 * 10.0 * LIMIT_APPROACH_TIME**2
    assert limit_speed(d, 10.0, 0.002) < final_approach(d, 10.0, 0.0)
    _, high, _, _ = limit_box(np.array([1.0 - d]), np.array([0.0]), *args)
    assert high[0] == pytest.approx(limit_speed(d, 10.0, 0.002), abs=1e-12)
    assert high[0] < final_approach(d, 10.0, 0.0) - 1e-3
    # The line ends at a T, where braking from 2 a T^2 / 2 takes over; none beyond a limit.
    assert final_approach(1.0, 10.0, 0.0) == pytest.approx(10.0 * LIMIT_APPROACH_TIME)
    assert final_approach(-0.01, 10.0, 0.02) == 0.0


def test_limit_box_brakes_as_hard_as_allowed_toward_either_limit():
    from rrc.law.joint_box import limit_box

    args = (np.array([-1.0]), np.array([1.0]), np.array([2.0]), np.array([10.0]), 0.002)
    low, high, low_kind, _ = limit_box(np.array([-0.999]), np.array([-1.0]), *args)
    assert low[0] == pytest.approx(-1.0 + 10.0 * 0.002) and low_kind[0] == POSITION
    _, high, _, high_kind = limit_box(np.array([0.999]), np.array([1.0]), *args)
    assert high[0] == pytest.approx(1.0 - 10.0 * 0.002) and high_kind[0] == POSITION
