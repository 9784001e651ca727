"""A suite for any arm, generated from its model: ``rrc gauntlet``.

`generate_gauntlet` finds the arm's singular configurations
(`rrc.models.singularities.find_singularities`) and builds reaches of six kinds:

- ``reach``: from home to the TCP pose (or position) of a seeded configuration
  (home plus uniform offsets), the line there clear of singularities;
- ``start``: from a singular configuration to the pose of a nearby one;
- ``cross``: from ``q_s - a n`` to the pose at ``q_s + a n``, ``n`` the joint direction
  across the singular set (`rrc.models.reachability.crossing_direction`), ``a`` =
  `CROSS_OFFSET`: the configuration goes through the singularity;
- ``approach``: from ``q_s + APPROACH_FROM n`` to the pose nearest the set (``APPROACH_STEPS``)
  where sigma_min is still ``APPROACH_SIGMA``;
- ``outside``: a position beyond the reach (``OUTSIDE_FACTOR`` x reach from the first
  joint, in front and above the table), ``expect = "closest"`` with its residual
  computed numerically (`rrc.models.reachability.closest_reachable`);
- ``hold``: hold the pose at a singular configuration near home (home with the involved
  joints moved onto the singular set), one per family.

Every reach is checked on the model before it is kept, never by running a controller:

- its start and goal configurations are collision free in the arm's scene (table and
  floor, `rrc.planners.prm.CollisionChecker`), and no two arm links the collision
  dampers watch are closer than their safety distance (`ARM_CLEARANCE`: below it the
  dampers push the pair apart, so a hold there drifts and a goal there is left);
- the straight TCP line from the start to the target (what a resolved-rate law asks
  of the arm) is tracked by clipped damped least squares
  (`rrc.models.reachability.track_line`) to `DESCENT_TOLERANCE`, through collision-free
  configurations at least `LIMIT_MARGIN` inside the limits, the goal configuration
  `GOAL_LIMIT_MARGIN` inside (where the guarded law's limit avoidance begins);
- the goal's sigma_min is at least `GOAL_SIGMA` (an approach's `APPROACH_SIGMA`), out
  of the band where the law's damping slows the convergence, and a plain reach's line
  stays above `PATH_SIGMA`, out of the singularity guard's band;
- an outside target's closest point is where a bounded local descent from home ends
  (no local minimum on the way), and a task-space pursuit from home (clipped damped
  least squares on the position error, as a resolved-rate law moves) ends within half
  the residual tolerance of it (no joint limit stopping it short);
- a hold's posture pull along the law's numerically-null directions is at most
  `HOLD_NULL_PULL`.

The thresholds come from the guarded law's default parameters (`ControllerParams`).
A candidate that fails is replaced by the next seeded one; a kind short of candidates
is made up with reachable targets (the file's header says so). The same robot, mask,
count and seed give the same file.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from rrc.common.errors import InvalidInput
from rrc.law.params import ControllerParams
from rrc.models.blas import single_threaded
from rrc.models.kinematics import Kinematics
from rrc.models.robot import Robot

MASKS = ("position", "pose")
DEFAULT_COUNT = 12
DEFAULT_STARTS = 32
#: Most reaches and finder starts a gauntlet takes.
MAX_COUNT = 500
MAX_STARTS = 2000
#: Joint offset across the singular set of a ``cross`` reach, each side [rad or m].
CROSS_OFFSET = 0.3
#: ``approach``: the start along the crossing direction [rad or m].
APPROACH_FROM = 0.6
#: ``start``: the goal configuration is the singular one plus uniform offsets this big [rad].
START_SPREAD = 0.6
#: ``reach``: the goal is home plus uniform offsets of up to ``REACH_SPREAD`` of each
#: joint's half range, at most ``MAX_SPREAD`` [rad or m], clipped to the limits.
REACH_SPREAD, MAX_SPREAD = 0.6, 1.2
#: ``outside``: the target's distance from the first joint, in reaches.
OUTSIDE_FACTOR = 1.3
#: Timeouts of the reaches [s]: four times the checked path's joint travel at the caps
#: plus 3 s, within these (a reach ends when it has settled: the timeout costs nothing
#: when it is met).
MIN_DURATION, MAX_DURATION = 5.0, 12.0
#: The shortest timeout of a reach from or past a singularity, or to an unreachable target
#: (whose closest point is singular) [s]: the guarded law slows there, and a redundant
#: arm's path may pass closer to the set than the checked line (a panda approach reached
#: at 9.5 s, passing sigma 0.004 where the line kept 0.024).
SINGULAR_DURATION = 12.0
#: Goals' smallest singular value (the reach's mask) at least this: twice the guarded
#: law's ``sigma_damping``, below which its damping slows the convergence along the thin
#: direction (rate ``gain sigma^2 / (sigma^2 + damping^2)``: 0.1 /s at sigma 0.006).
GOAL_SIGMA = 2.0 * ControllerParams().sigma_damping
#: A plain ``reach``'s line stays out of the singularity guard's band (``sigma_guard``),
#: with a margin: the guard bends the path where it acts.
PATH_SIGMA = 1.2 * ControllerParams().sigma_guard
#: An ``approach`` goal's: it sits where the damping begins.
APPROACH_SIGMA = 0.8 * ControllerParams().sigma_damping
#: Distances from the singular set an ``approach`` goal is tried at, nearest first [rad].
APPROACH_STEPS = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4)
#: Singular configurations used stay this far inside the joint limits [rad or m].
LIMIT_MARGIN = 0.05
#: A goal configuration stays the guarded law's ``limit_margin`` inside the limits (where
#: its joint-limit avoidance begins) [rad or m].
GOAL_LIMIT_MARGIN = ControllerParams().limit_margin
#: Largest position [m] and orientation [rad] error the descent check accepts.
DESCENT_TOLERANCE = (1e-5, 1e-4)
#: Distance the arm keeps from table and floor in the checks [m].
CLEARANCE = 0.01
#: Distance two arm links keep in the checks [m]: the collision dampers' safety distance,
#: below which they push the pair apart (a hold there would drift, a goal be left).
ARM_CLEARANCE = ControllerParams().collision_safety
#: A goal must lie at least this many reaches from its start's TCP.
MIN_TRAVEL = 0.1
#: Seeded configurations about home tried for the file's start when home will not do.
START_TRIES = 200
#: Candidates drawn per kept reach before the kind is given up.
TRIES = 12
#: Hold tolerances [m, rad] and duration [s] (the committed singular suites').
HOLD = (2e-4, 2e-3, 1.0)
#: A hold's configuration: home with the involved joints on the singular set
#: (`rrc.models.singularities.singular_near`), where the posture pulls along the law's
#: numerically-null directions by at most this [rad/s] (`_Builder._null_pull`).
HOLD_NULL_PULL = 0.05
#: ``closest``: the residual tolerance, at least 1 mm or this fraction of the residual. The
#: closest point of an outside target is singular (the workspace's boundary), and a damped
#: law's last approach to it slows as sigma -> 0: within 50 um of the residual on 11 of
#: the 12 outside reaches of the shipped arms, but 3.4 mm short of 0.288 m on one of the
#: panda's (stalled at sigma 0.005, the target 48 degrees above the shoulder).
RESIDUAL_FRACTION = 0.02
#: Seeded starts of the multi-start search for an outside target's closest point (besides
#: where the descents from home end).
CLOSEST_STARTS = 6
#: ``closest``: the stall window [s] (twice the default): an arm swinging through its
#: stretched singularity at the boundary bounces by up to 10 mm before it settles (the
#: ur10 at 1.3 reaches: 0.4134, 0.4217, then 0.4116 m), and the expectation holds over the
#: window before the stall.
CLOSEST_STALL_TIME = 1.0
#: Iterations of the task-space pursuit of an outside target (clipped damped least squares).
PURSUIT_ITERATIONS = 1500
#: Claim ``sigma_below`` on reaches starting where the masked sigma_min is below 1e-6.
SINGULAR_CLAIM = 1e-5
ROUND = 6  # decimals of the targets and angles written


@dataclass(frozen=True)
class GauntletReach:
    """One generated reach (the fields of a suite's ``[[reach]]``)."""

    name: str
    kind: str
    note: str
    expect: str = "reach"
    target: tuple[float, ...] | None = None
    rpy: tuple[float, ...] | None = None
    start: tuple[float, ...] | None = None
    duration: float = 4.0
    residual: float | None = None
    residual_tolerance: float | None = None
    stall_time: float | None = None
    sigma_below: float | None = None
    position_tolerance: float | None = None
    orientation_tolerance: float | None = None


@dataclass(frozen=True)
class Gauntlet:
    """A generated suite: the arm, its mask, the singular configurations and the reaches."""

    robot: Robot
    mask: str
    seed: int
    count: int
    singularities: tuple = ()
    reaches: tuple[GauntletReach, ...] = ()
    skipped: dict[str, int] = field(default_factory=dict)
    home_free: bool = True
    start: tuple[float, ...] | None = None
    rejected: dict[str, int] = field(default_factory=dict)


def default_mask(robot: Robot) -> str:
    """``planar_xy`` for a planar arm, ``pose`` with 6 joints or more, else ``position``."""
    if robot.planar:
        return "planar_xy"
    return "pose" if robot.nq >= 6 else "position"


@single_threaded
def generate_gauntlet(robot: Robot, mask: str | None = None, count: int = DEFAULT_COUNT,
                      seed: int = 0, starts: int = DEFAULT_STARTS) -> Gauntlet:
    """The gauntlet of `robot` (see the module docstring).

    Args:
        robot: The arm.
        mask: ``position`` or ``pose`` (a planar arm: ``planar_xy`` only); default
            `default_mask`.
        count: Number of reaches.
        seed: Seed of every draw (the singularity search's starts too).
        starts: Starts of the singularity search.

    Raises:
        InvalidInput: A mask the arm cannot take, or count/starts out of range.
    """
    from rrc.control.collision import CollisionModel
    from rrc.models.singularities import find_singularities
    from rrc.planners.prm import CollisionChecker

    mask = mask or default_mask(robot)
    allowed = ("planar_xy",) if robot.planar else MASKS
    if mask not in allowed:
        raise InvalidInput("--mask", f"unknown {mask!r} for {robot.name}; allowed: "
                                     f"{', '.join(allowed)}")
    if not 1 <= count <= MAX_COUNT:
        raise InvalidInput("--count", f"must be 1 to {MAX_COUNT} (got {count})")
    if not 1 <= starts <= MAX_STARTS:
        raise InvalidInput("--starts", f"must be 1 to {MAX_STARTS} (got {starts})")
    found = find_singularities(robot, mask, starts=starts, seed=seed, margin=LIMIT_MARGIN)
    defaults = ControllerParams()
    builder = _Builder(robot, mask, seed, Kinematics(robot),
                       CollisionChecker(robot, clearance=CLEARANCE),
                       CollisionModel(robot, defaults.collision_influence,
                                      defaults.collision_safety, defaults.collision_speed))
    singular = [s for s in found if builder.free(s.q)]
    reaches, skipped = builder.build(count, singular)
    if not reaches:
        raise InvalidInput("--robot", f"no reach of {robot.name} passed the checks"
                                      + ("" if builder.free(robot.home) else
                                         " (its home configuration touches the table, the "
                                         "floor or itself: give the robot file a home)"))
    return Gauntlet(robot=robot, mask=mask, seed=seed, count=count,
                    singularities=tuple(found), reaches=tuple(reaches), skipped=skipped,
                    home_free=builder.free(robot.home), rejected=builder.rejected,
                    start=None if np.array_equal(builder.start, robot.home)
                    else tuple(float(x) for x in builder.start))


def _allocation(count: int, singular: bool) -> dict[str, int]:
    """How many reaches of each kind: a quarter reachable, a sixth outside, an eighth holds."""
    holds = max(1, round(count / 8)) if singular and count >= 4 else 0
    outside = max(1, round(count / 6)) if count >= 3 else 0
    reach = max(1, round(count / 4))
    rest = count - holds - outside - reach
    if not singular or rest < 0:
        return {"reach": count - outside, "outside": outside}
    return {"reach": reach, "singular": rest, "outside": outside, "hold": holds}


class _Builder:
    """Draws and checks the candidates of one gauntlet."""

    def __init__(self, robot: Robot, mask: str, seed: int, kinematics: Kinematics,
                 checker: object, dampers: object):
        from rrc.models.dimensions import dimensions, table_top

        self.robot, self.mask, self.kinematics, self.checker = robot, mask, kinematics, checker
        self.dampers = dampers
        self.rng = np.random.default_rng(seed)
        self.size = dimensions(robot)
        self.table_top = -math.inf if robot.planar else table_top(robot)
        self.pose = mask == "pose"
        self.rejected: dict[str, int] = {}
        self.start = self._start()

    def _start(self) -> np.ndarray:
        """Where the reachable and outside reaches start: home if it is fit, else near it.

        Home if it is free and out of the damped band; else the nearest seeded
        configuration about home that is (a source's mid-range home can be singular or
        touch the floor: a UR's stretched zero).
        """
        robot = self.robot
        mask = self._reach_mask(() if self.pose else None)
        if self.free(robot.home) and _sigma(self.kinematics, robot.home, mask) >= GOAL_SIGMA:
            return robot.home.copy()
        rng = np.random.default_rng(int(self.rng.integers(2**31)))
        spread = np.minimum(REACH_SPREAD * (robot.upper - robot.lower) / 2.0, MAX_SPREAD)
        candidates = np.clip(robot.home + rng.uniform(-spread, spread, (START_TRIES, robot.nq)),
                             robot.lower, robot.upper)
        order = np.argsort(np.linalg.norm(candidates - robot.home, axis=1))
        for q in candidates[order]:
            if self.free(q) and _sigma(self.kinematics, q, mask) >= GOAL_SIGMA:
                return q
        return robot.home.copy()

    # --- checks -----------------------------------------------------------------

    def free(self, q: np.ndarray) -> bool:
        """Inside the limits, collision free (table, floor, itself), links `ARM_CLEARANCE` apart."""
        robot = self.robot
        inside = bool(np.all((robot.lower <= q) & (q <= robot.upper)))
        return (inside and not self.checker.in_collision(q)
                and self.dampers.arm_clearance(q)[0] >= ARM_CLEARANCE)

    def goal(self, q: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...] | None,
                                           np.ndarray, np.ndarray | None]:
        """The written (rounded) target and rpy at `q`, and the position and rotation they give."""
        position, rotation = self.kinematics.tcp_pose(q)
        if self.robot.planar:
            target = (round(float(position[0]), ROUND), round(float(position[1]), ROUND), 0.0)
            return target, None, np.array(target), None
        target = tuple(round(float(x), ROUND) for x in position)
        if not self.pose:
            return target, None, np.array(target), None
        rpy = tuple(round(float(x), ROUND) for x in pin.rpy.matrixToRpy(rotation))
        return target, rpy, np.array(target), pin.rpy.rpyToMatrix(np.array(rpy))

    def reachable(self, start: np.ndarray, goal: np.ndarray, goal_sigma: float = 0.0,
                  path_sigma: float = 0.0, shortest: float = MIN_DURATION) -> tuple | None:
        """The written target of `goal`'s pose, if the straight line to it is trackable.

        `start` and `goal` are free, the goal's sigma_min (the reach's mask) is at least
        `goal_sigma`, the TCP travels at least `MIN_TRAVEL` reaches, and the straight
        TCP line from start to target is tracked (`rrc.models.reachability.track_line`)
        through free configurations to the target, sigma_min at least `path_sigma` on
        the way, within `LIMIT_MARGIN` of no limit and the goal `GOAL_LIMIT_MARGIN` inside.
        Returns the target, the rpy (or None) and the reach's timeout [s].
        """
        from rrc.models.reachability import track_line

        if not (self.free(start) and self.free(goal)):
            return self._reject("start or goal touches the table, the floor or the arm")
        target, rpy, position, rotation = self.goal(goal)
        if goal_sigma > 0.0 and _sigma(self.kinematics, goal, self._reach_mask(rpy)) < goal_sigma:
            return self._reject(f"goal sigma_min below {goal_sigma:.3g}")
        start_tcp = self.kinematics.tcp_pose(start)[0]
        if np.linalg.norm(position - start_tcp) < MIN_TRAVEL * self.size.reach:
            return self._reject("goal too close to the start")
        descent = track_line(self.kinematics, start, position, rotation,
                             planar=self.robot.planar)
        if descent is None or (descent.position_error > DESCENT_TOLERANCE[0]
                or descent.orientation_error > DESCENT_TOLERANCE[1]):
            return self._reject("straight line not trackable")
        if not all(self.free(q) for q in descent.path[::2]):
            return self._reject("straight line touches")
        robot = self.robot
        margins = np.minimum(descent.path - robot.lower, robot.upper - descent.path)
        if margins.min() < LIMIT_MARGIN or np.min(margins[-1]) < GOAL_LIMIT_MARGIN:
            return self._reject("a joint at a limit on the way")
        if path_sigma > 0.0 and min(_sigma(self.kinematics, q, self._reach_mask(rpy))
                                    for q in descent.path[::3]) < path_sigma:
            return self._reject(f"line passes sigma_min below {path_sigma:.3g}")
        return target, rpy, self._duration(descent.path, shortest)

    def _reject(self, reason: str) -> None:
        """Count a rejected candidate under `reason`; None."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def _duration(self, path: np.ndarray, shortest: float = MIN_DURATION) -> float:
        """A reach's timeout [s]: the joint travel of `path` at the caps, four times, + 3 s."""
        seconds = float(np.max(np.abs(np.diff(path, axis=0)).sum(axis=0)
                               / self.robot.velocity_caps))
        return round(min(MAX_DURATION, max(shortest, 4.0 * seconds + 3.0)), 1)

    # --- kinds ------------------------------------------------------------------

    def build(self, count: int, singular: list) -> tuple[list[GauntletReach], dict[str, int]]:
        wanted = _allocation(count, bool(singular))
        reaches: list[GauntletReach] = []
        skipped: dict[str, int] = {}
        for kind, number in wanted.items():
            made = list(self._kind(kind, number, singular))
            reaches += made
            if len(made) < number:
                skipped[kind] = number - len(made)
        missing = count - len(reaches)
        if missing > 0:  # what a kind could not give, reachable targets make up
            extra = list(self._reach(missing, first=1 + sum(r.kind == "reach" for r in reaches),
                                     tries=4 * TRIES))
            reaches += extra
        return reaches, skipped

    def _kind(self, kind: str, number: int, singular: list) -> Iterator[GauntletReach]:
        if kind == "reach":
            yield from self._reach(number)
        elif kind == "outside":
            yield from self._outside(number)
        elif kind == "hold":
            yield from self._holds(number, singular)
        else:
            yield from self._singular(number, singular)

    def _reach(self, number: int, first: int = 1, tries: int = TRIES
               ) -> Iterator[GauntletReach]:
        robot = self.robot
        where = "home" if np.array_equal(self.start, robot.home) else "the start"
        made = 0
        for _ in range(number * tries):
            if made == number:
                return
            spread = np.minimum(REACH_SPREAD * (robot.upper - robot.lower) / 2.0, MAX_SPREAD)
            goal = np.clip(self.start + self.rng.uniform(-spread, spread), robot.lower,
                           robot.upper)
            checked = self.reachable(self.start, goal, GOAL_SIGMA, PATH_SIGMA)
            if checked is None:
                continue
            target, rpy, duration = checked
            yield GauntletReach(name=f"reach-{first + made}", kind="reach",
                                note=f"from {where} to the TCP " + ("pose" if rpy else "position")
                                     + f" of a seeded configuration {_vector(goal)}",
                                target=target, rpy=rpy, duration=duration)
            made += 1

    def _singular(self, number: int, singular: list) -> Iterator[GauntletReach]:
        from rrc.models.reachability import crossing_direction

        robot = self.robot
        made = 0
        order = [(kind, s) for kind in ("start", "cross", "approach") for s in
                 _one_per_family(singular)]
        order += [(kind, s) for kind in ("start", "cross", "approach") for s in singular
                  if s not in _one_per_family(singular)]
        used: dict[str, int] = {}
        for kind, s in order:
            if made == number:
                return
            normal = crossing_direction(self.kinematics, s.q, self.mask)
            what = (f"family {s.family} (joints {', '.join(s.joints) or '-'}; sigma_min "
                    f"{s.sigma_min:.1e})")
            for _ in range(TRIES if kind == "start" else 1):
                if kind == "start":
                    start = s.q.copy()
                    spread = np.minimum(START_SPREAD, robot.upper - robot.lower)
                    goal = s.q + self.rng.uniform(-spread, spread)
                    goal = np.clip(goal, robot.lower, robot.upper)
                    note = f"from the singular configuration of {what} to a nearby pose"
                elif kind == "cross":
                    start, goal = s.q - CROSS_OFFSET * normal, s.q + CROSS_OFFSET * normal
                    note = (f"across the singular set of {what}: from {CROSS_OFFSET} "
                            f"before it to the pose {CROSS_OFFSET} after it (joint "
                            f"direction {_vector(normal, 3)})")
                else:
                    sign = 1.0 if self.free(s.q + APPROACH_FROM * normal) else -1.0
                    start = s.q + sign * APPROACH_FROM * normal
                    mask = self._reach_mask(() if self.pose else None)
                    near = next((a for a in APPROACH_STEPS if _sigma(
                        self.kinematics, s.q + sign * a * normal, mask) >= APPROACH_SIGMA),
                        APPROACH_STEPS[-1])
                    goal = s.q + sign * near * normal
                    note = (f"towards the singular set of {what}: from {APPROACH_FROM} away "
                            f"to the pose {near} from it")
                checked = self.reachable(start, goal, shortest=SINGULAR_DURATION, goal_sigma=
                                         APPROACH_SIGMA if kind == "approach"
                                         else GOAL_SIGMA)
                if checked is None:
                    continue
                target, rpy, duration = checked
                used[kind] = used.get(kind, 0) + 1
                sigma = _sigma(self.kinematics, start, self._reach_mask(rpy))
                yield GauntletReach(
                    name=f"{kind}-{used[kind]}", kind=kind, note=note, target=target,
                    rpy=rpy, start=tuple(float(x) for x in start), duration=duration,
                    sigma_below=SINGULAR_CLAIM if sigma < 1e-6 else None)
                made += 1
                break

    def _reach_mask(self, rpy: tuple | None) -> str:
        if self.robot.planar:
            return "planar_xy"
        return "pose" if rpy is not None else "position"

    def _holds(self, number: int, singular: list) -> Iterator[GauntletReach]:
        from rrc.models.singularities import singular_near

        robot = self.robot
        mask = "planar_xy" if robot.planar else "pose"  # a hold keeps the full pose
        others = [s for s in singular if s not in _one_per_family(singular)]
        made, families = 0, set()
        for s in [*_one_per_family(singular), *others]:
            if made == number:
                return
            if s.family in families and len(families) < len({x.family for x in singular}):
                continue
            q, sigma = singular_near(robot, s, robot.home, self.mask, margin=LIMIT_MARGIN)
            if sigma >= 1e-6 or not self.free(q) or self._null_pull(q, mask) > HOLD_NULL_PULL:
                self._reject("hold: not singular near home, touching, or pulled along v_k")
                continue
            families.add(s.family)
            made += 1
            yield GauntletReach(
                name=f"hold-{made}", kind="hold", expect="hold",
                note=f"hold the pose at home with joints {', '.join(s.joints)} moved onto the "
                     f"singular set of family {s.family} (sigma_min {sigma:.1e})",
                start=tuple(float(x) for x in q), duration=HOLD[2], position_tolerance=HOLD[0],
                orientation_tolerance=None if robot.planar else HOLD[1],
                sigma_below=SINGULAR_CLAIM if _sigma(self.kinematics, q, mask) < 1e-6 else None)

    def _null_pull(self, q: np.ndarray, mask: str) -> float:
        """The posture pull [rad/s] along the directions the law takes for null space at `q`.

        The guarded law moves its posture through the directions of singular value below
        ``pinv_eps`` as through null space; at an exact singularity that includes the
        thin direction v_k, and a pull along it slides the arm off the held pose at up to
        the caps (second order: 9 mm in 1 s on the ur10 at wrist_2 = pi, far from home).
        """
        from rrc.models.singularities import MASK_ROWS

        params = ControllerParams()
        rows = list(MASK_ROWS[mask])
        k = min(len(rows), self.robot.nq)
        _, sigma, vt = np.linalg.svd(self.kinematics.tcp_jacobian(q)[rows])
        rank = int(np.sum(sigma[:k] >= params.pinv_eps))
        pull = params.null_gain * (self.robot.home - q)
        return float(np.abs(vt[rank:k] @ pull).max(initial=0.0))

    def _outside(self, number: int) -> Iterator[GauntletReach]:
        from scipy.optimize import minimize

        from rrc.models.reachability import closest_reachable, descend

        robot, kinematics = self.robot, self.kinematics
        origin = np.array(self.size.base_origin)
        made = 0
        for _ in range(number * TRIES):
            if made == number:
                return
            azimuth = self.rng.uniform(-math.pi / 3, math.pi / 3)
            if robot.planar:
                direction = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
            else:
                elevation = self.rng.uniform(math.radians(10), math.radians(50))
                direction = np.array([math.cos(elevation) * math.cos(azimuth),
                                      math.cos(elevation) * math.sin(azimuth),
                                      math.sin(elevation)])
            point = origin + OUTSIDE_FACTOR * self.size.reach * direction
            target = tuple(round(float(x), ROUND) for x in point)
            if robot.planar:
                target = (target[0], target[1], 0.0)
            point = np.array(target)
            rows = slice(0, 2) if robot.planar else slice(0, 3)
            local = minimize(_distance(kinematics, point, rows), self.start, jac=True,
                             method="L-BFGS-B",
                             bounds=list(zip(robot.lower, robot.upper, strict=True)),
                             options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 500})
            local_q = np.clip(local.x, robot.lower, robot.upper)
            local_distance = math.sqrt(max(float(local.fun), 0.0))
            seed = int(self.rng.integers(2**31))
            if local_distance <= 0.05 * self.size.reach or not self.free(local_q):
                self._reject("outside: reachable, or its closest point touches")
                continue
            pursuit = descend(kinematics, self.start, point, planar=robot.planar,
                              iterations=PURSUIT_ITERATIONS)
            if pursuit.position_error - local_distance > 0.5 * RESIDUAL_FRACTION * local_distance:
                self._reject("outside: a task-space pursuit stops short")
                continue  # pursued in task space (as a resolved-rate law does) it stops short
            residual, _ = closest_reachable(kinematics, point, starts=CLOSEST_STARTS,
                                            extra_starts=(local_q, pursuit.q), seed=seed)
            if local_distance - residual > 1e-4:
                self._reject("outside: a local minimum on the way")
                continue  # a descent from home stops short: a local minimum on the way
            yield GauntletReach(
                name=f"outside-{made + 1}", kind="outside", expect="closest",
                note=f"{OUTSIDE_FACTOR} reaches from the first joint: unreachable, the "
                     f"closest point {residual:.4f} m away (multi-start least squares)",
                target=target, duration=self._duration(np.array([self.start, local_q]),
                                                     SINGULAR_DURATION),
                residual=round(residual, ROUND),
                residual_tolerance=round(max(1e-3, RESIDUAL_FRACTION * residual), ROUND),
                stall_time=CLOSEST_STALL_TIME)
            made += 1


