"""Robot descriptions: registry, limits, and Pinocchio against MuJoCo kinematics."""

from importlib import metadata
from pathlib import Path

import mujoco
import numpy as np
import pytest

from rrc.common.errors import InvalidInput, ModelError, UnknownName
from rrc.models import ROBOT_NAMES, Kinematics, Robot, example_robot_data, load_robot
from rrc.models.dimensions import dimensions, table_top
from rrc.scenes import Simulation

N_RANDOM = 50


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot(request) -> Robot:
    return load_robot(request.param)


@pytest.fixture(scope="module")
def kinematics(robot) -> Kinematics:
    return Kinematics(robot)


def task_jacobian(robot: Robot, jacobian: np.ndarray) -> np.ndarray:
    """The rows the task uses: x, y for a planar arm, all six otherwise."""
    return jacobian[:2] if robot.planar else jacobian


def sigma_min(robot: Robot, kinematics: Kinematics, q) -> float:
    return np.linalg.svd(task_jacobian(robot, kinematics.tcp_jacobian(q)), compute_uv=False)[-1]


def random_configurations(robot: Robot, count: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(robot.lower, robot.upper, (count, robot.nq))


# --- registry -------------------------------------------------------------------------


def test_unknown_robot_lists_the_names():
    with pytest.raises(UnknownName) as caught:
        load_robot("kuka")
    assert caught.value.allowed[:len(ROBOT_NAMES)] == ROBOT_NAMES
    for name in (*ROBOT_NAMES, ".toml robot file", ".urdf/.xml file with its TCP"):
        assert name in str(caught.value)
    assert str(caught.value).startswith("robot:")


def test_get_robot_is_cached_and_read_only(robot):
    assert load_robot(robot.name) is robot
    with pytest.raises(ValueError):
        robot.home[0] = 1.0
    with pytest.raises(TypeError):
        robot.named_configurations["new"] = robot.home  # type: ignore[index]


def test_the_usual_folder_and_the_distribution_file_list_agree(monkeypatch, tmp_path):
    example_robot_data.share_dir.cache_clear()
    usual = example_robot_data.share_dir()
    monkeypatch.setattr(example_robot_data.sysconfig, "get_paths",
                        lambda: {"purelib": str(tmp_path)})  # not there: the file list
    example_robot_data.share_dir.cache_clear()
    try:
        assert example_robot_data.share_dir() == usual
    finally:
        monkeypatch.undo()
        example_robot_data.share_dir.cache_clear()


def test_missing_example_robot_data_is_a_model_error(monkeypatch, tmp_path):
    def not_installed(name):
        raise metadata.PackageNotFoundError(name)

    example_robot_data.share_dir.cache_clear()
    monkeypatch.setattr(example_robot_data.sysconfig, "get_paths",
                        lambda: {"purelib": str(tmp_path)})
    monkeypatch.setattr(example_robot_data.metadata, "distribution", not_installed)
    try:
        with pytest.raises(ModelError, match="pip install example-robot-data"):
            example_robot_data.share_dir()
    finally:
        monkeypatch.undo()
        example_robot_data.share_dir.cache_clear()
    assert (example_robot_data.share_dir() / "example-robot-data" / "robots").is_dir()


def test_missing_robot_file_is_a_model_error():
    with pytest.raises(ModelError, match="not found"):
        example_robot_data.robot_file("no_such_description/robot.urdf")


def test_robot_validates_its_fields():
    planar = load_robot("planar2")
    fields = {name: getattr(planar, name) for name in planar.__dataclass_fields__}
    with pytest.raises(InvalidInput, match="velocity_caps"):
        Robot(**{**fields, "velocity_caps": np.array([2.0, 0.0])})
    with pytest.raises(InvalidInput, match="home"):
        Robot(**{**fields, "home": np.zeros(3)})
    with pytest.raises(InvalidInput, match="stretched"):
        Robot(**{**fields, "named_configurations": {"stretched": np.array([0.0, 3.0])}})


# --- caps and configurations ------------------------------------------------------------


def test_published_caps():
    panda, ur5, planar = load_robot("panda"), load_robot("ur5"), load_robot("planar2")
    np.testing.assert_array_equal(panda.velocity_caps, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_array_equal(panda.acceleration_caps, [15, 7.5, 10, 12.5, 15, 20, 20])
    np.testing.assert_array_equal(ur5.velocity_caps, [np.pi] * 6)
    np.testing.assert_array_equal(planar.velocity_caps, [2.0, 2.0])
    np.testing.assert_array_equal(planar.acceleration_caps, [10.0, 10.0])


def test_caps_positive_and_within_the_source_velocity_limits(robot):
    assert np.all(robot.velocity_caps > 0) and np.all(robot.acceleration_caps > 0)
    model = robot.pinocchio_model()
    assert np.all(robot.velocity_caps <= model.velocityLimit)  # inf when the source gives none


def test_configurations_within_limits(robot):
    assert robot.planar == (robot.name == "planar2")
    assert "home" in robot.named_configurations
    np.testing.assert_array_equal(robot.named_configurations["home"], robot.home)
    assert len(robot.named_configurations) >= 2
    for q in robot.named_configurations.values():
        assert np.all((robot.lower <= q) & (q <= robot.upper))


def test_named_singular_configurations_are_singular(robot, kinematics):
    for name, q in robot.named_configurations.items():
        if name != "home":
            assert sigma_min(robot, kinematics, q) < 1e-9, name


def test_the_named_singularities_are_of_the_full_pose_task_as_the_docs_say(robot, kinematics):
    """docs/reach.md: the named configurations are singular for the full pose; the position
    task (x, y, z) keeps its rank there on panda, ur5 and ur10 (the wrist offsets); on z1 and
    so100 it is close to singular too (sigma_min 0.002-0.03)."""
    text = " ".join((Path(__file__).resolve().parents[1] / "docs" / "reach.md").read_text()
                    .split())
    assert "exact singularities of the full-pose Jacobian" in text
    assert "on z1 and so100 the position task is close to singular there too" in text
    if robot.planar:
        return
    for name, q in robot.named_configurations.items():
        position = np.linalg.svd(kinematics.tcp_jacobian(q)[:3], compute_uv=False)[-1]
        if robot.name in ("z1", "so100") and name != "home":
            assert position < 0.05, (name, position)
        else:
            assert position > 0.05, (name, position)


def test_home_is_not_singular(robot, kinematics):
    assert sigma_min(robot, kinematics, robot.home) > 0.05


def test_planar2_stretched():
    robot = load_robot("planar2")
    position, _ = Kinematics(robot).tcp_pose([0.0, 0.0])
    np.testing.assert_allclose(position, [2.0, 0.0, 0.0], atol=1e-12)
    jacobian = Kinematics(robot).tcp_jacobian([0.0, 0.0])
    np.testing.assert_allclose(jacobian[:2], [[0.0, 0.0], [2.0, 1.0]], atol=1e-12)
    np.testing.assert_allclose(jacobian[5], [1.0, 1.0], atol=1e-12)  # both hinges about z
    assert "folded" not in robot.named_configurations  # (0, pi) is outside joint2's range


def test_demo_target_is_reachable_and_non_trivial(robot, kinematics):
    """Damped least squares on the position alone, from home, inside the limits."""
    q = robot.home.copy()
    start, _ = kinematics.tcp_pose(q)
    # 0.2 m for the arms of ~1 m reach; a small arm (so100, 0.4 m) a third of its reach.
    assert np.linalg.norm(robot.demo_target - start) > min(0.2, 0.3 * dimensions(robot).reach)
    rows = slice(0, 2) if robot.planar else slice(0, 3)
    for _ in range(200):
        position, _, jacobian = kinematics.update(q)
        error = (robot.demo_target - position)[rows]
        if np.linalg.norm(error) < 1e-9:
            break
        jv = jacobian[rows]
        step = jv.T @ np.linalg.solve(jv @ jv.T + 1e-4 * np.eye(len(error)), error)
        q = np.clip(q + step, robot.lower, robot.upper)
    assert np.linalg.norm(error) < 1e-9
    if not robot.planar:
        assert robot.demo_target[2] > 2 * table_top(robot)  # above the table (0.1 m for panda)


# --- one source, two models -------------------------------------------------------------


def test_joint_order_and_limits_agree(robot):
    model = robot.pinocchio_model()
    assert tuple(model.names[1:]) == robot.joint_names
    assert model.nq == model.nv == robot.nq
    np.testing.assert_array_equal(model.lowerPositionLimit, robot.lower)
    np.testing.assert_array_equal(model.upperPositionLimit, robot.upper)
    assert model.existFrame(robot.tcp_frame)

    mj = robot.mujoco_spec().compile()
    names = tuple(mj.joint(i).name for i in range(mj.njnt))
    assert names == robot.joint_names
    assert mj.nq == robot.nq and mj.nu == 0 and mj.neq == 0
    assert np.all(mj.jnt_limited)
    np.testing.assert_array_equal(mj.jnt_range[:, 0], robot.lower)
    np.testing.assert_array_equal(mj.jnt_range[:, 1], robot.upper)
    assert mj.body(robot.tcp_frame).id > 0


def test_same_mass_in_both_models(robot):
    model = robot.pinocchio_model()
    pin_mass = sum(inertia.mass for inertia in model.inertias)
    mj_mass = robot.mujoco_spec().compile().body_mass.sum()
    assert pin_mass == pytest.approx(mj_mass, abs=1e-9)


def test_panda_fingers_locked_but_kept():
    robot = load_robot("panda")
    model = robot.pinocchio_model()
    assert not model.existJointName("panda_finger_joint1")
    assert model.existFrame("panda_leftfinger")
    spec = robot.mujoco_spec()
    assert spec.joint("panda_finger_joint1") is None and len(spec.equalities) == 0
    assert spec.body("panda_leftfinger") is not None
    assert len(spec.meshes) == 9 and all(mesh.file.endswith(".stl") for mesh in spec.meshes)


def test_mujoco_spec_is_fresh(robot):
    first = robot.mujoco_spec()
    first.delete(first.joint(robot.joint_names[0]))
    assert robot.mujoco_spec().joint(robot.joint_names[0]) is not None


def test_pinocchio_and_mujoco_agree_at_random_configurations(robot, kinematics):
    simulation = Simulation(robot)
    for q in random_configurations(robot, N_RANDOM, seed=7):
        simulation.reset(q)
        np.testing.assert_array_equal(simulation.q, q)
        position, rotation, jacobian = kinematics.update(q)
        mj_position, mj_rotation = simulation.tcp_pose()
        np.testing.assert_allclose(mj_position, position, rtol=0, atol=1e-9)
        np.testing.assert_allclose(mj_rotation, rotation, rtol=0, atol=1e-9)
        np.testing.assert_allclose(simulation.tcp_jacobian(), jacobian, rtol=0, atol=1e-9)


# --- Kinematics -------------------------------------------------------------------------


def test_update_matches_the_single_calls(robot, kinematics):
    for q in random_configurations(robot, 5, seed=3):
        position, rotation, jacobian = kinematics.update(q)
        single_position, single_rotation = kinematics.tcp_pose(q)
        np.testing.assert_allclose(position, single_position, atol=1e-14)
        np.testing.assert_allclose(rotation, single_rotation, atol=1e-14)
        np.testing.assert_allclose(jacobian, kinematics.tcp_jacobian(q), atol=1e-14)
        assert jacobian.shape == (6, robot.nq)


def test_update_returns_arrays_the_caller_may_keep(robot, kinematics):
    position, rotation, jacobian = kinematics.update(robot.home)
    kept = position.copy(), rotation.copy(), jacobian.copy()
    kinematics.update(robot.home + 0.1)
    kinematics.tcp_pose(robot.home - 0.1)
    for array, copy in zip((position, rotation, jacobian), kept, strict=True):
        np.testing.assert_array_equal(array, copy)


def test_rotation_is_orthonormal(robot, kinematics):
    for q in random_configurations(robot, 5, seed=4):
        _, rotation = kinematics.tcp_pose(q)
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(rotation) == pytest.approx(1.0)


def test_jacobian_matches_finite_differences_of_the_pose(robot, kinematics):
    """Linear rows: d(position)/dq; angular rows: log of the rotation increment."""
    h = 1e-6
    for q in random_configurations(robot, 3, seed=5):
        jacobian = kinematics.tcp_jacobian(q)
        _, rotation = kinematics.tcp_pose(q)
        for i in range(robot.nq):
            dq = np.zeros(robot.nq)
            dq[i] = h
            plus, rotation_plus = kinematics.tcp_pose(q + dq)
            minus, _ = kinematics.tcp_pose(q - dq)
            np.testing.assert_allclose(jacobian[:3, i], (plus - minus) / (2 * h), atol=1e-7)
            skew = (rotation_plus @ rotation.T - np.eye(3)) / h
            omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
            np.testing.assert_allclose(jacobian[3:, i], omega, atol=1e-5)


def test_jacobian_time_variation_matches_finite_differences(robot, kinematics):
    h = 1e-6
    rng = np.random.default_rng(6)
    for q in random_configurations(robot, 5, seed=6):
        qdot = rng.uniform(-1.0, 1.0, robot.nq) * robot.velocity_caps
        expected = kinematics.tcp_jacobian(q + h * qdot) - kinematics.tcp_jacobian(q - h * qdot)
        expected /= 2 * h
        np.testing.assert_allclose(
            kinematics.jacobian_time_variation(q, qdot), expected, rtol=0, atol=1e-6
        )


def test_mujoco_sees_the_robot_alone(robot):
    model = robot.mujoco_spec().compile()
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(model.ngeom)}
    assert "floor" not in names
    assert model.nlight == 0 and model.nmocap == 0
