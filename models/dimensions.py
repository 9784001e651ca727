"""Sizes of an arm, measured on its own model, and what scenes and planners derive from them.

Nothing here knows a robot by name. Measured (seeded, deterministic, once per robot):

- ``reach``: the largest distance from the first controlled joint's origin to the
  TCP over `SAMPLES` seeded configurations within the limits, rounded to
  `REACH_ROUNDING` (panda 0.947 and UR5 0.950 m measured -> 0.95; planar2 2.0);
- ``tool_radius``: how far the arm's geometry reaches out from the tool axis near
  the TCP: the geoms of the last link, and of the links before it while their joint
  is closer than `TOOL_LENGTH` to the TCP, at home, measured from the tool axis: the
  line through the TCP and the last joint origin away from it (planar2 0.040, panda
  0.104, UR5 0.155: its wrist_1 link sits beside the tool);
- ``base_radius``: the horizontal extent of the static geoms carrying the first
  joint (its ancestors welded to the world) around the vertical line through it
  (panda 0.155, UR5 0.110, planar2 0);
- ``min_reach``: the smallest horizontal TCP distance from that line over the
  samples (planar2 0.24: its elbow cannot fold completely).

A robot file's ``dimensions`` table overrides ``reach``, ``tool_radius`` and
``base_radius``. Derived (`table_box`, `camera`, `floor_z`, `plane_clearance`,
`plane_reach`, `demo_target`): see each function; the figures before and after
for the built-in arms are in the test and the report.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from rrc.models.robot import Robot

SAMPLES = 4096
SEED = 0
REACH_ROUNDING = 0.05  # [m]
#: The reach the fixed scene of the first three arms was laid out for [m] (panda, UR5).
REFERENCE_REACH = 0.95
#: The part of the arm near the TCP that the plane planners' inflation covers [m].
TOOL_LENGTH = 0.15
#: Added to the tool radius for the plane planners' footprint inflation [m].
TOOL_MARGIN = 0.03
#: A planar arm's floor lies this far below its lowest geometry [m].
FLOOR_GAP = 0.06
#: A spatial arm's floor stays at z = 0 unless its geometry reaches lower than this [m]
#: (panda's base mesh dips 3e-5 m, UR5's 0.003 m below its origin).
FLOOR_TOLERANCE = 0.01
#: The reference scene, for an arm of `REFERENCE_REACH`: table centre and half sizes,
#: camera target and eye offset [m] (spatial), camera target and offset (planar, per
#: metre of reach).
TABLE_CENTER = (0.6, 0.0, 0.05)
TABLE_HALF_SIZE = (0.25, 0.4, 0.05)
CAMERA_LOOK_AT = (0.3, 0.0, 0.3)
CAMERA_OFFSET = (1.3, -1.3, 0.8)
PLANAR_CAMERA_OFFSET = (0.5, -1.0, 1.5)


@dataclass(frozen=True)
class Dimensions:
    """Sizes of one arm [m] (see the module docstring)."""

    reach: float
    tool_radius: float
    base_radius: float
    min_reach: float
    base_origin: tuple[float, float, float]
    lowest_z: float
    highest_z: float
    static_lowest_z: float = 0.0


@functools.lru_cache(maxsize=32)
def dimensions(robot: Robot) -> Dimensions:
    """The measured sizes of `robot` (cached per robot instance)."""
    import mujoco
    import pinocchio as pin

    from rrc.models.kinematics import Kinematics

    kinematics = Kinematics(robot)
    model, data = kinematics.model, kinematics.data
    pin.forwardKinematics(model, data, robot.home)
    origin = data.oMi[1].translation.copy()
    rng = np.random.default_rng(SEED)
    samples = rng.uniform(robot.lower, robot.upper, (SAMPLES, robot.nq))
    tcp = np.array([kinematics.tcp_pose(q)[0] for q in samples])
    reach = float(np.linalg.norm(tcp - origin, axis=1).max())
    reach = max(REACH_ROUNDING, round(reach / REACH_ROUNDING) * REACH_ROUNDING)
    min_reach = float(np.linalg.norm(tcp[:, :2] - origin[:2], axis=1).min())

    mj = robot.mujoco_spec().compile()
    mjdata = mujoco.MjData(mj)
    qpos_index = [mj.jnt_qposadr[mj.joint(name).id] for name in robot.joint_names]
    mjdata.qpos[qpos_index] = robot.home
    mujoco.mj_kinematics(mj, mjdata)
    groups = _link_groups(mj)
    points = {body: _body_points(mj, mjdata, body) for body in range(1, mj.nbody)}
    every = np.vstack([p for p in points.values() if len(p)] or [np.zeros((1, 3))])

    tcp_home = kinematics.tcp_pose(robot.home)[0]
    joints = [mj.joint(name).id for name in robot.joint_names]
    anchors = mjdata.xanchor[joints]
    # The tool axis: from the last joint origin that is not at the TCP, to the TCP.
    away = [a for a in anchors[::-1] if np.linalg.norm(tcp_home - a) > 1e-3]
    if away:
        direction = tcp_home - away[0]
    else:
        direction = kinematics.tcp_pose(robot.home)[1][:, 2]
    direction = direction / np.linalg.norm(direction)
    tool = []
    for k in range(len(joints) - 1, -1, -1):
        tool.extend(body for body, group in groups.items() if group == joints[k])
        if np.linalg.norm(anchors[k] - tcp_home) >= TOOL_LENGTH:
            break
    tool_points = [points[b] for b in tool if len(points[b])]
    tool_radius = 0.0
    if tool_points:
        cloud = np.vstack(tool_points) - tcp_home
        along = cloud @ direction
        tool_radius = float(np.linalg.norm(cloud - np.outer(along, direction), axis=1).max())
    first_body = int(mj.jnt_bodyid[joints[0]])
    ancestors = set()
    body = int(mj.body_parentid[first_body])
    while body > 0:
        ancestors.add(body)
        body = int(mj.body_parentid[body])
    base_points = [points[b] for b in ancestors if groups[b] < 0 and len(points[b])]
    base_radius = 0.0
    if base_points:
        cloud = np.vstack(base_points)
        base_radius = float(np.linalg.norm(cloud[:, :2] - origin[:2], axis=1).max())
    given = robot.dimensions
    return Dimensions(
        reach=given.get("reach", reach), tool_radius=given.get("tool_radius", tool_radius),
        base_radius=given.get("base_radius", base_radius), min_reach=min_reach,
        base_origin=tuple(float(x) for x in origin), lowest_z=float(every[:, 2].min()),
        highest_z=float(every[:, 2].max()),
        static_lowest_z=min((float(points[b][:, 2].min()) for b in points
                             if groups[b] < 0 and len(points[b])), default=0.0))


def scale(robot: Robot) -> float:
    """The arm's reach over `REFERENCE_REACH`: the factor the reference scene is scaled by."""
    return dimensions(robot).reach / REFERENCE_REACH


