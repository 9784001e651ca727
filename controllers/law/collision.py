"""Collision dampers' math (Faverjon-Tournassoud): which pairs to measure, and their rows.

For a close pair of geoms at distance ``d`` below the influence distance ``d_i``
with unit normal ``n`` (from the other geom's witness point toward the arm's),
the approach speed along ``n`` is bounded::

    n^T (J_1 - J_2) q_dot >= -xi (d - d_s) / (d_i - d_s)

with ``J_1``, ``J_2`` the point Jacobians at the two witness points, ``d_s`` the
safety distance and ``xi`` [m/s] the approach speed allowed at ``d_i``. These are
the law's constraint rows (``resolved_rate.Constraints``), met inside the task's
re-solve (``controllers/law/saturation.py``). The distances themselves come from
MuJoCo, measured by the controller that binds the law to a robot
(``controllers/control/collision.py``); here only arrays: the travel bound that
decides which pairs must be measured (``due_pairs``), the extra witnesses of an arm
geom against a plane or a box (``sentinel_witnesses``) and the rows from the witness
points and the joints' axes and anchors (``damper_rows``). Compiled with numba.

One witness pair per geom pair is not enough where the closest point jumps: a link
lying parallel to the floor has its closest point at one end while the other end
swings down (the row of the closest point, near the joint, says the joint does not
approach). Against the world's planes and boxes each arm geom therefore also has
sentinel points spread over it (``controllers/control/collision.py``): each one's own
distance to the plane or box is exact for that point, and its row keeps that point
above the safety distance, so every row is a true condition of the geom staying clear.

A pair may be watched from farther than ``d_i`` (its watch distance ``d_w``, the
pair's entry of ``constants`` after the three scalars; ``d_i`` when there is none):
between ``d_i`` and ``d_w`` its row bounds the approach by the same line continued,
above ``xi``. The arm against the static world gets ``d_w > d_i``
(``controllers/control/collision.py``): a link swinging toward the floor at the arm's
full speed then starts braking while the acceleration caps can still stop it. Out
there a pair is measured only when it could approach faster than its line allows:
with ``r_j`` a bound on joint j's speed this step (its cap, and ``|q_dot_prev_j| +
a_j dt``) and ``R_kj`` one on the distance of pair k's points from joint j's axis,
no point of the pair closes faster than ``sum_j r_j R_kj`` over the joints that move
it, so a pair whose line at its nearest possible distance allows that much
would get a row that cannot bind, and is skipped.
"""

from __future__ import annotations

import numpy as np

from rrc.law.kernel_cache import kernel


@kernel
def due_pairs(q, state, reach, constants):
    """Indices of the pairs that may be within their watch distance at ``q`` (the module).

    ``reach`` (pairs, n) [m] bounds each pair's points' distance from joint j's axis
    (0 for a joint that does not move the pair); ``constants[:n]``, the same over
    the whole arm, bounds every pair's. ``state``'s last row holds the last full
    pass (where, and its margin): while the arm has moved less than that margin
    since (the travel over every joint), no pair can be due and the pass is
    skipped; otherwise it runs and updates both (``damper_rows`` then lowers the
    margin for the pairs it measures).
    """
    due = np.empty(state.shape[0] - 1, dtype=np.int64)
    unbounded = np.full((2, q.shape[0]), np.inf)
    return due[:due_count(q, state, reach, constants, due, unbounded[0], unbounded)]


