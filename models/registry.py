"""The robots this project knows, by name.

Joint limits are read from each robot's source file; the caps, the home pose,
the demo target and the named singular configurations are written down here.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rrc.common.errors import UnknownName
from rrc.models import example_robot_data
from rrc.models.names import ROBOT_NAMES
from rrc.models.robot import Robot, load_pinocchio_model

PI = math.pi

# Panda stretched elbow: q4 puts joints 2, 4 and 6 on one line (offsets 0.0825 m
# along links of 0.316 m and 0.384 m). With q5 = 0 the 6x7 Jacobian loses rank.
PANDA_STRETCHED_Q4 = -(math.atan(0.0825 / 0.316) + math.atan(0.0825 / 0.384))

# UR5 shoulder singularity: with q3 = pi/2 and q4 = -pi/2 the wrist centre is on
# the base axis when 0.425 cos q2 = (0.39225 + 0.09465) sin q2, i.e. for this q2
# (the upper arm leaning back, the forearm reaching over the base).
UR5_SHOULDER_Q2 = math.atan2(-0.425, -(0.39225 + 0.09465))


def load_robot(name: str) -> Robot:
    """The robot called `name` (one shared, read-only instance per name).

    Args:
        name: One of `ROBOT_NAMES`.

    Raises:
        UnknownName: `name` is not in `ROBOT_NAMES`.
        ModelError: The robot's description files are missing.
    """
    if name not in ROBOT_NAMES:
        raise UnknownName("robot", name, ROBOT_NAMES)
    return _build(name)


@functools.cache
def _build(name: str) -> Robot:
    return _BUILDERS[name]()


def _with(q: np.ndarray, **joints: float) -> np.ndarray:
    """A copy of `q` with some entries replaced, keyed ``q1``, ``q2``... (1-based) [rad]."""
    q = np.array(q, dtype=float)
    for key, value in joints.items():
        q[int(key[1:]) - 1] = value
    return q


def _limits(source: Path, joint_names: tuple[str, ...], locked: tuple[str, ...] = ()):
    """Lower and upper position limits of `joint_names` as the source states them [rad]."""
    model = load_pinocchio_model(source, locked)
    index = [model.joints[model.getJointId(name)].idx_q for name in joint_names]
    return model.lowerPositionLimit[index], model.upperPositionLimit[index]


def _planar2() -> Robot:
    source = Path(__file__).with_name("planar2.xml")
    joints = ("joint1", "joint2")
    lower, upper = _limits(source, joints)
    home = np.array([0.4, 1.2])
    return Robot(
        name="planar2",
        source=source,
        joint_names=joints,
        tcp_frame="tip",
        home=home,
        lower=lower,
        upper=upper,
        velocity_caps=np.full(2, 2.0),
        acceleration_caps=np.full(2, 10.0),
        planar=True,
        demo_target=np.array([1.2, 0.9, 0.0]),
        # "folded" (0, pi) is outside joint2's range of +-2.9 rad, so it is not listed.
        named_configurations={"stretched": np.zeros(2)},
    )


def _panda() -> Robot:
    source = example_robot_data.robot_file("panda_description/urdf/panda.urdf")
    joints = tuple(f"panda_joint{i}" for i in range(1, 8))
    fingers = ("panda_finger_joint1", "panda_finger_joint2")
    lower, upper = _limits(source, joints, fingers)
    home = np.array([0.0, -PI / 4, 0.0, -3 * PI / 4, 0.0, PI / 2, PI / 4])
    return Robot(
        name="panda",
        source=source,
        joint_names=joints,
        tcp_frame="panda_hand_tcp",
        home=home,
        lower=lower,
        upper=upper,
        # Franka's published joint limits (Panda datasheet, "Robot and interface specifications").
        velocity_caps=np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]),
        acceleration_caps=np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]),
        planar=False,
        demo_target=np.array([0.5, 0.2, 0.3]),
        named_configurations={
            "stretched_elbow": _with(home, q4=PANDA_STRETCHED_Q4, q5=0.0),
            # Axes 1 and 3 collinear (q2 = 0) with q3 = pi/2, q5 = 0.
            "shoulder_aligned": _with(home, q2=0.0, q3=PI / 2, q5=0.0),
        },
        locked_joints=fingers,
        package_dir=example_robot_data.share_dir(),
        disabled_collisions=example_robot_data.disabled_collisions(
            "panda_description/srdf/panda.srdf"),
    )


def _ur5() -> Robot:
    source = example_robot_data.robot_file("ur_description/urdf/ur5_robot.urdf")
    joints = (
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    )
    lower, upper = _limits(source, joints)
    home = np.array([0.0, -PI / 2, PI / 2, -PI / 2, -PI / 2, 0.0])
    return Robot(
        name="ur5",
        source=source,
        joint_names=joints,
        tcp_frame="tool0",
        home=home,
        lower=lower,
        upper=upper,
        # UR5 (CB3) user manual: 180 deg/s on every joint. The manual gives no joint
        # acceleration maximum; 15 rad/s^2 is a conservative cap chosen here.
        velocity_caps=np.full(6, PI),
        acceleration_caps=np.full(6, 15.0),
        planar=False,
        demo_target=np.array([0.4, 0.3, 0.3]),
        named_configurations={
            "wrist_singular": _with(home, q5=0.0),
            "elbow_stretched": _with(home, q3=0.0),
            "shoulder_singular": _with(home, q2=UR5_SHOULDER_Q2),
        },
        package_dir=example_robot_data.share_dir(),
        disabled_collisions=example_robot_data.disabled_collisions(
            "ur_description/srdf/ur5.srdf"),
    )


_BUILDERS: dict[str, Callable[[], Robot]] = {"planar2": _planar2, "panda": _panda, "ur5": _ur5}
