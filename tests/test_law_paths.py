"""The law's inner paths on hand-built arms (issue 11 point 15: the mutation check's gaps).

The fast tests of the law ran on closed-form planar arms where most of ``_law`` and of the
re-solve is never reached: the goal-aware singularity guard's inner branches, the second
re-solve (secondary motion dropped, or the box narrowed to the acceleration window), the
law with damper rows, the reporting of what bound the command. The mutation check's
survivors there (docs/testing.md) said "needs a test"; these are those tests.

An arm here is a constant Jacobian and a hand-built ``dJ/dt`` (``HandBuilt``): every number
the law reads is chosen, so each expectation follows from the law's definitions (the
guard's caps and scale, the SNS re-solve, the box and its segment) computed here on its
own, never from what the law printed. Each test is fast in pure Python too (the mutation
check runs them with ``NUMBA_DISABLE_JIT=1``).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from rrc.law.guards import GUARD_NAMES, SADDLE_FRACTION
from rrc.law.inverse_policies import POLICY_CODES, inverse_gains
from rrc.law.joint_box import POSITION, VELOCITY
from rrc.law.null_space import secondary_motion
from rrc.law.params import ControllerParams
from rrc.law.resolved_rate import (
    LEVEL_SIGMA_RATE,
    PROGRESS_TOLERANCE,
    Constraints,
    Limits,
    resolved_rate_step,
)
from rrc.law.saturation import solve_in_box
from rrc.law.svd import decompose
from rrc.law.task import Target

SINGULARITY, POSITION_LIMIT, VELOCITY_CAP, ACCELERATION_GUARD, COLLISION = range(5)
assert GUARD_NAMES[COLLISION] == "collision"
TIGHT = dict(rtol=1e-12, atol=1e-12)


class HandBuilt:
    """An arm with a constant Jacobian [task units / rad] at the origin.

    ``rates[j]`` (6, n) is dJ/dq_j, so dJ/dt along ``qdot`` is ``sum_j qdot_j rates[j]``.
    """

    def __init__(self, jacobian, rates=None):
        jacobian = np.atleast_2d(np.asarray(jacobian, dtype=float))
        m, n = jacobian.shape
        self.jacobian = np.zeros((6, n))
        self.jacobian[:m] = jacobian
        self.rates = np.zeros((n, 6, n)) if rates is None else np.asarray(rates, dtype=float)

    def placement_and_jacobian(self, q):
        return np.eye(4), self.jacobian.copy()

    def jacobian_time_variation(self, q, qdot):
        return np.tensordot(qdot, self.rates, axes=1)


def _limits(n, cap=100.0, accel=1e9, lower=-10.0, upper=10.0, posture=None) -> Limits:
    def full(value):
        return np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()

    return Limits.create(full(lower), full(upper), full(cap), full(accel),
                         np.zeros(n) if posture is None else full(posture))


def _params(**overrides) -> ControllerParams:
    """Gain 4 (dyadic twists), no task-speed limit, no posture pull unless asked."""
    base = dict(policy="pinv", gain=4.0, max_linear_speed=1e6, null_gain=0.0)
    return ControllerParams(**{**base, **overrides})


def _step(arm, twist, limits, params, q=None, prev=None, constraints=None):
    """One law step on the xy task whose twist is ``twist`` (target = twist / gain)."""
    n = arm.jacobian.shape[1]
    target = np.zeros(3)
    target[:2] = np.asarray(twist, dtype=float) / params.gain
    return resolved_rate_step(arm, np.zeros(n) if q is None else np.asarray(q, float),
                              Target(target), np.zeros(n) if prev is None else
                              np.asarray(prev, float), "planar_xy", limits, params, constraints)


def _thin_rates(n, curve):
    """dJ/dq of the second joint, whose second column is ``curve``: moving along that joint
    (the thin direction of ``diag(1, s)``) curves the task by ``curve`` per rad^2."""
    rates = np.zeros((n, 6, n))
    rates[1, :2, 1] = curve
    return rates


# -- the goal-aware singularity guard, as the law runs it -----------------------------------


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("case", ["reachable", "partly", "leaving", "level"])
def test_a_thin_direction_is_inverted_exactly_as_far_as_the_error_can_go_before_it(sign, case):
    """``J = diag(1, s)``, s = 0.02 < sigma_guard, dls damping: along the thin direction
    the gain moves from the damped ``g`` toward ``1 / s`` by ``min(1, s^2 / (2 k e))``
    (k = |u^T dJ/dt v v|, how fast sigma falls per rad, e the error along u) while
    approaching; leaving, the damped gain stays; level (k = 0: sigma does not change
    along v, neither approached nor left), exact. The caps lie above the demand, so the
    task speed along each u_i is sigma_i g_i c_i."""
    s, damping, error = 0.02, 0.01, 0.01
    k = {"reachable": 0.01, "partly": 0.05, "leaving": 0.01, "level": 0.0}[case]
    approaching = case in ("reachable", "partly")
    # sigma_rate = sign(c) u^T curve = sign(error_y) * b: negative when approaching.
    b = -sign * k if approaching else sign * k
    arm = HandBuilt([[1.0, 0.0], [0.0, s]], _thin_rates(2, [0.0, b]))
    params = _params(policy="dls", damping=damping, singular_speed=10.0, gain=5.0)
    twist = 5.0 * np.array([0.01, sign * error])
    solution = _step(arm, twist, _limits(2), params)

    damped = s / (s * s + damping * damping)
    before = min(1.0, s * s / (2.0 * k * error)) if approaching else float(case == "level")
    assert before == pytest.approx({"partly": 0.4, "leaving": 0.0}.get(case, 1.0))
    gain = damped + before * (1.0 / s - damped)
    expected = [twist[0] / (1.0 + damping ** 2), s * gain * twist[1]]
    np.testing.assert_allclose(arm.jacobian[:2] @ solution.qdot, expected, rtol=1e-12)
    if before == 1.0:  # exact inversion: the thin direction's task speed as asked
        assert arm.jacobian[1] @ solution.qdot == pytest.approx(twist[1], rel=1e-12)
    assert solution.scales == (1.0,) * len(GUARD_NAMES) and solution.binding == "none"


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_level_thin_direction_gets_one_command_whatever_the_rounding_of_its_sigma_rate(sign):
    """Where sigma is level along the thin direction (an arm's base yaw with the TCP near
    the base axis), its computed rate is rounding of either sign: the command must not
    depend on which (it flipped between exact and damped step to step, and the
    acceleration caps then held the arm to a crawl). Here sigma_rate = +-1e-15 per rad,
    below ``LEVEL_SIGMA_RATE``."""
    s, damping = 0.02, 0.01
    twist = 5.0 * np.array([0.01, sign * 0.01])
    params = _params(policy="dls", damping=damping, singular_speed=10.0, gain=5.0)
    commands = []
    assert 1e-15 < LEVEL_SIGMA_RATE
    for b in (1e-15, -1e-15):
        arm = HandBuilt([[1.0, 0.0], [0.0, s]], _thin_rates(2, [0.0, b]))
        commands.append(_step(arm, twist, _limits(2), params).qdot)
    np.testing.assert_allclose(commands[0], commands[1], rtol=1e-9, atol=0.0)
    # ... and it is the exact inversion, below the singular speed: 0.05 / 0.02 = 2.5 rad/s
    # along the thin joint (damped: s / (s^2 + damping^2) 0.05 = 2).
    assert abs(commands[0][1]) == pytest.approx(2.5, rel=1e-9)


@pytest.mark.parametrize("a,saddle", [(20.0, True), (10.0005, False)])
def test_the_approach_keeps_a_floor_speed_only_where_passing_the_singularity_helps(a, saddle):
    """Approaching a thin direction (s = 0.005, so the plain ramp allows s / sigma_guard =
    0.1 of the singular speed), the guard keeps SADDLE_FRACTION (0.25) of it where the task
    curves along the error faster than s^2 (``x^T curve / gain > s^2``: a saddle). Here
    ``x^T curve / gain`` is 0.2 (a saddle) or 1e-5 (not: below s^2 = 2.5e-5)."""
    s, speed = 0.005, 0.4
    twist = np.array([0.1, 0.5])  # gain 5: errors 0.02 and 0.1
    arm = HandBuilt([[1.0, 0.0], [0.0, s]], _thin_rates(2, [a, -2.0]))
    params = _params(gain=5.0, singular_speed=speed)
    solution = _step(arm, twist, _limits(2), params)
    curving = twist @ np.array([a, -2.0]) / 5.0
    assert (curving > s * s) == saddle
    fraction = SADDLE_FRACTION if saddle else s / params.sigma_guard
    # pinv: the gain is 1 / s; the joint speed along the thin direction is its cap.
    thin = abs(solution.Vt[-1] @ solution.qdot)
    assert thin == pytest.approx(speed * fraction, rel=1e-9)
    cap = speed * fraction * s  # on the task speed along u: allowed / gain
    assert solution.scales[SINGULARITY] == pytest.approx(cap / 0.5, rel=1e-9)
    assert solution.binding == "singularity"
    np.testing.assert_allclose(solution.qdot[0], 0.1, rtol=1e-12)


@pytest.mark.parametrize("thick", [0.0, 0.3])
def test_the_descent_counts_a_thin_direction_only_up_to_its_cap(thick):
    """The descent measure (what bounded motion could still do for the task, read by the
    stall rule) is ``sum_j cap_j |g_j| / |x|`` with ``g = J^T x``; along a thin direction
    it counts the task speed the guard leaves, not the demand. ``J = diag(1, s)``, s =
    0.005, pinv (gain 1/s), dJ/dt = 0 (neither approaching nor leaving: the cap is the
    singular speed, ``speed * s`` on the task speed along u)."""
    s, speed, cap = 0.005, 0.4, 3.0
    twist = np.array([thick, 0.5])
    arm = HandBuilt([[1.0, 0.0], [0.0, s]])
    params = _params(gain=5.0, singular_speed=speed)
    solution = _step(arm, twist, _limits(2, cap=cap), params)
    allowed = speed * s  # the guard's cap on |u_2^T x|
    assert solution.scales[SINGULARITY] == pytest.approx(allowed / 0.5, rel=1e-9)
    expected = (cap * thick + cap * s * allowed) / np.linalg.norm(twist)
    assert solution.descent == pytest.approx(expected, rel=1e-9)
    assert solution.blocked_descent == 0.0


def test_the_singularity_scale_counts_what_the_speed_limit_takes_from_a_capped_direction():
    """A far target on a stretched arm (s = 0.02, leaving: cap = singular_speed * s = 0.2),
    with the task-speed limit binding: the speed-limited demand along the thin direction
    (0.4 * L / |x|, 0.066) is below its cap, so the cap alone reports nothing; but the cap
    (0.2 of the raw 0.4) bends the twist once the limit rescales it. The guard's scale is
    what the capped direction kept of its demand: cap * s2 / (|c| * s1), with s1, s2 the
    speed limit's scales before and after the cap."""
    s, speed, limit = 0.02, 10.0, 0.5
    twist = np.array([3.0, 0.4])
    arm = HandBuilt([[1.0, 0.0], [0.0, s]])  # dJ/dt = 0: not approaching
    params = _params(singular_speed=speed, max_linear_speed=limit, gain=5.0)
    solution = _step(arm, twist, _limits(2), params)
    cap = speed * s
    s1 = min(1.0, limit / np.linalg.norm(twist))
    capped = np.array([twist[0], cap])
    s2 = min(1.0, limit / np.linalg.norm(capped))
    assert s1 * twist[1] < cap < twist[1]
    np.testing.assert_allclose(arm.jacobian[:2] @ solution.qdot, s2 * capped, rtol=1e-12)
    assert solution.scales[SINGULARITY] == pytest.approx(cap * s2 / (twist[1] * s1), rel=1e-12)
    assert solution.binding == "singularity"


