"""The collision dampers' math (``rrc.law.collision``) against an independent computation.

A hand-built spatial chain of revolute joints carries spheres: the distance between
two spheres, their witness points and the normal are closed-form, so each damper row
is checked against finite differences of that distance along each joint, its bound
against ``-xi (d - d_s) / (d_i - d_s)``, and ``due_pairs`` against the travel bound
it claims (a pair is measured when its travel since its last measurement could bring
it within the influence distance, never otherwise).
"""

from __future__ import annotations

import numpy as np
import pytest

from rrc.law.collision import damper_rows, due_count, due_pairs, sentinel_witnesses

N = 4
#: Each joint's axis and offset from the previous joint in the previous link's frame.
AXES = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
OFFSETS = np.array([[0.0, 0.0, 0.3], [0.1, 0.0, 0.4], [0.0, 0.2, 0.35], [0.3, 0.0, 0.1]])
#: The joints' ids in the (MuJoCo) arrays ``xaxis``/``xanchor``: not in chain order.
JOINT_IDS = np.array([3, 0, 4, 1], dtype=np.int64)
INFLUENCE, SAFETY, SPEED = 0.4, 0.05, 0.3
REACH = np.array([1.2, 0.9, 0.5, 0.3])
CONSTANTS = np.append(REACH, [INFLUENCE, SAFETY, SPEED])


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * k @ k


def _frames(q: np.ndarray):
    """Each link's rotation and origin, and the joints' world axes and anchors (by id)."""
    rotation, origin = np.eye(3), np.zeros(3)
    rotations, origins = [], []
    xaxis, xanchor = np.full((6, 3), np.nan), np.full((6, 3), np.nan)
    for j in range(N):
        origin = origin + rotation @ OFFSETS[j]
        xaxis[JOINT_IDS[j]] = rotation @ (AXES[j] / np.linalg.norm(AXES[j]))
        xanchor[JOINT_IDS[j]] = origin
        rotation = rotation @ _rotation(AXES[j], q[j])
        rotations.append(rotation)
        origins.append(origin)
    return rotations, origins, xaxis, xanchor


def _center(q: np.ndarray, link: int, local: np.ndarray) -> np.ndarray:
    """A sphere's centre: on link ``link`` (after joint ``link``), or fixed (-1)."""
    if link < 0:
        return local
    rotations, origins, _, _ = _frames(q)
    return origins[link] + rotations[link] @ local


def _spheres(q, pair):
    """Distance, fromto (witness point on the first sphere, then the second)."""
    (link1, local1, r1), (link2, local2, r2) = pair
    c1, c2 = _center(q, link1, local1), _center(q, link2, local2)
    gap = np.linalg.norm(c1 - c2)
    n = (c1 - c2) / gap
    return gap - r1 - r2, np.concatenate((c1 - r1 * n, c2 + r2 * n))


def _masks(pairs) -> np.ndarray:
    out = np.zeros((len(pairs), 3, N), dtype=np.bool_)
    for k, ((link1, _, _), (link2, _, _)) in enumerate(pairs):
        for j in range(N):
            out[k, 1, j] = j <= link1
            out[k, 2, j] = j <= link2
            out[k, 0, j] = out[k, 1, j] != out[k, 2, j]
    return out


def _state(count: int) -> np.ndarray:
    state = np.zeros((count + 1, 2 * N + 1))
    state[:, N] = -np.inf
    state[:, N + 1:] = np.inf  # no lever measured yet
    return state


def _geoms(q, pairs):
    """``damper_rows``' ``geom_xpos, first, geom_rbound`` for sphere pairs: pair k's first
    sphere is geom k (its centre and radius)."""
    centres = np.array([_center(q, link, local) for (link, local, _), _ in pairs])
    return (centres.reshape(len(pairs), 3), np.arange(len(pairs), dtype=np.int64),
            np.array([radius for (_, _, radius), _ in pairs]))


