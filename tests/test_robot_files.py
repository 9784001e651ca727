"""Robot files and bare URDF/MJCF robots: the format, real-file features, one-line errors."""

import math
import os
import shutil
import textwrap
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from rrc.common.errors import RobotFileError
from rrc.models import Kinematics, example_robot_data, load_robot
from rrc.models.dimensions import (
    camera,
    dimensions,
    floor_z,
    plane_clearance,
    plane_reach,
    table_box,
)
from rrc.models.robot_file import ACCELERATION_RAMP_TIME, load_bare, load_robot_file
from rrc.models.sources import CONTINUOUS_RANGE, clear_caches, dae_mesh
from rrc.scenes import Simulation

INERTIAL = ('<inertial><origin xyz="0 0 0.1"/><mass value="1"/>'
            '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>')


def link(name: str, geometry: str | None = '<cylinder radius="0.03" length="0.2"/>',
         visual_only: bool = False) -> str:
    shape = ""
    if geometry:
        element = "visual" if visual_only else "collision"
        shape = f'<{element}><origin xyz="0 0 0.1"/><geometry>{geometry}</geometry></{element}>'
    return f'<link name="{name}">{INERTIAL}{shape}</link>'


def joint(name: str, parent: str, child: str, kind: str = "revolute", axis: str = "0 1 0",
          limit: str = 'lower="-2" upper="2" effort="10" velocity="3"', extra: str = "",
          xyz: str = "0 0 0.2") -> str:
    limit_element = f"<limit {limit}/>" if limit else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}"/><axis xyz="{axis}"/>{limit_element}{extra}</joint>')


def arm_urdf(*, joints: list[str] | None = None, links: list[str] | None = None) -> str:
    """A 3-joint arm base -> l1 -> l2 -> l3 -> tool (fixed), plus optional extras."""
    links = links if links is not None else [link(n) for n in ("base", "l1", "l2", "l3")]
    joints = joints if joints is not None else [
        joint("j1", "base", "l1", axis="0 0 1"), joint("j2", "l1", "l2"), joint("j3", "l2", "l3")]
    tool = ('<link name="tool"/><joint name="tool_joint" type="fixed"><parent link="l3"/>'
            '<child link="tool"/><origin xyz="0 0 0.2"/></joint>')
    return f'<robot name="arm">{"".join(links)}{"".join(joints)}{tool}</robot>'


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    clear_caches()
    return path


def assert_models_agree(robot, count: int = 20, seed: int = 11) -> None:
    """Pinocchio FK and the 6xn TCP Jacobian against MuJoCo's, to 1e-9."""
    kinematics = Kinematics(robot)
    simulation = Simulation(robot)
    for q in np.random.default_rng(seed).uniform(robot.lower, robot.upper, (count, robot.nq)):
        simulation.reset(q)
        position, rotation, jacobian = kinematics.update(q)
        mj_position, mj_rotation = simulation.tcp_pose()
        np.testing.assert_allclose(mj_position, position, rtol=0, atol=1e-9)
        np.testing.assert_allclose(mj_rotation, rotation, rtol=0, atol=1e-9)
        np.testing.assert_allclose(simulation.tcp_jacobian(), jacobian, rtol=0, atol=1e-9)


def one_line_error(call, *keys: str) -> str:
    with pytest.raises(RobotFileError) as caught:
        call()
    message = str(caught.value)
    assert "\n" not in message and len(message) < 400, message
    for key in keys:
        assert key in message, message
    return message


# --- the format ----------------------------------------------------------------------


def test_defaults_of_a_bare_urdf(tmp_path):
    source = write(tmp_path, "arm.urdf", arm_urdf())
    robot = load_bare(source, "tool")
    assert robot.name == "arm" and robot.joint_names == ("j1", "j2", "j3")
    np.testing.assert_array_equal(robot.lower, [-2, -2, -2])
    np.testing.assert_array_equal(robot.velocity_caps, [3, 3, 3])  # <limit velocity>
    np.testing.assert_allclose(robot.acceleration_caps, np.full(3, 3 / ACCELERATION_RAMP_TIME))
    np.testing.assert_array_equal(robot.home, [0, 0, 0])  # the middle of each range
    assert robot.tcp_frame == "tool" and not robot.planar
    assert_models_agree(robot)


