"""Seeded random reaches, generated as a user would generate them (issue 13's benchmark set).

``generate(robot_name, seed)`` is pure: the same seed gives the same reaches,
bit for bit (numpy's PCG64 seeded per reach, deterministic SciPy minimisers,
Pinocchio and MuJoCo). Each reach draws from its own generator, seeded
``[seed, robot, kind, index]``, so one reach can be regenerated alone and a
change to one kind leaves the others as they were.

Kinds (``KINDS`` gives the counts per robot):

- ``random_home`` / ``random_pair``: the target is the TCP at a random
  configuration within the limits (so reachable), from home / from another
  random configuration.
- ``singular_start`` / ``singular_goal``: the start / goal configuration has
  the masked Jacobian's smallest singular value ``sigma_min`` below the guard
  threshold 0.05, found by minimising ``(log sigma_min - log s*)^2`` from a
  random configuration, ``s*`` drawn log-uniformly: two reaches in three in
  [1e-3, 0.05], one in three in [1e-5, 1e-3].
- ``max_reach``: the TCP at 93-99 % of the arm's largest distance from joint 2.
- ``boundary``: start and goal each with two or three joints within
  0.01-0.1 rad of a limit (boundary to boundary).
- ``pose_random`` / ``pose_singular_start`` / ``pose_singular_goal``: full-pose
  tasks (position and orientation), the 6-row ``sigma_min`` for the singular ones.
- planar2 only, ``outside`` / ``hole``: unreachable targets beyond the stretched
  radius / inside the disc that joint 2's limit leaves at the base, with
  ``expect = "closest"`` and the true closest distance ``residual`` computed
  numerically (multi-start bounded minimisation of the distance over the joint box;
  checked against the annulus formula ``rrc.suite.task_file.planar_residual``).

Any other arm, given as a ``.toml`` robot file, gets the spatial kinds (a planar arm
planar2's reachable ones, ``kinds_of``); its reach ids and seeds come from the arm's
``name``, so the same file anywhere gives the same reaches (``canonical`` names a shipped
arm's own file by the arm).

Every start and every goal configuration is collision-free: no MuJoCo contact of
an arm geom with anything (table, floor, itself) in the robot's default scene
(``rrc.scenes.contacts``). Every configuration keeps 1e-3 rad inside the limits.
Half the kinds start at home, so an arm whose home touches anything is refused
(``check_home``: give its robot file a collision-free ``home``).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from functools import cache
from typing import Any

import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from rrc.common.errors import InvalidInput, RrcError, UnknownName
from rrc.law.names import TASK_ROWS
from rrc.models import Kinematics, Robot, load_robot
from rrc.models.names import ROBOT_NAMES
from rrc.scenes.contacts import ContactCounter
from rrc.scenes.simulation import Simulation

#: The guard threshold the singular kinds are generated below [m/rad].
SIGMA_GUARD = 0.05
#: Timeout of every reach [s] (issue 13: 6 s, planar2 15 s; the other shipped arms 6 s).
DURATIONS = {"planar2": 15.0, "panda": 6.0, "ur5": 6.0, "ur10": 6.0, "z1": 6.0, "so100": 6.0}
#: Kinds and how many reaches of each, per robot, in generation order.
KINDS: dict[str, tuple[tuple[str, int], ...]] = {
    "panda": (("random_home", 25), ("random_pair", 35), ("singular_start", 25),
              ("singular_goal", 25), ("max_reach", 20), ("boundary", 20), ("pose_random", 20),
              ("pose_singular_start", 5), ("pose_singular_goal", 5)),
    "planar2": (("random_home", 10), ("random_pair", 15), ("singular_start", 10),
                ("singular_goal", 10), ("boundary", 10), ("outside", 25), ("hole", 20)),
}
KINDS["ur5"] = KINDS["panda"]
# The other shipped arms take the spatial kinds (not in the benchmark's default set,
# rrc.bench.random_bench.ROBOTS; so100's pose kinds ask 6 rows of a 5-joint arm).
for _name in ("ur10", "z1", "so100"):
    KINDS[_name] = KINDS["panda"]
#: The kinds of any other arm (a robot file): a spatial arm's, or planar2's reachable ones
#: (the unreachable kinds' targets are drawn from planar2's two-link geometry).
SPATIAL_KINDS = KINDS["panda"]
PLANAR_KINDS = tuple((kind, count) for kind, count in KINDS["planar2"]
                     if kind not in ("outside", "hole"))
#: Default seed of the benchmark set (chosen once, before any result was seen).
DEFAULT_SEED = 20261218
#: Kinds whose target is unreachable.
UNREACHABLE_KINDS = ("outside", "hole")
#: A configuration keeps this far inside every joint limit [rad].
INSIDE = 1e-3
#: The smallest start-to-target distance of a reachable reach [m] (no trivial reaches).
MIN_TRAVEL = 0.05
_ATTEMPTS = 400


@dataclass(frozen=True)
class RandomReach:
    """One generated reach.

    Attributes:
        id: ``<robot>-<kind>-<index>``, unique in a set.
        robot: Robot name.
        kind: One of ``KINDS[robot]``'s names.
        mask: Task mask (``planar_xy``, ``position`` or ``pose``).
        start: Start joint positions [rad].
        target: Target TCP position [m], world frame.
        rpy: Target roll, pitch, yaw [rad] (``pose`` only), else None.
        expect: ``reach`` or ``closest`` (unreachable: converge to ``residual``).
        residual: True closest distance [m] of an unreachable target, else None.
        duration: Timeout [s].
        start_sigma: Masked ``sigma_min`` at the start [m/rad or 1].
        goal_sigma: Masked ``sigma_min`` at ``goal_q``, None when unreachable.
        goal_q: The configuration the target was taken from [rad], None when unreachable.
        seed: The benchmark seed it was generated from.
    """

    id: str
    robot: str
    kind: str
    mask: str
    start: tuple[float, ...]
    target: tuple[float, float, float]
    rpy: tuple[float, float, float] | None
    expect: str
    residual: float | None
    duration: float
    start_sigma: float
    goal_sigma: float | None
    goal_q: tuple[float, ...] | None
    seed: int

    @property
    def singular(self) -> bool:
        """The start or the goal lies below the guard threshold."""
        return self.start_sigma < SIGMA_GUARD or (self.goal_sigma is not None
                                                  and self.goal_sigma < SIGMA_GUARD)

    def as_json(self) -> dict[str, Any]:
        """JSON-ready (lists for tuples)."""
        return {key: list(value) if isinstance(value, tuple) else value
                for key, value in asdict(self).items()}

    @staticmethod
    def from_json(data: dict[str, Any]) -> RandomReach:
        """The reach ``as_json`` wrote."""
        values = dict(data)
        for key in ("start", "target", "rpy", "goal_q"):
            if values.get(key) is not None:
                values[key] = tuple(float(x) for x in values[key])
        return RandomReach(**values)


class _Arm:
    """What the generator needs of one robot: kinematics, sigma, collisions."""

    def __init__(self, robot: Robot, spec: str):
        self.robot = robot
        self.spec = spec  # how ``load_robot`` names it: a shipped arm or a robot file
        self.kinematics = Kinematics(robot)
        self.lower = robot.lower + INSIDE
        self.upper = robot.upper - INSIDE
        self.contacts = None if robot.planar else ContactCounter(Simulation(robot))
        self.shoulder = 1 if robot.nq > 2 else 0  # joint 2's origin (planar: the base)

    def uniform(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lower, self.upper)

    def sigma_min(self, q: np.ndarray, mask: str) -> float:
        jacobian = self.kinematics.tcp_jacobian(q)[list(TASK_ROWS[mask])]
        return float(np.linalg.svd(jacobian, compute_uv=False)[-1])

    def free(self, q: np.ndarray) -> bool:
        """No arm contact at ``q`` and strictly inside the limits."""
        if not (np.all(q >= self.lower) and np.all(q <= self.upper)):
            return False
        return self.contacts is None or not self.contacts.touching(q)

    def tcp(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.kinematics.tcp_pose(q)

    def reach_distance(self, q: np.ndarray) -> float:
        """TCP distance from joint 2's origin [m]."""
        model, data = self.kinematics.model, self.kinematics.data
        position, _ = self.tcp(q)  # runs forward kinematics: oMi is current
        return float(np.linalg.norm(position - data.oMi[self.shoulder + 1].translation)) \
            if model.njoints > self.shoulder + 1 else float(np.linalg.norm(position))

    def minimise(self, cost: Callable[[np.ndarray], float], q0: np.ndarray) -> np.ndarray:
        result = minimize(cost, q0, method="L-BFGS-B", bounds=list(zip(self.lower, self.upper,
                                                                         strict=True)),
                          options={"maxiter": 200})
        return np.clip(result.x, self.lower, self.upper)