def _rows(q, pairs, due=None):
    due = np.arange(len(pairs), dtype=np.int64) if due is None else due
    measured = [_spheres(q, pairs[k]) for k in due]
    distances = np.array([d for d, _ in measured])
    fromto = np.array([f for _, f in measured]).reshape(len(due), 6)
    state = _state(len(pairs))
    state[-1, N] = np.inf  # as due_pairs leaves it when every pair was due
    _, _, xaxis, xanchor = _frames(q)
    rows, bounds = damper_rows(q, due, distances, fromto, state, _masks(pairs), CONSTANTS,
                               JOINT_IDS, xaxis, xanchor, *_geoms(q, pairs))
    return rows, bounds, distances, state


def _gradient(q, pair, step=1e-6):
    out = np.zeros(N)
    for j in range(N):
        dq = np.zeros(N)
        dq[j] = step
        out[j] = (_spheres(q + dq, pair)[0] - _spheres(q - dq, pair)[0]) / (2 * step)
    return out


def _pair(rng, link1, link2, distance):
    """A configuration, spheres on links ``link1`` > ``link2`` (fixed: -1) ``distance`` apart."""
    while True:
        q = rng.uniform(-2.0, 2.0, N)
        local1 = rng.uniform(-0.1, 0.1, 3)
        local2 = rng.uniform(-0.6, 0.6, 3)
        r1 = 0.05
        gap = np.linalg.norm(_center(q, link1, local1) - _center(q, link2, local2))
        r2 = gap - r1 - distance
        if r2 > 0.05:
            return q, ((link1, local1, r1), (link2, local2, r2))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(("link1", "link2"), [(3, -1), (3, 0), (2, 0), (3, 1)])
@pytest.mark.parametrize("distance", [0.3, 0.05, 0.01, -0.02])
def test_a_damper_row_is_the_distance_gradient_and_its_bound_the_damper(seed, link1, link2,
                                                                        distance):
    q, pair = _pair(np.random.default_rng(seed), link1, link2, distance)
    rows, bounds, distances, _ = _rows(q, [pair])
    assert distances[0] == pytest.approx(distance, abs=1e-12)
    gradient = _gradient(q, pair)
    assert np.abs(gradient).max() > 1e-3  # the pair's distance does change with q
    assert rows.shape == (1, N)
    np.testing.assert_allclose(rows[0], gradient, atol=1e-7)
    # Joints above both spheres do not change their distance: their rates cancel.
    common = np.arange(N) <= link2
    np.testing.assert_allclose(rows[0][common], 0.0, atol=1e-12)
    expected = -SPEED * (distance - SAFETY) / (INFLUENCE - SAFETY)
    assert bounds[0] == pytest.approx(expected, rel=1e-12)


def test_the_bound_is_the_full_speed_at_the_influence_zero_at_safety_and_separates_below():
    rng = np.random.default_rng(7)
    pairs, qs = [], []
    for distance in (INFLUENCE - 1e-7, SAFETY, 0.001, -0.01):
        q, pair = _pair(rng, 3, -1, distance)
        pairs.append(pair)
        qs.append(q)
    bounds = [_rows(q, [pair])[1][0] for q, pair in zip(qs, pairs, strict=True)]
    assert bounds[0] == pytest.approx(-SPEED, rel=1e-6)  # approach at xi at d_i
    assert bounds[1] == pytest.approx(0.0, abs=1e-12)  # no approach at d_s
    assert bounds[2] == pytest.approx(SPEED * (SAFETY - 0.001) / (INFLUENCE - SAFETY), rel=1e-9)
    assert bounds[3] > bounds[2] > 0.0  # must separate, faster the deeper