def test_robot_file_keys(tmp_path):
    write(tmp_path, "arm.urdf", arm_urdf())
    path = write(tmp_path, "my.toml", """
        name = "mine"
        source = "arm.urdf"
        tcp = "tool"
        limits = { j3 = [-1.0, 1.5] }
        velocity_caps = { j1 = 1.5 }
        acceleration_caps = 7.0
        home = { j2 = 0.5 }
        demo_target = [0.1, 0.2, 0.5]
        dimensions = { tool_radius = 0.05, floor_z = -0.3 }
        servo_tip = "j3"
        [named]
        bent = [0.1, 1.0, -0.5]
        up = { j2 = 0.0 }
    """)
    robot = load_robot_file(path)
    assert robot.name == "mine" and robot.robot_file == path.resolve()
    np.testing.assert_array_equal(robot.upper, [2, 2, 1.5])
    np.testing.assert_array_equal(robot.velocity_caps, [1.5, 3, 3])
    np.testing.assert_array_equal(robot.acceleration_caps, [7, 7, 7])
    np.testing.assert_array_equal(robot.home, [0, 0.5, 0.25])  # j3: middle of [-1, 1.5]
    np.testing.assert_array_equal(robot.named_configurations["up"], [0, 0, 0.25])
    np.testing.assert_array_equal(robot.demo_target, [0.1, 0.2, 0.5])
    assert dimensions(robot).tool_radius == 0.05 and floor_z(robot) == -0.3
    assert robot.servo_tip == "l3"  # a URDF joint names its child link, as tcp does
    assert Kinematics(robot).model.upperPositionLimit[2] == 1.5  # both models take the range
    assert Simulation(robot).model.jnt_range[2, 1] == 1.5


def test_the_chain_in_chain_order_whatever_the_file_order(tmp_path):
    """Joints listed child-first, an extra branch (a finger) off the chain, locked."""
    joints = [joint("j3", "l2", "l3"), joint("finger", "l1", "f", kind="prismatic",
                                             limit='lower="0.01" upper="0.04" effort="1" '
                                                   'velocity="0.1"'),
              joint("j2", "l1", "l2"), joint("j1", "base", "l1", axis="0 0 1")]
    links = [link(n) for n in ("l3", "f", "l2", "l1", "base")]
    robot = load_bare(write(tmp_path, "arm.urdf", arm_urdf(joints=joints, links=links)), "tool")
    assert robot.joint_names == ("j1", "j2", "j3")
    assert robot.locked_values == {"finger": 0.01}  # 0 is outside [0.01, 0.04]: nearest limit
    assert_models_agree(robot)


def test_continuous_joints_speak_angles(tmp_path):
    joints = [joint("j1", "base", "l1", kind="continuous", axis="0 0 1", limit=""),
              joint("j2", "l1", "l2"),
              joint("j3", "l2", "l3", kind="continuous",
                    limit='effort="5" velocity="2"')]
    source = write(tmp_path, "arm.urdf", arm_urdf(joints=joints))
    # j1 has no velocity limit at all: bad input naming the joint ...
    one_line_error(lambda: load_bare(source, "tool"), "velocity_caps", "j1")
    # ... given, the arm loads: nq == nv == 3, angles in [-2 pi, 2 pi]
    path = write(tmp_path, "arm.toml", 'source = "arm.urdf"\ntcp = "tool"\n'
                                       'velocity_caps = { j1 = 1.0 }\n')
    robot = load_robot_file(path)
    assert robot.joint_kinds == ("continuous", "revolute", "continuous")
    np.testing.assert_array_equal(robot.lower, [-CONTINUOUS_RANGE, -2, -CONTINUOUS_RANGE])
    np.testing.assert_array_equal(robot.velocity_caps, [1.0, 3.0, 2.0])
    model = robot.pinocchio_model()
    assert model.nq == model.nv == 3
    # The same TCP as Pinocchio's own (cos, sin) model of the untouched file
    original = pin.buildModelFromUrdf(str(source))
    assert original.nq == 5 and original.nv == 3
    data = original.createData()
    frame = original.getFrameId("tool", pin.FrameType.BODY)
    kinematics = Kinematics(robot)
    for q in np.random.default_rng(2).uniform(robot.lower, robot.upper, (10, 3)):
        configuration = np.array([np.cos(q[0]), np.sin(q[0]), q[1], np.cos(q[2]), np.sin(q[2])])
        pin.framesForwardKinematics(original, data, configuration)
        np.testing.assert_allclose(kinematics.tcp_pose(q)[0], data.oMf[frame].translation,
                                   atol=1e-12)
    assert_models_agree(robot)


