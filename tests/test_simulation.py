"""Simulation: velocity-command tracking, consistent state after a step, markers and contacts."""

import numpy as np
import pytest

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.models import ROBOT_NAMES, Kinematics, Robot, load_robot
from rrc.scenes import Simulation
from rrc.scenes.arm import SERVO_BANDWIDTH, SERVO_DAMPING_RATIO
from rrc.scenes.scene import PREFIX
from rrc.scenes.simulation import _selector

COMMAND = 0.5  # [rad/s]
DURATION = 0.3  # [s]


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot(request) -> Robot:
    return load_robot(request.param)


@pytest.fixture(scope="module")
def simulation(robot) -> Simulation:
    return Simulation(robot)


def test_control_dt_must_be_a_positive_multiple_of_the_timestep():
    robot = load_robot("planar2")
    for bad in (0.0, -0.002, 0.003, 0.001, float("nan")):
        with pytest.raises(InvalidInput, match="control_dt"):
            Simulation(robot, control_dt=bad)
    simulation = Simulation(robot, control_dt=0.01)
    assert simulation.n_substeps == 5
    simulation.step()
    assert simulation.data.time == pytest.approx(0.01)


def test_reset_places_the_arm_at_rest(robot, simulation):
    q = robot.named_configurations[next(iter(robot.named_configurations))]
    simulation.set_velocity_command(np.ones(robot.nq))
    simulation.step()
    simulation.reset(q)
    np.testing.assert_array_equal(simulation.q, q)
    np.testing.assert_array_equal(simulation.qvel, np.zeros(robot.nq))
    np.testing.assert_array_equal(simulation.data.act, q)
    np.testing.assert_array_equal(simulation.data.ctrl, np.zeros(robot.nq))
    assert simulation.data.time == 0.0
    with pytest.raises(InvalidInput, match="q"):
        simulation.reset(np.zeros(robot.nq + 1))
    with pytest.raises(NonFiniteInput):
        simulation.reset(np.full(robot.nq, np.nan))


def test_q_and_qvel_are_copies(robot, simulation):
    simulation.reset(robot.home)
    simulation.q[0] += 1.0
    simulation.qvel[0] += 1.0
    np.testing.assert_array_equal(simulation.q, robot.home)
    np.testing.assert_array_equal(simulation.qvel, 0.0)


def test_holds_home_for_one_second_without_warnings(robot, simulation):
    simulation.reset(robot.home)
    for _ in range(round(1.0 / simulation.control_dt)):
        simulation.step()
    assert all(w.number == 0 for w in simulation.data.warning)
    assert np.abs(simulation.q - robot.home).max() < 1e-3


def test_tracks_a_constant_joint_velocity_on_every_joint(robot, simulation):
    """0.5 rad/s for 0.3 s: the servo lags the reference by 2 zeta v / w in position."""
    steps = round(DURATION / simulation.control_dt)
    settled = round(0.1 / simulation.control_dt)
    lag = 2.0 * SERVO_DAMPING_RATIO * COMMAND / SERVO_BANDWIDTH  # [rad]
    for joint in range(robot.nq):
        simulation.reset(robot.home)
        command = np.zeros(robot.nq)
        command[joint] = COMMAND
        simulation.set_velocity_command(command)
        velocities = np.empty(steps)
        for k in range(steps):
            simulation.step()
            velocities[k] = simulation.qvel[joint]
        np.testing.assert_allclose(velocities[settled:], COMMAND, rtol=0.05)
        advance = simulation.q[joint] - robot.home[joint]
        assert advance == pytest.approx(COMMAND * DURATION, abs=0.015)
        # The source's joint damping and friction (z1: 1 N m s/rad, 1 N m) lag the servo
        # by (damping v + friction) / kp more.
        model = simulation.model
        dof = model.jnt_dofadr[model.joint(PREFIX + robot.joint_names[joint]).id]
        kp = model.actuator_gainprm[model.actuator(PREFIX + robot.joint_names[joint]).id, 0]
        passive = (model.dof_damping[dof] * COMMAND + model.dof_frictionloss[dof]) / kp
        assert advance == pytest.approx(COMMAND * DURATION - lag - passive, abs=1e-3)
        others = np.delete(simulation.q - robot.home, joint)
        assert np.abs(others).max() < 1e-3
        assert all(w.number == 0 for w in simulation.data.warning)


def test_state_is_consistent_after_a_step(robot, simulation):
    """tcp_pose / tcp_jacobian after step() belong to the new q, not the previous one."""
    kinematics = Kinematics(robot)
    simulation.reset(robot.home)
    simulation.set_velocity_command(np.linspace(-0.5, 0.5, robot.nq))
    for _ in range(25):
        simulation.step()
        position, rotation, jacobian = kinematics.update(simulation.q)
        mj_position, mj_rotation = simulation.tcp_pose()
        np.testing.assert_allclose(mj_position, position, atol=1e-9)
        np.testing.assert_allclose(mj_rotation, rotation, atol=1e-9)
        np.testing.assert_allclose(simulation.tcp_jacobian(), jacobian, atol=1e-9)


def test_set_target_moves_the_marker(robot, simulation):
    simulation.reset(robot.home)
    target = simulation.model.body("target")
    np.testing.assert_allclose(simulation.data.mocap_pos[target.mocapid[0]], robot.demo_target)
    simulation.set_target([0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 2.0])
    np.testing.assert_allclose(simulation.data.mocap_pos[target.mocapid[0]], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(simulation.data.mocap_quat[target.mocapid[0]], [0, 0, 0, 1])
    np.testing.assert_allclose(simulation.data.site("target").xpos, [0.1, 0.2, 0.3])
    with pytest.raises(InvalidInput, match="position"):
        simulation.set_target([0.1, 0.2])
    with pytest.raises(InvalidInput, match="quaternion_wxyz"):
        simulation.set_target([0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 0.0])


def test_no_contacts_at_home_nor_at_the_named_configurations(robot, simulation):
    for name, q in robot.named_configurations.items():
        simulation.reset(q)
        assert simulation.arm_contacts() == [], name


@pytest.mark.parametrize(("name", "joint", "angle"), [("panda", 1, 0.5), ("ur5", 1, -0.97)])
def test_arm_contacts_name_the_table(name, joint, angle):
    robot = load_robot(name)
    simulation = Simulation(robot)
    q = robot.home.copy()
    q[joint] = angle  # leans the arm forward into the table
    simulation.reset(q)
    contacts = simulation.arm_contacts()
    assert contacts and all(pair[0] == "table" for pair in contacts)
    assert all(pair[1].startswith("robot/") for pair in contacts)


def test_selector_is_a_slice_only_for_consecutive_indices():
    assert _selector(np.array([3, 4, 5])) == slice(3, 6)
    np.testing.assert_array_equal(_selector(np.array([0, 2, 3])), [0, 2, 3])
    values = np.arange(10.0)
    assert np.array_equal(values[_selector(np.array([3, 4, 5]))], values[[3, 4, 5]])
