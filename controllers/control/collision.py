"""Collision avoidance as velocity dampers on MuJoCo's distances (Faverjon-Tournassoud).

For each close pair of geoms, one of them on a moving arm link, at distance
``d`` below the influence distance ``d_i`` (``ControllerParams.collision_influence``)
with unit normal ``n`` (from the other geom's witness point toward the arm's),
the approach speed along ``n`` is bounded::

    n^T (J_1 - J_2) q_dot >= -xi (d - d_s) / (d_i - d_s)

with ``J_1``, ``J_2`` the point Jacobians at the two witness points (``J_2 = 0``
for the table, the floor and declared obstacles), ``d_s`` the safety distance
and ``xi`` [m/s] the approach speed allowed at ``d_i``. Below ``d_s`` the bound
turns positive: the pair must separate. These are the law's constraint rows
(``rrc.law.resolved_rate.Constraints``, ``rows @ q_dot >= bounds``), met inside the
task's re-solve (``controllers/law/saturation.py``), the joint box winning when both
cannot hold. mink's ``CollisionAvoidanceLimit`` is the QP form of the same damper.

What it needs from the scene: the MuJoCo model of the same world the plant
simulates (``rrc.scenes.scene.compile_scene`` with the same table and obstacles),
evaluated at the law's ``q`` in its own ``MjData`` (never the plant's). Against the
world's planes and boxes an arm geom within ``d_i`` also gives one row per sentinel point
(``sentinel_points``) within ``d_i``, each at its own distance: one witness a pair misses a
link end swinging down while the closest point sits at the other end
(``rrc.law.collision``). The arm's pairs with the static world (the floor, the table,
declared obstacles) are watched from ``WORLD_WATCH`` x ``d_i``, the damper's line
continued above ``xi`` out there: entering ``d_i`` at the arm's full speed (a UR5 link
swinging toward the floor at 1 m/s) left the acceleration caps too little room to
stop it. Pairs are
the ones MuJoCo itself would collide: an arm geom with the floor, the table, an
obstacle, or an arm geom of a link that is neither the same rigid body, nor its
parent or child, nor excluded by the robot's collision matrix
(``Robot.disabled_collisions``), with matching contype/conaffinity.

Cost: a distance is only computed for a pair that could be within ``d_i``.
Since a pair was last measured at ``q_k``, the two geoms have moved relative to
each other by at most ``sum_j |q_j - q_k_j| R_kj`` over the joints between them
(``pair_joints``; all the joints up to the arm link for a static geom), with
``R_kj`` a bound on the distance of the pair's points from joint j's axis
(``pair_reach``; ``joint_reach`` is the same over the whole arm), so a pair whose
last distance exceeds ``d_i`` by more than that is skipped. Far from everything a
step costs one compiled pass over the pairs (``rrc.law.collision.due_pairs``); near
something, ``mj_kinematics`` plus ``mj_geomDistance`` per pair that may be close.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from rrc.law.collision import damper_count, due_count, sentinel_witnesses
from rrc.law.resolved_rate import Constraints, no_constraints
from rrc.models.robot import Robot
from rrc.scenes.obstacles import SceneObstacle
from rrc.scenes.scene import PREFIX, compile_scene

#: How far distances are measured [m]: beyond it a pair counts as this far (no arm's
#: link moves that much between two measurements of a pair).
HORIZON = 1.0
#: The arm's pairs with the static world get rows from this many times the influence
#: distance (``rrc.law.collision.watch_distance``): the UR5's upper arm swinging down at
#: ~1 m/s toward the floor met its damper at 10 cm and touched with the caps braking.
WORLD_WATCH = 2.5
#: Sentinel points of an arm mesh against the world's planes and boxes
#: (``rrc.law.collision``): this many of its vertices, spread by farthest-point sampling.
MESH_SENTINELS = 12


class CollisionModel:
    """Close pairs and their damper rows at a configuration (one robot, one world).

    Args:
        robot: The arm.
        influence: ``d_i`` [m]: pairs closer than this get a row.
        safety: ``d_s`` [m], below ``influence``: the distance the damper keeps.
        speed: ``xi`` [m/s]: approach speed allowed at ``d_i``.
        table: As ``scenes.scene.build_scene`` (None: the robot's default).
        obstacles: Declared obstacles of the world.
    """

    def __init__(self, robot: Robot, influence: float, safety: float, speed: float, *,
                 table: bool | None = None, obstacles: Sequence[SceneObstacle] | None = None):
        self.robot = robot
        self.influence, self.safety, self.speed = influence, safety, speed
        model = compile_scene(robot, table=table, obstacles=obstacles)
        self.model, self.data = model, mujoco.MjData(model)
        joints = [model.joint(PREFIX + name).id for name in robot.joint_names]
        qpos = model.jnt_qposadr[joints]
        # A slice when the arm's positions are consecutive (every shipped scene): assigning
        # through it costs a tenth of an index array's ~1 us, paid on every measuring step.
        consecutive = np.array_equal(qpos, np.arange(qpos[0], qpos[0] + len(qpos)))
        self._qpos = slice(int(qpos[0]), int(qpos[0]) + len(qpos)) if consecutive else qpos
        self._dofs = model.jnt_dofadr[joints]
        mujoco.mj_kinematics(model, self.data)  # for the invariance test's axes and normals
        self.pairs = [pair for pair in candidate_pairs(model)
                      if not plane_distance_invariant(model, self.data, joints, pair)]
        self.reach = joint_reach(model, joints)
        self.moving = pair_joints(model, joints, self.pairs)
        self.pair_reach = pair_reach(model, joints, self.pairs, self.moving)
        self._joints = np.array(joints, dtype=np.int64)
        count, n = len(self.pairs), robot.nq
        # Per pair: the joints that move it, those above its first and its second geom.
        self._masks = np.concatenate((self.moving[:, None], pair_chains(model, joints,
                                                                        self.pairs)), axis=1)
        # Rows k < count: q at pair k's last measurement, its distance then (none yet: all
        # due) and, for a pair of an arm geom and a fixed one, the arm geom's lever about
        # each joint's axis then (``rrc.law.collision``; inf until measured); the last
        # row: where the last pass over every pair ran, and by how much the closest
        # unmeasured pair then stayed beyond the influence distance.
        self._state = np.zeros((count + 1, 2 * n + 1))
        self._state[:, n] = -np.inf
        self._state[:, n + 1:] = np.inf
        self._due = np.empty(count, dtype=np.int64)  # ``due_count``'s slots
        # The measured distances and witnesses, a slot per pair (and views of its rows, which
        # mj_geomDistance fills), and ``damper_count``'s rows, grown for the sentinels' rows.
        self._distances, self._fromto = np.empty(count), np.empty((count, 6))
        self._fromto_rows = list(self._fromto)
        self._rows, self._bounds = np.empty((count, n)), np.empty(count)
        arm = np.array([model.body(b).name.startswith(PREFIX) for b in model.geom_bodyid])
        world = (model.body_weldid[model.geom_bodyid] == 0) & ~arm  # floor, table, obstacles
        # Each pair's watch distance: farther for the static world (``WORLD_WATCH``).
        self.watch = np.array([WORLD_WATCH * influence if world[g2] else influence
                               for _, g2 in self.pairs])
        self._constants = np.concatenate((self.reach, [influence, safety, speed], self.watch))
        self._xaxis, self._xanchor = self.data.xaxis, self.data.xanchor  # fixed buffers
        # (as are these: each property read of MjData builds a new view, ~0.3 us)
        self._geom_xpos, self._geom_xmat = self.data.geom_xpos, self.data.geom_xmat
        self._geom_size, self._geom_rbound = model.geom_size, model.geom_rbound
        self._first = np.array([g1 for g1, _ in self.pairs], dtype=np.int64)
        self._qpos_view = self.data.qpos
        self._no_rows = no_constraints(n)
        self._any_speed = np.full(n, np.inf)
        #: Rows: each joint's speed cap [rad/s] and its change a step ``a_max dt`` [rad/s]
        #: (the controller's; ``inf`` until set: any speed).
        self.speed_limits = np.full((2, n), np.inf)
        self.evaluated = 0  # pairs whose distance was computed, over the model's life
        self._arm_pairs = [pair for pair in self.pairs if arm[pair[1]]]
        # Pairs of an arm geom with a static plane or box: its sentinels, their reach
        # beyond them, and the plane's (0) or box's (1) kind.
        # (Sampled once per arm geom, and only for geoms facing a static plane or box.)
        self._sentinels: dict[int, tuple[np.ndarray, float, int]] = {}
        kinds = {int(mujoco.mjtGeom.mjGEOM_PLANE): 0, int(mujoco.mjtGeom.mjGEOM_BOX): 1}
        sampled: dict[int, tuple[np.ndarray, float] | None] = {}
        for k, (g1, g2) in enumerate(self.pairs):
            kind = kinds.get(int(model.geom_type[g2]))
            if kind is None or model.body_weldid[model.geom_bodyid[g2]] != 0:
                continue
            if g1 not in sampled:
                sampled[g1] = sentinel_points(model, g1)
            if sampled[g1] is not None:
                self._sentinels[k] = (*sampled[g1], kind)

    def constraints(self, q: np.ndarray, qdot_prev: np.ndarray | None = None) -> Constraints:
        """The damper rows at ``q`` [rad]: the pairs within ``influence``, and beyond it.

        Beyond ``influence``, the pairs within their watch distance that could close
        faster than their line allows (``rrc.law.collision``), each joint at most at
        ``min(cap, |qdot_prev| + a_max dt)`` this step (``speed_limits``; None: the caps alone).
        The rows are views of buffers the next call overwrites (the law reads them at
        once): copy them to keep them.
        """
        if qdot_prev is None:
            qdot_prev = self._any_speed
        count = due_count(q, self._state, self.pair_reach, self._constants, self._due,
                          qdot_prev, self.speed_limits)
        if count == 0:
            return self._no_rows
        due = self._due[:count]
        model, data, pairs = self.model, self.data, self.pairs
        self._qpos_view[self._qpos] = q
        mujoco.mj_kinematics(model, data)
        distances, fromto, witnesses = self._distances, self._fromto, self._fromto_rows
        extra = []  # the sentinels' (pair, distances, witnesses)
        influence, sentinels, distance_of = self.influence, self._sentinels, mujoco.mj_geomDistance
        xpos, xmat = self._geom_xpos, self._geom_xmat
        for i, k in enumerate(due.tolist()):
            g1, g2 = pairs[k]
            distance = distances[i] = distance_of(model, data, g1, g2, HORIZON, witnesses[i])
            if distance < influence and k in sentinels:  # beyond d_i the closest point's row
                points, radius, kind = sentinels[k]
                found = sentinel_witnesses(points, radius, xpos[g1], xmat[g1], kind, xpos[g2],
                                           xmat[g2], self._geom_size[g2], influence)
                if found[0].shape[0]:
                    extra.append((np.full(found[0].shape[0], k), *found))
        self.evaluated += count
        if extra:  # the sentinels' rows first: each pair's last record is its own
            due = np.concatenate([e[0] for e in extra] + [due])
            distances = np.concatenate([e[1] for e in extra] + [distances[:count]])
            fromto = np.concatenate([e[2] for e in extra] + [fromto[:count]])
            if due.shape[0] > self._rows.shape[0]:
                self._rows, self._bounds = np.empty((due.shape[0], q.shape[0])), \
                    np.empty(due.shape[0])
        rows, bounds = self._rows, self._bounds
        kept = damper_count(q, due, distances, fromto, self._state, self._masks,
                            self._constants, self._joints, self._xaxis, self._xanchor,
                            self._geom_xpos, self._first, self._geom_rbound, rows, bounds)
        if kept == 0:
            return self._no_rows
        return Constraints(rows[:kept], bounds[:kept])


    def arm_clearance(self, q: np.ndarray) -> tuple[float, tuple[str, str] | None]:
        """The smallest distance [m] between two arm links the dampers watch, at ``q`` [rad].

        With the two bodies' names (None, and ``HORIZON``, when no pair is closer).
        Below ``safety`` the dampers push the pair apart: a configuration the arm
        should hold or reach (a suite's start, goal or hold) needs at least that.
        """
        model, data = self.model, self.data
        data.qpos[self._qpos] = q
        mujoco.mj_kinematics(model, data)
        closest, names = HORIZON, None
        for g1, g2 in self._arm_pairs:
            distance = mujoco.mj_geomDistance(model, data, g1, g2, HORIZON, None)
            if distance < closest:
                closest = distance
                names = (model.body(model.geom_bodyid[g1]).name.removeprefix(PREFIX),
                         model.body(model.geom_bodyid[g2]).name.removeprefix(PREFIX))
        return closest, names


def sentinel_points(model: mujoco.MjModel, geom: int) -> tuple[np.ndarray, float] | None:
    """Points spread over an arm geom, in its frame [m], and how far it reaches beyond them.

    A box's 8 corners; a capsule's two segment ends (reach: its radius); a cylinder's
    rims, 8 points each; a mesh's ``MESH_SENTINELS`` vertices by farthest-point
    sampling from the one farthest from its centre (MuJoCo collides a mesh as its
    convex hull, whose extreme points are vertices). None for other shapes (a sphere
    has one witness).
    """
    kind, size = int(model.geom_type[geom]), model.geom_size[geom]
    if kind == int(mujoco.mjtGeom.mjGEOM_BOX):
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        return signs * size, 0.0
    if kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
        return np.array([[0.0, 0.0, -size[1]], [0.0, 0.0, size[1]]]), float(size[0])
    if kind == int(mujoco.mjtGeom.mjGEOM_CYLINDER):
        angles = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
        rim = np.stack((size[0] * np.cos(angles), size[0] * np.sin(angles)), axis=1)
        return np.concatenate([np.column_stack((rim, np.full(8, z)))
                               for z in (-size[1], size[1])]), 0.0
    if kind == int(mujoco.mjtGeom.mjGEOM_MESH):
        mesh = model.geom_dataid[geom]
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        vertices = np.array(model.mesh_vert[start:start + count], dtype=float)
        chosen = [int(np.argmax(np.linalg.norm(vertices - vertices.mean(axis=0), axis=1)))]
        nearest = np.linalg.norm(vertices - vertices[chosen[0]], axis=1)
        while len(chosen) < min(MESH_SENTINELS, count):
            chosen.append(int(np.argmax(nearest)))
            nearest = np.minimum(nearest, np.linalg.norm(vertices - vertices[chosen[-1]], axis=1))
        return vertices[chosen], 0.0
    return None


def candidate_pairs(model: mujoco.MjModel) -> list[tuple[int, int]]:
    """Geom pairs ``(arm geom, other)`` MuJoCo would collide, with the arm geom moving.

    MuJoCo's own filters: contype/conaffinity, not on one rigid body (``body_weldid``),
    not parent and child (unless the model disables that filter), not excluded
    (``<exclude>``: the robot's collision matrix); and not both fixed to the world.
    """
    weld = model.body_weldid
    parent = model.body_parentid
    excluded = set(int(s) for s in model.exclude_signature)
    filter_parent = not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    arm = [model.body(b).name.startswith(PREFIX) for b in model.geom_bodyid]
    pairs = []
    for g1 in range(model.ngeom):
        if not arm[g1]:
            continue
        for g2 in range(model.ngeom):
            if g2 == g1 or (arm[g2] and g2 < g1):
                continue
            if not (model.geom_contype[g1] & model.geom_conaffinity[g2]
                    or model.geom_contype[g2] & model.geom_conaffinity[g1]):
                continue
            b1, b2 = model.geom_bodyid[g1], model.geom_bodyid[g2]
            w1, w2 = weld[b1], weld[b2]
            if w1 == w2 or (w1 == 0 and w2 == 0):
                continue
            if filter_parent and (weld[parent[w1]] == w2 or weld[parent[w2]] == w1):
                continue
            low, high = min(b1, b2), max(b1, b2)
            if (low << 16) + high in excluded:
                continue
            pairs.append((g1, g2) if w1 != 0 else (g2, g1))
    return pairs


def plane_distance_invariant(model: mujoco.MjModel, data: mujoco.MjData,
                             joints: Sequence[int], pair: tuple[int, int]) -> bool:
    """True when no joint motion can change the pair's distance: never a damper row.

    An arm geom and a static plane, every arm joint above the geom a hinge whose axis
    lies along the plane's normal: rotations about the normal keep each point's
    height over the plane, and keep the axes below them along it, for every ``q``
    (planar2's links over the floor; a base link over it). Measured every step
    while within the influence distance, such a pair costs a distance call per step
    for a row that is identically zero. ``data`` holds ``mj_kinematics`` at any ``q``.
    """
    arm_geom, other = pair
    if int(model.geom_type[other]) != int(mujoco.mjtGeom.mjGEOM_PLANE) \
            or model.body_weldid[model.geom_bodyid[other]] != 0:
        return False
    normal = data.geom_xmat[other].reshape(3, 3)[:, 2]
    above = _ancestors(model, model.geom_bodyid[arm_geom])
    for joint in joints:
        if model.jnt_bodyid[joint] not in above:
            continue
        if int(model.jnt_type[joint]) != int(mujoco.mjtJoint.mjJNT_HINGE) \
                or np.linalg.norm(np.cross(data.xaxis[joint], normal)) > 1e-12:
            return False
    return True


def joint_reach(model: mujoco.MjModel, joints: Sequence[int]) -> np.ndarray:
    """``R_j`` [m]: bounds on any arm point's distance from joint j's axis, any ``q``.

    The distance from joint j's anchor to any point of a later body is at most
    the sum of the joint-to-joint offsets up the chain plus the body's geoms'
    bounding radii around their own frame's anchor: a bound for every
    configuration (each offset is a fixed length in its body's frame).
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    body_of = model.jnt_bodyid[list(joints)]
    return np.array([max([_geom_reach(model, data, joint, g) for g in range(model.ngeom)
                          if _descends(model, model.geom_bodyid[g], body)], default=0.0)
                     for joint, body in zip(joints, body_of, strict=True)])


def pair_reach(model: mujoco.MjModel, joints: Sequence[int], pairs: Sequence[tuple[int, int]],
               moving: np.ndarray) -> np.ndarray:
    """``R_kj`` [m] (pairs, n): ``joint_reach`` over pair k's geoms alone, any ``q``.

    For each joint that moves the pair (``moving``, as ``pair_joints``), the bound on
    the distance from its axis of any point of the pair's geom below it; 0 for the
    other joints. At most ``joint_reach``: a link near the base gets its own, shorter
    lever, not the whole arm's.
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    out = np.zeros((len(pairs), len(joints)))
    for k, pair in enumerate(pairs):
        for j in np.flatnonzero(moving[k]):
            body = model.jnt_bodyid[joints[j]]
            below = [g for g in pair if _descends(model, model.geom_bodyid[g], body)]
            out[k, j] = max(_geom_reach(model, data, joints[j], g) for g in below)
    return out


def _geom_reach(model: mujoco.MjModel, data: mujoco.MjData, joint: int, geom: int) -> float:
    """A bound [m] on a point of ``geom`` (below ``joint``) from the joint's anchor, any ``q``.

    The chain length from the anchor to the geom's body frame, then the geom's
    centre offset and bounding radius.
    """
    body = model.geom_bodyid[geom]
    length = _chain_length(model, data, body, model.jnt_bodyid[joint], data.xanchor[joint])
    offset = np.linalg.norm(data.geom_xpos[geom] - data.xpos[body])
    return length + float(offset) + float(model.geom_rbound[geom])


def _descends(model: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = model.body_parentid[body]
    return ancestor == 0


def _chain_length(model: mujoco.MjModel, data: mujoco.MjData, body: int, ancestor: int,
                  anchor: np.ndarray) -> float:
    """Sum of frame-to-frame offsets from ``anchor`` (on ``ancestor``) down to ``body``."""
    chain = []
    while body != ancestor:
        chain.append(body)
        body = model.body_parentid[body]
    length, previous = 0.0, anchor
    for b in reversed(chain):
        length += float(np.linalg.norm(data.xpos[b] - previous))
        previous = data.xpos[b]
    return length


def pair_joints(model: mujoco.MjModel, joints: Sequence[int],
                pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    """(pairs, n) bool: the arm joints whose motion moves each pair's geoms relative to each other.

    For two arm links, the joints on the chain between them (below their common
    ancestor); for an arm link and a static geom, every joint above the link.
    """
    joint_body = model.jnt_bodyid[list(joints)]
    out = np.zeros((len(pairs), len(joints)), dtype=np.bool_)
    for k, (g1, g2) in enumerate(pairs):
        above1 = _ancestors(model, model.geom_bodyid[g1])
        above2 = _ancestors(model, model.geom_bodyid[g2])
        for j, body in enumerate(joint_body):
            out[k, j] = (body in above1) != (body in above2)
    return out


def pair_chains(model: mujoco.MjModel, joints: Sequence[int],
                pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    """(pairs, 2, n) bool: the arm joints above each pair's first and second geom."""
    joint_body = model.jnt_bodyid[list(joints)]
    out = np.zeros((len(pairs), 2, len(joints)), dtype=np.bool_)
    for k, pair in enumerate(pairs):
        for side, geom in enumerate(pair):
            above = _ancestors(model, model.geom_bodyid[geom])
            for j, body in enumerate(joint_body):
                out[k, side, j] = body in above
    return out


def _ancestors(model: mujoco.MjModel, body: int) -> set[int]:
    """The body and every body above it, up to (not including) the world."""
    out = set()
    while body > 0:
        out.add(int(body))
        body = model.body_parentid[body]
    return out