def test_prismatic_mimic_fixed_and_floating_joints(tmp_path):
    """A floating base and a planar joint (locked at neutral), a prismatic joint on the
    chain, a mimic finger (locked with its equality deleted), a fixed tool."""
    links = [link(n) for n in ("world_base", "base", "l1", "l2", "l3", "f1", "f2")]
    finger = 'lower="0" upper="0.04" effort="1" velocity="0.1"'
    joints = [
        joint("float", "world_base", "base", kind="floating", limit=""),
        joint("j1", "base", "l1", axis="0 0 1"),
        joint("slide", "l1", "l2", kind="prismatic", axis="0 0 1",
              limit='lower="0" upper="0.3" effort="50" velocity="0.2"'),
        joint("j3", "l2", "l3"),
        joint("f1", "l3", "f1", kind="prismatic", axis="1 0 0", limit=finger),
        joint("f2", "l3", "f2", kind="prismatic", axis="-1 0 0", limit=finger,
              extra='<mimic joint="f1" multiplier="1"/>'),
    ]
    source = write(tmp_path, "arm.urdf", arm_urdf(joints=joints, links=links))
    robot = load_bare(source, "tool")
    assert robot.joint_names == ("j1", "slide", "j3")
    assert robot.joint_kinds == ("revolute", "prismatic", "revolute")
    np.testing.assert_array_equal(robot.velocity_caps, [3.0, 0.2, 3.0])  # [m/s] for slide
    assert set(robot.locked_values) == {"float", "f1", "f2"}
    model = robot.mujoco_spec().compile()
    assert model.njnt == 3 and model.neq == 0
    assert_models_agree(robot)


def test_locked_at_a_value_moves_the_body_in_both_models(tmp_path):
    joints = [joint("j1", "base", "l1", axis="0 0 1"), joint("j2", "l1", "l2"),
              joint("j3", "l2", "l3", axis="1 0 0")]
    write(tmp_path, "arm.urdf", arm_urdf(joints=joints))
    path = write(tmp_path, "arm.toml", 'source = "arm.urdf"\ntcp = "tool"\n'
                                       'joints = ["j1", "j3"]\nlocked = { j2 = 0.7 }\n')
    robot = load_robot_file(path)
    assert robot.joint_names == ("j1", "j3") and robot.locked_values == {"j2": 0.7}
    assert_models_agree(robot)


