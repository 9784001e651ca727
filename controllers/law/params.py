"""Parameters of the resolved-rate law, validated once, with units.

Singular values of the masked Jacobian carry the task rows' units: [m/rad] for
position rows and [1] (rad/rad) for orientation rows. Thresholds on singular
values (``pinv_eps``, ``sigma_damping``, ``sigma_guard``) and damping factors
(``damping``, ``damping_max``) are in those units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from functools import cached_property

import numpy as np

from rrc.common.errors import InvalidInput, UnknownName
from rrc.law.names import POLICY_NAMES, POSE_PATHS

#: Layout of ``ControllerParams.vector``, the numbers as the compiled law reads them.
VECTOR_FIELDS = ("dt", "gain", "max_linear_speed", "max_angular_speed", "policy", "pinv_eps",
                 "damping", "damping_max", "sigma_damping", "guarded", "sigma_guard",
                 "singular_speed", "null_gain", "limit_margin", "limit_gain", "null_fraction",
                 "pose_path", "tracking_lag")
(P_DT, P_GAIN, P_MAX_LINEAR, P_MAX_ANGULAR, P_POLICY, P_PINV_EPS, P_DAMPING, P_DAMPING_MAX,
 P_SIGMA_DAMPING, P_GUARDED, P_SIGMA_GUARD, P_SINGULAR_SPEED, P_NULL_GAIN, P_LIMIT_MARGIN,
 P_LIMIT_GAIN, P_NULL_FRACTION, P_POSE_PATH, P_TRACKING_LAG) = range(len(VECTOR_FIELDS))


#: Every positive number of the law lies in this range (and the non-negative ones are 0
#: or in it): beyond it no robot's gains, speeds or thresholds lie, and the law's products
#: could overflow or underflow (a fuzz of 8000 configurations and parameter sets at these
#: bounds kept every guarded command finite and within its cap; at 1e-300 / 1e300 not).
PARAM_RANGE = (1e-12, 1e12)
_RANGE_TEXT = "[1e-12, 1e12]"
#: A posture reference beyond this many radians from 0 is bad input.
MAX_POSTURE = 1e3
#: Joint positions beyond this many radians from 0 are bad input [rad] (about 160,000
#: turns: room for a continuous joint's accumulated angle; float64 still resolves 1e-10
#: rad there, where at 1e296 sin and cos, and the law's products, are meaningless or NaN).
MAX_JOINT_POSITION = 1e6


def _in_range(value: float) -> bool:
    return PARAM_RANGE[0] <= value <= PARAM_RANGE[1]


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and _in_range(value)):
        raise InvalidInput(name, f"must be a finite number in {_RANGE_TEXT} (got {value!r})")


def _non_negative(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value)
            and (value == 0 or _in_range(value))):
        raise InvalidInput(name, f"must be 0 or a finite number in {_RANGE_TEXT} "
                                 f"(got {value!r})")


def _positive_vector(name: str, value: np.ndarray | None, n: int | None) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        raise InvalidInput(name, f"must be {n} numbers, one per joint (got shape {arr.shape})")
    if not (np.all(np.isfinite(arr)) and np.all(arr >= PARAM_RANGE[0])
            and np.all(arr <= PARAM_RANGE[1])):
        raise InvalidInput(name, f"every entry must be a finite number in {_RANGE_TEXT} "
                                 f"(got {arr.tolist()})")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ControllerParams:
    """Every number the control law uses.

    Attributes:
        dt: Control period [s].
        gain: Proportional task gain [1/s]: desired twist = gain * task error.
        max_linear_speed: Task-space linear speed limit [m/s].
        max_angular_speed: Task-space angular speed limit [rad/s].
        policy: Inverse policy name, one of ``POLICY_NAMES``.
        pose_path: How a pose task's twist moves the TCP, one of ``POSE_PATHS``:
            ``straight`` the TCP point on a straight line (the default), ``screw``
            along the SE(3) geodesic to the target (mink's and pink's frame task).
            Position-only tasks always move it straight.
        pinv_eps: ``pinv`` truncation: singular values below it get a zero inverse.
        damping: ``dls`` constant damping factor lambda.
        damping_max: ``adaptive``/``filtered`` damping reached at sigma = 0.
        sigma_damping: ``adaptive``/``filtered`` threshold below which damping rises.
        guarded: Apply the guards (singularity, position limits, velocity caps,
            acceleration caps) and the null-space objective. ``False`` gives the
            textbook law ``q_dot = J+ x_dot``.
        sigma_guard: Singularity guard threshold: directions whose singular value
            is below it are speed-limited.
        singular_speed: Joint-space speed allowed along a thin direction when
            moving away from the singularity [rad/s]; approaching, the allowance
            ramps linearly to zero as sigma -> 0. ``None``: the smallest velocity cap.
        null_gain: Posture gain toward ``posture`` through the null space [1/s].
        limit_margin: Joint-limit avoidance acts within this distance of a limit [rad].
        limit_gain: Joint-limit avoidance gain [1/s].
        null_fraction: Null-space (posture and limit avoidance) speed bound, as a
            fraction of each joint's velocity cap [-], in (0, 1].
        tracking_lag: How far the servos' position lags the commanded one, as a time [s]:
            the position-limit braking brakes each joint as if it stood at
            ``q + tracking_lag * q_dot_prev`` (where its servo is heading), its final
            approach from ``q`` (``joint_box.final_approach``). 0 brakes at the measured
            ``q``. The default is the simulated servos' lag, ``kv / kp`` = 0.02 s
            (``scenes/arm.py``): braking on the measured q lets the servo's reference reach
            the limit 0.02 s x speed early, where MuJoCo clamps it (docs/benchmarks.md).
            Set your servos' lag for a real arm.
        collision: Apply the collision dampers (``controllers/collision.py``) when
            guarded: arm links against each other, the table, the floor and the
            declared obstacles.
        collision_influence: Pairs closer than this get a damper [m].
        collision_safety: Distance the dampers keep, below ``collision_influence`` [m].
        collision_speed: Approach speed allowed at ``collision_influence`` [m/s],
            falling linearly to 0 at ``collision_safety``.
        velocity_caps: Joint velocity caps [rad/s]; ``None``: the robot's defaults.
        acceleration_caps: Joint acceleration caps [rad/s^2]; ``None``: the robot's.
        posture: Null-space posture reference [rad]; ``None``: the robot's home.
    """

    dt: float = 0.002
    gain: float = 5.0
    max_linear_speed: float = 0.5
    max_angular_speed: float = 1.5
    policy: str = "adaptive"
    pose_path: str = "straight"
    pinv_eps: float = 1e-6
    damping: float = 0.05
    damping_max: float = 0.05
    sigma_damping: float = 0.03
    guarded: bool = True
    sigma_guard: float = 0.05
    singular_speed: float | None = None
    null_gain: float = 1.0
    limit_margin: float = 0.15
    limit_gain: float = 2.0
    null_fraction: float = 0.7
    tracking_lag: float = 0.02
    collision: bool = True
    collision_influence: float = 0.1
    collision_safety: float = 0.01
    collision_speed: float = 0.3
    velocity_caps: np.ndarray | None = field(default=None, compare=False)
    acceleration_caps: np.ndarray | None = field(default=None, compare=False)
    posture: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for name in ("dt", "gain", "max_linear_speed", "max_angular_speed", "pinv_eps",
                     "sigma_damping", "sigma_guard"):
            _positive(name, getattr(self, name))
        for name in ("damping", "damping_max", "null_gain", "limit_margin", "limit_gain",
                     "tracking_lag"):
            _non_negative(name, getattr(self, name))
        for name in ("collision_influence", "collision_safety", "collision_speed"):
            _positive(name, getattr(self, name))
        if self.collision_safety >= self.collision_influence:
            raise InvalidInput("collision_safety", f"must be below collision_influence "
                                                   f"({self.collision_influence!r} m; got "
                                                   f"{self.collision_safety!r})")
        if not (isinstance(self.null_fraction, int | float) and 0 < self.null_fraction <= 1):
            raise InvalidInput("null_fraction", f"must be a number in (0, 1] "
                                                f"(got {self.null_fraction!r})")
        if self.singular_speed is not None:
            _positive("singular_speed", self.singular_speed)
        if self.policy not in POLICY_NAMES:
            raise UnknownName("policy", self.policy, POLICY_NAMES)
        if self.pose_path not in POSE_PATHS:
            raise UnknownName("pose_path", self.pose_path, POSE_PATHS)
        if self.policy == "dls" and self.damping <= 0:
            raise InvalidInput("damping", "must be > 0 for the dls policy")
        for name in ("velocity_caps", "acceleration_caps"):
            object.__setattr__(self, name, _positive_vector(name, getattr(self, name), None))
        if self.posture is not None:
            posture = np.asarray(self.posture, dtype=float)
            if (posture.ndim != 1 or not np.all(np.isfinite(posture))
                    or np.any(np.abs(posture) > MAX_POSTURE)):
                raise InvalidInput("posture", f"must be finite numbers within "
                                              f"+-{MAX_POSTURE:g} rad, one per joint")
            object.__setattr__(self, "posture", posture)

    @cached_property
    def vector(self) -> np.ndarray:
        """The scalar fields as one float array, in ``VECTOR_FIELDS`` order.

        The policy is its index in ``POLICY_NAMES``, the pose path its index in
        ``POSE_PATHS``, ``guarded`` is 0 or 1 and an
        unset ``singular_speed`` is 0 (the law then uses the smallest velocity cap).
        """
        values = {name: getattr(self, name) for name in VECTOR_FIELDS}
        values["policy"] = POLICY_NAMES.index(self.policy)
        values["pose_path"] = POSE_PATHS.index(self.pose_path)
        values["guarded"] = float(self.guarded)
        values["singular_speed"] = self.singular_speed or 0.0
        vector = np.array([float(values[name]) for name in VECTOR_FIELDS])
        vector.setflags(write=False)
        return vector

    def with_overrides(self, **overrides: object) -> ControllerParams:
        """Return a copy with some fields replaced; unknown names raise ``UnknownName``."""
        names = tuple(f.name for f in fields(self))
        for key in overrides:
            if key not in names:
                raise UnknownName("controller parameter", key, names)
        return replace(self, **overrides)