def is_shipped(robot: str) -> bool:
    """True for an arm of ``KINDS`` (named), False for a robot file."""
    return robot in KINDS


def canonical(robot: str) -> str:
    """``robot`` as the reaches name it.

    A shipped arm's own file (``models/robots/z1.toml``) as the arm's name, so that it
    gets the shipped arm's reaches; any other robot file as given.
    """
    if is_shipped(robot) or not str(robot).endswith(".toml"):
        return robot
    name = load_robot(robot).name
    return name if is_shipped(name) and load_robot(name) is load_robot(robot) else robot


def kinds_of(robot: str, field: str = "robot") -> tuple[tuple[str, int], ...]:
    """The kinds and counts of ``robot``: a shipped arm's ``KINDS``, else by its shape.

    Raises:
        UnknownName: ``robot`` is neither a shipped arm nor a ``.toml`` robot file (a
            URDF/MJCF gets one for its TCP: docs/robots.md); ``field`` names it.
        RobotFileError: A bad robot file (one line, naming it).
    """
    if is_shipped(robot):
        return KINDS[robot]
    if not str(robot).endswith(".toml"):
        raise UnknownName(field, str(robot), (*KINDS, "a .toml robot file"))
    return PLANAR_KINDS if load_robot(robot).planar else SPATIAL_KINDS


