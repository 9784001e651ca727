"""The resolved-rate law on closed-form planar arms: guarantees and policies."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rrc.common.errors import InvalidInput, NonFiniteInput, UnknownName
from rrc.control.names import CONTROLLER_NAMES
from rrc.law import guards
from rrc.law.inverse_policies import POLICY_CODES, damped_gains, inverse_gains
from rrc.law.names import POLICY_NAMES
from rrc.law.params import MAX_JOINT_POSITION, PARAM_RANGE, ControllerParams
from rrc.law.resolved_rate import Limits, resolved_rate_row, resolved_rate_step
from rrc.law.solution import pack, row_layout
from rrc.law.task import Target
from tests.planar_kinematics import PlanarKinematics

TWO = PlanarKinematics((1.0, 1.0))
THREE = PlanarKinematics((1.0, 0.8, 0.5))


def limits(n: int, cap: float = 2.0, accel: float = 10.0) -> Limits:
    return Limits.create(lower=np.full(n, -3.0), upper=np.full(n, 3.0),
                         velocity=np.full(n, cap), acceleration=np.full(n, accel),
                         posture=np.zeros(n))


angles = st.floats(-3.0, 3.0, allow_nan=False)
# Exact singular configurations are drawn on purpose, often.
singular_angle = st.sampled_from([0.0, np.pi, -np.pi, 1e-12, -1e-9, 3.0])
coordinate = st.floats(-5.0, 5.0, allow_nan=False)
speed = st.floats(-50.0, 50.0, allow_nan=False)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(q1=angles, q2=st.one_of(angles, singular_angle), x=coordinate, y=coordinate,
       prev=st.tuples(speed, speed), policy=st.sampled_from(POLICY_NAMES),
       cap=st.floats(0.01, 10.0))
def test_guarded_never_exceeds_caps_planar2(q1, q2, x, y, prev, policy, cap):
    params = ControllerParams(policy=policy)
    solution = resolved_rate_step(TWO, np.array([q1, q2]), Target([x, y, 0.0]),
                                  np.array(prev), "planar_xy", limits(2, cap), params)
    assert np.all(np.isfinite(solution.qdot))
    assert np.all(np.abs(solution.qdot) <= cap)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(q=st.tuples(angles, st.one_of(angles, singular_angle), st.one_of(angles, singular_angle)),
       x=coordinate, y=coordinate, yaw=st.floats(-4, 4), policy=st.sampled_from(POLICY_NAMES))
def test_guarded_never_exceeds_caps_planar3_pose(q, x, y, yaw, policy):
    params = ControllerParams(policy=policy)
    rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                         [0, 0, 1]])
    caps = np.array([0.5, 1.0, 3.0])
    lim = Limits.create(np.full(3, -3.0), np.full(3, 3.0), caps, np.full(3, 10.0), np.zeros(3))
    solution = resolved_rate_step(THREE, np.array(q), Target([x, y, 0.0], rotation),
                                  np.zeros(3), "pose", lim, params)
    assert np.all(np.abs(solution.qdot) <= caps)
    assert np.all(np.isfinite(solution.qdot_demanded))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(q=st.tuples(angles, angles, angles), x=coordinate, y=coordinate, yaw=st.floats(-4, 4),
       guarded=st.booleans())
# Found by a fuzz run: joint 2 held at its limit, the task's least-squares fit in the other
# two put 0.5246 m/s on the linear rows (limit 0.5), and 1.50035 rad/s on the yaw (1.5).
@example(q=(0.0, 3.0, 0.0), x=0.0, y=1.0, yaw=0.0, guarded=True)
@example(q=(0.0, 0.00390625, 0.0), x=0.0, y=0.0, yaw=1.0, guarded=True)
def test_the_twist_a_command_produces_keeps_the_task_speed_limits_with_fewer_joints_than_rows(
        q, x, y, yaw, guarded):
    # A pose task on a 3-joint arm: 6 task rows, 3 singular directions (U is 6 x 3). The
    # linear and angular speed limits bound the twist the command produces, J q_dot,
    # every row of it (the angular part here is the yaw row, the last).
    params = ControllerParams(policy="pinv", guarded=guarded)
    rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                         [0, 0, 1]])
    lim = limits(3, cap=1e3, accel=1e9)
    solution = resolved_rate_step(THREE, np.array(q), Target([x, y, 0.0], rotation),
                                  np.zeros(3), "pose", lim, params)
    jacobian = THREE.placement_and_jacobian(np.array(q))[1]
    produced = jacobian @ solution.qdot
    assert np.linalg.norm(produced[:3]) <= params.max_linear_speed * (1 + 1e-9)
    assert np.linalg.norm(produced[3:]) <= params.max_angular_speed * (1 + 1e-9)


# Any value the parameters accept (``PARAM_RANGE``), spread over its decades, bounds included.
magnitude = st.one_of(st.floats(-12.0, 12.0).map(lambda e: 10.0 ** e),
                      st.sampled_from(PARAM_RANGE + (1.0,)))
zero_or_magnitude = st.one_of(st.just(0.0), magnitude)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(q=st.tuples(angles, st.one_of(angles, singular_angle), st.one_of(angles, singular_angle)),
       x=st.floats(-100.0, 100.0), y=st.floats(-100.0, 100.0), yaw=st.floats(-4.0, 4.0),
       prev=st.tuples(speed, speed, speed), policy=st.sampled_from(POLICY_NAMES),
       positive=st.tuples(*[magnitude] * 7), non_negative=st.tuples(*[zero_or_magnitude] * 6),
       singular_speed=st.one_of(st.none(), magnitude), cap=magnitude, accel=magnitude,
       mask=st.sampled_from(["planar_xy", "pose"]))
# Found by a fuzz run: 2 k e underflowed to 0 in the singularity guard (a ZeroDivisionError).
@example(q=(0.0, 0.0, 1.6960966883159736e-221), x=1.0, y=0.0, yaw=0.0, prev=(0.0, 0.0, 0.0),
         policy="pinv", positive=(1.0, 1.0, 1.0, 1.0, 0.1, 1.0, 1.0),
         non_negative=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), singular_speed=None, cap=1.0, accel=1.0,
         mask="pose")
def test_guarded_stays_finite_and_within_caps_for_any_accepted_parameters(
        q, x, y, yaw, prev, policy, positive, non_negative, singular_speed, cap, accel, mask):
    """The key guarantee over every parameter set validation accepts, not only the defaults
    (at 1e-300 / 1e300 the products overflowed: a NaN command, a ZeroDivisionError)."""
    dt, gain, linear, angular, eps, sigma_damping, sigma_guard = positive
    damping, damping_max, null_gain, margin, limit_gain, lag = non_negative
    if policy == "dls" and damping == 0.0:
        damping = 1.0
    params = ControllerParams(policy=policy, dt=dt, gain=gain, max_linear_speed=linear,
                              max_angular_speed=angular, pinv_eps=eps,
                              sigma_damping=sigma_damping, sigma_guard=sigma_guard,
                              damping=damping, damping_max=damping_max, null_gain=null_gain,
                              limit_margin=margin, limit_gain=limit_gain,
                              singular_speed=singular_speed, tracking_lag=lag)
    caps = np.full(3, cap)
    lim = Limits.create(np.full(3, -3.0), np.full(3, 3.0), caps, np.full(3, accel), np.zeros(3))
    rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0],
                         [0, 0, 1]])
    solution = resolved_rate_step(THREE, np.array(q), Target([x, y, 0.0], rotation),
                                  np.array(prev), mask, lim, params)
    assert np.all(np.isfinite(solution.qdot))
    assert np.all(np.abs(solution.qdot) <= caps)


def test_the_removable_fraction_never_divides_by_zero():
    assert guards.removable_fraction(1e-10, 1e-200, 1e-200) == 1.0  # 2 k e underflows to 0
    assert guards.removable_fraction(0.0, 1e-200, 1e-200) == 0.0
    assert guards.removable_fraction(0.1, 1.0, 1.0) == pytest.approx(0.005, rel=1e-15)
    assert guards.removable_fraction(1.0, 0.1, 0.1) == 1.0


def test_damped_gains_never_divide_by_zero():
    # sigma and lambda small enough that sigma^2 + lambda^2 underflows to 0.
    gains = damped_gains(np.array([1e-170, 0.0, 1e-200]), np.array([1e-200, 1e-200, 0.0]), 1e-300)
    np.testing.assert_allclose(gains, [1e170, 0.0, 1e200], rtol=1e-15)


@pytest.mark.parametrize("field,value", [("gain", 1e300), ("pinv_eps", 5e-324),
                                         ("damping", 1e-13), ("max_linear_speed", 1e13)])
def test_parameters_beyond_the_accepted_range_are_bad_input(field, value):
    with pytest.raises(InvalidInput, match=rf"{field}: must be .*in \[1e-12, 1e12\]"):
        ControllerParams(**{field: value})


def test_unguarded_pinv_spikes_but_stays_finite():
    # Next to the stretched singularity a radial demand needs huge joint rates.
    params = ControllerParams(policy="pinv", guarded=False)
    q = np.array([0.0, 1e-4])
    solution = resolved_rate_step(TWO, q, Target([3.0, 0.0, 0.0]), np.zeros(2), "planar_xy",
                                  limits(2), params)
    assert np.all(np.isfinite(solution.qdot))
    assert np.max(np.abs(solution.qdot)) > 1e3  # the spike the guards exist to prevent
    guarded = resolved_rate_step(TWO, q, Target([3.0, 0.0, 0.0]), np.zeros(2), "planar_xy",
                                 limits(2), ControllerParams())
    assert np.max(np.abs(guarded.qdot)) <= 2.0


def test_exact_singularity_pinv_truncates_without_nan():
    params = ControllerParams(policy="pinv", guarded=False)
    solution = resolved_rate_step(TWO, np.zeros(2), Target([3.0, 0.5, 0.0]), np.zeros(2),
                                  "planar_xy", limits(2), params)
    assert np.all(np.isfinite(solution.qdot))
    # Only the range direction u1 = (0, 1) is served: the tip moves along y only.
    tip_velocity = TWO.update(np.zeros(2))[2][:2] @ solution.qdot
    assert abs(tip_velocity[0]) < 1e-12 and tip_velocity[1] > 0


def test_singularity_guard_decelerates_approach_and_allows_escape():
    sigma = np.array([2.0, 0.01])
    gains = 1.0 / sigma
    errors, sensitivity = np.array([0.1, 0.1]), np.array([0.4, 0.4])  # [m], [1/rad]
    no = np.zeros(2, dtype=bool)
    approach = guards.singularity_caps(sigma, gains, np.array([0.0, -1.0]), 0.05, 2.0, errors,
                                       sensitivity, no)
    away = guards.singularity_caps(sigma, gains, np.array([0.0, 1.0]), 0.05, 2.0, errors,
                                   sensitivity, no)
    saddle = guards.singularity_caps(sigma, gains, np.array([0.0, -1.0]), 0.05, 2.0, errors,
                                     sensitivity, np.array([False, True]))
    assert gains[1] * saddle[1] == pytest.approx(2.0 * guards.SADDLE_FRACTION)
    # Joint speed allowed along v2: ramped when approaching, full when backing out.
    assert gains[1] * approach[1] == pytest.approx(2.0 * 0.01 / 0.05)
    assert gains[1] * away[1] == pytest.approx(2.0)
    assert approach[0] == away[0] == np.inf  # the fat direction is untouched
    demand = np.array([0.1, 0.1])  # induces 10 rad/s along v2
    clipped, scale = guards.cap_coefficients(demand, approach, demand)
    assert clipped[0] == 0.1 and clipped[1] == pytest.approx(approach[1])
    assert scale == pytest.approx(approach[1] / 0.1)
    _, scale_away = guards.cap_coefficients(demand, away, demand)
    assert scale < scale_away < 1.0


def test_singularity_guard_lets_a_goal_before_the_singularity_be_approached_at_full_speed():
    # sigma = 0.01 falling at 0.4 per rad along v: at most 0.01^2 / 0.8 = 125 um of error
    # can go before sigma reaches 0. Beyond that the approach decelerates (ramp 0.2);
    # at 100 um left it may go at full speed; halfway between, in proportion.
    sigma, gains = np.array([2.0, 0.01]), np.array([0.5, 100.0])
    rate, sensitivity = np.array([0.0, -1.0]), np.array([0.0, 0.4])

    def allowed(error: float) -> float:  # joint speed allowed along v2 [rad/s]
        caps = guards.singularity_caps(sigma, gains, rate, 0.05, 2.0, np.array([0.0, error]),
                                       sensitivity, np.zeros(2, dtype=bool))
        return gains[1] * caps[1]

    assert allowed(0.1) == pytest.approx(2.0 * 0.01 / 0.05)  # far: the ramp
    assert allowed(100e-6) == pytest.approx(2.0)
    assert allowed(250e-6) == pytest.approx(2.0 * 0.5)


def test_guard_scale_is_one_far_from_singularities():
    solution = resolved_rate_step(TWO, np.array([0.3, 1.2]), Target([1.2, 0.9, 0.0]),
                                  np.zeros(2), "planar_xy", limits(2, cap=100, accel=1e6),
                                  ControllerParams())
    assert solution.scales == (1.0, 1.0, 1.0, 1.0, 1.0)
    assert solution.binding == "none"


@pytest.mark.parametrize("guarded", [True, False])
def test_the_packed_row_has_exactly_its_layout(guarded):
    # The loop stores each step's row in a (steps, layout.size) buffer: a row one entry
    # longer or shorter would not fit, and every entry is a field of the Solution.
    params = ControllerParams(guarded=guarded)
    q, prev = np.array([0.3, 1.2, -0.4]), np.array([0.1, -0.2, 0.05])
    row = resolved_rate_row(THREE, q, Target([1.2, 0.9, 0.0]), prev, "planar_xy",
                            limits(3), params)
    assert row.shape == (row_layout(3, 2).size,)
    solution = resolved_rate_step(THREE, q, Target([1.2, 0.9, 0.0]), prev, "planar_xy",
                                  limits(3), params)
    assert np.array_equal(pack(solution), row)


def test_velocity_cap_keeps_direction():
    qdot = np.array([3.0, -1.0, 0.5])
    scaled, scale = guards.velocity_cap(qdot, np.array([1.0, 1.0, 1.0]))
    assert scale == pytest.approx(1 / 3)
    assert np.allclose(np.cross(scaled, qdot), 0)
    assert np.max(np.abs(scaled)) == pytest.approx(1.0)


def test_null_space_motion_does_not_move_the_task():
    # The 3-link arm doing an xy task has a 1-D null space: posture moves through it.
    params = ControllerParams(null_gain=3.0)
    lim = limits(3, cap=100, accel=1e6)._replace(posture=np.array([1.0, -1.0, 1.0]))
    solution = resolved_rate_step(THREE, np.array([0.2, 0.4, 0.3]), Target([1.0, 1.0, 0.0]),
                                  np.zeros(3), "planar_xy", lim, params)
    assert np.linalg.norm(solution.qdot_null) > 0.1
    assert solution.leak < 1e-12


def gains_of(policy, sigma, params=None):
    p = params or ControllerParams()
    return inverse_gains(np.asarray(sigma, dtype=float), POLICY_CODES[policy], p.pinv_eps,
                         p.damping, p.damping_max, p.sigma_damping)


@pytest.mark.parametrize("policy", POLICY_NAMES)
def test_policies_agree_far_from_singularities(policy):
    sigma = np.array([2.0, 1.0, 0.5])
    gains, damping = gains_of(policy, sigma)
    if policy == "dls":
        assert damping > 0 and np.allclose(gains, sigma / (sigma**2 + damping**2))
    else:
        assert damping == 0 and np.allclose(gains, 1 / sigma, rtol=1e-15)


def test_adaptive_damping_rises_smoothly():
    params = ControllerParams()
    lams = [gains_of("adaptive", [1.0, s], params)[1]
            for s in np.linspace(0.0, 0.05, 51)]
    assert lams[0] == pytest.approx(params.damping_max)
    assert lams[-1] == 0.0
    assert np.all(np.diff(lams) <= 0)


def test_filtered_damps_only_small_directions():
    gains, _ = gains_of("filtered", [1.0, 0.001])
    assert gains[0] == 1.0 and gains[1] < 1.0


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_q_raises(bad):
    with pytest.raises(NonFiniteInput, match="q"):
        resolved_rate_step(TWO, np.array([0.0, bad]), Target([1.0, 1.0, 0.0]), np.zeros(2),
                           "planar_xy", limits(2), ControllerParams())


@pytest.mark.parametrize("value", [1e296, -1e300, np.nextafter(1e6, np.inf)])
def test_q_beyond_any_physical_range_is_bad_input(value):
    # At 1e296 rad sin/cos are meaningless and the law's commands came out NaN.
    for q in (np.array([value, 0.0]), np.array([0.0, value])):
        with pytest.raises(InvalidInput) as caught:
            resolved_rate_step(TWO, q, Target([1.0, 1.0, 0.0]), np.zeros(2), "planar_xy",
                               limits(2), ControllerParams())
        assert str(caught.value) == f"q: every entry must be within +-1e+06 rad (got {value:g})"
    # The bound itself is accepted, and gives a finite command within the caps.
    solution = resolved_rate_step(TWO, np.array([1e6, -1e6]), Target([1.0, 1.0, 0.0]),
                                  np.zeros(2), "planar_xy", limits(2), ControllerParams())
    assert np.all(np.isfinite(solution.qdot)) and MAX_JOINT_POSITION == 1e6


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e296])
def test_every_controller_refuses_a_q_beyond_range_or_not_finite(name, bad):
    from rrc.control.factory import make_controller
    from rrc.models import load_robot

    robot = load_robot("planar2")
    controller = make_controller(name, robot)
    error = NonFiniteInput if not np.isfinite(bad) else InvalidInput
    with pytest.raises(error) as caught:
        controller.solve(np.array([bad, 0.0]), Target([1.0, 1.0, 0.0]), np.zeros(2))
    assert str(caught.value).startswith("q: ")


def test_non_finite_target_raises():
    with pytest.raises(NonFiniteInput, match="target"):
        Target([np.nan, 0.0, 0.0])


@pytest.mark.parametrize("position", [[1e308, 0.0, 0.0], [0.0, -100.5, 0.0]])
def test_a_target_far_beyond_any_arm_is_bad_input(position):
    # 1e308 m: the task error times the gain overflowed to inf, and MuJoCo got a NaN command.
    with pytest.raises(InvalidInput, match=r"target: every coordinate must be within \+-100 m"):
        Target(position)
    Target([100.0, -100.0, 100.0])  # the bound itself is allowed


@pytest.mark.parametrize("rotation", [2.0 * np.eye(3), np.diag([1.0, 1.0, -1.0]),
                                      np.ones((3, 3))])
def test_a_target_rotation_must_be_a_rotation(rotation):
    with pytest.raises(InvalidInput, match="^rotation: must be a rotation matrix: orthonormal"):
        Target([0.5, 0.0, 0.5], rotation)


def test_a_python_target_names_its_own_fields_and_the_cli_its_flag():
    # The Python API's names (they said --rpy, a flag a Python user never typed).
    with pytest.raises(InvalidInput, match="^rotation: must be a finite 3x3"):
        Target([0.5, 0.0, 0.5], np.eye(2))
    with pytest.raises(InvalidInput, match="^rpy: needs 3 numbers"):
        Target.from_rpy([0.5, 0.0, 0.5], [0.0, 1.0])
    with pytest.raises(NonFiniteInput, match="^rpy: "):
        Target.from_rpy([0.5, 0.0, 0.5], [0.0, np.inf, 0.0])
    with pytest.raises(InvalidInput, match="^--rpy: needs 3 numbers"):
        Target.from_rpy([0.5, 0.0, 0.5], [0.0, 1.0], "--rpy")


@pytest.mark.parametrize("field,value", [("gain", 0.0), ("gain", -1.0), ("dt", np.nan),
                                         ("sigma_guard", 0.0)])
def test_params_validation_names_the_field(field, value):
    with pytest.raises(InvalidInput, match=field):
        ControllerParams(**{field: value})


def test_non_positive_cap_rejected():
    with pytest.raises(InvalidInput, match="velocity_caps"):
        ControllerParams(velocity_caps=np.array([1.0, 0.0]))


def test_unknown_policy_lists_names():
    with pytest.raises(UnknownName, match="adaptive"):
        ControllerParams(policy="magic")


@settings(max_examples=300, deadline=None, derandomize=True)
@given(axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
       angle=st.one_of(st.floats(0.0, np.pi), st.sampled_from([0.0, 1e-9, 1e-5, np.pi - 1e-6,
                                                                np.pi - 1e-5, np.pi])),
       base=st.tuples(st.floats(-np.pi, np.pi), st.floats(-1.5, 1.5), st.floats(-np.pi, np.pi)))
def test_rotation_error_equals_pinocchio_log3(axis, angle, base):
    import pinocchio as pin

    from rrc.law.task import rotation_error

    axis = np.asarray(axis)
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    axis = axis / np.linalg.norm(axis)
    current = pin.rpy.rpyToMatrix(np.asarray(base))
    target = pin.exp3(angle * axis) @ current
    ours = rotation_error(target, current)
    reference = pin.log3(target @ current.T)
    if angle > np.pi - 1e-5:  # at pi, +axis and -axis are the same rotation
        assert np.allclose(np.abs(ours), np.abs(reference), atol=1e-6)
        assert np.linalg.norm(ours) == pytest.approx(np.linalg.norm(reference), abs=1e-6)
    else:
        assert np.allclose(ours, reference, atol=1e-9)


def test_controller_solve_accepts_lists_and_rejects_wrong_lengths():
    from rrc.control.factory import make_controller
    from rrc.models import load_robot

    robot = load_robot("planar2")
    controller = make_controller("guarded", robot, "planar_xy")
    solution = controller.solve([0.4, 1.2], Target([1.2, 0.9, 0.0]), [0.0, 0.0])
    assert np.all(np.abs(solution.qdot) <= robot.velocity_caps)
    with pytest.raises(InvalidInput, match="q: needs 2 numbers"):
        controller.solve([0.4, 1.2, 0.0], Target([1.2, 0.9, 0.0]), [0.0, 0.0])
    with pytest.raises(InvalidInput, match="qdot_prev: needs 2 numbers"):
        controller.solve([0.4, 1.2], Target([1.2, 0.9, 0.0]), [0.0])


def test_other_float_and_integer_arrays_are_converted_for_the_law_and_the_dampers():
    """Only float64 reaches the compiled kernels (no other specialisation is compiled, and
    the collision dampers see the same q as the law)."""
    from rrc.control.factory import make_controller
    from rrc.law.collision import damper_count, due_count
    from rrc.law.resolved_rate import _law
    from rrc.models import load_robot

    robot = load_robot("panda")
    controller = make_controller("guarded", robot, "position")
    target = Target([0.45, -0.3, 0.35])
    q, previous = np.round(robot.home, 1), np.full(robot.nq, 0.25)
    expected = controller.solve_row(q, target, previous)
    for q_as, previous_as in ((q.astype(np.float32), previous),
                              (q, previous.astype(np.float32)),
                              (q.astype(np.float32), previous.astype(np.int64))):
        row = controller.solve_row(q_as, target, previous_as)
        again = controller.solve_row(q_as.astype(float), target, previous_as.astype(float))
        np.testing.assert_array_equal(row, again)
    assert np.isfinite(expected).all()
    for kernel in (_law, due_count, damper_count):  # (none under NUMBA_DISABLE_JIT=1, the
        for signature in getattr(kernel, "signatures", ()):  # mutation check's pure Python)
            assert all(getattr(a, "dtype", None) is None or a.dtype.name in ("float64", "int64",
                                                                             "bool")
                       for a in signature), (kernel, signature)


def test_tracking_lag_brakes_each_joint_from_where_its_servo_is_heading():
    # The elbow at 2.9 rad, 0.1 rad short of its limit, commanded up at 1.2 rad/s, the target
    # asking it to fold further. Braking from 2.9 allows 1.31 rad/s: the command need not slow.
    # With a lag of 0.05 s the brake counts from 2.9 + 0.05 * 1.2 = 2.96 rad, 0.04 from the
    # limit (0.73 rad/s): the command brakes as hard as a_max allows, to 1.2 - a_max dt.
    from rrc.law.joint_box import limit_speed

    lim, dt = limits(2, cap=2.0, accel=10.0), 0.002
    fast = dict(null_gain=0.0, gain=50.0, max_linear_speed=100.0)  # the task asks for the caps
    q, prev = np.array([0.0, 2.9]), np.array([0.0, 1.2])
    tcp = TWO.placement_and_jacobian(q)[0][:3, 3]
    target = Target(0.2 * tcp)  # nearer the base: the elbow folds further
    qdot = {}
    for lag in (0.0, 0.05):
        params = ControllerParams(tracking_lag=lag, dt=dt, **fast)
        qdot[lag] = resolved_rate_step(TWO, q, target, prev, "planar_xy", lim, params).qdot
    assert limit_speed(0.1, 10.0, dt) > 1.2 + 10.0 * dt > 1.2 - 10.0 * dt > limit_speed(0.04, 10.0,
                                                                                         dt)
    assert qdot[0.0][1] > 1.2  # not braking
    assert qdot[0.05][1] == pytest.approx(1.2 - 10.0 * dt, abs=1e-12)  # braking as hard as it may
    # The default is the simulated servos' lag, 0.02 s (tests/test_scenes.py): heading
    # 2.924 rad, braking allows limit_speed(0.076) = 1.12 rad/s: braking as hard as it may.
    default = resolved_rate_step(TWO, q, target, prev, "planar_xy", lim,
                                 ControllerParams(dt=dt, **fast)).qdot
    assert limit_speed(0.1 - 0.02 * 1.2, 10.0, dt) < 1.2 - 10.0 * dt
    assert default[1] == pytest.approx(1.2 - 10.0 * dt, abs=1e-12)
    # Where the braking speed from the heading lies inside the acceleration window it is the
    # bound itself: lag 0.0125 s heads to 2.915 rad, 0.085 from the limit.
    params = ControllerParams(tracking_lag=0.0125, dt=dt, **fast)
    bounded = resolved_rate_step(TWO, q, target, prev, "planar_xy", lim, params).qdot
    assert bounded[1] == pytest.approx(limit_speed(0.085, 10.0, dt), abs=1e-12)
    # A previous command beyond the cap counts at the cap (as the box takes it): from 2.5 rad
    # at 3 rad/s with a lag of 0.1 s the heading is 2.7 (braking allows 2.39, above the
    # cap: full speed), not 2.8 (1.93: braking).
    q, prev = np.array([0.0, 2.5]), np.array([0.0, 3.0])
    target = Target(0.2 * TWO.placement_and_jacobian(q)[0][:3, 3])
    params = ControllerParams(tracking_lag=0.1, dt=dt, **fast)
    assert resolved_rate_step(TWO, q, target, prev, "planar_xy", lim, params).qdot[1] == 2.0