def test_rows_follow_the_due_order_and_skip_far_touching_and_fixed_pairs():
    q, near0 = _pair(np.random.default_rng(11), 3, -1, 0.1)
    near1 = ((1, np.array([0.1, 0.0, 0.0]), 0.02), (-1, np.array([0.0, 0.3, 0.2]), 0.05))
    d1 = _spheres(q, near1)[0]
    near1 = (near1[0], (-1, near1[1][1], near1[1][2] + d1 - 0.2))  # 0.2 apart
    far = ((3, np.zeros(3), 0.05), (-1, np.array([5.0, 0.0, 0.0]), 0.05))
    pairs = [near0, far, near1]
    due = np.array([2, 1, 0], dtype=np.int64)
    rows, bounds, distances, state = _rows(q, pairs, due)
    assert rows.shape == (2, N) and bounds.shape == (2,)
    for i, k in enumerate((2, 0)):
        np.testing.assert_allclose(rows[i], _gradient(q, pairs[k]), atol=1e-7)
    np.testing.assert_allclose(bounds, -SPEED * (np.array([0.2, 0.1]) - SAFETY)
                               / (INFLUENCE - SAFETY), rtol=1e-9)
    # Every measured pair records where and how far; the pass's margin is the closest one's.
    for i, k in enumerate(due):
        np.testing.assert_array_equal(state[k, :N], q)
        assert state[k, N] == distances[i]
    assert state[len(pairs), N] == pytest.approx(0.1 - INFLUENCE)
    _, _, xaxis, xanchor = _frames(q)
    one = np.zeros(1, dtype=np.int64)
    # Exactly at the influence distance: recorded, no row (the damper acts below it).
    gap = np.linalg.norm(_center(q, 3, np.zeros(3)) - far[1][1])
    exactly = (far[0], (-1, far[1][1], gap - 0.05 - INFLUENCE))
    d, fromto = _spheres(q, exactly)
    state = _state(1)
    state[1, N] = 1.0
    rows, bounds = damper_rows(q, one, np.array([INFLUENCE]), fromto[None], state,
                               _masks([exactly]), CONSTANTS, JOINT_IDS, xaxis, xanchor,
                               *_geoms(q, [exactly]))
    assert rows.shape == (0, N) and bounds.shape == (0,)
    assert state[1, N] == 0.0 and state[0, N] == INFLUENCE
    # Touching (coincident witness points, no normal): no row.
    point = np.tile(_center(q, 3, np.zeros(3)), 2)
    rows, _ = damper_rows(q, one, np.array([0.0]), point[None], _state(1), _masks([near0]),
                          CONSTANTS, JOINT_IDS, xaxis, xanchor, *_geoms(q, [near0]))
    assert rows.shape == (0, N)
    # No joint moves either geom: a zero row, none returned.
    d, fromto = _spheres(q, near0)
    none = np.zeros((1, 3, N), dtype=np.bool_)
    rows, _ = damper_rows(q, one, np.array([d]), fromto[None], _state(1), none, CONSTANTS,
                          JOINT_IDS, xaxis, xanchor, *_geoms(q, [near0]))
    assert rows.shape == (0, N)
    # A touching pair before a close one: the close one still gets its row.
    fromtos = np.stack((point, _spheres(q, near0)[1]))
    rows, _ = damper_rows(q, np.array([0, 1], dtype=np.int64), np.array([0.0, d]), fromtos,
                          _state(2), _masks([near0, near0]), CONSTANTS, JOINT_IDS, xaxis,
                          xanchor, *_geoms(q, [near0, near0]))
    assert rows.shape == (1, N)
    np.testing.assert_allclose(rows[0], _gradient(q, near0), atol=1e-7)
    # One joint alone moving it: a row.
    some = none.copy()
    some[0, 1, 0] = True
    rows, _ = damper_rows(q, one, np.array([d]), fromto[None], _state(1), some, CONSTANTS,
                          JOINT_IDS, xaxis, xanchor, *_geoms(q, [near0]))
    assert rows.shape == (1, N) and rows[0, 0] != 0.0 and (rows[0, 1:] == 0.0).all()