@pytest.mark.parametrize("s", [0.02, 0.01, 0.005])
def test_near_a_singularity_the_secondary_motion_bound_shrinks_with_sigma_min(s):
    """The null space of ``[[1, 0, 0], [0, s, 0]]`` is joint 3; a posture far away pulls it
    beyond its bound, ``null_fraction * cap`` shrunk by t = sigma_min / sigma_guard (the
    smallest singular value, not the largest) near the singularity, and by t (4 t)^3 below a
    quarter of sigma_guard (docs/control-law.md): t = 0.4, 0.2 and 0.1 here. (The joints turn
    more than once: the posture 2 rad is its own nearest equivalent angle.)"""
    cap = 2.0
    arm = HandBuilt([[1.0, 0.0, 0.0], [0.0, s, 0.0]])
    params = _params(null_gain=1.0)
    solution = _step(arm, [0.0, 0.0], _limits(3, cap=cap, posture=[0.0, 0.0, 2.0]), params)
    t = s / params.sigma_guard
    shrink = t if t >= 0.25 else t * (4.0 * t) ** 3
    bound = params.null_fraction * cap * shrink
    assert bound < 2.0  # the pull (2 rad/s) is beyond it
    np.testing.assert_allclose(solution.qdot_null, [0.0, 0.0, bound], **TIGHT)
    np.testing.assert_allclose(solution.qdot, [0.0, 0.0, bound], **TIGHT)