@kernel
def due_count(q, state, reach, constants, due, qdot_prev, speed_limits):
    """``due_pairs`` written into ``due`` (one slot per pair); returns how many are due.

    Each joint's speed this step is at most ``min(cap, |qdot_prev| + a dt)``
    (``speed_limits`` rows: the caps [rad/s] and ``a dt`` [rad/s]; ``inf``: any speed):
    a pair between the influence distance and its watch distance is due only if it
    could close faster than its line allows there (the module).
    The controller's path: a count crosses to Python cheaper than a new array, and
    most steps find none.
    """
    n = q.shape[0]
    count = state.shape[0] - 1
    arm_reach, influence = constants[:n], constants[n]
    slope = constants[n + 2] / (influence - constants[n + 1])  # the line's xi / (d_i - d_s)
    moved = 0.0
    for j in range(n):
        moved += abs(q[j] - state[count, j]) * arm_reach[j]
    if moved < state[count, n]:
        return 0
    found = 0
    closest = np.inf
    for k in range(count):
        travel = 0.0
        for j in range(n):
            travel += abs(q[j] - state[k, j]) * reach[k, j]
        nearest = state[k, n] - travel  # the closest the pair can be now [m]
        watch = watch_distance(constants, n, k)
        if nearest < influence:
            due[found] = k
            found += 1
        elif nearest < watch:
            closing = 0.0  # the fastest any point of the pair can close this step [m/s]
            for j in range(n):
                if reach[k, j] > 0.0:
                    # (a NaN q_dot_prev, which the law refuses, leaves the cap)
                    rate = min(speed_limits[0, j], abs(qdot_prev[j]) + speed_limits[1, j])
                    # its lever now: at most the one measured, plus how far the pair moved
                    closing += rate * min(reach[k, j], state[k, n + 1 + j] + travel)
            if closing > slope * (nearest - constants[n + 1]):
                due[found] = k
                found += 1
            else:  # not due for its speed alone: faster joints could make it due at once
                closest = min(closest, 0.0)
        else:
            closest = min(closest, nearest - watch)
    state[count, :n] = q
    state[count, n] = closest
    return found


@kernel
def damper_rows(q, due, distances, fromto, state, masks, constants, joints, xaxis, xanchor,
                geom_xpos, first, geom_rbound):
    """The measured pairs' damper rows ``n^T (J_1 - J_2)`` and bounds; records the distances.

    A revolute joint j moves a point p of a body below it at ``axis_j x (p - anchor_j)``
    (``mj_kinematics``'s ``xaxis``, ``xanchor``), so the rows need no Jacobian call. A
    pair whose witness points coincide (touching: no normal) or whose row is zero
    (its distance cannot change) gets none.
    """
    rows = np.empty((due.shape[0], q.shape[0]))
    bounds = np.empty(due.shape[0])
    count = damper_count(q, due, distances, fromto, state, masks, constants, joints, xaxis,
                         xanchor, geom_xpos, first, geom_rbound, rows, bounds)
    return rows[:count].copy(), bounds[:count].copy()


@kernel
def damper_count(q, due, distances, fromto, state, masks, constants, joints, xaxis, xanchor,
                 geom_xpos, first, geom_rbound, rows, bounds):
    """``damper_rows`` written into ``rows`` and ``bounds`` (a slot per due pair); returns how many.

    The controller's path: most measured pairs are beyond the influence distance, and
    a count crosses to Python cheaper than two new arrays.
    """
    n = q.shape[0]
    last = state.shape[0] - 1
    influence, safety, speed = constants[n], constants[n + 1], constants[n + 2]
    normal, lever = np.empty(3), np.empty(3)  # (filled per pair and joint: no allocation there)
    count = 0
    for i in range(due.shape[0]):
        k, distance = due[i], distances[i]
        watch = watch_distance(constants, n, k)
        state[k, :n] = q
        state[k, n] = distance
        state[last, n] = min(state[last, n], distance - watch)
        if watch > influence:
            _record_levers(state, k, masks, joints, xaxis, xanchor, geom_xpos[first[k]],
                           geom_rbound[first[k]])
        if distance >= watch:
            continue
        for c in range(3):
            normal[c] = fromto[i, c] - fromto[i, 3 + c]
        length = np.sqrt(normal[0] * normal[0] + normal[1] * normal[1] + normal[2] * normal[2])
        if length < 1e-9:
            continue
        normal *= (1.0 if distance >= 0.0 else -1.0) / length
        nonzero = False
        for j in range(n):
            axis, anchor = xaxis[joints[j]], xanchor[joints[j]]
            rate = 0.0
            for side in range(2):
                if masks[k, 1 + side, j]:
                    for c in range(3):
                        lever[c] = fromto[i, 3 * side + c] - anchor[c]
                    # normal . (axis x lever), the second point's motion counted negative
                    moved = (normal[0] * (axis[1] * lever[2] - axis[2] * lever[1])
                             + normal[1] * (axis[2] * lever[0] - axis[0] * lever[2])
                             + normal[2] * (axis[0] * lever[1] - axis[1] * lever[0]))
                    rate += moved if side == 0 else -moved
            rows[count, j] = rate
            nonzero |= rate != 0.0
        if nonzero:
            bounds[count] = -speed * (distance - safety) / (influence - safety)
            count += 1
    return count