def test_a_joint_outside_a_sides_chain_adds_nothing_to_that_side():
    rng = np.random.default_rng(5)
    q, pair = _pair(rng, 3, -1, 0.1)
    d, fromto = _spheres(q, pair)
    _, _, xaxis, xanchor = _frames(q)
    masks = _masks([pair])
    full, _ = damper_rows(q, np.zeros(1, dtype=np.int64), np.array([d]), fromto[None],
                          _state(1), masks, CONSTANTS, JOINT_IDS, xaxis, xanchor,
                          *_geoms(q, [pair]))
    masks[0, 1, 1] = False  # joint 1 no longer above the first sphere
    cut, _ = damper_rows(q, np.zeros(1, dtype=np.int64), np.array([d]), fromto[None],
                         _state(1), masks, CONSTANTS, JOINT_IDS, xaxis, xanchor,
                         *_geoms(q, [pair]))
    assert full[0, 1] != 0.0 and cut[0, 1] == 0.0
    np.testing.assert_array_equal(np.delete(cut[0], 1), np.delete(full[0], 1))
    # The second side's motion counts against the first's: the same joint on both sides
    # cancels, on the second side alone it is the first side's rate negated.
    masks = _masks([pair])
    masks[0, 1, 1], masks[0, 2, 1] = False, True
    second, _ = damper_rows(q, np.zeros(1, dtype=np.int64), np.array([d]), fromto[None],
                            _state(1), masks, CONSTANTS, JOINT_IDS, xaxis, xanchor,
                            *_geoms(q, [pair]))
    assert second[0, 1] != 0.0
    # Only the witness point differs between the sides: the first's lever from fromto[:3],
    # the second's from fromto[3:], so the rates differ by normal . (axis x (p1 - p2)) = 0.
    assert second[0, 1] == pytest.approx(-full[0, 1], rel=1e-9)


def _measured(q_at: np.ndarray, distances: list[float]) -> np.ndarray:
    state = _state(len(distances))
    for k, d in enumerate(distances):
        state[k, :N] = q_at
        state[k, N] = d
    return state


def _chain_reach(count: int, moving: list[list[int]]) -> np.ndarray:
    """``due_pairs``' per-pair reach: ``REACH`` on the joints that move each pair."""
    reach = np.zeros((count, N))
    for k, joints in enumerate(moving):
        reach[k, joints] = REACH[joints]
    return reach


def test_every_pair_is_due_before_any_measurement_and_the_pass_is_recorded():
    q = np.array([0.1, -0.2, 0.3, 0.4])
    state = _state(3)
    due = due_pairs(q, state, _chain_reach(3, [[0], [1], [2]]), CONSTANTS)
    np.testing.assert_array_equal(due, [0, 1, 2])
    assert due.dtype == np.int64
    np.testing.assert_array_equal(state[3, :N], q)
    assert state[3, N] == np.inf  # every pair due: no unmeasured margin yet
    # More pairs than joints (an arm has tens): every one of them, none lost.
    many = [[j % N] for j in range(3 * N)]
    due = due_pairs(q, _state(len(many)), _chain_reach(len(many), many), CONSTANTS)
    np.testing.assert_array_equal(due, np.arange(3 * N))


def test_a_pair_is_due_exactly_when_its_travel_bound_could_bring_it_within_influence():
    # The arm's reach = (1.2, 0.9, 0.5, 0.3); pair 0 moved by joints 0 and 2, its own
    # reach from joint 0 only 0.8 (a link nearer the base); pair 1 by joint 1 only.
    start = np.array([0.3, -0.2, 0.1, 0.5])  # where each pair was last measured
    reach = _chain_reach(3, [[0, 2], [1], [3]])
    reach[0, 0] = 0.8
    q = start + np.array([0.25, 0.5, -0.5, 0.0])
    travel0 = 0.25 * 0.8 + 0.5 * 0.5  # joint 1's motion does not move pair 0
    travel1 = 0.5 * 0.9
    # Pair 0 can just not reach d_i; pair 1 can by a hair; pair 2 (joint 3 still) cannot.
    distances = [INFLUENCE + travel0 + 1e-9, INFLUENCE + travel1 - 1e-9, INFLUENCE + 0.02]
    state = _measured(start, distances)
    state[3, N] = -1.0  # the last full pass: any motion runs a new one
    due = due_pairs(q, state, reach, CONSTANTS)
    np.testing.assert_array_equal(due, [1])
    np.testing.assert_array_equal(state[3, :N], q)
    # The margin recorded: the closest unmeasured pair's distance beyond d_i after its travel.
    assert state[3, N] == pytest.approx(1e-9, abs=1e-13)
    # The measured rows are left for damper_rows to update.
    np.testing.assert_array_equal(state[:3, :N], np.tile(start, (3, 1)))


