"""The simulated world: floor, light, camera, optional table and obstacles, target marker, arm.

The arm is attached at the world origin with the prefix ``robot/``: its joints
and actuators are ``robot/<joint>``. Its TCP site is ``tcp``, unprefixed: every name
of the robot's own starts with ``robot/``, so no site of the source (an MJCF's own
``tcp`` site included) can take it. The table is a
static body ``table`` (so contacts name it); the mocap body and site ``target``
are a visual marker only (a site never collides).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from rrc.common.errors import InvalidInput
from rrc.models import dimensions
from rrc.models.build import tcp_placement
from rrc.models.robot import Robot
from rrc.scenes.arm import arm_spec
from rrc.scenes.obstacles import SceneObstacle, add_obstacles

PREFIX = "robot/"
#: The site on the arm's TCP frame that the simulation reads (no robot name can be it).
TCP_SITE = "tcp"
TARGET = "target"
TABLE = "table"
CAMERA = "overview"
TIMESTEP = 0.002  # [s]


def control_substeps(control_dt: float, field: str = "control_dt") -> int:
    """MuJoCo timesteps in one control period of ``control_dt`` [s] (a whole number of them).

    Raises:
        InvalidInput: ``control_dt`` is not a positive multiple of ``TIMESTEP`` (field ``field``).
    """
    ratio = float(control_dt) / TIMESTEP
    if not (np.isfinite(ratio) and round(ratio) >= 1 and abs(ratio - round(ratio)) < 1e-9):
        raise InvalidInput(field, f"must be a positive multiple of the simulation's timestep "
                                  f"{TIMESTEP} s (got {control_dt})")
    return round(ratio)

# Sizes come from the arm's own model (`rrc.models.dimensions`): the table and the camera
# are the panda/UR5 layout (table centre (0.6, 0, 0.05), half sizes (0.25, 0.4, 0.05),
# top at 0.1 m) scaled by reach / 0.95 m; a planar arm's floor sits 0.06 m below its
# lowest geometry (planar2: z = -0.1 m).


def build_scene(robot: Robot, *, table: bool | None = None,
                obstacles: Sequence[SceneObstacle] | None = None) -> mujoco.MjSpec:
    """The world for `robot` as a fresh MjSpec, with a ``home`` keyframe.

    Args:
        robot: The arm to place at the world origin.
        table: Add a table in front of the arm; None means yes for spatial arms
            and no for planar ones.
        obstacles: Obstacles to add on a static body ``obstacles``
            (`rrc.scenes.obstacles.add_obstacles`); None or empty adds nothing.

    Raises:
        InvalidInput: A table was asked for a planar arm (it lies in z = 0).
    """
    if table is None:
        table = not robot.planar
    if table and robot.planar:
        raise InvalidInput("table", f"{robot.name} lies in the plane z = 0 and takes no table")

    scene = mujoco.MjSpec()
    scene.modelname = f"{robot.name}_scene"
    scene.compiler.degree = False
    scene.option.timestep = TIMESTEP
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    world = scene.worldbody
    floor_z = dimensions.floor_z(robot)
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.05],
        pos=[0.0, 0.0, floor_z],
        rgba=[0.85, 0.85, 0.85, 1.0],
    )
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.0, 0.0, 3.0],
        dir=[0.3, 0.2, -1.0],
    )
    _add_camera(world, robot)
    if table:
        center, half_size = dimensions.table_box(robot)
        world.add_body(name=TABLE, pos=list(center)).add_geom(
            name=TABLE,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(half_size),
            rgba=[0.55, 0.4, 0.25, 1.0],
        )
    _add_target(world, robot.demo_target)
    if obstacles:
        add_obstacles(scene, obstacles)

    scene.attach(arm_spec(robot), prefix=PREFIX, frame=world.add_frame())
    _add_tcp_site(scene, robot)
    scene.add_key(name="home", qpos=robot.home, act=robot.home, ctrl=np.zeros(robot.nq))
    return scene


def compile_scene(robot: Robot, *, table: bool | None = None,
                  obstacles: Sequence[SceneObstacle] | None = None) -> mujoco.MjModel:
    """The compiled `build_scene` world (same arguments)."""
    return build_scene(robot, table=table, obstacles=obstacles).compile()


def _add_tcp_site(scene: mujoco.MjSpec, robot: Robot) -> None:
    """The site `TCP_SITE` on the attached arm's TCP frame (a body, or an MJCF site)."""
    body, pos, quat = tcp_placement(scene, PREFIX + robot.tcp_frame)
    body.add_site(name=TCP_SITE, pos=pos, quat=quat, size=[0.01, 0.01, 0.01],
                  rgba=[1.0, 0.5, 0.0, 0.6], group=1)


def _add_target(world: mujoco.MjsBody, position: np.ndarray) -> None:
    """A mocap body ``target`` with a non-colliding sphere site, at `position` [m]."""
    body = world.add_body(name=TARGET, mocap=True, pos=list(position))
    body.add_site(
        name=TARGET,
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[0.02, 0.02, 0.02],
        rgba=[0.1, 0.8, 0.1, 0.5],
    )


def _add_camera(world: mujoco.MjsBody, robot: Robot) -> None:
    """A fixed camera ``overview`` looking at the arm's workspace from the front right.

    Placed by `rrc.models.dimensions.camera` (scaled with the arm's reach).
    """
    eye, look_at = dimensions.camera(robot)
    forward = (look_at - eye) / np.linalg.norm(look_at - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.column_stack([right, up, -forward]).ravel())
    world.add_camera(name=CAMERA, pos=list(eye), quat=list(quat), fovy=45.0)