def reach_label(robot: str) -> str:
    """How reach ids name ``robot``: its name (a robot file's, ``-`` as ``_``)."""
    return robot if is_shipped(robot) else load_robot(robot).name.replace("-", "_")


def _robot_key(robot: str) -> int:
    """``robot``'s part of each reach's seed.

    Its index among the shipped arms, else a stable hash of its name: the same arm
    file anywhere gives the same reaches.
    """
    if robot in ROBOT_NAMES:
        return ROBOT_NAMES.index(robot)
    return 1000 + zlib.crc32(load_robot(robot).name.encode()) % 1_000_000


def _duration(robot: str) -> float:
    """Each reach's timeout [s]: ``DURATIONS``, else 6 s (15 s for a planar arm)."""
    if robot in DURATIONS:
        return DURATIONS[robot]
    return 15.0 if load_robot(robot).planar else 6.0


@cache
def _arm(name: str) -> _Arm:
    return _Arm(load_robot(name), name)


def check_home(name: str, field: str = "robot") -> None:
    """``InvalidInput`` naming ``field`` when ``name``'s home touches anything.

    Half the kinds start at home; from a home in contact every such reach would
    start in contact, and its measured speeds and contacts would describe the
    collision, not the controller (UR3's URDF, no home given: all zeros, the arm
    stretched flat, its wrist in the table).
    """
    arm = _arm(canonical(name))
    if arm.contacts is None:
        return
    pairs, _ = arm.contacts.contacts_at(np.array(arm.robot.home))
    if pairs:
        touching = ", ".join(f"{a} - {b}" for a, b in list(dict.fromkeys(pairs))[:3])
        raise InvalidInput(field, f"{arm.robot.name}'s home touches {touching}: the reaches "
                                  f"that start at home would start in contact (give the "
                                  f"robot file a collision-free home)")


@cache
def max_reach(name: str) -> float:
    """The arm's largest TCP distance from joint 2's origin [m] (multi-start maximisation)."""
    arm = _arm(name)
    rng = np.random.default_rng([DEFAULT_SEED, 99])
    best = 0.0
    for _ in range(12):
        q = arm.minimise(lambda q: -arm.reach_distance(q), arm.uniform(rng))
        best = max(best, arm.reach_distance(q))
    return best


def closest_distance(name: str, target: np.ndarray, starts: int = 48) -> float:
    """Distance [m] from ``target`` to the closest TCP position within the joint limits.

    Multi-start bounded minimisation (L-BFGS-B) of ``|p_tcp(q) - target|^2`` from a
    deterministic grid over the first two joints (the rest at the box centre).
    """
    arm = _arm(name)
    target = np.asarray(target, dtype=float)

    def cost(q: np.ndarray) -> float:
        difference = arm.tcp(q)[0] - target
        return float(difference @ difference)

    lower, upper = arm.robot.lower, arm.robot.upper  # the true limits, not the inner box
    centre = 0.5 * (lower + upper)
    side = max(2, int(math.sqrt(starts)))
    best = math.inf
    for a in np.linspace(lower[0], upper[0], side):
        for b in np.linspace(lower[1], upper[1], side):
            q0 = centre.copy()
            q0[0], q0[1] = a, b
            result = minimize(cost, q0, method="L-BFGS-B",
                              bounds=list(zip(lower, upper, strict=True)),
                              options={"maxiter": 500, "ftol": 1e-15, "gtol": 1e-12})
            best = min(best, float(result.fun))
    return math.sqrt(max(best, 0.0))


