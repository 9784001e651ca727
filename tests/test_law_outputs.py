"""What the law computes, not only its bounds: the command, the Solution's fields, its errors.

The property tests (caps, finiteness) pass for a law that moves away from the target;
these pin the law to its definition on closed-form arms and on the Panda (issue 11 point
15: the first mutation run left the task error's sign, the null-space sum, the speed
limits' scale and most Solution fields untested). The bounds themselves, before the
final clip, are in tests/test_saturation.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.law.guards import GUARD_NAMES
from rrc.law.params import ControllerParams
from rrc.law.resolved_rate import Limits, resolved_rate_step
from rrc.law.task import Target
from tests.planar_kinematics import PlanarKinematics

TWO = PlanarKinematics((1.0, 1.0))
THREE = PlanarKinematics((1.0, 0.8, 0.5))


def _limits(n: int, cap: float = 100.0, accel: float = 1e9, posture=None) -> Limits:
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
                                  _limits(2), params)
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
    solution = resolved_rate_step(THREE, q, target, np.zeros(3), "pose", _limits(3), UNGUARDED)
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
                                  _limits(2), params)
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
                                  _limits(3), params)
    np.testing.assert_allclose(solution.sigma, sigma, rtol=1e-12)
    assert solution.manipulability == pytest.approx(np.prod(sigma), rel=1e-12)
    assert solution.condition == pytest.approx(sigma[0] / sigma[-1], rel=1e-12)
    assert solution.damping == 0.07
    exact = resolved_rate_step(TWO, np.zeros(2), Target([1.0, 1.0, 0.0]), np.zeros(2),
                               "planar_xy", _limits(2), UNGUARDED)
    assert exact.condition == pytest.approx(exact.sigma[0] / 1e-12, rel=1e-12)


def test_the_null_space_carries_posture_and_limit_avoidance_and_adds_to_the_task():
    q = np.array([0.2, 0.4, 2.9])  # joint 3 within limit_margin (0.15) of its upper limit
    _, _, jacobian = THREE.update(q)
    params = ControllerParams(policy="pinv", null_gain=2.0, limit_gain=3.0)
    posture = np.array([0.5, -0.5, 0.0])
    solution = resolved_rate_step(THREE, q, Target([1.0, 1.2, 0.0]), np.zeros(3), "planar_xy",
                                  _limits(3, posture=posture), params)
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
                           _limits(2), UNGUARDED)
    assert str(caught.value) == "mask: unknown 'xy'; allowed: planar_xy, position, pose"
    with pytest.raises(InvalidInput) as caught:
        resolved_rate_step(THREE, np.zeros(3), Target([1.0, 1.0, 0.0]), np.zeros(3), "pose",
                           _limits(3), UNGUARDED)
    assert str(caught.value) == "target: the 'pose' task needs an orientation (rpy)"
    # A position task needs none (three rows).
    resolved_rate_step(THREE, np.array([0.1, 0.2, 0.3]), Target([1.0, 1.0, 0.0]), np.zeros(3),
                       "position", _limits(3), UNGUARDED)


def test_lists_and_integer_arrays_are_the_same_command_as_floats():
    reference = resolved_rate_step(TWO, np.array([1.0, 2.0]), Target([0.5, 1.0, 0.0]),
                                   np.array([0.0, 1.0]), "planar_xy", _limits(2, 2.0, 10.0),
                                   ControllerParams())
    for q, prev in (([1, 2], [0, 1]), (np.array([1, 2]), np.array([0, 1])),
                    (np.array([1.0, 2.0]), [0, 1]), ([1.0, 2.0], np.array([0.0, 1.0]))):
        solution = resolved_rate_step(TWO, q, Target([0.5, 1.0, 0.0]), prev, "planar_xy",
                                      _limits(2, 2.0, 10.0), ControllerParams())
        np.testing.assert_array_equal(solution.qdot, reference.qdot)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_non_finite_previous_command_is_named(bad):
    with pytest.raises(NonFiniteInput) as caught:
        resolved_rate_step(TWO, np.zeros(2), Target([1.0, 1.0, 0.0]), np.array([0.0, bad]),
                           "planar_xy", _limits(2), ControllerParams())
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
                                  _limits(3), UNGUARDED)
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
                                  _limits(3, posture=posture), params)
    assert solution.scales[0] < 1.0 and solution.scales[2:] == (1.0,) * (len(GUARD_NAMES) - 2)
    bound = params.null_fraction * 100.0 * solution.sigma[-1] / params.sigma_guard
    assert 0.0 < np.abs(solution.qdot_null).max() <= bound * (1 + 1e-12)
    rows = solution.Vt[:2]
    null_part = solution.qdot - rows.T @ (rows @ solution.qdot)
    np.testing.assert_allclose(null_part, solution.qdot_null, rtol=1e-9, atol=1e-12)


# -- the inverse policies' edges, exactly (mutation survivors of issue 11's first run) -------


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