def test_meshes_stl_scaled_package_uri_and_collada(tmp_path):
    """package:// URIs through package_dirs, an STL with scale, a COLLADA (.dae) mesh."""
    robots = example_robot_data.share_dir() / "example-robot-data" / "robots"
    package = tmp_path / "my_pkg" / "meshes"
    package.mkdir(parents=True)
    shutil.copy(robots / "ur_description/meshes/ur5/collision/forearm.stl", package / "a.stl")
    shutil.copy(robots / "kinova_description/meshes/arm.dae", package / "b.dae")
    links = [link("base"), link("l1", '<mesh filename="package://my_pkg/meshes/a.stl" '
                                      'scale="2 2 2"/>'),
             link("l2", '<mesh filename="package://my_pkg/meshes/b.dae"/>'), link("l3")]
    folder = tmp_path / "robot"
    folder.mkdir()
    write(folder, "arm.urdf", arm_urdf(links=links))
    path = write(folder, "arm.toml", f'source = "arm.urdf"\ntcp = "tool"\n'
                                     f'package_dirs = ["{tmp_path}"]\n')
    robot = load_robot_file(path)
    model = robot.mujoco_spec().compile()
    assert model.nmesh == 2
    stl, dae = model.mesh("a"), model.mesh("b")
    vertices, faces = dae_mesh((package / "b.dae").resolve())
    assert model.mesh_vertnum[dae.id] > 0 and len(faces) > 1000
    extent = np.ptp(model.mesh_vert[stl.vertadr[0]:stl.vertadr[0] + stl.vertnum[0]], axis=0)
    unscaled = mujoco.MjSpec()
    unscaled.add_mesh(name="a", file=str(package / "a.stl"))
    unscaled.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="a")
    reference = unscaled.compile()
    np.testing.assert_allclose(np.sort(extent), np.sort(2 * np.ptp(reference.mesh_vert, axis=0)),
                               rtol=1e-5)
    assert_models_agree(robot, count=5)


def test_no_collision_geometry_falls_back_to_visuals(tmp_path):
    links = [link(n, visual_only=True) for n in ("base", "l1", "l2", "l3")]
    robot = load_bare(write(tmp_path, "arm.urdf", arm_urdf(links=links)), "tool")
    model = robot.mujoco_spec().compile()
    assert model.ngeom == 4 and np.all(model.geom_contype > 0)


MJCF = """
<mujoco model="m">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0 0 0.1">
      <freejoint name="free"/>
      <geom type="box" size="0.05 0.05 0.05" mass="1"/>
      <body name="l1">
        <joint name="j1" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.03" mass="1"/>
        <body name="l2" pos="0.5 0 0">
          <joint name="j2" axis="0 1 0" range="-1 1"/>
          <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" mass="1"/>
          <site name="tip" pos="0.4 0 0" quat="0.7071067811865476 0 0.7071067811865476 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <intvelocity joint="j1" kp="10" ctrlrange="-1.5 1.5" actrange="-3 3"/>
    <velocity joint="j2" kv="5" ctrlrange="-0.8 0.9"/>
  </actuator>
  <keyframe><key name="home" qpos="0 0 0.1 1 0 0 0 0.3 0.2"/></keyframe>
</mujoco>
"""


def test_bare_mjcf_site_tcp_keyframe_home_and_actuator_caps(tmp_path):
    robot = load_bare(write(tmp_path, "m.xml", MJCF), "tip")
    assert robot.joint_names == ("j1", "j2") and "free" in robot.locked_values
    assert robot.joint_kinds == ("continuous", "revolute")  # j1 has no range
    np.testing.assert_array_equal(robot.home, [0.3, 0.2])  # the keyframe "home"
    np.testing.assert_array_equal(robot.velocity_caps, [1.5, 0.8])  # the actuators' ranges
    model = robot.mujoco_spec().compile()
    assert model.nu == 0 and model.nkey == 0 and model.njnt == 2
    assert_models_agree(robot)


def test_an_mjcf_site_named_tcp_does_not_clash_with_the_scene_s_tcp_site(tmp_path):
    other = MJCF.replace('<joint name="j1" axis="0 0 1"/>',
                         '<joint name="j1" axis="0 0 1"/><site name="tcp"/>')
    robot = load_bare(write(tmp_path, "other.xml", other), "tip")  # a site "tcp", not the TCP
    assert_models_agree(robot, count=5)
    robot = load_bare(write(tmp_path, "own.xml", MJCF.replace('"tip"', '"tcp"')), "tcp")
    assert_models_agree(robot, count=5)  # the TCP itself a site "tcp"


