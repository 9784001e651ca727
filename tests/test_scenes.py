"""Every scene compiles, steps without a MuJoCo warning, holds home, and reloads from XML."""

import mujoco
import numpy as np
import pytest

from rrc.common.errors import InvalidInput
from rrc.law.params import ControllerParams
from rrc.models import ROBOT_NAMES, Robot, load_robot
from rrc.scenes import build_scene, compile_scene
from rrc.scenes.arm import ARMATURE, SERVO_BANDWIDTH, SERVO_DAMPING_RATIO
from rrc.scenes.scene import PREFIX, TCP_SITE, TIMESTEP
from rrc.scenes.simulation import Simulation


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot(request) -> Robot:
    return load_robot(request.param)


@pytest.fixture(scope="module")
def model(robot) -> mujoco.MjModel:
    return compile_scene(robot)


def warnings(data: mujoco.MjData) -> dict[str, int]:
    return {
        mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number
    }


def test_steps_one_second_from_home_without_warnings_and_holds(robot, model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_step(model, data, nstep=round(1.0 / model.opt.timestep))
    assert data.time == pytest.approx(1.0)
    assert warnings(data) == {}
    assert np.all(np.isfinite(data.qpos))
    assert np.abs(data.qpos - robot.home).max() < 1e-3
    assert data.ncon == 0


def test_options(model):
    assert model.opt.timestep == TIMESTEP == 0.002
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_names_and_order(robot, model):
    for i, name in enumerate(robot.joint_names):
        assert model.joint(PREFIX + name).id == i
        assert model.actuator(PREFIX + name).id == i
    assert model.nq == model.nv == model.nu == model.na == robot.nq
    assert model.site(TCP_SITE).bodyid == model.body(PREFIX + robot.tcp_frame).id
    assert model.body("target").mocapid == 0
    assert model.site("target").bodyid == model.body("target").id
    assert model.body("target").geomnum == 0  # the marker is a site: it never collides
    assert model.camera("overview").id >= 0
    assert model.light_type[0] == mujoco.mjtLightType.mjLIGHT_DIRECTIONAL


def test_home_keyframe(robot, model):
    key = model.key("home")
    np.testing.assert_array_equal(key.qpos, robot.home)
    np.testing.assert_array_equal(key.act, robot.home)
    np.testing.assert_array_equal(key.ctrl, np.zeros(robot.nq))


def test_robot_bodies_gravity_compensated_and_joints_with_armature(model):
    robot_bodies = [i for i in range(model.nbody) if model.body(i).name.startswith(PREFIX)]
    assert robot_bodies and all(model.body_gravcomp[i] == 1.0 for i in robot_bodies)
    np.testing.assert_array_equal(model.dof_armature, ARMATURE)


def _arm_inertia(model: mujoco.MjModel, data: mujoco.MjData, robot: Robot, q: np.ndarray
                 ) -> np.ndarray:
    """The diagonal of the joint-space inertia at ``q``, in the robot's joint order."""
    joints = [model.joint(PREFIX + name).id for name in robot.joint_names]
    data.qpos[model.jnt_qposadr[joints]] = q
    mujoco.mj_forward(model, data)
    inertia = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, inertia)
    return np.diag(inertia)[model.jnt_dofadr[joints]]


def test_servos_are_integrated_velocity_actuators_never_underdamped(robot, model):
    """kv / kp = 2 zeta / w; damping ratio >= 1 at home and at fresh seeded configurations.

    (The gains come from the largest inertia over 256 other seeded configurations: a
    fresh one may be a little heavier, hence 0.97.)
    """
    data = mujoco.MjData(model)
    kp = model.actuator_gainprm[:, 0]
    kv = -model.actuator_biasprm[:, 2]
    np.testing.assert_allclose(kv / kp, 2.0 * SERVO_DAMPING_RATIO / SERVO_BANDWIDTH, rtol=1e-9)
    # The law's default tracking_lag is this lag: it brakes from where these servos head.
    np.testing.assert_allclose(kv / kp, ControllerParams().tracking_lag, rtol=1e-9)
    at_home = _arm_inertia(model, data, robot, robot.home)
    assert np.all(kp >= at_home * SERVO_BANDWIDTH**2 * (1.0 - 1e-9))  # home is in the search
    rng = np.random.default_rng(12345)
    for _ in range(64):
        inertia = _arm_inertia(model, data, robot, rng.uniform(robot.lower, robot.upper))
        assert np.all(kv / (2.0 * np.sqrt(kp * inertia)) >= 0.97)
    np.testing.assert_array_equal(model.actuator_biasprm[:, 1], -kp)
    assert np.all(model.actuator_dyntype == mujoco.mjtDyn.mjDYN_INTEGRATOR)
    assert np.all(model.actuator_actlimited)
    np.testing.assert_array_equal(
        model.actuator_actrange, np.column_stack([robot.lower, robot.upper])
    )
    np.testing.assert_array_equal(model.actuator_actrange, model.jnt_range)


