"""Saturation in the null space (SNS): the best task motion inside the joint box.

The anchor is Flacco, De Luca and Khatib's SNS (ICRA 2012, IEEE T-RO 2015), with
the linear inequality rows of its generalized form (arXiv 2202.13184) for the
collision dampers. Given the task ``J q_dot = x_dot``, the box
``low <= q_dot <= high`` (the velocity caps and the position-limit braking,
``controllers/joint_box.limit_box``) and rows ``A q_dot >= b``:

1. Start with every joint free and no row active.
2. Fixed joints sit at the bound they hit (``q_dot_f``); active rows are met as
   equalities ``A_a q_dot = b_a`` by the free joints (least squares when they
   cannot be). With ``W`` the free joints' selection, ``P`` the projector onto
   the null space of ``A_a W`` and ``M = J W P``::

       q_p    = q_dot_f + (A_a W)^+ (b_a - A_a q_dot_f)       (constraints)
       q_dot  = q_p + M^# (s x_dot - J q_p) = p + s t,   t = M^# x_dot

   ``M^#`` is the inverse policy's (damped) inverse through the SVD of ``M``, so
   the singularity handling holds for the reduced Jacobian too.
3. If ``p + t`` lies in the box and meets every row: done, task scale 1.
4. Else the task scale ``s*``: the largest ``s`` in [0, 1] with ``p + s t``
   feasible (when ``p`` is). The best scaled command over the iterations is kept.
   The constraint that limits ``s`` first (the most critical) is saturated: a
   joint is fixed at the bound it hits, a row made active. Repeat from 2.
5. When the free joints can no longer produce the task (``rank M`` below
   ``rank J``), no in-box solution exists. If only transient bounds (velocity
   and acceleration caps) saturated joints, the best scaled command is the
   answer: the task is scaled, keeping its direction (optimal task scaling).
   If a lasting one did (a joint braking at a position limit, an active row),
   scaling would hold the task at ~0 for as long as the constraint lasts (a
   target beyond a joint limit: the arm would stop wherever the limit caught
   it), so saturation goes on with the task's least-squares part in the
   remaining joints, and the feasible command that moves the task fastest
   along its twist (largest ``x_dot^T J q_dot``) is the answer. If no scaled
   command was feasible, saturation goes on until every joint is fixed, which
   is in the box.

Every iteration fixes a joint or activates a row, so there are at most
``n + rows`` of them; the result always lies in the box (to rounding), rows
yielding to the box when they cannot both hold. Compiled with numba.
"""

from __future__ import annotations

import numpy as np

from rrc.law.inverse_policies import inverse_gains
from rrc.law.joint_box import POSITION
from rrc.law.kernel_cache import kernel
from rrc.law.null_space import secondary_motion
from rrc.law.svd import _dot, decompose, decompose_thin, rank

#: Slack [rad/s] under which a bound counts as met (rounding of the products).
FEASIBILITY_TOLERANCE = 1e-12
#: The critical constraint code when none limited the task.
NO_CONSTRAINT = -1