def test_a_nan_in_an_mjcf_is_one_line_naming_it_and_mujoco_prints_nothing(tmp_path, capfd):
    text = MJCF.replace('qpos="0 0 0.1 1 0 0 0 0.3 0.2"', 'qpos="0 0 0.1 1 0 0 0 nan 0.2"')
    one_line_error(lambda: load_bare(write(tmp_path, "m.xml", text), "tip"), "source",
                   '<key qpos="0 0 0.1 1 0 0 0 nan 0.2"> (in \'home\') is not a finite number')
    captured = capfd.readouterr()
    assert captured.out == captured.err == ""  # no MuJoCo warning


def test_mjcf_body_with_two_joints_on_the_chain_is_refused(tmp_path):
    text = MJCF.replace('<joint name="j2" axis="0 1 0" range="-1 1"/>',
                        '<joint name="j2" axis="0 1 0" range="-1 1"/>'
                        '<joint name="s2" type="slide" axis="1 0 0" range="0 0.2"/>'
                        ).replace('0.3 0.2"/>', '0.3 0.2 0"/>')  # the keyframe: one more joint
    one_line_error(lambda: load_bare(write(tmp_path, "m.xml", text), "tip"), "source",
                   "several joints")


def test_load_robot_takes_a_name_a_robot_file_or_a_bare_path(tmp_path):
    source = write(tmp_path, "arm.urdf", arm_urdf())
    robot = load_robot(str(source), "tool")
    assert robot is load_robot(str(source), "tool") and robot.nq == 3
    path = write(tmp_path, "arm.toml", 'source = "arm.urdf"\ntcp = "tool"\n')
    assert load_robot(str(path)).nq == 3
    one_line_error(lambda: load_robot(str(source)), "tcp", "arm.urdf")
    one_line_error(lambda: load_robot("panda", "tool0"), "tcp")


def test_a_folder_or_a_pipe_as_robot_is_not_called_missing(tmp_path):
    folder, pipe = tmp_path / "dir.toml", tmp_path / "pipe.urdf"
    folder.mkdir()
    os.mkfifo(pipe)
    one_line_error(lambda: load_robot(str(folder)), "file: is not a regular file (a folder")
    one_line_error(lambda: load_robot(str(pipe), "tool"), "source: is not a regular file")
    one_line_error(lambda: load_robot(str(tmp_path / "gone.toml")), "file: no such file")


def test_a_folder_as_source_or_srdf_is_not_called_missing(tmp_path):
    (tmp_path / "urdf").mkdir()
    write(tmp_path, "arm.urdf", arm_urdf())
    path = write(tmp_path, "a.toml", 'source = "urdf"\ntcp = "tool"\n')
    one_line_error(lambda: load_robot_file(path), "source: urdf: is not a regular file (a folder, "
                   f"a device or a pipe: {tmp_path / 'urdf'})")
    path = write(tmp_path, "b.toml", 'source = "arm.urdf"\ntcp = "tool"\nsrdf = "urdf"\n')
    one_line_error(lambda: load_robot_file(path), "srdf: urdf: is not a regular file")
    path = write(tmp_path, "c.toml", 'source = "arm.urdf"\ntcp = "tool"\nsrdf = "gone.srdf"\n')
    one_line_error(lambda: load_robot_file(path), "srdf: gone.srdf: no such file (looked for")


# --- bad robot files: one line naming the file and the key --------------------------