def _distance(kinematics: Kinematics, point: np.ndarray, rows: slice):
    """The squared TCP distance to `point` (over `rows`) and its gradient, of q."""

    def objective(q: np.ndarray) -> tuple[float, np.ndarray]:
        difference = (kinematics.tcp_pose(q)[0] - point)[rows]
        return (float(difference @ difference),
                2.0 * kinematics.tcp_jacobian(q)[rows].T @ difference)

    return objective


def _one_per_family(singular: list) -> list:
    """The first (most hits) singular configuration of each family."""
    seen, chosen = set(), []
    for s in singular:
        if s.family not in seen:
            seen.add(s.family)
            chosen.append(s)
    return chosen


def _sigma(kinematics: Kinematics, q: np.ndarray, mask: str) -> float:
    from rrc.models.singularities import MASK_ROWS, sigma_values

    rows = MASK_ROWS[mask]
    return float(sigma_values(kinematics, q, rows)[min(len(rows), kinematics.robot.nq) - 1])


def _vector(values: np.ndarray, digits: int = 2) -> str:
    return "[" + ", ".join(f"{x:.{digits}f}" for x in values) + "]"


# --- the file ------------------------------------------------------------------------


def gauntlet_toml(gauntlet: Gauntlet, robot_line: str, tcp: str | None = None,
                  command: str = "") -> str:
    """The suite file of `gauntlet` (``rrc suite`` reads it as it is).

    Args:
        gauntlet: What `generate_gauntlet` made.
        robot_line: The ``robot =`` value: a built-in name or a path relative to the file.
        tcp: The ``tcp =`` value (a URDF/MJCF robot), or None.
        command: The command that generated it, for the header.
    """
    robot = gauntlet.robot
    families = sorted({s.family for s in gauntlet.singularities})
    lines = [f"# Generated by: {command or 'rrc gauntlet'}",
             "# Do not edit: regenerate. Every reach was checked on the arm's model, never by",
             "# running a controller (the checks: rrc.suite.gauntlet, docs/robots.md).",
             f"# Singular configurations found ({mask_rows(gauntlet)}, seed {gauntlet.seed}): "
             f"{_plural(len(gauntlet.singularities), 'configuration')} in "
             f"{_plural(len(families), 'family', 'families')}"]
    for family in families:
        members = [s for s in gauntlet.singularities if s.family == family]
        joints = sorted({j for s in members for j in s.joints}, key=robot.joint_names.index)
        lines.append(f"#   family {family}: {_plural(len(members), 'configuration')}, "
                     f"{_plural(sum(s.hits for s in members), 'hit')}; joints "
                     f"{', '.join(joints) or '-'}; smallest sigma_min "
                     f"{min(s.sigma_min for s in members):.1e}")
    if gauntlet.skipped:
        lines.append("# Kinds short of candidates (made up with reachable targets): "
                     + ", ".join(f"{k} {v}" for k, v in gauntlet.skipped.items()))
    if len(gauntlet.reaches) < gauntlet.count:
        lines.append(f"# {len(gauntlet.reaches)} of the {gauntlet.count} reaches asked for "
                     f"passed the checks.")
    if len(gauntlet.reaches) < gauntlet.count or gauntlet.skipped:
        lines.append("# Candidates rejected: " + rejections(gauntlet))
    if not gauntlet.home_free:
        lines.append("# The home configuration touches the table, the floor or the arm itself.")
    description = (f"{robot.name}: generated gauntlet, {gauntlet.mask} mask, "
                   f"{len(gauntlet.reaches)} reaches, seed {gauntlet.seed}")
    lines += [f"description = {_string(description)}", f"robot = {_string(robot_line)}"]
    if tcp is not None:
        lines.append(f"tcp = {_string(tcp)}")
    if gauntlet.start is None:
        lines += ['controller = "guarded"', 'start = "home"', ""]
    else:
        lines += ['controller = "guarded"',
                  "# home touches the table, the floor or the arm, or is near a singularity: the",
                  "# reaches start at the nearest seeded configuration about it that is not",
                  f"start = [{', '.join(repr(x) for x in gauntlet.start)}]", ""]
    for reach in gauntlet.reaches:
        lines += ["[[reach]]", f"name = {_string(reach.name)}", f"note = {_string(reach.note)}"]
        if reach.start is not None:
            lines.append(f"start = [{', '.join(repr(x) for x in reach.start)}]")
        if reach.target is not None:
            target = reach.target[:2] if robot.planar else reach.target
            lines.append(f"target = [{', '.join(repr(x) for x in target)}]")
        if reach.rpy is not None:
            lines.append(f"rpy = [{', '.join(repr(x) for x in reach.rpy)}]")
        if reach.expect != "reach":
            lines.append(f"expect = {_string(reach.expect)}")
        for key in ("residual", "residual_tolerance", "stall_time", "position_tolerance",
                    "orientation_tolerance", "duration", "sigma_below"):
            value = getattr(reach, key)
            if value is not None:
                lines.append(f"{key} = {value!r}")
        lines.append("")
    return "\n".join(lines)


def rejections(gauntlet: Gauntlet, most: int = 4) -> str:
    """The most frequent reasons candidates were rejected, with their counts."""
    top = sorted(gauntlet.rejected.items(), key=lambda item: -item[1])[:most]
    return "; ".join(f"{reason} ({count})" for reason, count in top) or "none"


def mask_rows(gauntlet: Gauntlet) -> str:
    """E.g. ``pose Jacobian 6x7``."""
    from rrc.models.singularities import MASK_ROWS

    return f"{gauntlet.mask} Jacobian {len(MASK_ROWS[gauntlet.mask])}x{gauntlet.robot.nq}"


def _plural(count: int, one: str, many: str | None = None) -> str:
    return f"{count} {one if count == 1 else (many or one + 's')}"


def _string(text: str) -> str:
    """A TOML basic string."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return f'"{escaped}"'