@kernel
def _record_levers(state, k, masks, joints, xaxis, xanchor, centre, radius):
    """Pair ``k``'s levers into ``state[k, n + 1:]``: its first geom's reach from each axis [m].

    For each joint j above the first geom, ``|(c - o_j) x a_j| + r`` with ``c`` and
    ``r`` the geom's bounding sphere: no point of the geom lies farther from the
    axis. Only for a pair whose second geom is fixed (no joint above it; the others'
    levers stay ``inf``, and ``reach`` bounds them).
    """
    n = state.shape[1] // 2
    for j in range(n):
        if masks[k, 2, j]:
            return
    for j in range(n):
        if masks[k, 1, j]:
            axis, anchor = xaxis[joints[j]], xanchor[joints[j]]
            x, y, z = centre[0] - anchor[0], centre[1] - anchor[1], centre[2] - anchor[2]
            cx = y * axis[2] - z * axis[1]
            cy = z * axis[0] - x * axis[2]
            cz = x * axis[1] - y * axis[0]
            state[k, n + 1 + j] = np.sqrt(cx * cx + cy * cy + cz * cz) + radius


@kernel
def watch_distance(constants, n, k):
    """Pair ``k``'s watch distance [m]: its entry after ``constants``' scalars, else ``d_i``."""
    if constants.shape[0] > n + 3:
        return constants[n + 3 + k]
    return constants[n]


@kernel
def sentinel_witnesses(points, radius, position, rotation, kind, other_position,
                       other_rotation, half, influence):
    """Distances and witness points of an arm geom's sentinels against a plane or box.

    Args:
        points: (s, 3) the sentinels in the arm geom's frame [m].
        radius: How far the geom reaches beyond its sentinels [m] (a capsule's).
        position: (3,) the arm geom's position [m].
        rotation: (9,) its frame, row-major.
        kind: 0 for a plane (its normal the frame's z axis), 1 for a box.
        other_position: (3,) the plane's or box's position [m].
        other_rotation: (9,) its frame, row-major.
        half: (3,) the box's half sizes [m] (unused for a plane).
        influence: Only sentinels closer than this [m] are returned.

    Returns:
        ``(distances, fromto)``: (w,) and (w, 6), each sentinel's distance to the other
        geom (less ``radius``) and its witness points, the sentinel's first, as
        ``mj_geomDistance`` gives them.
    """
    count = points.shape[0]
    distances = np.empty(count)
    fromto = np.empty((count, 6))
    world, local, closest = np.empty(3), np.empty(3), np.empty(3)
    found = 0
    for i in range(count):
        for c in range(3):
            world[c] = (position[c] + rotation[3 * c] * points[i, 0]
                        + rotation[3 * c + 1] * points[i, 1] + rotation[3 * c + 2] * points[i, 2])
        for c in range(3):  # in the other geom's frame
            local[c] = ((world[0] - other_position[0]) * other_rotation[c]
                        + (world[1] - other_position[1]) * other_rotation[3 + c]
                        + (world[2] - other_position[2]) * other_rotation[6 + c])
        if kind == 0:
            closest[0], closest[1], closest[2] = local[0], local[1], 0.0
            distance = local[2]
        else:
            outside = 0.0
            deepest = -np.inf
            for c in range(3):
                closest[c] = min(max(local[c], -half[c]), half[c])
                gap = abs(local[c]) - half[c]
                deepest = max(deepest, gap)
                if gap > 0.0:
                    outside += gap * gap
            if outside > 0.0:
                distance = np.sqrt(outside)
            else:  # inside the box: out through the nearest face
                distance = deepest
                for c in range(3):
                    if abs(local[c]) - half[c] == deepest:
                        closest[c] = half[c] if local[c] >= 0.0 else -half[c]
                        break
        distance -= radius
        if distance >= influence:
            continue
        distances[found] = distance
        for c in range(3):
            fromto[found, c] = world[c]
            fromto[found, 3 + c] = (other_position[c] + other_rotation[3 * c] * closest[0]
                                    + other_rotation[3 * c + 1] * closest[1]
                                    + other_rotation[3 * c + 2] * closest[2])
        found += 1
    return distances[:found].copy(), fromto[:found].copy()