def test_limit_avoidance_acts_near_a_positive_lower_limit():
    """Lower limits 0.5 rad, joint 3 at 0.55 (within the 0.15 rad margin): the push
    ``limit_gain (margin - 0.05)`` away from it rides in the null space (joint 3 here)."""
    arm = HandBuilt([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    q = np.array([1.5, 1.5, 0.55])
    params = _params(limit_gain=2.0)
    limits = _limits(3, lower=0.5, upper=4.5, posture=q)
    solution = _step(arm, [0.0, 0.0], limits, params, q=q)
    push = 2.0 * (params.limit_margin - 0.05)
    np.testing.assert_allclose(solution.qdot_null, [0.0, 0.0, push], **TIGHT)


# -- the law with damper rows (Constraints) -------------------------------------------------


@pytest.mark.parametrize("s", [1.0, 0.02])
def test_a_broken_damper_row_is_met_as_an_equality_with_the_task(s):
    """``[[1, 0, 1], [0, s, 0]]`` asked for x = (1, 0): the pseudo-inverse gives joint 3
    0.5 rad/s, the row ``-qdot_3 >= -0.2`` allows 0.2. Three equations (the task and the
    row), three joints: (0.8, 0, 0.2). The collision scale is the allowed approach over the
    demanded one, 0.2 / 0.5. With s = 0.02 the law takes its second call (dJ/dt along the
    thin direction): the rows reach it too."""
    arm = HandBuilt([[1.0, 0.0, 1.0], [0.0, s, 0.0]])
    rows = Constraints(np.array([[0.0, 0.0, -1.0]]), np.array([-0.2]))
    solution = _step(arm, [1.0, 0.0], _limits(3), _params(), constraints=rows)
    np.testing.assert_allclose(solution.qdot, [0.8, 0.0, 0.2], **TIGHT)
    assert solution.scales[COLLISION] == pytest.approx(0.2 / 0.5, rel=1e-12)
    assert solution.binding == "collision"
    # Without the row the same step is the pseudo-inverse: the row is what moved it.
    free = _step(arm, [1.0, 0.0], _limits(3), _params())
    np.testing.assert_allclose(free.qdot, [0.5, 0.0, 0.5], **TIGHT)


@pytest.mark.parametrize("loose", [True, False])
def test_with_rows_met_the_command_steps_along_the_segment_toward_the_solution(loose):
    """Rows met (a loose one, or one the previous command and the solution both meet
    exactly): the command moves from the previous one toward the re-solved command along
    the segment, ``prev + f (target - prev)`` with f = a_max dt / max |target - prev|; it is
    not re-solved against the acceleration walls (which would take (0.1, 0.1, 0.2))."""
    arm = HandBuilt([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    prev = np.array([0.0, 0.0, 0.2])
    if loose:
        rows = Constraints(np.array([[1.0, 0.0, 0.0]]), np.array([-10.0]))
        target = np.linalg.pinv(arm.jacobian[:2]) @ [1.0, 1.0]
    else:  # -qdot_3 >= -0.2, met exactly by prev; the solution holds it as an equality
        rows = Constraints(np.array([[0.0, 0.0, -1.0]]), np.array([-0.2]))
        target = np.array([0.8, 1.0, 0.2])
    accel, dt = 50.0, 0.002
    solution = _step(arm, [1.0, 1.0], _limits(3, accel=accel), _params(), prev=prev,
                     constraints=rows)
    fraction = accel * dt / np.abs(target - prev).max()
    np.testing.assert_allclose(solution.qdot, prev + fraction * (target - prev), **TIGHT)
    assert solution.scales[ACCELERATION_GUARD] == pytest.approx(fraction, rel=1e-12)
    assert solution.binding == "acceleration"


def _closing(prev3, policy, sign=1.0):
    """Joint 3 (outside the task) closing at ``prev3`` on a row ``qdot_3 >= -0.5``, the
    task asking joint 1 for far more than a_max dt = 0.1. ``sign = -1`` mirrors it all
    (joint 3 closing upward on ``-qdot_3 >= -0.5``, the task asking joint 1 downward)."""
    arm = HandBuilt([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    rows = Constraints(np.array([[0.0, 0.0, sign]]), np.array([-0.5]))
    params = _params(policy=policy, damping=0.05)
    prev = np.array([0.0, 0.0, sign * prev3])
    return arm, rows, prev, _step(arm, sign * np.array([1.2, 0.05]), _limits(3, accel=50.0),
                                  params, prev=prev, constraints=rows)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("policy", ["adaptive", "dls"])
def test_a_row_the_segment_would_break_is_re_solved_within_the_acceleration_window(policy,
                                                                                   sign):
    """From -0.55 the segment toward the solution (joint 1 needs 12 steps of a_max dt)
    moves joint 3 by 0.046 only: -0.504 breaks the row. Re-solved within the whole box
    (the window of +-0.1 around the previous command), joint 1 is held at its wall 0.1,
    joint 3 goes as near its demand (0: the task does not use it) as the window allows,
    -0.45, which meets the row, and joint 2 does its task part through the policy's inverse
    of the joints left, ``[[0, 0], [0, 1]]``: damping lambda at sigma = (1, 0) (dls's
    constant, or adaptive's damping_max, sigma_min being 0). Mirrored, the same negated."""
    arm, rows, prev, solution = _closing(-0.55, policy, sign)
    params = _params(policy=policy, damping=0.05)
    lam = params.damping if policy == "dls" else params.damping_max
    np.testing.assert_allclose(solution.qdot, sign * np.array([0.1, 0.05 / (1.0 + lam * lam),
                                                               -0.45]), **TIGHT)
    assert rows.rows[0] @ solution.qdot >= rows.bounds[0]
    assert np.all(np.abs(solution.qdot - prev) <= 0.1 * (1 + 1e-12))
    # Joint 3 held at a wall against its (zero) demand: the acceleration scale is 0.
    assert solution.scales[ACCELERATION_GUARD] == 0.0 and solution.saturated == (0, 2)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("policy", ["adaptive", "dls"])
def test_a_row_no_command_in_the_window_can_meet_is_closed_as_fast_as_a_max_allows(policy,
                                                                                   sign):
    """From -1.0 no command within a_max dt = 0.1 reaches the row's -0.5: joint 3 (the
    row's gradient) goes to the top of its window, -0.9; the others keep the re-solve."""
    arm, rows, prev, solution = _closing(-1.0, policy, sign)
    assert solution.qdot[2] == pytest.approx(sign * (-1.0 + 0.1), rel=1e-12)
    assert solution.qdot[0] == pytest.approx(sign * 0.1, rel=1e-12)
    assert np.all(np.abs(solution.qdot - prev) <= 0.1 * (1 + 1e-12))


# -- the second re-solve: the secondary motion yields to the task -----------------------------


#: Hand-grid cases where the secondary motion (posture pull z, q = 0) costs the re-solved
#: task: (policy, J, twist, caps, z). The first is pinv, where the re-solve without z reaches
#: the largest feasible task scale (a linear program's); the second is dls.
YIELDING = [
    ("pinv", [[0.0, 2.0, -1.0, 0.0], [2.0, 1.0, -2.0, 0.0]], [-2.0, -0.5],
     [0.5, 0.75, 0.625, 0.625], [0.75, -0.25, 0.75, 0.25]),
    ("dls", [[0.0, -1.0, -2.0, 0.0], [1.0, -1.0, 0.0, -2.0]], [2.0, 0.0],
     [0.125, 0.125, 0.375, 0.25], [-0.75, -1.0, 0.0, 0.25]),
]


@pytest.mark.parametrize("size", [1.0, 4.0])
@pytest.mark.parametrize("policy,jacobian,twist,caps,z", YIELDING)
def test_when_the_task_and_the_secondary_motion_do_not_fit_the_secondary_motion_yields(
        policy, jacobian, twist, caps, z, size):
    """With the posture pull the re-solve scales the task more than without it: the law
    drops the secondary motion, giving the command it gives with null_gain = 0 (a loose
    damper row rides along). ``size`` scales the twist, the caps and the pull together
    (the same geometry at four times the speeds)."""
    arm, twist, caps = HandBuilt(jacobian), size * np.array(twist), size * np.array(caps)
    z = size * np.array(z)
    loose = Constraints(np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([-10.0]))
    params = _params(policy=policy, null_gain=1.0, null_fraction=1.0, damping=0.1)
    # Limits 3 rad away (less than a turn: the posture is z itself).
    pulled = _step(arm, twist, _limits(4, cap=caps, lower=-3.0, upper=3.0, posture=z), params,
                   constraints=loose)
    plain = _step(arm, twist, _limits(4, cap=caps, lower=-3.0, upper=3.0),
                  params.with_overrides(null_gain=0.0), constraints=loose)
    np.testing.assert_allclose(pulled.qdot, plain.qdot, **TIGHT)
    np.testing.assert_array_equal(pulled.qdot_null, 0.0)
    assert pulled.task_scale == plain.task_scale < 1.0
    # The posture pull really had something to do (it is not in the null space of J).
    jac = np.asarray(jacobian)
    assert np.abs(z - np.linalg.pinv(jac) @ (jac @ z)).max() > 0.1
    if policy == "pinv":  # the task scaled, direction kept, as far as the box allows
        best = linprog(np.r_[np.zeros(4), -1.0], A_eq=np.hstack((jac, -twist[:, None])),
                       b_eq=np.zeros(2), bounds=[(-c, c) for c in caps] + [(0.0, 1.0)])
        assert best.status == 0
        assert pulled.task_scale == pytest.approx(best.x[-1], rel=1e-9)
        np.testing.assert_allclose(jac @ pulled.qdot, pulled.task_scale * twist, **TIGHT)


def test_the_secondary_motion_is_kept_when_it_costs_the_task_nothing():
    """Joint 3 lies outside the task; the cap scales the task to 0.5 / 2 whether or not the
    posture moves joint 3 (0.05 rad/s): the pull stays."""
    arm = HandBuilt([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    params = _params(null_gain=1.0)
    solution = _step(arm, [2.0, 0.0], _limits(3, cap=0.5, posture=[0.0, 0.0, 0.05]), params)
    np.testing.assert_allclose(solution.qdot, [0.5, 0.0, 0.05], **TIGHT)
    np.testing.assert_allclose(solution.qdot_null, [0.0, 0.0, 0.05], **TIGHT)
    assert solution.task_scale == 0.25 and solution.null_scale == 1.0


@pytest.mark.parametrize("coupling,speed", [(1e-12, 2.0), (1e-9, 20.0)])
def test_the_secondary_motion_is_not_dropped_for_a_rounding_level_gain_in_progress(coupling,
                                                                                   speed):
    """Joint 3 barely touches the task (``coupling`` m/rad along x, against it); the cap
    scales the task: its progress with the posture pull is lower than without by
    ``speed * coupling * 0.05``, below ``PROGRESS_TOLERANCE`` of the full progress
    ``speed^2``: rounding, not a gain, so the pull stays (it was dropped on such a margin,
    and where the task was blocked the choice flipped step to step: a wrist at 0.7 of its
    cap, then 0). The second case's margin, 1e-9, lies below 1e-9 speed^2 but above
    1e-9 / speed^2: the tolerance grows with the task's own progress."""
    arm = HandBuilt([[1.0, 0.0, -coupling], [0.0, 1.0, 0.0]])
    params = _params(null_gain=1.0)
    twist = np.array([speed, 0.0])
    solution = _step(arm, twist, _limits(3, cap=0.5, posture=[0.0, 0.0, 0.05]), params)
    plain = _step(arm, twist, _limits(3, cap=0.5), params.with_overrides(null_gain=0.0))
    lost = twist @ arm.jacobian[:2] @ (plain.qdot - solution.qdot)
    assert 0.0 < lost < PROGRESS_TOLERANCE * twist @ twist
    np.testing.assert_allclose(solution.qdot, [0.5, 0.0, 0.05], rtol=1e-12, atol=1e-9)
    assert solution.null_scale == 1.0


# -- what the law reports: the binding kind, the saturated joints, the clip -----------------


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_cap_that_scales_the_task_is_named_by_the_side_it_limits(side):
    """Joint 1 of ``J = I`` is 1 mm inside a position limit: toward it the brake (POSITION)
    bounds it, away from it the cap 0.5 (VELOCITY). The task asks it for 2 rad/s away from
    the limit: the cap scales the task to 0.5 / 2, keeping its direction, and the velocity
    cap (not the position limit on the other side) is the guard that scaled it."""
    arm = HandBuilt(np.eye(2))
    limit = -side * 3.0  # the limit behind the motion
    q = np.array([limit + side * 0.001, 0.0])
    limits = Limits.create(np.array([-3.0, -3.0]), np.array([3.0, 3.0]), np.full(2, 0.5),
                           np.array([10.0, 1e9]), q)
    solution = _step(arm, [side * 2.0, 0.0], limits, _params(limit_gain=0.0), q=q)
    assert solution.task_scale == 0.25 and solution.critical == 0
    assert solution.scales[VELOCITY_CAP] == 0.25 and solution.scales[POSITION_LIMIT] == 1.0


def test_a_damper_row_that_scales_the_task_is_named_as_the_critical_constraint():
    """``[[1, -2], [2, 0]]`` asked for x = (-0.75, 0): the unconstrained (0, 0.375) breaks
    the row ``q_1 - 2 q_2 >= -0.375`` at twice its bound. Scaled by 0.375 / 0.75 the task
    meets it (direction kept); the row (code n + 0 = 2) is what limited the scale, and the
    joints' caps (0.25, 0.375) are not reached."""
    arm = HandBuilt([[1.0, -2.0], [2.0, 0.0]])
    row = Constraints(np.array([[1.0, -2.0]]), np.array([-0.375]))
    limits = _limits(2, cap=[0.25, 0.375])
    solution = _step(arm, [-0.75, 0.0], limits, _params(), constraints=row)
    first = np.linalg.solve(arm.jacobian[:2], [-0.75, 0.0])
    scale = row.bounds[0] / (row.rows[0] @ first)
    assert scale == 0.5 and solution.critical == 2
    assert solution.task_scale == pytest.approx(scale, rel=1e-12)
    np.testing.assert_allclose(solution.qdot, scale * first, **TIGHT)
    assert solution.scales[VELOCITY_CAP] == 1.0 and solution.scales[POSITION_LIMIT] == 1.0


def test_a_joint_stopped_at_a_limit_reports_the_position_limit_not_the_caps():
    """Joint 1 of ``[[1, 0, 0], [0, 1, 1]]`` at its upper limit, the task x = (1, 1) asking
    it to go on: it stops there (a lasting bound), the others do the second row, the task
    scale is the progress kept, x^T J q / x^T J q_unconstrained = 1 / 2, and no constraint
    limited a scaled task (critical -1): the velocity caps report 1."""
    arm = HandBuilt([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    q = np.array([3.0, 0.0, 0.0])
    limits = _limits(3, lower=-3.0, upper=3.0, posture=q)
    solution = _step(arm, [1.0, 1.0], limits, _params(limit_gain=0.0), q=q)
    np.testing.assert_allclose(solution.qdot, [0.0, 0.5, 0.5], **TIGHT)
    assert solution.task_scale == pytest.approx(0.5, rel=1e-12) and solution.critical == -1
    assert solution.scales[POSITION_LIMIT] == 0.0 and solution.scales[VELOCITY_CAP] == 1.0
    assert solution.saturated == (0,) and solution.binding == "position_limit"


#: Large caps where the segment toward the solution lands an ulp outside the acceleration
#: window: (J, cap, a_max, twist, previous command), from a seeded search.
CLIPPING = [
    ([[0.3, 0.57, -0.86], [-1.48, -0.22, -0.21]], 30439.0, 1247999.0, [30051.0, 52525.0],
     [-21090.0, 4578.0, -25178.0]),
    ([[0.5, 0.34, 0.58], [1.08, -1.36, -0.56]], 43383.0, 3817704.0, [-58513.0, -23087.0],
     [21018.0, 42469.0, 39850.0]),
    ([[-0.19, 0.88, 0.5], [0.46, -0.51, 0.08]], 57090.0, 3710850.0, [-36690.0, -63868.0],
     [14958.0, -6291.0, -22105.0]),
]


def test_the_final_clip_moves_the_command_by_rounding_only_relative_to_the_caps():
    """``clipped`` is the clip's largest change over the caps: rounding, ~1e-16, whatever
    the caps' size (here ~1e4 rad/s, where one ulp of the command is ~4e-12 rad/s)."""
    params = _params(gain=1e5, max_linear_speed=1e12)
    sizes = []
    for jacobian, cap, accel, twist, prev in CLIPPING:
        solution = _step(HandBuilt(jacobian), twist, _limits(3, cap, accel, -1e5, 1e5),
                         params, prev=prev)
        assert solution.scales[ACCELERATION_GUARD] < 1.0
        sizes.append(solution.clipped)
    assert max(sizes) <= 1e-15 and max(sizes) > 0.0


# -- the re-solve (``saturation.solve_in_box``) on its own ----------------------------------


def _solve(jacobian, twist, low, high, low_kind=VELOCITY, high_kind=None, rows=None,
           bounds=None, z=None, null=0.0, gains=None, policy="pinv", damping=0.1):
    jacobian = np.atleast_2d(np.asarray(jacobian, dtype=float))
    m, n = jacobian.shape
    rows = np.zeros((0, n)) if rows is None else np.atleast_2d(rows).astype(float)
    bounds = np.zeros(0) if bounds is None else np.atleast_1d(bounds).astype(float)
    U, sigma, Vt = decompose(jacobian)
    code = POLICY_CODES[policy]
    if gains is None:
        gains, _ = inverse_gains(sigma, code, 1e-6, damping, 0.1, 0.03)
    low_kind = np.broadcast_to(np.asarray(low_kind, dtype=np.int64), (n,)).copy()
    high_kind = low_kind if high_kind is None else np.broadcast_to(
        np.asarray(high_kind, dtype=np.int64), (n,)).copy()
    return solve_in_box(jacobian, np.asarray(twist, dtype=float), np.asarray(low, float),
                        np.asarray(high, float), low_kind, high_kind, rows, bounds,
                        np.zeros(n) if z is None else np.asarray(z, float), np.full(n, -null),
                        np.full(n, null), U, sigma, Vt, np.asarray(gains, float), code, 1e-6,
                        damping, 0.1, 0.03)


def _random_task(seed, m, n):
    rng = np.random.default_rng(seed)
    return rng, rng.standard_normal((m, n)), rng.standard_normal(m)


@pytest.mark.parametrize("seed", [1, 2, 3, 5])  # seeds where the cap and the row both bind
def test_an_active_row_is_met_with_a_saturated_joint_it_weighs(seed):
    """A joint past its cap (fixed at it) and a row the unconstrained command breaks,
    with a coefficient on that joint: the free joints meet the task and the row as
    equalities, the fixed joint's share of the row moved to its right-hand side."""
    rng, jacobian, twist = _random_task(seed, 2, 4)
    first = np.linalg.pinv(jacobian) @ twist
    j = int(np.argmax(np.abs(first)))
    cap = np.full(4, 1e3)
    cap[j] = 0.6 * abs(first[j])
    row = rng.uniform(0.5, 1.5, 4) * rng.choice([-1.0, 1.0], 4)
    bound = row @ first + 0.3
    qdot, scale, free, active, _, _, _, _ = _solve(jacobian, twist, -cap, cap, rows=row,
                                                   bounds=bound)
    fixed = np.sign(first[j]) * cap[j]
    others = np.delete(np.arange(4), j)
    stacked = np.vstack((jacobian[:, others], row[others]))
    expected = np.zeros(4)
    expected[j] = fixed
    expected[others] = np.linalg.solve(stacked, np.r_[twist - jacobian[:, j] * fixed,
                                                      bound - row[j] * fixed])
    assert list(free) == [k != j for k in range(4)] and list(active) == [True]
    np.testing.assert_allclose(qdot, expected, atol=1e-10)
    assert row @ qdot == pytest.approx(bound, abs=1e-10) and scale == 1.0


@pytest.mark.parametrize("seed", [1, 2, 3, 4])  # seeds where all three rows bind
def test_three_broken_rows_are_all_met_with_the_task(seed):
    """Five joints, a 2-row task and three rows the unconstrained command breaks: five
    equations, the stacked system's solution."""
    rng, jacobian, twist = _random_task(10 + seed, 2, 5)
    first = np.linalg.pinv(jacobian) @ twist
    rows = rng.standard_normal((3, 5))
    bounds = rows @ first + 0.5
    big = np.full(5, 1e3)
    qdot, scale, free, active, _, _, _, _ = _solve(jacobian, twist, -big, big, rows=rows,
                                                   bounds=bounds)
    expected = np.linalg.solve(np.vstack((jacobian, rows)), np.r_[twist, bounds])
    np.testing.assert_allclose(qdot, expected, atol=1e-9)
    assert scale == 1.0 and free.all() and active.all()


def test_lasting_bounds_saturate_every_joint_and_row_when_that_moves_the_task_most():
    """``J = [-2, -1]``, x = -1, position limits |qdot| <= (1/8, 3/8) and a row qdot_2 <= 0:
    the row, then both joints saturate (every iteration the loop has, n + r + 1), ending at
    the box's best corner for the task, (1/8, 0) (the progress x^T J q = 2 q_1 + q_2 is
    largest there: a linear program), the task scale its progress over the unconstrained
    one's, 0.25 / 1."""
    jacobian, twist = np.array([[-2.0, -1.0]]), np.array([-1.0])
    low, high = np.array([-0.125, -0.375]), np.array([0.125, 0.375])
    row, bound = np.array([[0.0, -1.0]]), np.array([0.0])
    qdot, scale, _, active, _, first, _, _ = _solve(jacobian, twist, low, high, POSITION,
                                                    rows=row, bounds=bound)
    best = linprog(-(twist @ jacobian), A_ub=-row, b_ub=-bound,
                   bounds=list(zip(low, high, strict=True)))
    np.testing.assert_allclose(qdot, best.x, **TIGHT)
    np.testing.assert_allclose(qdot, [0.125, 0.0], **TIGHT)
    progress = twist @ jacobian
    assert scale == pytest.approx((progress @ qdot) / (progress @ first), rel=1e-12)
    assert list(active) == [True]


def test_the_first_iteration_inverts_with_the_gains_it_is_given():
    """The law hands the re-solve its own gains (the singularity guard's exact inversion
    changes the policy's): inside the box the command is V diag(gains) U^T x with those."""
    _, jacobian, twist = _random_task(3, 2, 3)
    U, sigma, Vt = decompose(jacobian)
    gains = np.array([0.5, 3.0]) / sigma  # neither the policy's nor pinv's
    big = np.full(3, 1e3)
    qdot = _solve(jacobian, twist, -big, big, gains=gains, policy="adaptive")[0]
    np.testing.assert_allclose(qdot, Vt.T @ (gains * (U.T @ twist)), **TIGHT)


def test_without_any_feasible_scaled_command_saturation_ends_at_the_best_corner():
    """A box excluding 0 on both joints (q_1 in [1/8, 1/4], q_2 in [1/4, 5/8], velocity
    caps): no s in [0, 1] puts s x's inverse in it, so no scaled command is feasible; the
    joints saturate until the command is the box's point that moves the task most along x
    (a linear program: the corner (1/8, 1/4)), not the clip of the unconstrained one."""
    jacobian, twist = np.array([[-1.0, -1.0], [1.0, 2.0]]), np.array([0.0, -0.5])
    low, high = np.array([0.125, 0.25]), np.array([0.25, 0.625])
    qdot, scale, *_ = _solve(jacobian, twist, low, high)
    best = linprog(-(twist @ jacobian), bounds=list(zip(low, high, strict=True)))
    np.testing.assert_allclose(qdot, best.x, **TIGHT)
    clip_of_first = np.clip(np.linalg.solve(jacobian, twist), low, high)
    assert np.abs(clip_of_first - qdot).max() > 0.1
    assert scale == 0.0  # it moves the task backward: no progress kept


def test_a_scaled_re_solve_reports_its_sns_scale_with_damping_too():
    """dls (lambda 0.3) on a 2 x 3 task: joint j past its cap is fixed, the other two
    re-solve ``p + s t`` (p the fixed joint's motion corrected through the damped inverse
    M# of the free columns, t = M# x); joint a, capped at |p_a + c t_a|, stops them at
    s = c < 1, and fixing it leaves one column, which cannot do the task: the answer is
    that scaled command, and its task scale is c (the SNS scale), not its progress ratio
    (damping makes the two differ)."""
    _, jacobian, twist = _random_task(5, 2, 3)
    lam = 0.3

    def damped(columns, y):
        return columns.T @ np.linalg.solve(columns @ columns.T + lam * lam * np.eye(2), y)

    first = damped(jacobian, twist)
    j = int(np.argmax(np.abs(first)))
    others = np.delete(np.arange(3), j)
    cap = np.full(3, 1e3)
    cap[j] = 0.5 * abs(first[j])
    fixed = np.sign(first[j]) * cap[j]
    p = -damped(jacobian[:, others], jacobian[:, j] * fixed)
    t = damped(jacobian[:, others], twist)
    reach = 2.0 * np.abs(p) / np.abs(t)  # beyond this s, |p + s t| exceeds |p|
    a = int(np.argmin(reach))
    c = (1.0 + reach[a]) / 2.0
    cap[others[a]] = abs(p[a] + c * t[a])
    assert reach[a] < 0.5
    qdot, scale, free, _, critical, _, _, _ = _solve(jacobian, twist, -cap, cap, policy="dls",
                                                     damping=lam)
    assert critical == others[a] and list(free) == [k != j for k in range(3)]
    assert scale == pytest.approx(c, rel=1e-12)
    expected = np.zeros(3)
    expected[j], expected[others] = fixed, p + c * t
    np.testing.assert_allclose(qdot, expected, atol=1e-12)
    progress = twist @ jacobian
    assert abs(progress @ qdot / (progress @ first) - scale) > 0.1


def test_with_a_lasting_bound_the_task_scale_is_the_progress_kept():
    """A joint held at a position limit makes the re-solve go on with the task's
    least-squares part: the direction is not kept (J q is not parallel to x), so the task
    scale is x^T J q / x^T J q_first, not the SNS scale of the best scaled command."""
    jacobian, twist = np.array([[1.0, 0.0, 2.0], [0.0, -1.0, 1.0]]), np.array([1.0, 0.75])
    low, high = np.array([-0.375, -0.5, -0.5]), np.array([0.375, 0.5, 0.125])
    qdot, scale, _, _, _, first, _, _ = _solve(
        jacobian, twist, low, high, low_kind=[VELOCITY, POSITION, POSITION],
        high_kind=[POSITION, VELOCITY, POSITION], z=[0.25, 0.5, 0.0], null=0.1)
    produced = jacobian @ qdot
    assert abs(produced[0] * twist[1] - produced[1] * twist[0]) > 0.1  # not parallel
    assert scale == pytest.approx((twist @ produced) / (twist @ jacobian @ first), rel=1e-12)
    assert np.all((low <= qdot) & (qdot <= high))


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_side_a_joint_stops_at_says_whether_the_bound_lasts(direction):
    """Joint 1 of ``[[1, 0, 0], [0, 1, 1]]`` stops at 0 on the side the task pushes it
    (x_1 = +-1): that side is a position limit, the other a velocity cap. The limit lasts,
    so the other joints do the second row exactly, (0, 0.5, 0.5), where a cap (transient)
    would scale the whole task to 0."""
    jacobian, twist = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]), np.array([direction, 1.0])
    low = np.array([0.0 if direction < 0 else -1.0, -1.0, -1.0])
    high = np.array([0.0 if direction > 0 else 1.0, 1.0, 1.0])
    at = [POSITION, VELOCITY, VELOCITY]
    other = [VELOCITY, VELOCITY, VELOCITY]
    kinds = (other, at) if direction > 0 else (at, other)  # (low_kind, high_kind)
    qdot, scale, free, *_ = _solve(jacobian, twist, low, high, *kinds)
    np.testing.assert_allclose(qdot, [0.0, 0.5, 0.5], **TIGHT)
    assert not free[0] and scale == pytest.approx(0.5, rel=1e-12)
    # The same stop as a velocity cap on both sides: the task scaled, direction kept, to 0.
    qdot, scale, *_ = _solve(jacobian, twist, low, high, VELOCITY, VELOCITY)
    np.testing.assert_allclose(qdot, 0.0, **TIGHT)
    assert scale == 0.0


def test_a_lasting_bound_stays_lasting_after_a_cap_saturates_too():
    """Joint 1 stops at a position limit (lasting), then joint 2 reaches its velocity cap:
    the bound that lasts still holds, so the remaining joints 3 and 4 take the second row
    (x_2 = 3) whole, min-norm (1.25 each), rather than the task staying scaled."""
    jacobian = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 1.0, 1.0]])
    low, high = np.full(4, -2.0), np.array([0.0, 0.5, 2.0, 2.0])
    kinds = [POSITION, VELOCITY, VELOCITY, VELOCITY]
    qdot, _, free, *_ = _solve(jacobian, np.array([1.0, 3.0]), low, high, kinds, kinds)
    np.testing.assert_allclose(qdot, [0.0, 0.5, 1.25, 1.25], **TIGHT)
    assert list(free) == [False, False, True, True]


def test_when_every_joint_ends_at_a_bound_no_secondary_motion_is_kept():
    """Every joint saturated: the command is the bounds, the secondary motion is zero and
    the scale reported for it 0."""
    jacobian, twist = np.array([[-2.0, 0.0, 2.0], [-1.0, -1.0, 1.0]]), np.array([0.75, 0.0])
    low, high = np.array([-0.125, -0.25, -0.5]), np.array([0.25, 0.25, 0.125])
    qdot, _, free, _, _, _, null, null_scale = _solve(
        jacobian, twist, low, high, low_kind=[POSITION, VELOCITY, VELOCITY],
        high_kind=[POSITION, VELOCITY, POSITION], z=[0.0, 0.0, 0.5], null=0.1)
    assert not free.any()
    assert all(qdot[j] in (low[j], high[j]) for j in range(3))
    np.testing.assert_array_equal(null, 0.0)
    assert null_scale == 0.0


def test_secondary_motion_below_its_lower_bound_is_scaled_onto_it():
    """``secondary_motion``: one scale for the whole projected motion, the smallest
    bound / value over the joints beyond a bound, here -0.1 / -0.4 on the lower side."""
    free = np.ones(3, dtype=np.bool_)
    none = np.zeros((0, 3))
    out, scale = secondary_motion(np.array([0.05, -0.4, 0.1]), free, none, 0, none, 0,
                                  np.full(3, -0.1), np.full(3, 0.2))
    assert scale == pytest.approx(0.25, rel=1e-15)
    np.testing.assert_allclose(out, [0.0125, -0.1, 0.025], rtol=1e-15)


# -- the pose task's path ---------------------------------------------------------------


@pytest.mark.parametrize("path", ["straight", "screw"])
def test_a_pose_task_demands_the_twist_of_its_path(path):
    """A 6 x 7 arm at the origin frame (identity rotation) and a target half a turn away:
    the twist is gain * (linear, w) with w = log3(R_t), and linear the position error
    (``straight``) or the world-aligned linear part of log6(T^-1 T_t) (``screw``),
    computed here with Pinocchio."""
    import pinocchio as pin

    rng = np.random.default_rng(11)
    arm = HandBuilt(rng.normal(size=(6, 7)))
    params = _params(pose_path=path, gain=2.0, max_linear_speed=1e6, max_angular_speed=1e6)
    rotation = pin.exp3(np.array([0.4, -1.1, 1.3]))
    position = np.array([0.3, -0.2, 0.5])
    solution = resolved_rate_step(arm, np.zeros(7), Target(position, rotation), np.zeros(7),
                                  "pose", _limits(7), params)
    xi = pin.log6(pin.SE3(rotation, position))  # from the identity frame at the origin
    linear = xi.linear if path == "screw" else position
    np.testing.assert_allclose(solution.twist, 2.0 * np.concatenate((linear, xi.angular)),
                               rtol=1e-12, atol=1e-12)
    assert not np.allclose(xi.linear, position, atol=1e-3)  # the two paths differ here
