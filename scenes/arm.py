"""A robot's MuJoCo spec made ready to simulate under a joint-velocity command.

On top of `Robot.mujoco_spec` (the description alone) this adds what the
description does not carry: gravity compensation, rotor armature and one
integrated-velocity servo per arm joint. (The TCP site is the scene's:
`rrc.scenes.scene.TCP_SITE`, outside the robot's names.)

The servo (MuJoCo ``intvelocity``): the control is a joint velocity [rad/s],
the activation integrates it into a position reference [rad] clamped to the
joint range, and the force is ``kp (reference - q) - kv qdot`` [N m]. Gains are
set per joint from the joint-space inertia where that joint is heaviest: critically
damped there at the bandwidth `SERVO_BANDWIDTH`, overdamped elsewhere (`servo_gains`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from rrc.models.robot import Robot

ARMATURE = 0.1  # rotor inertia added to every arm joint [kg m^2]
SERVO_BANDWIDTH = 100.0  # natural frequency of every joint servo where it is heaviest [rad/s]
SERVO_DAMPING_RATIO = 1.0  # critical damping [-], where a joint's inertia is largest
INERTIA_SAMPLES = 256  # seeded configurations searched for each joint's largest inertia


def arm_spec(robot: Robot) -> mujoco.MjSpec:
    """The robot alone, gravity compensated, with velocity servos.

    Actuators are named after their joints, in `robot.joint_names` order. The
    link pairs of ``robot.disabled_collisions`` are excluded from collision
    (the SRDF collision matrix: the same self-collisions MoveIt ignores); this
    also skips their narrow phase, about 40 % of a panda step. So are the first
    moving links against the static base (`base_adjacent_pairs`) and the pairs
    touching at home (`touching_at`).

    Args:
        robot: The robot to prepare.
    """
    spec = robot.mujoco_spec()
    for body in spec.bodies:
        if body is not spec.worldbody:
            body.gravcomp = 1.0
    for joint in spec.joints:
        joint.armature = ARMATURE
    bodies = {body.name for body in spec.bodies}
    excluded = set()
    for link1, link2 in robot.disabled_collisions:
        if link1 in bodies and link2 in bodies and frozenset((link1, link2)) not in excluded:
            spec.add_exclude(bodyname1=link1, bodyname2=link2)
            excluded.add(frozenset((link1, link2)))
    for link1, link2 in [*base_adjacent_pairs(spec), *touching_at(spec, robot)]:
        if frozenset((link1, link2)) not in excluded:
            spec.add_exclude(bodyname1=link1, bodyname2=link2)
            excluded.add(frozenset((link1, link2)))
    kp, kv = servo_gains(spec, robot.home, robot.lower, robot.upper)
    for i, name in enumerate(robot.joint_names):
        actuator = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_intvelocity(kp=kp[i], kv=kv[i])
        actuator.actlimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.actrange = [robot.lower[i], robot.upper[i]]
    return spec


def base_adjacent_pairs(spec: mujoco.MjSpec) -> list[tuple[str, str]]:
    """(moving body, base body) pairs MuJoCo's parent filter misses.

    MuJoCo never collides a body with its parent, unless the parent is welded to the
    world: the robot's static base bodies then collide with the first moving link
    (the so100's base and shoulder overlap by 3 cm at home). Every SRDF disables
    such adjacent pairs; here they are excluded for every robot, SRDF or not.
    Returns the pairs of each body with a joint and the static bodies above it.
    """
    pairs = []
    for body in spec.bodies:
        if body is spec.worldbody or not body.joints:
            continue
        parent = body.parent
        while parent is not None and parent is not spec.worldbody and not parent.joints:
            if parent.geoms:
                pairs.append((body.name, parent.name))
            parent = parent.parent
        # `parent` is now the world (the base was static) or a moving body (MuJoCo filters)
        if parent is not None and parent is not spec.worldbody:
            pairs = [p for p in pairs if p[0] != body.name]
    return pairs


def touching_at(spec: mujoco.MjSpec, robot: Robot) -> list[tuple[str, str]]:
    """Body pairs of the robot alone that touch at home (after the excludes so far).

    MoveIt's setup assistant disables such pairs ("Default": in collision at the
    default pose): they overlap by design, like tiago's torso lift link inside its
    fixed column, and would jam the joint. None for panda, UR5 or planar2.
    """
    model = spec.copy().compile()
    data = mujoco.MjData(model)
    for name, value in zip(robot.joint_names, robot.home, strict=True):
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = value
    mujoco.mj_forward(model, data)
    pairs = []
    for contact in data.contact[:data.ncon]:
        b1, b2 = (int(model.geom_bodyid[g]) for g in contact.geom)
        pair = (model.body(b1).name, model.body(b2).name)
        if b1 != b2 and pair not in pairs and pair[::-1] not in pairs:
            pairs.append(pair)
    return pairs


def servo_gains(spec: mujoco.MjSpec, q: np.ndarray, lower: np.ndarray, upper: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint stiffness kp [N m/rad] and damping kv [N m s/rad] for the servos.

    ``kp = M_max w^2`` and ``kv = 2 zeta M_max w``, with ``M_max`` the largest
    diagonal entry of the joint-space inertia (armature included) over `q` [rad]
    and `INERTIA_SAMPLES` seeded configurations within [lower, upper] [rad],
    ``w`` = `SERVO_BANDWIDTH` and ``zeta`` = `SERVO_DAMPING_RATIO`. Where the joint
    is heaviest the servo is critically damped at ``w``; wherever its inertia is
    ``M < M_max`` it is overdamped (damping ratio ``sqrt(M_max / M)``), its slow
    pole no slower than ``w / 2``: it does not ring, and its measured speed follows the
    command without overshoot (up to the coupling between joints).
    (Tuned at home alone, a joint whose inertia grows k-fold as the arm stretches
    rings with damping ratio ``1 / sqrt(k)``: 0.25 for a kinova's base, 15 times
    heavier stretched than at home, whose measured speed overshot its cap by 6 %.)
    MuJoCo's implicit integration of the damping keeps this stable for any ``M``:
    ``kp dt^2 / (M + kv dt) <= w dt / 2``.

    Args:
        spec: The robot spec (armature set, no actuators yet); compiled on a copy.
        q: A configuration always included in the search (home) [rad].
        lower: Lower joint limits [rad].
        upper: Upper joint limits [rad].
    """
    model = spec.copy().compile()
    data = mujoco.MjData(model)
    inertia = np.zeros((model.nv, model.nv))

    def diagonal(at: np.ndarray) -> np.ndarray:
        data.qpos[:] = at
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_crb(model, data)
        mujoco.mj_fullM(model, data, inertia)
        return np.diag(inertia).copy()

    samples = np.random.default_rng(0).uniform(lower, upper, (INERTIA_SAMPLES, len(q)))
    heaviest = np.max([diagonal(q), *(diagonal(sample) for sample in samples)], axis=0)
    kp = heaviest * SERVO_BANDWIDTH**2
    kv = 2.0 * SERVO_DAMPING_RATIO * SERVO_BANDWIDTH * heaviest
    return kp, kv