@pytest.mark.parametrize(("urdf", "toml", "keys"), [
    ("<robot name='x'><link name='a'/>", None, ("source", "not valid XML")),
    ("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='missing'/></joint></robot>", None, ("source",)),
    (arm_urdf(), 'tcp = "tol"', ("tcp", "'tol'", "closest", "tool")),
    (arm_urdf(), 'joints = ["j1", "j5"]', ("joints", "'j5'")),
    (arm_urdf(joints=[joint("j1", "base", "l1"), joint("j2", "l1", "l2"),
                      joint("j3", "l2", "l3"), joint("side", "base", "s")],
              links=[link(n) for n in ("base", "l1", "l2", "l3", "s")]),
     'joints = ["j1", "side"]', ("joints", "'side' is not on the chain", "j1, j2, j3")),
    (arm_urdf(), 'joints = ["j2", "j1"]', ("joints", "chain order: j1, j2",)),
    (arm_urdf(links=[link("base"), link("l1", '<mesh filename="meshes/gone.stl"/>'),
                     link("l2"), link("l3")]), None, ("source", "gone.stl", "not found")),
    (arm_urdf(links=[link("base"), link("l1", '<mesh filename="package://nope/a.stl"/>'),
                     link("l2"), link("l3")]), None, ("package_dirs", "package://nope/a.stl")),
    (arm_urdf(joints=[joint("j1", "base", "l1"), joint("j2", "l1", "l2"),
                      joint("j3", "l2", "l3", limit='lower="-1" upper="1" effort="1" '
                                                    'velocity="0"')]),
     None, ("velocity_caps", "joint j3", "no velocity limit")),
    (arm_urdf(), "velocity_caps = [1.0, -2.0, 1.0]", ("velocity_caps.j2", "positive")),
    (arm_urdf(), "acceleration_caps = { j3 = 0 }", ("acceleration_caps.j3", "positive")),
    (arm_urdf(), "home = [0.0, 2.5, 0.0]", ("home", "j2 = 2.5", "outside its limits")),
    (arm_urdf(), "named = { bad = { j1 = -3.0 } }", ("named.bad", "j1 = -3")),
    (arm_urdf(), "locked = { j1 = 0.0 }", ("locked.j1", "controlled")),
    (arm_urdf(), "colour = 'red'", ("colour", "unknown key")),
    (arm_urdf(), "description = 5", ("description: must be a string of free text (got 5)",)),
    (arm_urdf(), 'name = "a\\nb"', ("name: must be printable, without newlines or control "
                                    "characters (got 'a\\nb')",)),
    (arm_urdf(), 'name = "arm\\u001b[2J"', ("name: must be printable", r"'arm\x1b[2J'")),
    (arm_urdf(), "planar = true", ("planar", "leaves the plane")),
    (arm_urdf(), "limits = { j1 = [1.0, -1.0] }", ("limits.j1", "not a range")),
    (arm_urdf(), "home = [", ("syntax", "Invalid value")),
    (arm_urdf(), 'servo_tip = "tip"', ("servo_tip", "no frame 'tip'", "closest")),
    (arm_urdf(), "dimensions = { floor_z = 1e3 }", ("dimensions.floor_z", "within +-100 m")),
    (arm_urdf(), "dimensions = { reach = 0 }", ("dimensions.reach", "positive")),
    (arm_urdf(), "limits = { j1 = [-1e150, 1e150] }",
     ("limits.j1", "must lie within +-1e+06 rad", "1e+150")),
    (arm_urdf(joints=[joint("j1", "base", "l1", limit='lower="-1e300" upper="1" effort="1" '
                                                      'velocity="3"'),
                      joint("j2", "l1", "l2"), joint("j3", "l2", "l3")]),
     None, ("limits.j1", "must lie within +-1e+06 rad")),
    (arm_urdf(), "velocity_caps = 1e300", ("velocity_caps.j1", "in [1e-12, 1e+12]")),
    (arm_urdf(), "acceleration_caps = [1e-300, 1, 1]",
     ("acceleration_caps.j1", "in [1e-12, 1e+12]")),
    (arm_urdf(joints=[joint("j1", "base", "l1"), joint("j2", "l1", "l2"),
                      joint("j3", "l2", "l3", limit='lower="-1" upper="1" effort="1" '
                                                    'velocity="1e300"')]),
     None, ("velocity_caps.j3", "in [1e-12, 1e+12]")),
    (arm_urdf(), "dimensions = { reach = 1e300 }", ("dimensions.reach", "in [1e-06, 100] m")),
    (arm_urdf(), "dimensions = { tool_radius = 1e-300 }", ("dimensions.tool_radius", "1e-06")),
    (arm_urdf(links=[link("base"), link("l1").replace('value="1"', 'value="nan"'), link("l2"),
                     link("l3")]),
     None, ("source", '<mass value="nan"> (in \'l1\') is not a finite number')),
    (arm_urdf(), "locked = { nope = 0.0 }", ("locked.nope", "no such joint; joints: j1, j2")),
    (arm_urdf(), 'joints = ["j2"]', ("joints", "needs at least 2 controlled joints", "(j2)")),
    (arm_urdf(joints=[joint("j1", "base", "l1", axis="0 0 1"), joint("j2", "l1", "l2", "fixed"),
                      joint("j3", "l2", "l3", "fixed")]),
     None, ("tcp", "needs at least 2 controlled joints; got 1 (j1)")),
])
def test_bad_robot_files_are_one_line(tmp_path, urdf, toml, keys):
    write(tmp_path, "arm.urdf", urdf)
    path = write(tmp_path, "arm.toml", 'source = "arm.urdf"\n' + (
        toml if toml and toml.startswith("tcp") else 'tcp = "tool"\n' + (toml or "")))
    message = one_line_error(lambda: load_robot_file(path), *keys)
    assert message.startswith(str(path))