def test_a_pair_landing_exactly_on_the_influence_distance_is_not_due():
    reach = np.array([[1.0, 0.0, 0.0, 0.0]])
    state = _measured(np.zeros(N), [0.5])
    state[1, N] = -1.0
    constants = np.append(np.ones(N), [0.25, 0.05, 0.3])
    due = due_pairs(np.array([0.25, 0.0, 0.0, 0.0]), state, reach, constants)
    assert due.shape == (0,) and state[1, N] == 0.0
    state = _measured(np.zeros(N), [0.5])
    state[1, N] = -1.0
    due = due_pairs(np.array([-0.25 - 2**-20, 0.0, 0.0, 0.0]), state, reach, constants)
    np.testing.assert_array_equal(due, [0])


def test_the_pass_is_skipped_while_the_arm_moved_less_than_its_margin():
    reach = _chain_reach(2, [[0], [1]])
    state = _measured(np.zeros(N), [0.1, 0.1])  # both would be due
    state[2, :N] = np.array([0.0, 0.0, 0.0, 1.0])
    state[2, N] = 0.5
    before = state.copy()
    # Moved 0.1 * 1.2 + 0.1 * 0.9 + 0.2 * 0.5 + |0.9 - 1.0| * 0.3 = 0.34 over every joint.
    q = np.array([0.1, -0.1, 0.2, 0.9])
    skipped = due_pairs(q, state, reach, CONSTANTS)
    assert skipped.shape == (0,) and skipped.dtype == np.int64
    np.testing.assert_array_equal(state, before)
    # At exactly the margin the pass runs (every joint counted, also those of no pair).
    state[2, N] = sum(abs(q[j] - state[2, j]) * REACH[j] for j in range(N))
    np.testing.assert_array_equal(due_pairs(q, state, reach, CONSTANTS), [0, 1])
    # Beyond the margin only through the joint no pair uses: still a pass.
    state = _measured(np.zeros(N), [0.1, 0.1])
    state[2, N] = 0.29
    np.testing.assert_array_equal(due_pairs(np.array([0.0, 0.0, 0.0, 1.0]), state, reach,
                                            CONSTANTS), [0, 1])


