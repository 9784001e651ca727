"""The arm geometry drawn in 3D is where the simulated scene has its geoms, link by link."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rrc.common.errors import ModelError
from rrc.models import ROBOT_NAMES, load_robot
from rrc.recording.arm_geometry import (
    DEFAULT_RGBA,
    _vertex_normals,
    arm_geometry,
    link_poses,
    rotation_matrices,
)
from rrc.scenes.scene import PREFIX
from rrc.scenes.simulation import Simulation

KINDS = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
         int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
         int(mujoco.mjtGeom.mjGEOM_SPHERE): "ellipsoid",
         int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_geometry_moved_by_link_poses_is_the_scenes_geometry(name):
    """At seeded random q, every robot geom of the simulated scene (mesh vertices, primitive
    centres, axes and sizes) equals the link-frame geometry moved by ``link_poses``."""
    robot = load_robot(name)
    geometry = arm_geometry(robot)
    simulation = Simulation(robot)
    model, data = simulation.model, simulation.data
    q = np.random.default_rng(7).uniform(robot.lower, robot.upper, (6, robot.nq))
    positions, quaternions = link_poses(geometry, q)
    rotations = rotation_matrices(quaternions)
    scene_geoms = [g for g in range(model.ngeom)
                   if model.body(model.geom_bodyid[g]).name.startswith(PREFIX)]
    bodies = {model.body(model.geom_bodyid[g]).name.removeprefix(PREFIX) for g in scene_geoms}
    assert {body for link in geometry.links for body in link.bodies} == bodies
    for frame in range(q.shape[0]):
        simulation.reset(q[frame])
        mujoco.mj_kinematics(model, data)
        for i, link in enumerate(geometry.links):
            geoms = [g for body in link.bodies for g in scene_geoms
                     if model.geom_bodyid[g] == model.body(PREFIX + body).id]
            rotation, origin = rotations[frame, i], positions[frame, i]
            vertices = []
            counters = dict.fromkeys(link.primitives, 0)
            for g in geoms:
                xmat = data.geom_xmat[g].reshape(3, 3)
                if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                    mesh = model.geom_dataid[g]
                    first, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
                    vertices.append(model.mesh_vert[first:first + count] @ xmat.T
                                    + data.geom_xpos[g])
                    continue
                kind = KINDS[int(model.geom_type[g])]
                shapes, k = link.primitives[kind], counters[kind]
                counters[kind] += 1
                np.testing.assert_allclose(origin + rotation @ shapes.centers[k],
                                           data.geom_xpos[g], atol=1e-9)
                np.testing.assert_allclose(rotation @ rotation_matrices(shapes.quaternions[k]),
                                           xmat, atol=1e-9)
                sphere = model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
                np.testing.assert_allclose(shapes.sizes[k], np.full(3, model.geom_size[g][0])
                                           if sphere else model.geom_size[g])
            assert counters == {kind: shapes.centers.shape[0]
                                for kind, shapes in link.primitives.items()}
            assert (link.mesh is None) == (not vertices)
            if vertices:
                np.testing.assert_allclose(link.mesh.vertices @ rotation.T + origin,
                                           np.concatenate(vertices), atol=1e-6)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_links_are_the_rigid_groups_and_only_the_base_is_fixed(name):
    robot = load_robot(name)
    geometry = arm_geometry(robot)
    model = geometry.model
    q = np.random.default_rng(3).uniform(robot.lower, robot.upper, (4, robot.nq))
    positions, quaternions = link_poses(geometry, q)
    for i, link in enumerate(geometry.links):
        first = model.body(link.body).id
        assert model.body_jntnum[first] == (0 if link.fixed else 1)
        for body in link.bodies[1:]:  # joined to the first body without a joint
            assert model.body_jntnum[model.body(body).id] == 0
        moved = np.ptp(positions[:, i], axis=0).max() + np.ptp(quaternions[:, i], axis=0).max()
        assert (moved == 0.0) == link.fixed, link.body
    assert sum(link.fixed for link in geometry.links) == (0 if robot.planar else 1)


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_meshes_are_well_formed(name):
    for link in arm_geometry(load_robot(name)).links:
        if link.mesh is None:
            continue
        mesh = link.mesh
        assert mesh.triangles.min() >= 0 and mesh.triangles.max() < mesh.vertices.shape[0]
        np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
        assert mesh.colors.shape == (mesh.vertices.shape[0], 4)
        # Wound outward: the signed volume (divergence theorem) is positive.
        corners = mesh.vertices[mesh.triangles]
        volume = np.einsum("ti,ti->t", corners[:, 0],
                           np.cross(corners[:, 1], corners[:, 2])).sum() / 6.0
        assert volume > 0.0, link.body


def test_vertex_normals_of_a_tetrahedron_point_outward():
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    triangles = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # wound outward
    normals = _vertex_normals(vertices, triangles)
    np.testing.assert_allclose(normals[0], -np.ones(3) / np.sqrt(3.0))
    assert np.all(np.einsum("ij,ij->i", normals, vertices - vertices.mean(0)) > 0.0)
    # A vertex on no face gets +z, not NaN.
    normals = _vertex_normals(np.vstack([vertices, [5.0, 5.0, 5.0]]), triangles)
    np.testing.assert_array_equal(normals[4], [0.0, 0.0, 1.0])


def test_colours_default_to_light_grey_and_keep_the_sources():
    panda = arm_geometry(load_robot("panda"))
    assert np.all(panda.links[1].mesh.colors == DEFAULT_RGBA)
    planar2 = arm_geometry(load_robot("planar2"))  # its MJCF colours its capsules
    colors = {tuple(link.primitives["capsule"].colors[0]) for link in planar2.links}
    assert len(colors) == 2 and tuple(DEFAULT_RGBA) not in colors


def test_a_geom_that_cannot_be_drawn_is_a_model_error(monkeypatch):
    robot = load_robot("planar2")
    spec = robot.mujoco_spec()
    spec.worldbody.add_body(name="stand").add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE,
                                                   size=[1, 1, 0.1])

    class PlaneArm:
        name = "plane-arm"

        def mujoco_spec(self):
            return spec

    with pytest.raises(ModelError, match="'stand'.*mjGEOM_PLANE, which cannot be drawn"):
        arm_geometry(PlaneArm())
