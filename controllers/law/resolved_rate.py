"""The resolved-rate control law, top to bottom.

One step, from the joint positions ``q`` and a TCP target to a joint velocity
command:

1. Kinematics (Pinocchio): TCP pose and the 6 x n Jacobian, world-aligned.
2. SVD of the masked Jacobian, ``J = U diag(sigma) V^T``, every step (LAPACK's
   Jacobi SVD, ``controllers/law/svd.py``).
3. Task: error -> desired twist (gain [1/s]); keep the masked rows. A pose task's
   twist moves the TCP point straight, or along the SE(3) geodesic
   (``params.pose_path``).
4. Inverse policy: gains ``g_i`` so that ``q_dot = V diag(g) U^T x_dot``; the
   task-space speed limits apply to the twist this command produces.
5. Secondary motion ``z``: posture toward the reference (nearest equivalent
   angle on joints that turn more than once) and a push away from limits
   inside the limit margin.
6. Singularity guard (when guarded): the task speed along thin singular
   directions is capped, approaching ones decelerating (``controllers/law/guards.py``).
7. The joint box (``controllers/law/joint_box.py``): velocity caps, position-limit
   braking (from where the servo is heading with ``params.tracking_lag``) and
   acceleration caps as one interval per joint. The task is solved
   inside the caps and braking by saturation in the null space
   (``controllers/law/saturation.py``): the most critical joint is held at its bound
   and the task re-solved with the others through the same inverse policy,
   scaled (direction kept) only when no command within them produces it;
   constraint rows (collision dampers) enter the same loop, and ``z`` rides in
   the null space left (``null_space.py``). The command then moves from the
   previous one toward that solution by at most ``a_max dt`` per joint, along
   the segment between the two (``joint_box.accelerate``), so it lies in the box.
   When that step would produce a twist over the speed limits (the re-solve's
   least-squares fit can move the motion between linear and angular rows), the
   solution is scaled toward 0 first, where the box and the dampers allow it.

Every intermediate the user may want to inspect comes back in a ``Solution``
(``controllers/law/solution.py``; the kernel returns it as one packed row).
The guarantee: with ``params.guarded``, for any finite ``q`` and target, the
command lies in the joint box, so every ``|solution.qdot[i]| <= velocity_caps[i]``
and ``|qdot - qdot_prev| <= a_max dt`` (with ``qdot_prev`` taken within the caps).

Step 1 runs in Python (Pinocchio); steps 2-7 run in one numba-compiled
kernel, ``_law``, because numpy's per-call cost on 7-vectors would otherwise be
most of the step. Parameters reach it as one vector (``ControllerParams.vector``),
the target as one (``Target.vector``) and the joint bounds as one table
(``Limits.table``), which keeps the call cheap. Near a singularity the guard
needs dJ/dt along each thin direction: the kernel then asks for it and is
called a second time.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Protocol

import numpy as np

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.law import guards
from rrc.law.inverse_policies import inverse_gains
from rrc.law.joint_box import (
    ACCELERATION,
    POSITION,
    VELOCITY,
    accelerate,
    limit_box,
    window_box,
)
from rrc.law.kernel_cache import is_ready, kernel
from rrc.law.names import TASK_SLICES
from rrc.law.null_space import (
    limit_avoidance_velocity,
    posture_velocity,
    project_null,
    secondary_bounds,
)
from rrc.law.params import (
    MAX_JOINT_POSITION,
    P_DAMPING,
    P_DAMPING_MAX,
    P_DT,
    P_GAIN,
    P_GUARDED,
    P_LIMIT_GAIN,
    P_LIMIT_MARGIN,
    P_MAX_ANGULAR,
    P_MAX_LINEAR,
    P_NULL_FRACTION,
    P_NULL_GAIN,
    P_PINV_EPS,
    P_POLICY,
    P_POSE_PATH,
    P_SIGMA_DAMPING,
    P_SIGMA_GUARD,
    P_SINGULAR_SPEED,
    P_TRACKING_LAG,
    ControllerParams,
)
from rrc.law.saturation import (  # _mul: the law's one small A @ x kernel
    FEASIBILITY_TOLERANCE,
    NO_CONSTRAINT,
    _mul,
    brake_for_rows,
    solve_in_box,
)
from rrc.law.solution import (
    I_ACCELERATION,
    I_BINDING,
    I_BLOCKED_DESCENT,
    I_BLOCKER,
    I_CLIPPED,
    I_COLLISION,
    I_CONDITION,
    I_CRITICAL,
    I_DAMPING,
    I_DESCENT,
    I_LEAK,
    I_MANIPULABILITY,
    I_NEEDS_RATE,
    I_NULL_SCALE,
    I_ORIENTATION_ERROR,
    I_POSITION,
    I_POSITION_ERROR,
    I_SATURATED,
    I_SINGULARITY,
    I_TASK_SCALE,
    I_VELOCITY,
    INFO_SIZE,
    NO_BINDING,
    Solution,
    row_layout,
    unpack,
)
from rrc.law.svd import CONDITION_FLOOR, _dot, decompose, rank
from rrc.law.task import Target, screw_position_error, twist_speed_scale
from rrc.law.task import rotation_error as rotation_error_of


class KinematicsLike(Protocol):
    """What the law needs from a kinematics backend (``models.Kinematics``)."""

    def placement_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the TCP placement (4, 4) [m] and the (6, n) world-aligned Jacobian."""
        ...

    def jacobian_time_variation(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Return dJ/dt (6, n) along ``qdot``."""
        ...


class Limits(NamedTuple):
    """Per-joint bounds the guards enforce (build with ``Limits.create``).

    Attributes:
        lower: Position lower limits [rad].
        upper: Position upper limits [rad].
        velocity: Velocity caps [rad/s].
        acceleration: Acceleration caps [rad/s^2].
        posture: Null-space posture reference [rad].
        brake_distance: ``cap^2 / (2 a_max)`` [rad]: closer to a limit than this,
            braking may bind.
        table: The six rows above stacked (6, n), as the compiled law reads them.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    posture: np.ndarray
    brake_distance: np.ndarray
    table: np.ndarray

    @staticmethod
    def create(lower: np.ndarray, upper: np.ndarray, velocity: np.ndarray,
               acceleration: np.ndarray, posture: np.ndarray) -> Limits:
        """Bundle the bounds and derive the braking distances."""
        arrays = [np.array(a, dtype=float) for a in (lower, upper, velocity, acceleration,
                                                     posture)]
        arrays.append(arrays[2] ** 2 / (2.0 * arrays[3]))
        return Limits(*arrays, np.ascontiguousarray(np.vstack(arrays)))


class Constraints(NamedTuple):
    """Linear inequality rows on the joint velocity, ``rows @ q_dot >= bounds``.

    Attributes:
        rows: (r, n) [task units per rad/s], e.g. a close pair's normal times the
            relative point Jacobian (``controllers/collision.py``).
        bounds: (r,) [m/s].
    """

    rows: np.ndarray
    bounds: np.ndarray


@functools.cache
def no_constraints(n: int) -> Constraints:
    """No rows, for ``n`` joints."""
    return Constraints(np.zeros((0, n)), np.zeros(0))


def resolved_rate_step(kinematics: KinematicsLike, q: np.ndarray, target: Target,
                       qdot_prev: np.ndarray, mask: str, limits: Limits,
                       params: ControllerParams, constraints: Constraints | None = None
                       ) -> Solution:
    """One step of the resolved-rate law.

    Args:
        kinematics: Pinocchio kinematics of the robot.
        q: (n,) joint positions [rad].
        target: TCP goal.
        qdot_prev: (n,) previous command [rad/s] (for the acceleration caps).
        mask: Task mask name, a key of ``rrc.law.task.TASK_ROWS``.
        limits: Joint bounds.
        params: Gains, thresholds and policy.
        constraints: Inequality rows the command must meet (the box wins when both
            cannot hold); None for none.

    Returns:
        The command and every intermediate, as a ``Solution``.

    Raises:
        NonFiniteInput: ``q`` or ``qdot_prev`` holds NaN or inf.
        InvalidInput: Unknown mask, a pose task without a target orientation, or a
            ``q`` entry beyond ``MAX_JOINT_POSITION`` (1e6 rad) from 0.
    """
    row = resolved_rate_row(kinematics, q, target, qdot_prev, mask, limits, params,
                            constraints)
    return unpack(row, row_layout(limits.table.shape[1], TASK_SLICES[mask].stop))


def resolved_rate_row(kinematics: KinematicsLike, q: np.ndarray, target: Target,
                      qdot_prev: np.ndarray, mask: str, limits: Limits,
                      params: ControllerParams, constraints: Constraints | None = None
                      ) -> np.ndarray:
    """``resolved_rate_step`` as a packed row (``controllers/law/solution.py``): the loop's path."""
    rows = TASK_SLICES.get(mask)
    if rows is None:
        raise InvalidInput("mask", f"unknown {mask!r}; allowed: {', '.join(TASK_SLICES)}")
    if rows.stop > 3 and target.rotation is None:
        raise InvalidInput("target", f"the {mask!r} task needs an orientation (rpy)")
    n = limits.table.shape[1]
    if (type(q) is not np.ndarray or type(qdot_prev) is not np.ndarray or q.dtype != float
            or qdot_prev.dtype != float):
        q, qdot_prev = np.asarray(q, dtype=float), np.asarray(qdot_prev, dtype=float)
    if q.shape != (n,) or qdot_prev.shape != (n,):
        _raise_bad_input(q, qdot_prev, n)

    if constraints is None:
        constraints = no_constraints(n)

    # 1. Kinematics.
    placement, jacobian = kinematics.placement_and_jacobian(q)

    # 2-7. The compiled law (SVD onward) on the task rows; near a singularity it asks
    # for dJ/dt along its thin directions and is called again with them.
    row = _law(jacobian, rows.stop, placement, target.vector, q, qdot_prev, params.vector,
               limits.table, _NO_RATES, False, constraints.rows, constraints.bounds)
    needs_rate = row[3 * n + I_NEEDS_RATE]
    if needs_rate:
        if needs_rate < 0:  # q or qdot_prev not finite, or q beyond MAX_JOINT_POSITION:
            # the kernel checks before any math
            _raise_bad_input(q, qdot_prev, n)
        # dJ/dt along each thin direction's right singular vector v_i (unit joint speed).
        layout = row_layout(n, rows.stop)
        sigma = row[layout.sigma:layout.tcp]
        vt = row[layout.vt:layout.size].reshape(layout.k, n)
        jacobian_rate = np.zeros((layout.k, 6, n))
        for i in np.flatnonzero(sigma < params.sigma_guard):
            jacobian_rate[i] = kinematics.jacobian_time_variation(q, vt[i])
        row = _law(jacobian, rows.stop, placement, target.vector, q, qdot_prev,
                   params.vector, limits.table, jacobian_rate, True, constraints.rows,
                   constraints.bounds)
    return row


def law_kernel_ready() -> bool:
    """True when the next step will not compile the law's kernel (``kernel_cache.is_ready``)."""
    return is_ready(_law)


#: |d sigma / d theta| along a thin direction v [task units / rad^2] at or below which sigma
#: counts as level there (neither approached nor left: rounding of a zero, e.g. base yaw):
#: the singularity guard then inverts the direction exactly, whatever the rounding's sign.
LEVEL_SIGMA_RATE = 1e-9

#: A gain in task progress (x_dot^T J q_dot) below this fraction of the full progress
#: |x_dot|^2 is rounding, not a gain: the secondary motion is kept over it.
PROGRESS_TOLERANCE = 1e-9

#: A produced twist this far over a speed limit (relative) is rounding: left as it is.
SPEED_LIMIT_ROUNDING = 1e-9

#: The first call's stand-in for the rates (the kernel reads them only when asked).
_NO_RATES = np.zeros((1, 6, 1))

# Rows of ``Limits.table``.
_LOWER, _UPPER, _VELOCITY, _ACCELERATION, _POSTURE, _BRAKE = range(6)


def _raise_bad_input(q: np.ndarray, qdot_prev: np.ndarray, n: int) -> None:
    for name, values in (("q", q), ("qdot_prev", qdot_prev)):
        if values.shape != (n,):
            raise InvalidInput(name, f"needs {n} numbers, one per joint (got shape "
                                     f"{values.shape})")
        if not np.all(np.isfinite(values)):
            raise NonFiniteInput(name)
    if np.abs(q).max() > MAX_JOINT_POSITION:
        raise InvalidInput("q", f"every entry must be within +-{MAX_JOINT_POSITION:g} rad "
                                f"(got {q[np.argmax(np.abs(q))]:g})")


@kernel
def _law(jacobian_full, task_rows, placement, target, q, qdot_prev, p, table, jacobian_rate,
         have_rate, rows, bounds):
    """Steps 2-7 of the law (see the module docstring) on ``jacobian_full[:task_rows]``.

    ``placement`` is the TCP's (4, 4), ``target`` is ``Target.vector``, ``p`` is
    ``params.vector``; ``rows @ q_dot >= bounds`` are the constraint rows (the
    collision dampers; (0, n) when there are none). Returns the packed row
    (``controllers/law/solution.py``); its ``info[I_NEEDS_RATE]`` is 1 when dJ/dt is
    needed, -1 when ``q`` or ``qdot_prev`` is not finite or ``q`` lies beyond
    ``MAX_JOINT_POSITION`` (nothing else is computed then).
    """
    info = np.zeros(INFO_SIZE)
    if not _sound_input(q, qdot_prev):
        info[I_NEEDS_RATE] = -1.0
        return np.concatenate((q, q, q, info))
    jacobian = jacobian_full[:task_rows]
    # 2. SVD every step, on the masked Jacobian: U (m, m), sigma (k,), Vt (k, n).
    U, sigma, Vt = decompose(jacobian)
    k = sigma.shape[0]
    m = U.shape[0]
    n_linear = min(m, 3)
    U_k = U[:, :k]
    lower, upper, velocity = table[_LOWER], table[_UPPER], table[_VELOCITY]
    acceleration = table[_ACCELERATION]
    # 3. Task error -> desired twist, masked rows only.
    position = placement[:3, 3]
    position_error = target[:3] - position
    rotation_error = np.zeros(3)  # 0 when not controlled
    if m > 3:
        rotation_error = rotation_error_of(target[3:].reshape((3, 3)),
                                           np.ascontiguousarray(placement[:3, :3]))
    # A pose task moves the TCP point straight, or along the SE(3) geodesic (``screw``).
    linear_error = position_error
    if m > 3 and p[P_POSE_PATH] == 1.0:
        linear_error = screw_position_error(position_error, rotation_error)
    twist = np.zeros(m)
    for i in range(m):
        twist[i] = p[P_GAIN] * (linear_error[i] if i < 3 else rotation_error[i - 3])
    info[I_POSITION_ERROR] = _norm(position_error)
    info[I_ORIENTATION_ERROR] = _norm(rotation_error)
    info[I_SINGULARITY] = info[I_POSITION] = info[I_VELOCITY] = 1.0
    info[I_ACCELERATION] = info[I_COLLISION] = info[I_TASK_SCALE] = info[I_NULL_SCALE] = 1.0
    info[I_CRITICAL] = NO_CONSTRAINT
    product = 1.0
    for i in range(k):
        product *= sigma[i]
    info[I_MANIPULABILITY] = product
    info[I_CONDITION] = sigma[0] / max(sigma[k - 1], CONDITION_FLOOR)

    # 4. Inverse policy. Task speed demanded along each singular direction; the speed
    #    limits scale the twist this command would produce (U diag(sigma g) c).
    gains, damping = inverse_gains(sigma, int(p[P_POLICY]), p[P_PINV_EPS], p[P_DAMPING],
                                   p[P_DAMPING_MAX], p[P_SIGMA_DAMPING])
    info[I_DAMPING] = damping
    coefficients = _tmul(U_k, twist)
    transmission = sigma * gains
    demanded = coefficients * twist_speed_scale(_mul_product(U_k, transmission, coefficients),
                                                n_linear, p[P_MAX_LINEAR], p[P_MAX_ANGULAR])
    qdot_task = _tmul_product(Vt, gains, demanded)
    if p[P_GUARDED] == 0.0:  # textbook law: q_dot = J+ x_dot, nothing else.
        return _pack(qdot_task, qdot_task, np.zeros_like(q), info, twist, sigma, position, U,
                     Vt)

    # 5. Secondary motion: posture (nearest equivalent angle) and limit avoidance.
    z = posture_velocity(q, table[_POSTURE], p[P_NULL_GAIN], lower, upper, p[P_LIMIT_MARGIN])
    clearance = _clearance(q, lower, upper)  # [rad] to the nearest limit
    if clearance < p[P_LIMIT_MARGIN]:
        z += limit_avoidance_velocity(q, lower, upper, p[P_LIMIT_MARGIN], p[P_LIMIT_GAIN])
    eps = p[P_PINV_EPS]
    qdot_demanded = qdot_task + project_null(Vt, rank(sigma, eps), z)

    # 6. Singularity guard: the joint speed along thin directions is capped, approaching
    #    ones decelerating, unless the error along the direction can be removed before
    #    the singularity: then the direction is also inverted exactly (damping would
    #    slow the last millimetres to a near-singular goal by sigma^2/(sigma^2+lambda^2)).
    limited = demanded
    descent_twist = twist  # what the descent measure below may count on
    if sigma[k - 1] < p[P_SIGMA_GUARD]:
        if not have_rate:  # the caller computes dJ/dt along the thin v_i and calls again
            info[I_NEEDS_RATE] = 1.0
            return _pack(qdot_demanded, qdot_demanded, qdot_demanded - qdot_task, info,
                         twist, sigma, position, U, Vt)
        # Along v_i itself (unit joint speed), sigma_i changes at u_i^T (dJ/dt) v_i; the
        # command moves along v_i with the sign of c_i: a falling sigma means approaching.
        # Moving along v_i, the task also curves by (dJ/dt) v_i: where that runs along the
        # error faster than sigma_i^2 (a saddle: the error falls either way along v_i),
        # passing the singularity helps the task, and the approach keeps a floor speed.
        sigma_rate = np.zeros(k)
        sensitivity = np.zeros(k)
        saddle = np.zeros(k, dtype=np.bool_)
        errors = np.abs(coefficients) / p[P_GAIN]  # task error along each u_i
        for i in range(k):
            if sigma[i] >= p[P_SIGMA_GUARD]:
                continue
            curve = _mul(jacobian_rate[i, :task_rows], Vt[i])
            saddle[i] = np.sum(twist * curve) / p[P_GAIN] > sigma[i] * sigma[i]
            change = np.sum(U_k[:, i] * curve)
            sigma_rate[i] = change if coefficients[i] >= 0.0 else -change
            sensitivity[i] = abs(change)
            # Invert the direction exactly where the error along u_i can go before sigma_i
            # reaches 0 (the cap below bounds the joint speed instead): approaching, in
            # proportion as it can; level (sigma_i neither falls nor rises along v_i, e.g.
            # base yaw with the TCP near the base axis), fully: the sign of sigma_rate is
            # rounding there, and with the damped gain on one side of it the command
            # flipped step to step, the acceleration caps holding the arm to a crawl.
            if sigma[i] >= eps and errors[i] > 0.0:
                before = 0.0  # leaving: the damped gain stays
                if sensitivity[i] <= LEVEL_SIGMA_RATE:
                    before = 1.0
                elif sigma_rate[i] < 0.0:
                    before = guards.removable_fraction(sigma[i], sensitivity[i], errors[i])
                gains[i] += before * (1.0 / sigma[i] - gains[i])
        transmission = sigma * gains
        demanded = coefficients * twist_speed_scale(_mul_product(U_k, transmission,
                                                                 coefficients),
                                                    n_linear, p[P_MAX_LINEAR],
                                                    p[P_MAX_ANGULAR])
        speed = p[P_SINGULAR_SPEED] if p[P_SINGULAR_SPEED] > 0.0 else velocity.min()
        caps = guards.singularity_caps(sigma, gains, sigma_rate, p[P_SIGMA_GUARD], speed,
                                       errors, sensitivity, saddle)
        capped, info[I_SINGULARITY] = guards.cap_coefficients(coefficients, caps, demanded)
        # Motion along a thin direction counts for the descent only as far as its cap lets
        # it: the guard bounds it as the box bounds the joints.
        descent_twist = twist + _mul(U_k, capped - coefficients)
        # The speed limits apply again to what the capped command produces.
        limited = capped * twist_speed_scale(_mul_product(U_k, transmission, capped),
                                             n_linear, p[P_MAX_LINEAR], p[P_MAX_ANGULAR])
        # A cap below the raw speed but above the speed-limited demand still bends the
        # twist once the speed limits rescale it: the scale is what each capped direction
        # kept of its demand (e.g. a stretched arm, caps far above the demand).
        for i in range(k):
            if capped[i] != coefficients[i] and demanded[i] != 0.0:
                info[I_SINGULARITY] = min(info[I_SINGULARITY], abs(limited[i] / demanded[i]))

    # 7. The limit box (velocity caps, position-limit braking) and the task re-solved in
    #    it, saturating joints (SNS), the secondary motion riding along in the null space
    #    left; when the two do not fit, the secondary motion yields. Then the step toward
    #    that command, at most a_max dt per joint (the acceleration caps).
    # Braking for a limit starts from where the servo is heading (``params.tracking_lag``).
    low, high, low_kind, high_kind = limit_box(q, qdot_prev, lower, upper, velocity,
                                               acceleration, p[P_DT], p[P_TRACKING_LAG])
    # What bounded motion could still do for the task: the error's gradient g = J^T x_dot,
    # split between joints free to move along it and joints pinned at a limit against it
    # (the end reasons of a reach, ``controllers/closed_loop.py``).
    (info[I_DESCENT], info[I_BLOCKED_DESCENT],
     info[I_BLOCKER]) = _descent(jacobian, descent_twist, _norm(twist), low, high, velocity)
    # Near a singularity the null space turns fast and its motion moves the task at second
    # order: the secondary motion's bound shrinks with t = sigma_min / sigma_guard there, and
    # as t (4 t)^3 below t = 1/4 (as 4 t^2, z1's posture rode the bound at a wrist
    # singularity of a closest point, reversing: 3.6 % of a cap; now 0.8 %).
    thin = sigma[k - 1] / p[P_SIGMA_GUARD]
    fraction = p[P_NULL_FRACTION] * min(1.0, thin) * min(1.0, 4.0 * thin) ** 3
    null_low, null_high = secondary_bounds(q, lower, upper, p[P_LIMIT_MARGIN], velocity,
                                           fraction, acceleration, p[P_DT])
    guarded_twist = _mul(U_k, limited)
    policy = int(p[P_POLICY])
    solved = solve_in_box(jacobian, guarded_twist, low, high, low_kind, high_kind, rows,
                          bounds, z, null_low, null_high, U, sigma, Vt, gains, policy, eps,
                          p[P_DAMPING], p[P_DAMPING_MAX], p[P_SIGMA_DAMPING])
    if solved[1] < 1.0 and np.abs(solved[6]).max() > 0.0:
        alone = solve_in_box(jacobian, guarded_twist, low, high, low_kind, high_kind, rows,
                             bounds, np.zeros_like(z), null_low, null_high, U, sigma, Vt,
                             gains, policy, eps, p[P_DAMPING], p[P_DAMPING_MAX],
                             p[P_SIGMA_DAMPING])
        # The secondary motion yields only for a real gain in progress: where the task is
        # blocked both are ~0, and a rounding-level "gain" dropped it every other step (a
        # wrist at 0.7 of its cap then 0, the acceleration caps averaging it into a creep).
        if np.sum(guarded_twist * _mul(jacobian, alone[0])) > \
                np.sum(guarded_twist * _mul(jacobian, solved[0])) + \
                PROGRESS_TOLERANCE * np.sum(guarded_twist * guarded_twist):
            solved = alone
    qdot, info[I_ACCELERATION] = accelerate(solved[0], qdot_prev, low, high, velocity,
                                            acceleration, p[P_DT])
    # Step 4's speed limits bound the twist of the unconstrained command. Re-solved with a
    # joint held at a limit, the task's least-squares part in the other joints can put
    # more of the motion on the linear or the angular rows than their limit (a pose task:
    # up to 5 % over, found by a fuzz run). When the step's command would produce such a
    # twist, the re-solved one is scaled toward 0 (in the box whenever 0 is, as far as the
    # rows that push a pair apart allow) and the step taken toward it: along the segment
    # from a previous command within the limits, the twist stays within them.
    if twist_speed_scale(_mul(jacobian, qdot), n_linear, p[P_MAX_LINEAR],
                         p[P_MAX_ANGULAR]) < 1.0 - SPEED_LIMIT_ROUNDING:
        over = _speed_limit_scale(solved[0], jacobian, n_linear, p[P_MAX_LINEAR],
                                  p[P_MAX_ANGULAR], low, high, rows, bounds)
        if over < 1.0:
            solved = (solved[0] * over, solved[1] * over, solved[2], solved[3], solved[4],
                      solved[5], solved[6] * over, solved[7] * over)
            qdot, info[I_ACCELERATION] = accelerate(solved[0], qdot_prev, low, high,
                                                    velocity, acceleration, p[P_DT])
    box_low, box_high, box_low_kind, box_high_kind = window_box(
        low, high, low_kind, high_kind, qdot_prev, velocity, acceleration, p[P_DT])
    braking = rows.shape[0] > 0 and (_mul(rows, qdot) < bounds - FEASIBILITY_TOLERANCE).any()
    if braking:
        # The step toward the solution is too slow to keep a damper (a point already
        # closing faster than it allows): re-solve within the whole box, acceleration
        # walls included, so the dampers are met as far as a_max allows.
        solved = solve_in_box(jacobian, guarded_twist, box_low, box_high, box_low_kind,
                              box_high_kind, rows, bounds, z, null_low, null_high, U, sigma,
                              Vt, gains, policy, eps, p[P_DAMPING], p[P_DAMPING_MAX],
                              p[P_SIGMA_DAMPING])
        qdot = solved[0]
        low, high, low_kind, high_kind = box_low, box_high, box_low_kind, box_high_kind
        if (_mul(rows, qdot) < bounds - FEASIBILITY_TOLERANCE).any():
            qdot = brake_for_rows(qdot, rows, bounds, box_low, box_high)
    target_qdot, task_scale, free, _, critical, first, qdot_null, info[I_NULL_SCALE] = solved
    info[I_LEAK] = _norm(_mul(jacobian, qdot_null))
    info[I_COLLISION] = _damper_scale(rows, bounds, first, qdot)

    # What the limits did: each bound kind's scale, the task scale and what limited it.
    kinds = guards.box_scales(target_qdot, first, free, low, high, low_kind, high_kind)
    info[I_TASK_SCALE], info[I_CRITICAL] = task_scale, critical
    if 0 <= critical < q.shape[0] and task_scale < 1.0:
        kind = high_kind[critical] if target_qdot[critical] >= high[critical] \
            else low_kind[critical]
        kinds[kind] = min(kinds[kind], task_scale)
    info[I_POSITION], info[I_VELOCITY] = kinds[POSITION], kinds[VELOCITY]
    if braking:  # no step along a segment then: the acceleration walls' own scale
        info[I_ACCELERATION] = kinds[ACCELERATION]
    saturated = 0.0
    for j in range(q.shape[0]):
        if not free[j]:
            saturated += 2.0 ** j
    info[I_SATURATED] = saturated
    # The command lies in the joint box up to rounding; the clip removes that rounding.
    clipped, info[I_CLIPPED] = _clip(qdot, box_low, box_high, velocity)
    return _pack(clipped, qdot_demanded, qdot_null, info, twist, sigma, position, U, Vt)


@kernel
def _sound_input(q, qdot_prev):
    """True when ``q`` and ``qdot_prev`` are finite and ``|q| <= MAX_JOINT_POSITION``."""
    for j in range(q.shape[0]):
        if not (np.isfinite(q[j]) and np.isfinite(qdot_prev[j])):
            return False
    for j in range(q.shape[0]):
        if abs(q[j]) > MAX_JOINT_POSITION:
            return False
    return True


@kernel
def _norm(x):
    """Euclidean norm of a 1-d array."""
    return np.sqrt(_dot(x, x))


@kernel
def _clip(qdot, low, high, velocity):
    """``qdot`` clipped to ``[low, high]`` and the largest change over the caps."""
    clipped = np.empty(qdot.shape[0])
    largest = 0.0
    for j in range(qdot.shape[0]):
        clipped[j] = np.minimum(np.maximum(qdot[j], low[j]), high[j])
        largest = max(largest, abs(clipped[j] - qdot[j]) / velocity[j])
    return clipped, largest


@kernel
def _speed_limit_scale(qdot, jacobian, n_linear, max_linear, max_angular, low, high, rows,
                       bounds):
    """The scale in (0, 1] that brings the twist ``qdot`` produces within the speed limits.

    ``twist_speed_scale`` of ``J qdot``, raised where a row with a positive bound (a
    pair that must separate) needs more of ``qdot``; 1 when the box does not hold 0
    (a joint braking hard for a limit: ``s qdot`` would leave it).
    """
    scale = twist_speed_scale(_mul(jacobian, qdot), n_linear, max_linear, max_angular)
    if scale >= 1.0 - SPEED_LIMIT_ROUNDING:
        return 1.0
    for j in range(qdot.shape[0]):
        if low[j] > 0.0 or high[j] < 0.0:
            return 1.0
    for k in range(rows.shape[0]):
        along = _dot(rows[k], qdot)
        if bounds[k] > 0.0 and along > bounds[k]:
            scale = max(scale, bounds[k] / along)
        elif bounds[k] > 0.0 and along > 0.0:
            return 1.0  # the row already short of its bound: no less of it
    return scale


@kernel
def _damper_scale(rows, bounds, first, qdot):
    """The collision guard's scale: the smallest allowed / demanded approach speed.

    For each damper row the unconstrained command would break (approaching along
    its normal faster than allowed), the approach it is allowed over the one the
    unconstrained command demanded, in [0, 1] (0 for a pair that must separate);
    1 when no damper acted.
    """
    scale = 1.0
    for k in range(rows.shape[0]):
        demanded = -np.sum(rows[k] * first)  # approach speed [m/s]
        allowed = max(-bounds[k], 0.0)
        if demanded > allowed:
            scale = min(scale, allowed / demanded)
    return scale


@kernel
def _descent(jacobian, twist, norm, low, high, velocity):
    """``(free, blocked, blocker)``: first-order error-reduction rates, see ``Solution``.

    ``twist`` is the task's, its components along thin directions capped by the
    singularity guard; ``norm`` is the uncapped twist's norm.
    """
    free, blocked, blocker, largest = 0.0, 0.0, -1.0, 0.0
    if norm == 0.0:
        return free, blocked, blocker
    gradient = _tmul(jacobian, twist)
    for j in range(gradient.shape[0]):
        rate = velocity[j] * abs(gradient[j]) / norm
        room = high[j] if gradient[j] > 0.0 else -low[j]
        if room < 0.01 * velocity[j]:
            blocked += rate
            if rate > largest:
                blocker, largest = float(j), rate
        else:
            free += rate
    return free, blocked, blocker


@kernel
def _pack(qdot, qdot_demanded, qdot_null, info, twist, sigma, position, U, Vt):
    """The packed row; ``info[I_BINDING]`` set from the guard scales.

    Written piece by piece into one new row (``np.concatenate`` of the nine pieces
    cost more than the rest of a fast step's bookkeeping).
    """
    binding, smallest = NO_BINDING, 1.0
    for i, scale in enumerate((info[I_SINGULARITY], info[I_POSITION], info[I_VELOCITY],
                               info[I_ACCELERATION], info[I_COLLISION])):
        if scale < smallest:
            binding, smallest = i, scale
    info[I_BINDING] = binding
    row = np.empty(3 * qdot.shape[0] + info.shape[0] + twist.shape[0] + sigma.shape[0] + 3
                   + U.size + Vt.size)
    at = _put(row, 0, qdot)
    at = _put(row, at, qdot_demanded)
    at = _put(row, at, qdot_null)
    at = _put(row, at, info)
    at = _put(row, at, twist)
    at = _put(row, at, sigma)
    at = _put(row, at, position)
    at = _put_rows(row, at, U)
    _put_rows(row, at, Vt)
    return row


@kernel
def _put(row, at, values):
    """Write ``values`` (1-d) into ``row`` from ``at``; return the index after them."""
    for i in range(values.shape[0]):
        row[at + i] = values[i]
    return at + values.shape[0]


@kernel
def _put_rows(row, at, matrix):
    """Write ``matrix`` (2-d) row by row into ``row`` from ``at``; return the index after it."""
    for i in range(matrix.shape[0]):
        for j in range(matrix.shape[1]):
            row[at] = matrix[i, j]
            at += 1
    return at


@kernel
def _clearance(q, lower, upper):
    """``min((q - lower).min(), (upper - q).min())`` without the two arrays."""
    below, above = np.inf, np.inf
    for j in range(q.shape[0]):
        below = min(below, q[j] - lower[j])
        above = min(above, upper[j] - q[j])
    return min(below, above)


@kernel
def _mul_product(A, a, b):
    """``A @ (a * b)`` without the product's array (the same sums, in the same order)."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i] += A[i, j] * (a[j] * b[j])
    return out


@kernel
def _tmul_product(A, a, b):
    """``A.T @ (a * b)`` without the product's array (the same sums, in the same order)."""
    out = np.zeros(A.shape[1])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[j] += A[i, j] * (a[i] * b[i])
    return out


@kernel
def _tmul(A, x):
    """``A.T @ x`` for small matrices of any memory layout."""
    out = np.zeros(A.shape[1])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[j] += A[i, j] * x[i]
    return out