@kernel
def solve_in_box(jacobian, twist, low, high, low_kind, high_kind, rows, bounds, z, null_low,
                 null_high, U, sigma, Vt, gains, policy, eps, damping, damping_max,
                 sigma_damping):
    """The task motion inside the box, secondary motion in what it leaves (module docstring).

    Args:
        jacobian: (m, n) masked Jacobian ``J``.
        twist: (m,) desired task velocity ``x_dot`` (already speed-limited and guarded).
        low: (n,) the box's lower side [rad/s].
        high: (n,) its upper side [rad/s], ``low <= high``.
        low_kind: (n,) the bound kind that set ``low`` (``joint_box``).
        high_kind: (n,) the bound kind that set ``high``.
        rows: (r, n) inequality rows, ``rows @ q_dot >= bounds``.
        bounds: (r,) their right-hand sides.
        z: (n,) desired secondary joint velocity [rad/s] (posture, limit avoidance).
        null_low: (n,) lower bound on the secondary motion itself [rad/s], <= 0
            (``null_space.secondary_bounds``).
        null_high: (n,) its upper bound [rad/s], >= 0.
        U: (m, m) left singular vectors of ``J`` (``decompose``): the first ``M``.
        sigma: (k,) its singular values.
        Vt: (k, n) its right singular vectors.
        gains: (k,) the inverse policy's gains for ``sigma``.
        policy: Inverse policy code (``inverse_policies.inverse_gains``), used for
            the reduced Jacobians, with the next four numbers.
        eps: ``pinv`` truncation threshold, also the rank threshold.
        damping: ``dls`` damping.
        damping_max: ``adaptive``/``filtered`` damping at sigma = 0.
        sigma_damping: ``adaptive``/``filtered`` damping threshold.

    Returns:
        A tuple ``(qdot, scale, free, active, critical, first, null, null_scale)``:
        the command (n,); the task scale in [0, 1] (the SNS scale ``s`` when the
        direction is kept, else ``x_dot^T J qdot / x_dot^T J first``); the free
        joints (n,) bool; the active rows (r,) bool; the constraint that limited
        the scale (joint ``j``, row ``n + k``, or ``NO_CONSTRAINT``); the first
        iteration's command, the unconstrained solution (n,); the secondary
        motion in ``qdot`` (n,) and the scale applied to it.
    """
    m, n = jacobian.shape
    r = rows.shape[0]
    free = np.ones(n, dtype=np.bool_)
    active = np.zeros(r, dtype=np.bool_)
    fixed = np.zeros(n)  # values of the fixed joints, 0 on free ones
    task_rank = rank(sigma, eps)
    Vt_A = np.zeros((0, n))
    rank_A = 0
    first = np.zeros(n)
    full = 0.0  # progress x_dot^T J first of the unconstrained solution
    p, t = np.zeros(n), np.zeros(n)
    null, null_scale = np.zeros(n), 1.0
    held = False  # a joint held at a position limit, or an active row: lasting constraints
    least_squares = False
    best_progress = -np.inf
    best_scale = 0.0
    best = (p, free, active, NO_CONSTRAINT, null, 1.0)  # replaced (by copies) before any use
    for iteration in range(n + r + 1):
        if iteration > 0:
            Vt_A, rank_A, U, sigma, Vt, gains = _reduced(jacobian, rows, free, active, policy,
                                                         eps, damping, damping_max,
                                                         sigma_damping)
            if rank(sigma, eps) < task_rank:
                # The free joints cannot produce the task. A transient bound (cap,
                # acceleration) saturated it: scale the task, direction kept (SNS). A
                # lasting one (position limit, constraint row) would keep it scaled to 0:
                # go on with the task's least-squares part and keep what progresses most.
                if not held and best_progress > -np.inf:
                    break
                least_squares = True
        # p: fixed joints at their bounds, active rows met, the secondary motion in the
        # null space of both and of M, and the task's correction of the fixed joints' motion.
        null, null_scale = secondary_motion(z, free, Vt_A, rank_A, Vt, rank(sigma, eps),
                                            null_low, null_high)
        base = _constraint_solution(rows, bounds, free, active, fixed, eps)
        k = sigma.shape[0]
        t = _inverse(U, gains, Vt, twist, k)
        # p = base - M^# (J base) + null and qdot = p + t, in place of the correction's array.
        p = _inverse(U, gains, Vt, _mul(jacobian, base), k)
        qdot = np.empty(n)
        for j in range(n):
            p[j] = base[j] - p[j] + null[j]
            qdot[j] = p[j] + t[j]
        if iteration == 0:
            first[:] = qdot
        if _feasible(qdot, low, high, free, rows, bounds, active):
            if not least_squares:
                return qdot, 1.0, free, active, NO_CONSTRAINT, first, null, null_scale
            progress = _progress(jacobian, twist, qdot)
            if progress >= best_progress:
                return (qdot, _ratio(progress, full), free, active, NO_CONSTRAINT, first, null,
                        null_scale)
            break
        if iteration == 0:  # (only needed from here on: iteration 0 in the box returned above)
            full = _progress(jacobian, twist, first)
        scale, critical, side = _task_scale(p, t, low, high, free, rows, bounds, active)
        if scale >= 0.0:
            candidate = p + scale * t
            progress = _progress(jacobian, twist, candidate)
            if progress > best_progress:
                best_progress = progress
                best_scale = _ratio(progress, full) if least_squares else scale
                best = (candidate, free.copy(), active.copy(), critical, null.copy(),
                        null_scale)
        if critical == NO_CONSTRAINT:  # nothing left to saturate (rounding): keep the best
            break
        if critical < n:  # saturate the critical joint at the bound it hits
            free[critical] = False
            fixed[critical] = high[critical] if side > 0 else low[critical]
            held |= (high_kind[critical] if side > 0 else low_kind[critical]) == POSITION
        else:
            active[critical - n] = True
            held = True
        if not free.any():
            progress = _progress(jacobian, twist, fixed)
            if progress > best_progress:  # every joint at a bound: in the box
                return (fixed.copy(), _ratio(progress, full), free, active, critical, first,
                        np.zeros(n), 0.0)
            break
    if best_progress == -np.inf:  # (not reached: saturation ends in the box) clip what is left
        qdot = np.minimum(np.maximum(p + t, low), high)
        return qdot, 0.0, free, active, NO_CONSTRAINT, first, np.zeros(n), 0.0
    qdot, free, active, critical, null, null_scale = best
    return qdot, best_scale, free, active, critical, first, null, null_scale