def test_measuring_lowers_the_margin_so_the_next_step_checks_again():
    # The loop the controller runs: due_pairs, then damper_rows on what was due.
    rng = np.random.default_rng(2)
    q, pair = _pair(rng, 3, -1, 0.6)  # beyond the influence distance
    masks = _masks([pair])
    reach = masks[:, 0] * REACH
    state = _state(1)
    due = due_pairs(q, state, reach, CONSTANTS)
    np.testing.assert_array_equal(due, [0])
    d, fromto = _spheres(q, pair)
    _, _, xaxis, xanchor = _frames(q)
    rows, _ = damper_rows(q, due, np.array([d]), fromto[None], state, masks, CONSTANTS,
                          JOINT_IDS, xaxis, xanchor, *_geoms(q, [pair]))
    assert rows.shape == (0, N)
    assert state[1, N] == pytest.approx(0.6 - INFLUENCE)
    # Still within that margin: skipped; a move of more than it: measured again.
    small = q + np.array([0.0, 0.0, 0.0, 0.5 * (0.6 - INFLUENCE) / REACH[3]])
    assert due_pairs(small, state, reach, CONSTANTS).shape == (0,)
    large = q + np.array([1.01 * (0.6 - INFLUENCE) / REACH[0], 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(due_pairs(large, state, reach, CONSTANTS), [0])


def test_a_pair_watched_from_farther_gets_the_damper_line_continued_out_there():
    # Three pairs at the same distance beyond d_i: the two with a watch distance past it
    # (the arm against the static world) get rows whose bound continues the damper's
    # line (an approach faster than xi allowed), the other none; they are due on that.
    # (Joint 3 moves no point here, R_3 = 0: an unbounded speed times 0 counts nothing.)
    rng = np.random.default_rng(4)
    q, pair = _pair(rng, 3, -1, 0.5)  # beyond INFLUENCE = 0.4
    d, fromto = _spheres(q, pair)
    _, _, xaxis, xanchor = _frames(q)
    masks = _masks([pair, pair, pair])
    reach = np.append(REACH[:3], 0.0)
    constants = np.concatenate((reach, [INFLUENCE, SAFETY, SPEED],
                                [INFLUENCE, 2.0 * INFLUENCE, 2.0 * INFLUENCE]))  # per pair
    state = _state(3)
    state[3, N] = np.inf  # as due_pairs leaves it when every pair was due
    rows, bounds = damper_rows(q, np.array([0, 1, 2], dtype=np.int64), np.full(3, d),
                               np.stack((fromto, fromto, fromto)), state, masks, constants,
                               JOINT_IDS, xaxis, xanchor, *_geoms(q, [pair, pair, pair]))
    assert rows.shape == (2, N)
    for row, bound in zip(rows, bounds, strict=True):
        np.testing.assert_allclose(row, _gradient(q, pair), atol=1e-7)
        assert bound == pytest.approx(-SPEED * (0.5 - SAFETY) / (INFLUENCE - SAFETY), rel=1e-12)
        assert bound < -SPEED
    # The margin: the far-watched pairs are 0.3 inside their watch distance.
    assert state[3, N] == pytest.approx(0.5 - 2.0 * INFLUENCE)
    # Later, last seen 0.702, 0.65 and 0.65 away, all moved 0.2 closer at most: 0.45 is
    # due only within the farther watch distance (both pairs, at any speed), 0.502 not.
    state[3, N] = -1.0
    state[0, N], state[1, N], state[2, N] = 0.702, 0.65, 0.65
    moved = q + np.array([0.2 / REACH[0], 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(due_pairs(moved, state, masks[:, 0] * reach, constants), [1, 2])


def test_beyond_the_influence_a_pair_is_due_only_if_it_could_close_faster_than_its_line():
    # A pair last seen 0.6 away (watched from 0.8, moved by joints 0 and 2), not moved
    # since: its line allows SLOPE (0.6 - d_s) of closing there. Its points close at
    # most at sum_j min(cap_j, |qdot_prev_j| + a_j dt) R_j: due only above that.
    slope = SPEED / (INFLUENCE - SAFETY)
    allowed = slope * (0.6 - SAFETY)
    constants = np.append(CONSTANTS, [2.0 * INFLUENCE])
    reach = _chain_reach(1, [[0, 2]])
    q = np.array([0.3, -0.2, 0.1, 0.5])
    caps, step = np.full(N, 10.0), np.full(N, 0.05)

    def due(qdot_prev, caps=caps):
        state = _measured(q, [0.6])
        state[1, N] = -1.0
        found = np.empty(1, dtype=np.int64)
        count = due_count(q, state, reach, constants, found, qdot_prev, np.stack((caps, step)))
        return count, state[1, N]

    # Joints 0 and 2 at speeds just below and above: closing = (r0 R0 + r2 R2).
    r = allowed / (REACH[0] + REACH[2])
    below, above = np.full(N, 50.0), np.full(N, 50.0)  # joints 1 and 3 move no point
    below[[0, 2]] = r - 0.05 - 1e-9
    above[[0, 2]] = r - 0.05 + 1e-9
    assert due(below) == (0, 0.0)  # not due, and the next step checks again
    assert due(above)[0] == 1
    assert due(-above)[0] == 1  # the speed's size counts, not its sign
    # The cap bounds the speed whatever qdot_prev says (NaN included).
    capped = np.full(N, r - 1e-9)
    assert due(above * 100.0, capped)[0] == 0
    assert due(np.full(N, np.nan), capped)[0] == 0
    # Within the influence distance a pair is due at any speed.
    state = _measured(q, [0.3])
    state[1, N] = -1.0
    assert due_count(q, state, reach, constants, np.empty(1, dtype=np.int64), np.zeros(N),
                     np.stack((caps, step))) == 1


def _lever_bound(q, pair):
    """Each joint's ``|(c - o_j) x a_j| + r`` for the pair's first sphere (0 off its chain)."""
    (link, local, radius), _ = pair
    _, _, xaxis, xanchor = _frames(q)
    centre = _center(q, link, local)
    return np.array([np.linalg.norm(np.cross(centre - xanchor[JOINT_IDS[j]],
                                             xaxis[JOINT_IDS[j]])) + radius
                     if j <= link else 0.0 for j in range(N)])


@pytest.mark.parametrize("seed", range(10))
def test_a_far_watched_pair_records_levers_that_bound_its_points_speed_now_and_later(seed):
    # Measured, an arm sphere against a fixed one (watched from 2 d_i) records each
    # joint's lever about its axis; a pair of two moving spheres, or one watched from
    # d_i only, records none (inf: the reach bounds it).
    rng = np.random.default_rng(seed)
    q, pair = _pair(rng, 3, -1, 0.6)
    _, arm_pair = _pair(rng, 3, 1, 0.6)
    pairs = [pair, arm_pair, pair]
    constants = np.concatenate((CONSTANTS, [2.0 * INFLUENCE, 2.0 * INFLUENCE, INFLUENCE]))
    state = _state(3)
    measured = [_spheres(q, p) for p in pairs]
    _, _, xaxis, xanchor = _frames(q)
    damper_rows(q, np.arange(3, dtype=np.int64), np.array([d for d, _ in measured]),
                np.array([f for _, f in measured]), state, _masks(pairs), constants,
                JOINT_IDS, xaxis, xanchor, *_geoms(q, pairs))
    np.testing.assert_allclose(state[0, N + 1:], _lever_bound(q, pair), rtol=1e-12)
    assert np.isinf(state[1:, N + 1:]).all()
    # Every point of the sphere moves at most at sum_j |qdot_j| lever_j; after a move by
    # dq, each lever is at most the one recorded plus the pair's travel sum_j |dq_j| R_j.
    (link, local, radius), _ = pair
    for _ in range(20):
        qdot = rng.normal(size=N)
        offset = rng.normal(size=3)
        offset *= radius * rng.uniform() / np.linalg.norm(offset)
        step = 1e-7
        speed = np.linalg.norm(_center(q + step * qdot, link, local + offset)
                               - _center(q - step * qdot, link, local + offset)) / (2 * step)
        assert speed <= np.abs(qdot) @ state[0, N + 1:] + 1e-6
        dq = rng.uniform(-0.3, 0.3, N)
        travel = np.abs(dq) @ REACH
        assert (_lever_bound(q + dq, pair) <= state[0, N + 1:] + travel + 1e-12).all()


def test_beyond_the_influence_the_closing_bound_takes_the_measured_levers_plus_the_travel():
    # A pair last seen at d (watched from 3 d_i = 1.2), moved by joints 0 and 2, its levers
    # about them 0.3 and 0.1 (shorter than their reach, 1.2 and 0.5): joints at r close
    # it at most at r (0.3 + 0.1) while it stays put, and at r (0.3 + t + 0.1 + t),
    # each lever capped at its reach, once it moved by t since.
    slope = SPEED / (INFLUENCE - SAFETY)
    constants = np.append(CONSTANTS, [3.0 * INFLUENCE])
    reach = _chain_reach(1, [[0, 2]])
    start = np.array([0.3, -0.2, 0.1, 0.5])
    limits = np.stack((np.full(N, 100.0), np.zeros(N)))

    def due(q, distance, rate):
        state = _measured(start, [distance])
        state[0, N + 1:] = [0.3, np.inf, 0.1, np.inf]
        state[1, N] = -1.0
        return due_count(q, state, reach, constants, np.empty(1, dtype=np.int64),
                         np.full(N, rate), limits)

    def threshold(q, distance, closing):
        allowed = slope * (distance - SAFETY)
        return due(q, distance, allowed / closing * (1 - 1e-9)), \
            due(q, distance, allowed / closing * (1 + 1e-9))

    assert threshold(start, 0.6, 0.3 + 0.1) == (0, 1)
    # Where the reach alone (1.2 + 0.5) would measure it, the levers do not.
    assert threshold(start, 0.6, 1.2 + 0.5) == (0, 0)
    moved = start + np.array([0.0, 0.0, 0.01, 0.0])  # t = 0.01 R_2: 5 mm nearer, longer levers
    t = 0.01 * 0.5
    assert due(moved, 0.6, slope * (0.6 - t - SAFETY) / (0.4 + 2 * t) * (1 - 1e-9)) == 0
    assert due(moved, 0.6, slope * (0.6 - t - SAFETY) / (0.4 + 2 * t) * (1 + 1e-9)) == 1
    # Far from where it was measured joint 2's lever grows past its reach: capped there.
    far = start + np.array([0.0, 0.0, 0.9, 0.0])
    t = 0.9 * 0.5
    closing = (0.3 + t) + 0.5
    assert due(far, 1.1, slope * (1.1 - t - SAFETY) / closing * (1 - 1e-9)) == 0
    assert due(far, 1.1, slope * (1.1 - t - SAFETY) / closing * (1 + 1e-9)) == 1


# -- sentinel witnesses against a plane or a box (tests/test_sentinels.py: on the arms) --


def _frame(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.parametrize("seed", range(20))
def test_sentinel_distances_and_witnesses_against_a_closed_form(seed):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.3, 0.3, size=(9, 3))
    radius = rng.uniform(0.0, 0.05)
    rotation, position = _frame(rng), rng.uniform(-0.5, 0.5, 3)
    other_rotation, other_position = _frame(rng), rng.uniform(-0.5, 0.5, 3)
    half = rng.uniform(0.05, 0.4, 3)
    world = points @ rotation.T + position
    local = (world - other_position) @ other_rotation  # in the other geom's frame
    outside = np.linalg.norm(np.maximum(np.abs(local) - half, 0.0), axis=1)
    inside = np.max(np.abs(local) - half, axis=1)
    expected = {0: local[:, 2] - radius, 1: np.where(outside > 0, outside, inside) - radius}
    for kind in (0, 1):
        distances, fromto = sentinel_witnesses(points, radius, position, rotation.reshape(-1),
                                               kind, other_position,
                                               other_rotation.reshape(-1), half, 10.0)
        np.testing.assert_allclose(distances, expected[kind], atol=1e-12)
        np.testing.assert_allclose(fromto[:, :3], world, atol=1e-12)
        # The witness on the other geom: on the plane (z = 0) or on the box's surface, at
        # the sentinel's distance (plus the reach beyond it) from the sentinel.
        on_other = (fromto[:, 3:] - other_position) @ other_rotation
        gap = np.linalg.norm(fromto[:, :3] - fromto[:, 3:], axis=1)
        np.testing.assert_allclose(gap, np.abs(expected[kind] + radius), atol=1e-12)
        if kind == 0:
            np.testing.assert_allclose(on_other[:, 2], 0.0, atol=1e-12)
        else:
            np.testing.assert_allclose(np.max(np.abs(on_other) - half, axis=1), 0.0,
                                       atol=1e-12)
        # Only those within the influence distance come back.
        ordered = np.sort(expected[kind])
        cut = float(0.5 * (ordered[4] + ordered[5]))  # between two of them
        near, _ = sentinel_witnesses(points, radius, position, rotation.reshape(-1), kind,
                                     other_position, other_rotation.reshape(-1), half, cut)
        np.testing.assert_allclose(near, expected[kind][expected[kind] < cut], atol=1e-12)