def _singular(arm: _Arm, rng: np.random.Generator, mask: str, index: int) -> np.ndarray | None:
    """A collision-free configuration with ``sigma_min`` near a drawn level below the guard."""
    low, high = (1e-5, 1e-3) if index % 3 == 2 else (1e-3, SIGMA_GUARD)
    level = math.exp(rng.uniform(math.log(low), math.log(high)))
    for _ in range(40):
        q = arm.minimise(lambda q: (math.log(max(arm.sigma_min(q, mask), 1e-300))
                                    - math.log(level)) ** 2, arm.uniform(rng))
        sigma = arm.sigma_min(q, mask)
        if sigma < SIGMA_GUARD and level / 3 <= sigma <= 3 * level and arm.free(q):
            return q
    return None


def _near_max_reach(arm: _Arm, rng: np.random.Generator) -> np.ndarray | None:
    reach = max_reach(arm.spec)
    goal = rng.uniform(0.93, 0.99) * reach
    for _ in range(40):
        q = arm.minimise(lambda q: (arm.reach_distance(q) - goal) ** 2, arm.uniform(rng))
        if abs(arm.reach_distance(q) - goal) < 1e-3 and arm.free(q):
            return q
    return None


def _on_boundary(arm: _Arm, rng: np.random.Generator) -> np.ndarray | None:
    n = arm.robot.nq
    for _ in range(_ATTEMPTS):
        q = arm.uniform(rng)
        count = 1 if n <= 2 else int(rng.integers(2, 4))
        for j in rng.choice(n, size=count, replace=False):
            gap = rng.uniform(0.01, 0.1)
            q[j] = arm.robot.lower[j] + gap if rng.random() < 0.5 else arm.robot.upper[j] - gap
        if arm.free(q):
            return q
    return None


def _free_uniform(arm: _Arm, rng: np.random.Generator) -> np.ndarray:
    for _ in range(_ATTEMPTS):
        q = arm.uniform(rng)
        if arm.free(q):
            return q
    raise RrcError(f"no collision-free configuration of {arm.robot.name} in "
                       f"{_ATTEMPTS} draws")


def _unreachable_target(arm: _Arm, rng: np.random.Generator, kind: str) -> np.ndarray:
    """planar2: a target beyond the stretched radius, or inside the folded radius."""
    kinematics = arm.kinematics
    outer = float(np.linalg.norm(kinematics.tcp_pose(np.zeros(2))[0]))
    fold = min(abs(arm.robot.lower[1]), abs(arm.robot.upper[1]))
    inner = float(np.linalg.norm(kinematics.tcp_pose(np.array([0.0, fold]))[0]))
    radius = rng.uniform(outer + 0.02, outer + 1.0) if kind == "outside" \
        else rng.uniform(0.0, inner - 0.02)
    angle = rng.uniform(-math.pi, math.pi)
    return np.array([radius * math.cos(angle), radius * math.sin(angle), 0.0])


def _one(name: str, kind: str, index: int, seed: int) -> RandomReach:
    robot = load_robot(name)
    arm = _arm(name)
    kinds = kinds_of(name)
    kind_index = [k for k, _ in kinds].index(kind)
    rng = np.random.default_rng([seed, _robot_key(name), kind_index, index])
    mask = "planar_xy" if robot.planar else ("pose" if kind.startswith("pose") else "position")
    home = np.array(robot.home)
    for _ in range(_ATTEMPTS):
        start, goal = None, None
        if kind in UNREACHABLE_KINDS:
            start = home if index % 2 == 0 else _free_uniform(arm, rng)
        elif kind in ("random_home",):
            start, goal = home, _free_uniform(arm, rng)
        elif kind in ("random_pair", "pose_random"):
            start = home if kind == "pose_random" and index % 2 == 0 else _free_uniform(arm, rng)
            goal = _free_uniform(arm, rng)
        elif kind.endswith("singular_start"):
            start, goal = _singular(arm, rng, mask, index), _free_uniform(arm, rng)
        elif kind.endswith("singular_goal"):
            start = home if index % 2 == 0 else _free_uniform(arm, rng)
            goal = _singular(arm, rng, mask, index)
        elif kind == "max_reach":
            start = home if index % 2 == 0 else _free_uniform(arm, rng)
            goal = _near_max_reach(arm, rng)
        elif kind == "boundary":
            start, goal = _on_boundary(arm, rng), _on_boundary(arm, rng)
        else:
            raise UnknownName("kind", kind, [k for k, _ in kinds])
        if start is None or (goal is None and kind not in UNREACHABLE_KINDS):
            continue
        start_position = arm.tcp(start)[0]
        rpy = None
        residual = None
        if kind in UNREACHABLE_KINDS:
            target = _unreachable_target(arm, rng, kind)
            residual = closest_distance(name, target)
            goal_sigma = None
        else:
            position, rotation = arm.tcp(goal)
            target = position
            if mask == "pose":
                rpy = tuple(float(x) for x in pin.rpy.matrixToRpy(rotation))
            elif np.linalg.norm(position - start_position) < MIN_TRAVEL:
                continue
            goal_sigma = arm.sigma_min(goal, mask)
        return RandomReach(
            id=f"{reach_label(name)}-{kind}-{index:03d}", robot=name, kind=kind, mask=mask,
            start=tuple(float(x) for x in start),
            target=tuple(float(x) for x in target), rpy=rpy,
            expect="closest" if residual is not None else "reach", residual=residual,
            duration=_duration(name), start_sigma=arm.sigma_min(start, mask),
            goal_sigma=goal_sigma,
            goal_q=None if goal is None else tuple(float(x) for x in goal), seed=seed)
    raise RrcError(f"could not generate {name} {kind} #{index} in {_ATTEMPTS} attempts")