def test_the_reader_s_bounds_are_the_law_s():
    from rrc.law.params import MAX_JOINT_POSITION, PARAM_RANGE
    from rrc.models import robot_file

    assert robot_file.MAX_LIMIT == MAX_JOINT_POSITION  # limits as --start, --q
    assert robot_file.CAP_RANGE == PARAM_RANGE  # caps as --caps, [params] velocity_caps


def test_a_urdf_pinocchio_refuses_gives_urdfdom_s_reason_and_prints_nothing(tmp_path, capfd):
    joints = [joint("j1", "base", "l1"), joint("j2", "l1", "l2", limit=""),
              joint("j3", "l2", "l3")]
    source = write(tmp_path, "arm.urdf", arm_urdf(joints=joints))
    one_line_error(lambda: load_bare(source, "tool"), "source", "Pinocchio cannot read",
                   "Joint [j2] is of type REVOLUTE but it does not specify limits")
    captured = capfd.readouterr()
    assert captured.out == captured.err == ""


def test_joints_with_lower_equal_upper_are_named_and_mujoco_prints_nothing(tmp_path, capfd):
    # example-robot-data's double pendulum: revolute joints with <limit lower="0" upper="0">.
    # They are taken as locked; the error says so and how to move them, in one line, and
    # MuJoCo's parser warning about the same ranges is not printed beside it.
    fixed = 'lower="0" upper="0" effort="10" velocity="3"'
    joints = [joint("j1", "base", "l1", limit=fixed), joint("j2", "l1", "l2", limit=fixed),
              joint("j3", "l2", "l3", limit=fixed)]
    source = write(tmp_path, "arm.urdf", arm_urdf(joints=joints))
    message = one_line_error(lambda: load_bare(source, "tool"), "tcp",
                             "no actuated joint between the root and 'tool'",
                             "j1, j2, j3: lower = upper = 0 in the source, taken as locked",
                             'a robot file with joints = ["j1", "j2", "j3"]',
                             "limits.<joint> = [lower, upper]")
    assert message.count("(") == 1
    assert capfd.readouterr().err == ""
    # Named, with their ranges, they move; still nothing from MuJoCo on stderr.
    path = write(tmp_path, "arm.toml", f"""\
        source = "{source}"
        tcp = "tool"
        joints = ["j1", "j2", "j3"]
        limits = {{ j1 = [-2.0, 2.0], j2 = [-1.5, 1.5], j3 = [-1.0, 1.0] }}
        """)
    robot = load_robot_file(path)
    assert robot.joint_names == ("j1", "j2", "j3") and list(robot.upper) == [2.0, 1.5, 1.0]
    assert_models_agree(robot, count=5)
    assert capfd.readouterr().err == ""