def test_the_base_joint_does_not_overshoot_a_speed_step_where_it_is_heaviest():
    """Panda's joint 1 stretched out is ~6 x heavier than at home; tuned at home alone
    (damping ratio ~0.4 there) its measured speed overshot a 0.5 rad/s step by 24 %."""
    robot = load_robot("panda")
    simulation = Simulation(robot)
    model, scratch = simulation.model, mujoco.MjData(simulation.model)
    rng = np.random.default_rng(7)
    candidates = rng.uniform(robot.lower, robot.upper, (200, robot.nq))
    q = max(candidates, key=lambda c: _arm_inertia(model, scratch, robot, c)[0])
    assert _arm_inertia(model, scratch, robot, q)[0] > \
        4.0 * _arm_inertia(model, scratch, robot, robot.home)[0]
    simulation.reset(q)
    command = np.zeros(robot.nq)
    command[0] = 0.5
    simulation.set_velocity_command(command)
    peak = 0.0
    for _ in range(round(0.3 / simulation.control_dt)):
        simulation.step()
        peak = max(peak, simulation.qvel[0])
    assert 0.49 < peak <= 0.5 * 1.01  # the coupling to the other joints: 0.7 %


def test_table_where_it_fits(robot, model):
    has_table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table") >= 0
    assert has_table == (not robot.planar)
    if robot.planar:
        with pytest.raises(InvalidInput, match="table"):
            build_scene(robot, table=True)
        assert model.geom("floor").pos[2] < -0.05  # below the links in z = 0
    else:
        bare = compile_scene(robot, table=False)
        assert mujoco.mj_name2id(bare, mujoco.mjtObj.mjOBJ_GEOM, "table") == -1


def test_panda_meshes_load_and_fingers_are_welded():
    model = compile_scene(load_robot("panda"))
    assert model.nmesh == 9 and model.neq == 0
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, PREFIX + "panda_finger_joint1") == -1
    finger = model.body(PREFIX + "panda_leftfinger")
    assert finger.jntnum == 0 and finger.mass > 0


def test_xml_reloads(robot):
    spec = build_scene(robot)
    reloaded = mujoco.MjModel.from_xml_string(spec.to_xml())
    original = spec.compile()
    assert (reloaded.nq, reloaded.nu, reloaded.nbody, reloaded.ngeom, reloaded.nkey) == (
        original.nq,
        original.nu,
        original.nbody,
        original.ngeom,
        original.nkey,
    )
    # to_xml writes 6 significant digits: the reload is close, not bit-exact.
    np.testing.assert_allclose(reloaded.actuator_gainprm, original.actuator_gainprm, rtol=1e-5)
    np.testing.assert_allclose(reloaded.jnt_range, original.jnt_range, rtol=1e-5)
    np.testing.assert_allclose(reloaded.key_qpos, original.key_qpos, rtol=1e-5)


def test_build_scene_is_fresh(robot):
    first = build_scene(robot)
    first.delete(first.key("home"))
    assert build_scene(robot).key("home") is not None


SRDFS = {"panda": "panda_description/srdf/panda.srdf", "ur5": "ur_description/srdf/ur5.srdf"}


@pytest.mark.parametrize("name", sorted(SRDFS))
def test_scene_excludes_exactly_the_srdf_collision_matrix(name):
    robot = load_robot(name)
    model = compile_scene(robot)
    pairs = {frozenset((PREFIX + a, PREFIX + b)) for a, b in robot.disabled_collisions}
    assert len(pairs) == len(robot.disabled_collisions) > 0
    excluded = {frozenset((model.body(s >> 16).name, model.body(s & 0xFFFF).name))
                for s in model.exclude_signature}
    assert excluded == pairs


def test_panda_never_pairs_never_touch_so_excluding_them_changes_no_contact():
    # The SRDF's "Never" pairs, checked on MuJoCo's own collision geometry at seeded random
    # configurations with every exclusion removed: none of them ever touches.
    import xml.etree.ElementTree as ElementTree

    from rrc.models import example_robot_data

    robot = load_robot("panda")
    root = ElementTree.parse(example_robot_data.robot_file(SRDFS["panda"])).getroot()
    never = {frozenset((PREFIX + e.get("link1"), PREFIX + e.get("link2")))
             for e in root.iter("disable_collisions") if e.get("reason") == "Never"}
    assert len(never) >= 20
    spec = build_scene(robot)
    for exclude in list(spec.excludes):
        spec.delete(exclude)
    model = spec.compile()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    touched = set()
    for _ in range(400):
        data.qpos[:robot.nq] = rng.uniform(robot.lower, robot.upper)
        mujoco.mj_forward(model, data)
        for contact in data.contact[:data.ncon]:
            touched.add(frozenset((model.body(model.geom_bodyid[contact.geom1]).name,
                                   model.body(model.geom_bodyid[contact.geom2]).name)))
    assert len(touched) > 5  # the check can see contacts at all
    assert not touched & never