@kernel
def brake_for_rows(qdot, rows, bounds, low, high):
    """Within the box, the command that closes the broken rows' gap fastest.

    When no command in the box meets every row (a pair already closing faster
    than the accelerations can stop in one step), the rows come before the task:
    each joint goes to the side of the box along the gradient of the total
    shortfall ``sum_k max(0, bounds_k - rows_k @ q_dot)`` at ``qdot`` (steepest
    descent in the box's own norm); joints that do not move it stay.

    Returns:
        The command (n,), in ``[low, high]``.
    """
    n = qdot.shape[0]
    gradient = np.zeros(n)
    for k in range(rows.shape[0]):
        if _dot(rows[k], qdot) < bounds[k] - FEASIBILITY_TOLERANCE:
            for j in range(n):
                gradient[j] += rows[k, j]
    out = np.minimum(np.maximum(qdot, low), high)
    for j in range(n):
        if gradient[j] > 0.0:
            out[j] = high[j]
        elif gradient[j] < 0.0:
            out[j] = low[j]
    return out


@kernel
def _progress(jacobian, twist, qdot):
    """``x_dot^T J q_dot``: how fast ``q_dot`` moves the task along the twist."""
    return _dot(twist, _mul(jacobian, qdot))


@kernel
def _ratio(progress, full):
    """Task scale: ``progress / full`` within [0, 1] (1 when the task asks for nothing)."""
    if not full > 0.0:
        return 1.0
    return min(max(progress / full, 0.0), 1.0)


@kernel
def _reduced(jacobian, rows, free, active, policy, eps, damping, damping_max, sigma_damping):
    """SVD of ``M = J W P`` and its gains, with ``P``'s basis: the active rows over free joints."""
    m, n = jacobian.shape
    count = 0
    for k in range(active.shape[0]):
        if active[k]:
            count += 1
    Vt_A = np.zeros((0, n))
    rank_A = 0
    if count > 0:
        A = np.zeros((count, n))
        i = 0
        for k in range(active.shape[0]):
            if active[k]:
                for j in range(n):
                    A[i, j] = rows[k, j] if free[j] else 0.0
                i += 1
        _, sigma_A, Vt_A = decompose_thin(A)
        rank_A = rank(sigma_A, eps)
    M = np.zeros((m, n))
    for i in range(m):
        for j in range(n):
            if free[j]:
                M[i, j] = jacobian[i, j]
    for a in range(rank_A):  # M <- M (I - v_a v_a^T) for each basis row v_a
        for i in range(m):
            weight = 0.0
            for j in range(n):
                weight += M[i, j] * Vt_A[a, j]
            for j in range(n):
                M[i, j] -= weight * Vt_A[a, j]
    U, sigma, Vt = decompose(M)
    gains, _ = inverse_gains(sigma, policy, eps, damping, damping_max, sigma_damping)
    return Vt_A, rank_A, U, sigma, Vt, gains


@kernel
def _constraint_solution(rows, bounds, free, active, fixed, eps):
    """``q_p``: fixed joints at their bounds, active rows met by the free joints (min norm)."""
    n = fixed.shape[0]
    base = fixed.copy()
    count = 0
    for k in range(active.shape[0]):
        if active[k]:
            count += 1
    if count == 0:
        return base
    A = np.zeros((count, n))
    rhs = np.zeros(count)
    i = 0
    for k in range(active.shape[0]):
        if active[k]:
            rhs[i] = bounds[k]
            for j in range(n):
                if free[j]:
                    A[i, j] = rows[k, j]
                else:
                    rhs[i] -= rows[k, j] * fixed[j]
            i += 1
    U_A, sigma_A, Vt_A = decompose_thin(A)
    for a in range(sigma_A.shape[0]):
        if sigma_A[a] >= eps:
            weight = 0.0
            for i in range(count):
                weight += U_A[i, a] * rhs[i]
            weight /= sigma_A[a]
            for j in range(n):
                base[j] += weight * Vt_A[a, j]
    return base


