"""A MuJoCo world for one robot, driven by joint-velocity commands at the control rate."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.models.robot import Robot
from rrc.scenes.obstacles import SceneObstacle
from rrc.scenes.scene import PREFIX, TARGET, TCP_SITE, compile_scene, control_substeps


class Simulation:
    """A MuJoCo world for one robot, stepped at the control rate.

    The state is kept consistent after `reset` and `step`: positions, contacts
    and Jacobians always belong to the current ``qpos`` (each step ends with
    ``mj_step1``; see `step`).

    Attributes:
        robot: The simulated robot.
        model: The compiled scene.
        data: Its MuJoCo data.
        control_dt: Control period [s], a whole number of timesteps.
        n_substeps: MuJoCo timesteps per control period.
    """

    def __init__(self, robot: Robot, *, control_dt: float = 0.002, table: bool | None = None,
                 obstacles: Sequence[SceneObstacle] | None = None):
        """Compile the scene for `robot` and reset it to ``robot.home``.

        Args:
            robot: The robot to simulate.
            control_dt: Control period [s]; a positive multiple of the model timestep.
            table: Passed to `rrc.scenes.scene.build_scene`.
            obstacles: Passed to `rrc.scenes.scene.build_scene` (None: no obstacles).

        Raises:
            InvalidInput: `control_dt` is not a positive multiple of the timestep.
        """
        self.robot = robot
        self.model = compile_scene(robot, table=table, obstacles=obstacles)
        self.data = mujoco.MjData(self.model)
        self.n_substeps = control_substeps(control_dt)
        self.control_dt = self.n_substeps * self.model.opt.timestep

        model, data = self.model, self.data
        joints = [model.joint(PREFIX + name).id for name in robot.joint_names]
        actuators = [model.actuator(PREFIX + name).id for name in robot.joint_names]
        self._qpos_index = _selector(model.jnt_qposadr[joints])
        self._dof_index = _selector(model.jnt_dofadr[joints])
        self._ctrl_index = _selector(np.array(actuators))
        self._act_index = _selector(model.actuator_actadr[actuators])
        # Views on MjData's fixed buffers: skip the attribute lookup in the hot path.
        self._qpos, self._qvel, self._ctrl = data.qpos, data.qvel, data.ctrl
        self._site_id = model.site(TCP_SITE).id
        self._mocap_id = model.body_mocapid[model.body(TARGET).id]
        self._robot_geom = np.array(
            [model.body(b).name.startswith(PREFIX) for b in model.geom_bodyid]
        )
        self._jacobian = np.zeros((6, model.nv))
        self.reset(robot.home)

    def reset(self, q: ArrayLike) -> None:
        """Place the arm at `q` [rad] at rest: qvel = 0, servo references = q, ctrl = 0.

        Everything else returns to the model defaults too: time 0, the target
        marker back at ``robot.demo_target``.
        """
        q = _vector(q, self.robot.nq, "q")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qpos_index] = q
        self.data.act[self._act_index] = q
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        """Arm joint positions (n,) [rad], in ``robot.joint_names`` order (a copy)."""
        return self._qpos[self._qpos_index].copy()

    @property
    def qvel(self) -> np.ndarray:
        """Measured arm joint velocities (n,) [rad/s], same order (a copy)."""
        return self._qvel[self._dof_index].copy()

    def read_q(self, out: np.ndarray) -> np.ndarray:
        """Write the arm joint positions (n,) [rad] into ``out`` and return it (no allocation)."""
        out[:] = self._qpos[self._qpos_index]
        return out

    def read_qvel(self, out: np.ndarray) -> np.ndarray:
        """Write the measured arm joint velocities (n,) [rad/s] into ``out`` and return it."""
        out[:] = self._qvel[self._dof_index]
        return out

    def set_velocity_command(self, qdot: ArrayLike) -> None:
        """Command joint velocities (n,) [rad/s], held until the next command."""
        self._ctrl[self._ctrl_index] = qdot

    @property
    def velocity_command(self) -> np.ndarray:
        """The joint velocity command (n,) [rad/s] being held (a copy; zero after `reset`)."""
        return self._ctrl[self._ctrl_index].copy()

    def step(self) -> None:
        """Advance `control_dt` seconds (`n_substeps` MuJoCo steps).

        Runs ``mj_step2`` then ``mj_step1`` per timestep: the same work as
        ``mj_step``, ending with the kinematics of the new state.
        """
        model, data = self.model, self.data
        for _ in range(self.n_substeps):
            mujoco.mj_step2(model, data)
            mujoco.mj_step1(model, data)

    def warning_counts(self) -> np.ndarray:
        """How often MuJoCo raised each of its warnings since the last `reset`.

        In ``mjtWarning`` order. On a bad control, position, velocity or acceleration
        MuJoCo zeroes the control or resets the state by itself: a run after which
        these grew is not to be trusted.
        """
        return np.array(self.data.warning.number)  # a copy: the counts go on growing

    def set_target(self, position: ArrayLike, quaternion_wxyz: ArrayLike | None = None) -> None:
        """Move the (visual only) target marker to `position` (3,) [m], optional orientation.

        Args:
            position: World position [m].
            quaternion_wxyz: World orientation as a quaternion (w, x, y, z); normalized here.

        Raises:
            InvalidInput: Wrong shape, non-finite values or a zero quaternion.
        """
        self.data.mocap_pos[self._mocap_id] = _vector(position, 3, "position")
        if quaternion_wxyz is not None:
            quat = _vector(quaternion_wxyz, 4, "quaternion_wxyz")
            norm = np.linalg.norm(quat)
            if norm < 1e-12:
                raise InvalidInput("quaternion_wxyz", "must be a non-zero quaternion")
            self.data.mocap_quat[self._mocap_id] = quat / norm
        mujoco.mj_kinematics(self.model, self.data)

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) [m] and rotation (3, 3) of MuJoCo's ``tcp`` site, world frame."""
        return (
            self.data.site_xpos[self._site_id].copy(),
            self.data.site_xmat[self._site_id].reshape(3, 3).copy(),
        )

    def tcp_jacobian(self) -> np.ndarray:
        """TCP Jacobian (6, n) from ``mj_jacSite``: rows ``[jacp; jacr]``, joint order."""
        jacobian = self._jacobian
        mujoco.mj_jacSite(self.model, self.data, jacobian[:3], jacobian[3:], self._site_id)
        return jacobian[:, self._dof_index].copy()

    def arm_contacts(self) -> list[tuple[str, str]]:
        """Body-name pairs of the current contacts that involve a robot geom."""
        model, data = self.model, self.data
        geoms = data.contact.geom[: data.ncon]
        involved = self._robot_geom[geoms].any(axis=1)
        bodies = model.geom_bodyid[geoms[involved]]
        return [(model.body(b1).name, model.body(b2).name) for b1, b2 in bodies]


def _selector(indices: np.ndarray) -> slice | np.ndarray:
    """A slice when `indices` are consecutive (cheaper to apply), else the index array."""
    indices = np.asarray(indices, dtype=int)
    if len(indices) and np.array_equal(indices, np.arange(indices[0], indices[0] + len(indices))):
        return slice(int(indices[0]), int(indices[0]) + len(indices))
    return indices


def _vector(values: ArrayLike, size: int, name: str) -> np.ndarray:
    """`values` as a finite float array of shape (size,)."""
    array = np.asarray(values, dtype=float)
    if array.shape != (size,):
        raise InvalidInput(name, f"must have shape ({size},), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise NonFiniteInput(name)
    return array