def test_other_mujoco_parser_warnings_still_reach_stderr(tmp_path, capfd):
    import mujoco

    from rrc.models.build import raw_mujoco_spec
    from rrc.models.sources import read_source

    source = read_source(write(tmp_path, "arm.urdf", arm_urdf()), ())
    previous = mujoco.get_mju_user_warning()
    real = mujoco.MjSpec.from_string

    def warning_parse(text):  # as MuJoCo's parser warns: through the user handler
        mujoco.get_mju_user_warning()("something else about the file")
        return real(text)

    mujoco.MjSpec.from_string = warning_parse
    try:
        raw_mujoco_spec(source)
    finally:
        mujoco.MjSpec.from_string = real
    assert capfd.readouterr().err == "MuJoCo: arm.urdf: something else about the file\n"
    assert mujoco.get_mju_user_warning() is previous  # the handler is given back


def test_a_missing_source_and_a_wrong_suffix(tmp_path):
    path = write(tmp_path, "a.toml", 'source = "nothing.urdf"\ntcp = "tool"\n')
    one_line_error(lambda: load_robot_file(path), "source", "no such file")
    write(tmp_path, "arm.stl", "solid")
    path = write(tmp_path, "b.toml", 'source = "arm.stl"\ntcp = "tool"\n')
    one_line_error(lambda: load_robot_file(path), "source", ".urdf")
    path = write(tmp_path, "c.toml", 'source = "example-robot-data:nope/nope.urdf"\n'
                                     'tcp = "tool"\n')
    one_line_error(lambda: load_robot_file(path), "source", "not found")


# --- derived sizes: the three first arms keep their scene ---------------------------


def test_derived_scene_and_planner_sizes_of_the_first_arms():
    panda, ur5, planar2 = load_robot("panda"), load_robot("ur5"), load_robot("planar2")
    for robot in (panda, ur5):
        assert table_box(robot) == ((0.6, 0.0, 0.05), (0.25, 0.4, 0.05))  # as before
        eye, look_at = camera(robot)
        np.testing.assert_allclose(look_at, [0.3, 0.0, 0.3])
        np.testing.assert_allclose(eye, [1.6, -1.3, 1.1])
        assert floor_z(robot) == 0.0
    assert floor_z(planar2) == -0.1  # as before
    np.testing.assert_allclose(camera(planar2)[0], [1.0, -2.0, 3.0])
    # plane planners: before 0.07 / 0.14 / 0.15 and (0.3, 1.95) / (0.2, 0.8) / (0.2, 0.8)
    assert (plane_clearance(planar2), plane_clearance(panda), plane_clearance(ur5)) == (
        0.07, 0.14, 0.19)
    assert plane_reach(planar2) == (0.3, 1.95)  # as before
    assert plane_reach(panda) == (0.3, 0.8)
    assert plane_reach(ur5) == (0.3, 0.75)


@pytest.mark.parametrize("name", ["ur10", "z1", "so100"])
def test_derived_scene_of_the_new_arms_is_clear_at_home(name):
    robot = load_robot(name)
    simulation = Simulation(robot)
    assert simulation.arm_contacts() == []
    inner, outer = plane_reach(robot)
    assert 0 < inner < outer < dimensions(robot).reach
    center, half = table_box(robot)
    assert center[2] + half[2] < robot.demo_target[2]


def test_demo_target_of_the_new_arms_is_the_tcp_at_a_configuration():
    """Reachable by construction: a damped least-squares solve gets there from home."""
    for name in ("ur10", "z1", "so100"):
        robot = load_robot(name)
        kinematics = Kinematics(robot)
        q = robot.home.copy()
        for _ in range(300):
            position, _, jacobian = kinematics.update(q)
            error = robot.demo_target - position
            if np.linalg.norm(error) < 1e-6:
                break
            jv = jacobian[:3]
            q = np.clip(q + jv.T @ np.linalg.solve(jv @ jv.T + 1e-4 * np.eye(3), error),
                        robot.lower, robot.upper)
        assert np.linalg.norm(error) < 1e-6, name
        assert math.isfinite(float(np.linalg.norm(error)))