@kernel
def _feasible(qdot, low, high, free, rows, bounds, active):
    """True when the free joints lie in the box and every inactive row holds."""
    for j in range(qdot.shape[0]):
        if free[j] and not (low[j] - FEASIBILITY_TOLERANCE <= qdot[j]
                            <= high[j] + FEASIBILITY_TOLERANCE):
            return False
    for k in range(rows.shape[0]):
        if not active[k] and _dot(rows[k], qdot) < bounds[k] - FEASIBILITY_TOLERANCE:
            return False
    return True


@kernel
def _task_scale(p, t, low, high, free, rows, bounds, active):
    """Largest ``s`` in [0, 1] with ``p + s t`` feasible, and the constraint to saturate.

    Returns ``(scale, critical, side)``. When some ``s`` in [0, 1] is feasible,
    ``critical`` is the joint (``j``) or row (``n + k``) whose bound caps ``s``
    lowest (the first one ``p + s t`` meets), ``side`` +1 when that joint meets
    ``high``, -1 for ``low``. When none is (``scale`` is -1: the fixed joints
    push ``p`` itself out of the box), it is the joint furthest out of the box
    at ``s = 1``, at the bound it crosses, else the most violated row.
    """
    n = p.shape[0]
    upper_s, lower_s = np.inf, 0.0
    critical, side = NO_CONSTRAINT, 0
    for j in range(n):
        if not free[j]:
            continue
        if t[j] > 0.0:
            up, down, hits = (high[j] - p[j]) / t[j], (low[j] - p[j]) / t[j], 1
        elif t[j] < 0.0:
            up, down, hits = (low[j] - p[j]) / t[j], (high[j] - p[j]) / t[j], -1
        elif low[j] - FEASIBILITY_TOLERANCE <= p[j] <= high[j] + FEASIBILITY_TOLERANCE:
            continue
        else:  # out of the box whatever s
            up, down, hits = -np.inf, np.inf, 1 if p[j] > high[j] else -1
        lower_s = max(lower_s, down)
        if up < upper_s:
            upper_s, critical, side = up, j, hits
    for k in range(rows.shape[0]):
        if active[k]:
            continue
        a = _dot(rows[k], t)
        c = _dot(rows[k], p) - bounds[k]  # p + s t holds the row when c + s a >= 0
        if a < 0.0:
            up = c / -a
            if up < upper_s:
                upper_s, critical, side = up, n + k, 0
        elif a > 0.0:
            lower_s = max(lower_s, -c / a)
        elif c < -FEASIBILITY_TOLERANCE:
            upper_s, critical, side = -np.inf, n + k, 0
    scale = min(upper_s, 1.0)
    if scale >= 0.0 and lower_s <= scale:
        return scale, critical, side
    # Infeasible for every s: saturate what lies furthest out at s = 1.
    worst, critical, side = 0.0, NO_CONSTRAINT, 0
    for j in range(n):
        if free[j]:
            value = p[j] + t[j]
            if value - high[j] > worst:
                worst, critical, side = value - high[j], j, 1
            elif low[j] - value > worst:
                worst, critical, side = low[j] - value, j, -1
    if critical == NO_CONSTRAINT:
        for k in range(rows.shape[0]):
            if not active[k]:
                short = bounds[k] - _dot(rows[k], p + t)
                if short > worst:
                    worst, critical, side = short, n + k, 0
    return -1.0, critical, side


@kernel
def _inverse(U, gains, Vt, y, k):
    """``M^# y = Vt^T diag(gains) U[:, :k]^T y``."""
    n = Vt.shape[1]
    out = np.zeros(n)
    for a in range(k):
        if gains[a] == 0.0:
            continue
        weight = 0.0
        for i in range(U.shape[0]):
            weight += U[i, a] * y[i]
        weight *= gains[a]
        for j in range(n):
            out[j] += weight * Vt[a, j]
    return out


@kernel
def _mul(A, x):
    """``A @ x`` for small matrices of any memory layout (resolved_rate uses it too)."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            out[i] += A[i, j] * x[j]
    return out
