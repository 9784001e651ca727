"""The arm's simulated geometry, link by link, for drawing it in 3D at recorded configurations.

What the recording's 3D view draws as the robot is exactly what MuJoCo
simulates and collides: every geom of the robot's own model
(``Robot.mujoco_spec``: the source's collision geometry). Geoms are grouped by
rigid link: a body joined to its parent without a joint (a flange, the hand, the
locked fingers) belongs to the link of its nearest ancestor that has a joint, or
to the base. Each link's geoms are expressed in that ancestor body's frame, so
one rigid transform per link and frame moves them (``link_poses``); the base's
never moves. Meshes are merged per link into one triangle mesh with per-vertex
normals; boxes, capsules, cylinders, spheres and ellipsoids stay primitives
(rerun draws them shaded).

Lengths in [m]; quaternions ``xyzw`` (rerun's order; MuJoCo's is ``wxyz``).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import mujoco
import numpy as np

from rrc.common.errors import ModelError
from rrc.models.robot import Robot

#: MuJoCo's default geom colour: a geom left at it is drawn in ``DEFAULT_RGBA`` instead.
MUJOCO_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)
#: Colour [0-255] of a geom without a colour of its own (a light grey arm).
DEFAULT_RGBA = (205, 208, 212, 255)


class Primitives(NamedTuple):
    """``k`` shapes of one kind on one link, link frame.

    Attributes:
        centers: (k, 3) shape centres [m].
        quaternions: (k, 4) shape orientations, ``xyzw``.
        sizes: (k, 3) MuJoCo's ``geom_size``: a box's half sizes; a capsule's or a
            cylinder's radius and half length; a sphere's radius; an ellipsoid's
            semi-axes [m].
        colors: (k, 4) RGBA [0-255].
    """

    centers: np.ndarray
    quaternions: np.ndarray
    sizes: np.ndarray
    colors: np.ndarray


class TriangleMesh(NamedTuple):
    """One link's meshes merged, link frame.

    Attributes:
        vertices: (V, 3) [m].
        triangles: (T, 3) vertex indices.
        normals: (V, 3) unit vertex normals (area-weighted mean of the faces').
        colors: (V, 4) RGBA [0-255] per vertex (each mesh keeps its geom's colour).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    colors: np.ndarray


class LinkGeometry(NamedTuple):
    """Every geom of one rigid link, in the frame of the link's first body.

    Attributes:
        body: That body's name (a URDF link's).
        mesh: Its meshes merged, or None.
        primitives: Kind (``"box"``, ``"capsule"``, ``"cylinder"``, ``"ellipsoid"``;
            spheres are ellipsoids) -> its shapes; only the kinds present.
        fixed: True when no joint moves the link (the base): its pose is the same at
            every configuration.
        bodies: Every body whose geoms it holds (``body`` first).
    """

    body: str
    mesh: TriangleMesh | None
    primitives: dict[str, Primitives]
    fixed: bool
    bodies: tuple[str, ...]


class ArmGeometry(NamedTuple):
    """A robot's geometry and the model that places it.

    Attributes:
        links: The links that carry geoms, in body order.
        model: The robot's own MuJoCo model (``Robot.mujoco_spec``), for ``link_poses``.
        body_ids: (L,) each link's (first) body id in ``model``.
        data: ``link_poses``'s scratch data on ``model`` (making one costs ~0.3 ms).
    """

    links: tuple[LinkGeometry, ...]
    model: mujoco.MjModel
    body_ids: np.ndarray
    data: mujoco.MjData


_PRIMITIVE_KINDS = {mujoco.mjtGeom.mjGEOM_BOX: "box", mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
                    mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder",
                    mujoco.mjtGeom.mjGEOM_SPHERE: "ellipsoid",
                    mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid"}


@functools.lru_cache(maxsize=8)
def arm_geometry(robot: Robot) -> ArmGeometry:
    """The geometry of ``robot`` (built once per robot and process: ~15 ms for the Panda).

    Raises:
        ModelError: A robot geom is of a type that cannot be drawn (plane, height field,
            signed distance field).
    """
    model = robot.mujoco_spec().compile()
    data = mujoco.MjData(model)  # then link_poses's scratch
    mujoco.mj_kinematics(model, data)  # at qpos0: only poses within rigid links are read
    groups: dict[int, list[int]] = {}
    for body in range(1, model.nbody):
        if np.any(model.geom_bodyid == body):
            groups.setdefault(_link_root(model, body), []).append(body)
    links = []
    for root, bodies in sorted(groups.items()):
        root_rotation = data.xmat[root].reshape(3, 3)
        meshes, shapes = [], {}
        for body in bodies:
            for geom in np.flatnonzero(model.geom_bodyid == body):
                # The geom's pose in the root's frame (constant: no joint in between).
                rotation = root_rotation.T @ data.geom_xmat[geom].reshape(3, 3)
                position = root_rotation.T @ (data.geom_xpos[geom] - data.xpos[root])
                kind = int(model.geom_type[geom])
                rgba = _rgba(model.geom_rgba[geom])
                if kind == mujoco.mjtGeom.mjGEOM_MESH:
                    meshes.append(_mesh(model, int(model.geom_dataid[geom]), rotation, position,
                                        rgba))
                elif kind in _PRIMITIVE_KINDS:
                    size = np.array(model.geom_size[geom], dtype=float)
                    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
                        size[1:] = size[0]
                    shapes.setdefault(_PRIMITIVE_KINDS[kind], []).append(
                        (position, _quaternion_xyzw(rotation), size, rgba))
                else:
                    raise ModelError(f"{robot.name}: geom {model.geom(geom).name or geom} of "
                                     f"body {model.body(body).name!r} has type "
                                     f"{mujoco.mjtGeom(kind).name}, which cannot be drawn")
        primitives = {kind: Primitives(*(np.array(column) for column in zip(*rows, strict=True)))
                      for kind, rows in shapes.items()}
        fixed = model.body_jntnum[root] == 0  # a root without a joint hangs from the world
        links.append(LinkGeometry(model.body(root).name, _merge(meshes), primitives, bool(fixed),
                                  tuple(model.body(body).name for body in bodies)))
    return ArmGeometry(tuple(links), model, np.array(sorted(groups)), data)


def _link_root(model: mujoco.MjModel, body: int) -> int:
    """The first body of ``body``'s rigid link: up the tree while joined without a joint."""
    while model.body_jntnum[body] == 0 and model.body_parentid[body] != 0:
        body = int(model.body_parentid[body])
    return body


def link_poses(geometry: ArmGeometry, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the links of ``geometry`` at each row of ``q``.

    MuJoCo's forward kinematics (``mj_kinematics``) of the robot's own model, the
    base at the world origin, as in every scene.

    Args:
        geometry: From ``arm_geometry``.
        q: (F, n) joint positions [rad], ``robot.joint_names`` order.

    Returns:
        (F, L, 3) link origins [m] and (F, L, 4) link orientations ``xyzw``.
    """
    model, data = geometry.model, geometry.data
    count = q.shape[0]
    positions = np.empty((count, model.nbody, 3))
    quaternions = np.empty((count, model.nbody, 4))
    qpos, xpos, xquat = data.qpos, data.xpos, data.xquat
    for frame in range(count):
        qpos[:] = q[frame]
        mujoco.mj_kinematics(model, data)
        positions[frame] = xpos
        quaternions[frame] = xquat
    ids = geometry.body_ids
    return positions[:, ids], _xyzw(quaternions[:, ids])


def _mesh(model: mujoco.MjModel, mesh: int, rotation: np.ndarray, position: np.ndarray,
          rgba: np.ndarray) -> TriangleMesh:
    """Mesh ``mesh`` placed by its geom's pose in the body frame."""
    first, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    face, faces = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
    vertices = model.mesh_vert[first:first + count].astype(float) @ rotation.T + position
    triangles = model.mesh_face[face:face + faces].astype(np.int64)
    return TriangleMesh(vertices, triangles, _vertex_normals(vertices, triangles),
                        np.tile(rgba, (count, 1)))


def _vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals; a vertex on no face of any area gets +z."""
    corners = vertices[triangles]
    face_normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(normals, triangles[:, corner], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.where(length > 0.0, normals / np.where(length > 0.0, length, 1.0), [0.0, 0.0, 1.0])


def _merge(meshes: list[TriangleMesh]) -> TriangleMesh | None:
    """One mesh of several (triangle indices shifted), None for none."""
    if not meshes:
        return None
    offsets = np.cumsum([0] + [mesh.vertices.shape[0] for mesh in meshes[:-1]])
    return TriangleMesh(np.concatenate([mesh.vertices for mesh in meshes]),
                        np.concatenate([mesh.triangles + offset
                                        for mesh, offset in zip(meshes, offsets, strict=True)]),
                        np.concatenate([mesh.normals for mesh in meshes]),
                        np.concatenate([mesh.colors for mesh in meshes]))


def _rgba(rgba: np.ndarray) -> np.ndarray:
    """A geom's colour in [0-255]; MuJoCo's default grey becomes ``DEFAULT_RGBA``."""
    if np.allclose(rgba, MUJOCO_DEFAULT_RGBA):
        return np.array(DEFAULT_RGBA, dtype=np.uint8)
    return np.round(np.clip(rgba, 0.0, 1.0) * 255.0).astype(np.uint8)


def rotation_matrices(xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions ``xyzw`` (..., 4)."""
    x, y, z, w = np.moveaxis(np.asarray(xyzw, dtype=float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """The unit quaternion ``xyzw`` of a rotation matrix."""
    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, np.ascontiguousarray(rotation, dtype=float).reshape(9))
    return _xyzw(wxyz)


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo's ``wxyz`` quaternions (..., 4) in rerun's ``xyzw`` order."""
    return np.roll(np.asarray(wxyz, dtype=float), -1, axis=-1)