def table_box(robot: Robot) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Centre and half sizes of the table [m]: the reference table scaled by `scale`.

    Panda and UR5 (reach 0.95): centre (0.6, 0, 0.05), half (0.25, 0.4, 0.05), the
    top at 0.1 m, clear of both arms at home (a 0.2 m top touched the UR5).
    """
    s = scale(robot)
    center = [round(x * s, 4) for x in TABLE_CENTER]
    center[2] = round(center[2] + floor_z(robot), 4)  # standing on the floor
    return tuple(center), tuple(round(x * s, 4) for x in TABLE_HALF_SIZE)


def table_top(robot: Robot) -> float:
    """Height of the table's top [m]."""
    center, half = table_box(robot)
    return center[2] + half[2]


def camera(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """The overview camera's eye and look-at points [m], scaled with the reach."""
    if robot.planar:
        reach = dimensions(robot).reach
        look_at = np.zeros(3)
        return look_at + reach * np.array(PLANAR_CAMERA_OFFSET), look_at
    s = scale(robot)
    look_at = s * np.array(CAMERA_LOOK_AT)
    return look_at + s * np.array(CAMERA_OFFSET), look_at


def floor_z(robot: Robot) -> float:
    """The floor's height [m]: 0, or `FLOOR_GAP` below the robot's static geometry.

    A planar arm's floor lies `FLOOR_GAP` below its lowest geometry at home (planar2:
    -0.1 m as before). A spatial arm's is at z = 0 unless its static geometry (the links
    welded to the world) reaches below `FLOOR_TOLERANCE`: then it stands on that (baxter's
    pedestal, 0.97 m below its origin). Links that dip below z = 0 at home touch the floor
    (`rrc inspect` warns). A robot file's ``dimensions.floor_z`` sets it (an arm hung at
    its shoulder).
    """
    if "floor_z" in robot.dimensions:
        return float(robot.dimensions["floor_z"])
    size = dimensions(robot)
    if robot.planar:
        return -round(max(0.0, -size.lowest_z) + FLOOR_GAP, 2)
    if size.static_lowest_z < -FLOOR_TOLERANCE:
        return -round(-size.static_lowest_z + FLOOR_GAP, 2)
    return 0.0


def plane_clearance(robot: Robot) -> float:
    """The plane planners' footprint inflation [m]: tool radius + `TOOL_MARGIN`, up to 1 cm."""
    return math.ceil((dimensions(robot).tool_radius + TOOL_MARGIN) * 100 - 1e-6) / 100


def plane_reach(robot: Robot) -> tuple[float, float]:
    """Keep-out radii around the base axis in the plane [m]: (inner, outer).

    Inner: the larger of the base's radius and the smallest horizontal reach, plus
    the clearance; outer: the reach less the clearance. Both rounded to
    `REACH_ROUNDING` like the reach (planar2 (0.30, 1.95), panda (0.30, 0.80), UR5
    (0.30, 0.75)): a small change of the model does not move the planners' world.
    """
    size = dimensions(robot)
    clearance = plane_clearance(robot)
    inner = max(size.base_radius, size.min_reach) + clearance
    outer = size.reach - clearance
    return _rounded(inner), _rounded(outer)


def _rounded(length: float) -> float:
    """`length` [m] to the nearest multiple of `REACH_ROUNDING` (at least one of it)."""
    return round(max(1, round(length / REACH_ROUNDING)) * REACH_ROUNDING, 4)


def demo_target(robot: Robot) -> np.ndarray:
    """A reachable, non-trivial TCP target [m]: the TCP at one seeded configuration.

    Among `SAMPLES` // 16 seeded configurations between home and random points of the
    joint ranges (halfway), the TCP positions inside the plane planners' ring
    (`plane_reach`), above the table (spatial: by a tenth of the reach) and in front
    (x > 0); the one whose distance from the home TCP is closest to 0.35 reach. The
    configuration itself reaches it, so it is reachable by construction.
    """
    from rrc.models.kinematics import Kinematics

    kinematics = Kinematics(robot)
    size = dimensions(robot)
    home_tcp = kinematics.tcp_pose(robot.home)[0]
    inner, outer = plane_reach(robot)
    rng = np.random.default_rng(SEED + 1)
    q = robot.home + 0.5 * (rng.uniform(robot.lower, robot.upper, (SAMPLES // 16, robot.nq))
                            - robot.home)
    best, best_score = None, math.inf
    floor = table_top(robot) + 0.1 * size.reach if not robot.planar else -math.inf
    base = np.array(size.base_origin)
    for row in q:
        p = kinematics.tcp_pose(row)[0]
        radius = float(np.linalg.norm(p[:2] - base[:2]))
        if not (inner <= radius <= outer and p[2] >= floor and p[0] > 0.0):
            continue
        score = abs(float(np.linalg.norm(p - home_tcp)) - 0.35 * size.reach)
        if score < best_score:
            best, best_score = p, score
    if best is None:  # no sample fits: the TCP at the first sample
        best = kinematics.tcp_pose(q[0])[0]
    return np.round(best, 4)


def _link_groups(model: object) -> dict[int, int]:
    """Body id -> the id of the nearest joint above it (-1: fixed to the world)."""
    groups = {}
    for body in range(1, model.nbody):
        b = body
        while b > 0 and model.body_jntnum[b] == 0:
            b = int(model.body_parentid[b])
        groups[body] = int(model.body_jntadr[b]) + int(model.body_jntnum[b]) - 1 if b > 0 else -1
    return groups


def _body_points(model: object, data: object, body: int) -> np.ndarray:
    """World points on the surface of `body`'s geoms (mesh vertices; primitives sampled)."""
    import mujoco

    points = []
    for geom in np.flatnonzero(model.geom_bodyid == body):
        position = data.geom_xpos[geom]
        rotation = data.geom_xmat[geom].reshape(3, 3)
        kind = int(model.geom_type[geom])
        size = model.geom_size[geom]
        if kind == int(mujoco.mjtGeom.mjGEOM_MESH):
            mesh = model.geom_dataid[geom]
            first, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
            local = model.mesh_vert[first:first + count].astype(float)
        else:
            local = _primitive_points(kind, size)
            if local is None:
                continue
        points.append(local @ rotation.T + position)
    return np.vstack(points) if points else np.zeros((0, 3))


def _primitive_points(kind: int, size: np.ndarray) -> np.ndarray | None:
    """Points on a primitive's surface in its frame (rims of 16 points, poles, corners)."""
    import mujoco

    geom = mujoco.mjtGeom
    angles = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
    circle = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(16)])
    if kind == int(geom.mjGEOM_BOX):
        return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * size
    if kind == int(geom.mjGEOM_SPHERE):
        return np.vstack([circle, circle[:, [0, 2, 1]], circle[:, [2, 0, 1]]]) * size[0]
    if kind == int(geom.mjGEOM_ELLIPSOID):
        return np.vstack([circle, circle[:, [0, 2, 1]], circle[:, [2, 0, 1]]]) * size[:3]
    if kind in (int(geom.mjGEOM_CAPSULE), int(geom.mjGEOM_CYLINDER)):
        radius, half = size[0], size[1]
        rims = [circle * radius + [0.0, 0.0, z] for z in (-half, half)]
        if kind == int(geom.mjGEOM_CAPSULE):
            rims.append(np.array([[0.0, 0.0, half + radius], [0.0, 0.0, -half - radius]]))
        return np.vstack(rims)
    return None