def generate(robot_name: str, seed: int = DEFAULT_SEED, kinds: Iterable[str] | None = None,
             per_kind: int | None = None) -> list[RandomReach]:
    """The random reaches of one robot for ``seed`` (see the module docstring).

    Args:
        robot_name: A shipped arm (``KINDS``; the benchmark's set is ``planar2``,
            ``panda`` and ``ur5``) or a robot file (``kinds_of``).
        seed: Benchmark seed, an integer >= 0.
        kinds: Only these kinds (default: all of ``kinds_of(robot_name)``).
        per_kind: At most this many reaches of each kind (the first ones: the same
            reaches as in the full set), for tiny settings; default all.

    Raises:
        InvalidInput: An unknown robot or kind, a negative seed, ``per_kind < 1``, or a
            home that touches anything (``check_home``).
        RobotFileError: A bad robot file.
    """
    robot_name = canonical(robot_name)
    robot_kinds = kinds_of(robot_name)
    check_seed(seed)
    check_home(robot_name)
    names = [k for k, _ in robot_kinds]
    wanted = None if kinds is None else list(kinds)
    for kind in wanted or ():
        if kind not in names:
            raise UnknownName("kind", kind, names)
    if per_kind is not None and (isinstance(per_kind, bool) or not isinstance(per_kind, int)
                                 or per_kind < 1):
        raise InvalidInput("per_kind", f"must be an integer >= 1 (got {per_kind!r})")
    return [_one(robot_name, kind, i, seed) for kind, count in robot_kinds
            if wanted is None or kind in wanted
            for i in range(count if per_kind is None else min(count, per_kind))]


def check_seed(seed: object) -> int:
    """``seed`` if it is an integer >= 0 (what numpy's generators take), else ``InvalidInput``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InvalidInput("--seed", f"must be an integer >= 0 (got {seed!r})")
    return seed


def parse_id(reach_id: str) -> tuple[str, str, int]:
    """``(robot, kind, index)`` of a reach id ``<robot>-<kind>-<index>``.

    Raises:
        InvalidInput: Not the id of a reach this generator makes.
    """
    robot, _, rest = str(reach_id).partition("-")
    kind, _, index = rest.rpartition("-")
    # A robot file's arm is named by its own name: its kinds are a spatial or planar arm's.
    known = dict(KINDS[robot]) if robot in KINDS else {**dict(PLANAR_KINDS),
                                                      **dict(SPATIAL_KINDS)}
    if not robot or kind not in known or not index.isdigit() or int(index) >= known[kind]:
        shown = repr(reach_id) if len(repr(reach_id)) <= 40 else repr(reach_id)[:37] + "..."
        raise InvalidInput("reach id", f"{shown} is not <robot>-<kind>-<index> of a generated "
                                       f"reach (e.g. panda-random_pair-011; robots: "
                                       f"{', '.join(KINDS)} or a robot file's arm)")
    return robot, kind, int(index)


def reach_by_id(reach_id: str, seed: int = DEFAULT_SEED) -> RandomReach:
    """The one reach ``reach_id`` of the set for ``seed``, generated alone (about a second).

    Each reach has its own generator, so it is the same reach as in ``generate``'s list.
    """
    robot, kind, index = parse_id(reach_id)
    return _one(robot, kind, index, check_seed(seed))
