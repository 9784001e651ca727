"""Probabilistic roadmap (PRM) in an arm's joint space, collision-checked by MuJoCo.

The roadmap method of the seed notes in configuration space: sample collision-free
configurations (the highway's junctions), join each to its ``k`` nearest
neighbours by straight joint-space segments (the highway), then answer a query by
joining the start and the goal to the roadmap (getting on and off) and searching
the graph. When the straight segment from start to goal is free the highway is
not used at all.

Collision checking (``CollisionChecker``) runs MuJoCo's own collision detection
on the scene the simulation uses (`rrc.scenes.scene.build_scene` with the same
obstacles and table), in a model and data of its own: planning never touches a
running simulation. A configuration is in collision when MuJoCo reports a contact

- between a robot geom and any other geom (obstacles, table, floor) closer than
  ``clearance`` (the environment geoms get ``geom_margin = clearance``, so MuJoCo
  reports them from that distance on: the obstacles are inflated by it), or
- between two robot geoms (self collision, no clearance), except the pairs that
  MuJoCo itself never collides (geoms of one body or of bodies welded together,
  and of a body and its parent: adjacent links) and the pairs already in contact
  at the robot's home (``CollisionChecker.excluded_pairs``; measured empty for
  planar2, panda and ur5). The other self pairs are kept: MuJoCo collides
  meshes through their convex hulls, and the simulation feels those contacts,
  so the planner must avoid them too.

Optionally (``min_sigma``) configurations near a singularity of a chosen task
count as not free either, so that no edge crosses one (see ``CollisionChecker``).

Edges are checked lazily (Lazy PRM, Bohlin and Kavraki 2000): only the edges of a
candidate shortest path are checked, at configurations at most ``resolution``
apart in every joint (default 0.05 rad), bisection order; a colliding edge is
removed and the search repeated. Samples come in batches from a seeded
``numpy.random.Generator``, so a seed gives one path. A returned path is
shortened: greedy vertex shortcuts, then random partial shortcuts, each new
segment checked like an edge.

"No path" is a result (``PrmResult.reason``, a ``rrc.planners.path.NoPathReason``):
start or goal outside the joint limits or in collision, or not connected on the
roadmap after ``max_samples`` samples. The last is reported as
``DIFFERENT_ISLANDS``: on a free-space island boundary it is the truth, but a
sampling planner can also miss a narrow passage (``detail`` says how many
samples were tried).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import networkx as nx
import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from rrc.common.errors import InvalidInput, NonFiniteInput
from rrc.models.kinematics import Kinematics
from rrc.models.robot import Robot
from rrc.planners.path import NoPathReason
from rrc.scenes.obstacles import SceneObstacle
from rrc.scenes.scene import PREFIX, compile_scene

#: Largest joint step between checked configurations on an edge [rad].
RESOLUTION = 0.05
#: Distance the arm keeps from obstacles, table and floor while planning [m].
CLEARANCE = 0.02


class CollisionChecker:
    """MuJoCo collision checks of an arm configuration, on a private copy of the scene.

    Optionally also a singularity check (``min_sigma`` > 0): a configuration whose
    TCP Jacobian, restricted to ``task_rows``, has its smallest singular value
    below ``min_sigma`` is not free either. A roadmap built on such a checker
    never crosses a singularity of that task, which a resolved-rate controller
    tracking the path through TCP waypoints could not follow (it would stay on
    its side of the singularity and leave the planned path).

    Args:
        robot: The arm.
        obstacles: Scene obstacles (as given to ``Simulation``).
        table: Passed to `rrc.scenes.scene.build_scene` (None: the robot's default).
        clearance: Distance [m] below which a robot geom counts as touching a
            non-robot geom (>= 0); the floor's is at most half the gap the arm leaves
            it at home.
        min_sigma: Smallest singular value allowed ([m/rad] for position rows);
            0 turns the singularity check off.
        task_rows: Twist rows of the Jacobian the singularity check uses
            (``rrc.law.task.TASK_ROWS`` values); default all six (two for a
            planar arm).

    Attributes:
        robot: The arm.
        model: The private scene model (environment geoms carry ``margin = clearance``).
        data: Its private data.
        clearance: As given [m].
        min_sigma: As given.
        excluded_pairs: Robot body-name pairs ignored as self collisions (those
            touching at home), sorted.
        checks: Number of configurations checked so far.
    """

    def __init__(self, robot: Robot, obstacles: Sequence[SceneObstacle] = (), *,
                 table: bool | None = None, clearance: float = CLEARANCE,
                 min_sigma: float = 0.0, task_rows: Sequence[int] | None = None):
        for name, value in (("clearance", clearance), ("min_sigma", min_sigma)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise InvalidInput(name, f"must be a finite number >= 0 (got {value!r})")
        self.robot = robot
        self.clearance = float(clearance)
        self.min_sigma = float(min_sigma)
        self._rows = list(task_rows) if task_rows is not None else (
            [0, 1] if robot.planar else list(range(6)))
        self._kinematics = Kinematics(robot) if self.min_sigma > 0 else None
        self.model = compile_scene(robot, table=table, obstacles=tuple(obstacles))
        self.data = mujoco.MjData(self.model)
        model = self.model
        joints = [model.joint(PREFIX + name).id for name in robot.joint_names]
        self._qpos_index = np.asarray(model.jnt_qposadr[joints])
        body_names = [model.body(b).name for b in range(model.nbody)]
        self._geom_body = np.asarray(model.geom_bodyid)
        self._robot = np.array([body_names[b].startswith(PREFIX) for b in self._geom_body])
        model.geom_margin[~self._robot] = self.clearance
        self._body_names = body_names
        self.checks = 0
        self._floor_margin(robot.home)
        self._excluded: set[tuple[int, int]] = set()
        self._excluded = set(self._self_pairs(robot.home))
        self.excluded_pairs = tuple(sorted(
            (body_names[a], body_names[b]) for a, b in self._excluded))

    def _floor_margin(self, home: np.ndarray) -> None:
        """The floor keeps at most half the gap the arm leaves it at home.

        A small arm's first moving link turns close above the floor it stands on (the
        so100's shoulder, 1.5 cm): with the full clearance its home would be a collision.
        Arms higher above it keep the clearance (panda, UR5: unchanged).
        """
        model, data = self.model, self.data
        floor = model.geom("floor").id
        self._collide(np.asarray(home, dtype=float))
        gaps = [float(contact.dist) for contact in data.contact[: data.ncon]
                if floor in (int(contact.geom[0]), int(contact.geom[1]))]
        if gaps:
            model.geom_margin[floor] = max(0.0, min(self.clearance, 0.5 * min(gaps)))
        self.checks = 0

    def _collide(self, q: np.ndarray) -> None:
        data = self.data
        data.qpos[self._qpos_index] = q
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_collision(self.model, data)
        self.checks += 1

    def _self_pairs(self, q: np.ndarray) -> list[tuple[int, int]]:
        """Body-id pairs of the robot-robot contacts at ``q``."""
        self._collide(np.asarray(q, dtype=float))
        geoms = self.data.contact.geom[: self.data.ncon]
        pairs = []
        for g1, g2 in geoms:
            if self._robot[g1] and self._robot[g2]:
                b1, b2 = sorted((int(self._geom_body[g1]), int(self._geom_body[g2])))
                pairs.append((b1, b2))
        return pairs

    def contacts(self, q: ArrayLike) -> list[tuple[str, str]]:
        """The contacts that make ``q`` [rad] a collision, as geom-name pairs.

        Robot geoms against the environment within ``clearance``, and self
        contacts except ``excluded_pairs``. Empty when ``q`` is free.
        """
        self._collide(np.asarray(q, dtype=float))
        model = self.model
        found: list[tuple[str, str]] = []
        for g1, g2 in self.data.contact.geom[: self.data.ncon]:
            pair = (_geom_label(model, g1), _geom_label(model, g2))
            if self._counts(g1, g2) and pair not in found:
                found.append(pair)
        return found

    def in_collision(self, q: ArrayLike) -> bool:
        """Whether ``q`` [rad] is in collision (see ``contacts``)."""
        self._collide(np.asarray(q, dtype=float))
        return any(self._counts(g1, g2) for g1, g2 in self.data.contact.geom[: self.data.ncon])

    def sigma_min(self, q: ArrayLike) -> float:
        """Smallest singular value of the TCP Jacobian's ``task_rows`` at ``q`` [rad]."""
        kinematics = self._kinematics or Kinematics(self.robot)
        self._kinematics = kinematics
        jacobian = kinematics.tcp_jacobian(np.asarray(q, dtype=float))[self._rows]
        return float(np.linalg.svd(jacobian, compute_uv=False)[-1])

    def is_free(self, q: ArrayLike) -> bool:
        """Whether ``q`` [rad] is collision free and, with ``min_sigma``, not near a singularity."""
        if self.in_collision(q):
            return False
        return self.min_sigma <= 0 or self.sigma_min(q) >= self.min_sigma

    def why_not_free(self, q: ArrayLike) -> str:
        """What makes ``q`` [rad] not free, one line; empty when it is free."""
        contacts = self.contacts(q)
        if contacts:
            return "touches " + ", ".join(f"{a} - {b}" for a, b in contacts[:3])
        if self.min_sigma > 0:
            sigma = self.sigma_min(q)
            if sigma < self.min_sigma:
                return f"near a singularity (sigma_min {sigma:.3g} < {self.min_sigma:g})"
        return ""

    def _counts(self, g1: int, g2: int) -> bool:
        robot1, robot2 = self._robot[g1], self._robot[g2]
        if robot1 and robot2:
            pair = tuple(sorted((int(self._geom_body[g1]), int(self._geom_body[g2]))))
            return pair not in self._excluded
        return bool(robot1 or robot2)

    def segment_free(self, qa: ArrayLike, qb: ArrayLike, resolution: float = RESOLUTION
                     ) -> bool:
        """Whether the straight joint-space segment from ``qa`` to ``qb`` is free (``is_free``).

        Checks ``ceil(max |qb - qa| / resolution)`` evenly spaced configurations
        (no two consecutive ones more than ``resolution`` [rad] apart in any joint),
        in bisection order so a collision is usually found early. Both ends
        are checked too.
        """
        qa, qb = np.asarray(qa, dtype=float), np.asarray(qb, dtype=float)
        steps = max(1, math.ceil(float(np.max(np.abs(qb - qa))) / resolution))
        for i in _bisection_order(steps):
            if not self.is_free(qa + (qb - qa) * (i / steps)):
                return False
        return True

    def path_free(self, path: ArrayLike, resolution: float = RESOLUTION) -> bool:
        """Whether every segment of the joint-space polyline ``path`` ``(k, n)`` is free."""
        points = np.asarray(path, dtype=float)
        if len(points) == 1:
            return self.is_free(points[0])
        return all(self.segment_free(a, b, resolution) for a, b in zip(points[:-1], points[1:],
                                                                       strict=True))


def _geom_label(model: mujoco.MjModel, geom: int) -> str:
    """A geom's name, or its body's name when the geom has none (robot meshes)."""
    name = model.geom(geom).name
    return name or model.body(model.geom_bodyid[geom]).name


def _bisection_order(steps: int) -> list[int]:
    """``0 .. steps``, each once: the ends first, then midpoints of ever finer halvings."""
    order = [0, steps]
    intervals = deque([(0, steps)])
    while intervals:
        lo, hi = intervals.popleft()
        if hi - lo >= 2:
            mid = (lo + hi) // 2
            order.append(mid)
            intervals.extend(((lo, mid), (mid, hi)))
    return order


@dataclass(frozen=True)
class PrmSettings:
    """How the roadmap is built and searched.

    Attributes:
        samples: Collision-free configurations added per batch.
        max_samples: The roadmap stops growing at this many samples (then: no path).
        neighbours: Each node is joined to this many nearest nodes (``k``).
        resolution: Largest joint step between checked configurations on an edge [rad].
        shortcut: Shorten the found path (greedy vertex shortcuts, then
            ``shortcut_rounds`` random partial shortcuts).
        shortcut_rounds: Random partial shortcut attempts.
        seed: Seed of the ``numpy.random.Generator`` the samples come from.
        lower: Lower corner of the sampling box [rad]; None: the joint limits.
        upper: Upper corner of the sampling box [rad]; None: the joint limits. The
            box is clipped to the joint limits; start and goal are joined to the
            roadmap wherever they lie within the limits.
        max_draws: Uniform draws allowed per wanted sample (gives up on a
            C-space that is almost all obstacle).
    """

    samples: int = 200
    max_samples: int = 1200
    neighbours: int = 10
    resolution: float = RESOLUTION
    shortcut: bool = True
    shortcut_rounds: int = 40
    seed: int = 0
    lower: np.ndarray | None = field(default=None, compare=False)
    upper: np.ndarray | None = field(default=None, compare=False)
    max_draws: int = 50

    def __post_init__(self) -> None:
        for name in ("samples", "max_samples", "neighbours", "max_draws", "shortcut_rounds"):
            value = getattr(self, name)
            smallest = 0 if name == "shortcut_rounds" else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < smallest:
                raise InvalidInput(name, f"must be an integer >= {smallest} (got {value!r})")
        if not (isinstance(self.resolution, int | float) and math.isfinite(self.resolution)
                and self.resolution > 0):
            raise InvalidInput("resolution", f"must be a finite number > 0 [rad] "
                                             f"(got {self.resolution!r})")
        for name in ("lower", "upper"):
            value = getattr(self, name)
            if value is not None:
                array = np.asarray(value, dtype=float)
                if array.ndim != 1 or not np.all(np.isfinite(array)):
                    raise InvalidInput(name, "must be finite joint positions [rad]")
                object.__setattr__(self, name, array)


@dataclass(frozen=True, eq=False)
class PrmResult:
    """A joint-space path, or why there is none.

    Attributes:
        success: Whether a path was found.
        waypoints: ``(k, n)`` configurations from start to goal [rad]; every segment
            was checked free at ``resolution``. ``(0, n)`` on failure; one row when
            start equals goal.
        length: Euclidean joint-space length of the polyline [rad]; ``inf`` on failure.
        reason: A ``NoPathReason`` on failure, None on success.
        detail: One line on what happened (samples, edges checked, colliding pair).
        planning_time_s: Wall-clock time of the query, roadmap growth included [s].
        nodes: ``(m, n)`` roadmap configurations [rad] (start and goal included).
        edges: Roadmap edges (index pairs into ``nodes``) not known to collide.
        roadmap_path: ``(j, n)`` the path on the roadmap before shortcutting [rad].
        resolution: Edge-check resolution used [rad].
        collision_checks: Configurations checked during the query.
    """

    success: bool
    waypoints: np.ndarray
    length: float
    reason: NoPathReason | None
    detail: str
    planning_time_s: float
    nodes: np.ndarray
    edges: list[tuple[int, int]]
    roadmap_path: np.ndarray
    resolution: float
    collision_checks: int


def joint_path_length(path: ArrayLike) -> float:
    """Euclidean length [rad] of the joint-space polyline ``path`` ``(k, n)``."""
    points = np.asarray(path, dtype=float)
    if len(points) < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


class Roadmap:
    """A PRM over one scene, grown on demand and reused across queries.

    Args:
        checker: The collision checker of the scene.
        settings: Sampling and search settings; default ``PrmSettings()``.
    """

    def __init__(self, checker: CollisionChecker, settings: PrmSettings | None = None):
        self.checker = checker
        self.settings = settings or PrmSettings()
        robot = checker.robot
        self._rng = np.random.default_rng(self.settings.seed)
        self._lower, self._upper = _sampling_box(robot, self.settings)
        self._nodes: list[np.ndarray] = []
        self._graph = nx.Graph()
        self._free: set[tuple[int, int]] = set()  # edges checked free
        self._blocked: set[tuple[int, int]] = set()  # edges checked in collision
        self.samples = 0

    @property
    def nodes(self) -> np.ndarray:
        """``(m, n)`` roadmap configurations [rad]."""
        if not self._nodes:
            return np.zeros((0, self.checker.robot.nq))
        return np.array(self._nodes)

    def query(self, start: ArrayLike, goal: ArrayLike) -> PrmResult:
        """Plan a collision-free joint-space path from ``start`` to ``goal`` [rad].

        Raises:
            InvalidInput: ``start`` or ``goal`` is not ``n`` finite numbers.
        """
        began = time.perf_counter()
        checks_before = self.checker.checks
        robot = self.checker.robot
        start_q = _configuration(start, robot, "start")
        goal_q = _configuration(goal, robot, "goal")

        def fail(reason: NoPathReason, detail: str) -> PrmResult:
            return self._result(False, np.zeros((0, robot.nq)), np.zeros((0, robot.nq)),
                                reason, detail, began, checks_before)

        for q, outside, colliding, label in (
                (start_q, NoPathReason.START_OUTSIDE_BOUNDS, NoPathReason.START_IN_COLLISION,
                 "start"),
                (goal_q, NoPathReason.GOAL_OUTSIDE_BOUNDS, NoPathReason.GOAL_IN_COLLISION,
                 "goal")):
            if np.any(q < robot.lower) or np.any(q > robot.upper):
                return fail(outside, f"{label} outside the joint limits of {robot.name}")
            why = self.checker.why_not_free(q)
            if why:
                return fail(colliding, f"{label} {why}")

        # Close enough to skip the highway: the straight segment is free.
        resolution = self.settings.resolution
        if np.array_equal(start_q, goal_q) or self.checker.segment_free(start_q, goal_q,
                                                                       resolution):
            path = np.array([start_q]) if np.array_equal(start_q, goal_q) else np.array(
                [start_q, goal_q])
            return self._result(True, path, path, None, "direct segment free", began,
                                checks_before)

        # Get on the highway, traverse it, get off: lazy search, growing the roadmap
        # until start and goal connect or the sample budget is spent.
        if not self._nodes:
            self._grow(self.settings.samples)
        s, g = self._add_node(start_q), self._add_node(goal_q)
        while True:
            indices = self._lazy_search(s, g)
            if indices is not None:
                roadmap_path = np.array([self._nodes[i] for i in indices])
                path = self._shortcut(roadmap_path) if self.settings.shortcut else roadmap_path
                return self._result(True, path, roadmap_path, None,
                                    f"{len(indices)} roadmap nodes, {self.samples} samples",
                                    began, checks_before)
            if self.samples >= self.settings.max_samples:
                start_size = len(nx.node_connected_component(self._graph, s))
                goal_size = len(nx.node_connected_component(self._graph, g))
                return fail(NoPathReason.DIFFERENT_ISLANDS,
                            f"no roadmap path after {self.samples} samples (start's component "
                            f"{start_size} nodes, goal's {goal_size})")
            self._grow(min(self.settings.samples, self.settings.max_samples - self.samples))

    def _result(self, success: bool, path: np.ndarray, roadmap_path: np.ndarray,
                reason: NoPathReason | None, detail: str, began: float, checks_before: int
                ) -> PrmResult:
        edges = [(int(a), int(b)) for a, b in self._graph.edges]
        return PrmResult(
            success=success, waypoints=path,
            length=joint_path_length(path) if success else math.inf, reason=reason,
            detail=detail, planning_time_s=time.perf_counter() - began, nodes=self.nodes,
            edges=edges, roadmap_path=roadmap_path, resolution=self.settings.resolution,
            collision_checks=self.checker.checks - checks_before)

    def _grow(self, count: int) -> None:
        """Add ``count`` collision-free samples and join each to its nearest nodes."""
        added = 0
        draws = 0
        budget = count * self.settings.max_draws
        new: list[int] = []
        while added < count and draws < budget:
            q = self._rng.uniform(self._lower, self._upper)
            draws += 1
            if not self.checker.is_free(q):
                continue
            self._nodes.append(q)
            self._graph.add_node(len(self._nodes) - 1)
            new.append(len(self._nodes) - 1)
            added += 1
        self.samples += count  # the budget is spent even when the draws ran out
        self._connect(new)

    def _add_node(self, q: np.ndarray) -> int:
        for i, node in enumerate(self._nodes):
            if np.array_equal(node, q):
                return i
        self._nodes.append(q)
        index = len(self._nodes) - 1
        self._graph.add_node(index)
        self._connect([index])
        return index

    def _connect(self, indices: list[int]) -> None:
        """Join every node in ``indices`` to its ``neighbours`` nearest nodes (unchecked)."""
        if not indices or len(self._nodes) < 2:
            return
        points = np.array(self._nodes)
        tree = cKDTree(points)
        k = min(self.settings.neighbours + 1, len(points))
        distances, neighbours = tree.query(points[indices], k=k)
        for i, row_d, row_n in zip(indices, np.atleast_2d(distances), np.atleast_2d(neighbours),
                                   strict=True):
            for d, neighbour in zip(row_d, row_n, strict=True):
                j = int(neighbour)
                edge = (min(i, j), max(i, j))
                if j == i or edge in self._blocked:
                    continue
                self._graph.add_edge(i, j, weight=float(d))

    def _lazy_search(self, s: int, g: int) -> list[int] | None:
        """Shortest roadmap path from ``s`` to ``g`` whose edges all check free, or None."""
        nodes = self._nodes
        goal = nodes[g]

        def heuristic(a: int, _b: int) -> float:
            return float(np.linalg.norm(nodes[a] - goal))

        while True:
            try:
                path = nx.astar_path(self._graph, s, g, heuristic=heuristic, weight="weight")
            except nx.NetworkXNoPath:
                return None
            clear = True
            for a, b in zip(path[:-1], path[1:], strict=True):
                edge = (min(a, b), max(a, b))
                if edge in self._free:
                    continue
                if self.checker.segment_free(nodes[a], nodes[b], self.settings.resolution):
                    self._free.add(edge)
                else:
                    self._blocked.add(edge)
                    self._graph.remove_edge(a, b)
                    clear = False
            if clear:
                return path

    def _shortcut(self, path: np.ndarray) -> np.ndarray:
        """Shorten a free path: greedy vertex shortcuts, then random partial ones.

        First each waypoint is joined to the farthest later waypoint it sees.
        Then, ``shortcut_rounds`` times, two points are drawn at random along the
        path (anywhere on its segments) and, when the segment between them is
        free, the path between them is replaced by it.
        """
        resolution = self.settings.resolution
        out = [path[0]]
        i = 0
        last = len(path) - 1
        while i < last:
            for j in range(last, i, -1):
                if j == i + 1 or self.checker.segment_free(path[i], path[j], resolution):
                    out.append(path[j])
                    i = j
                    break
        points = np.array(out)
        for _ in range(self.settings.shortcut_rounds):
            if len(points) < 3:
                break
            cumulative = np.concatenate([[0.0], np.cumsum(
                np.linalg.norm(np.diff(points, axis=0), axis=1))])
            a, b = np.sort(self._rng.uniform(0.0, cumulative[-1], 2))
            ia = int(np.searchsorted(cumulative, a, side="right")) - 1
            ib = int(np.searchsorted(cumulative, b, side="right")) - 1
            ib = min(ib, len(points) - 2)
            if ia >= ib:  # on one segment: nothing to cut
                continue
            pa = _along(points, cumulative, ia, a)
            pb = _along(points, cumulative, ib, b)
            if self.checker.segment_free(pa, pb, resolution):
                points = np.vstack([points[: ia + 1], pa, pb, points[ib + 1:]])
        return points


def _along(points: np.ndarray, cumulative: np.ndarray, segment: int, distance: float
           ) -> np.ndarray:
    """The point at arc length ``distance`` on segment ``segment`` of the polyline."""
    length = cumulative[segment + 1] - cumulative[segment]
    t = 0.0 if length <= 0 else (distance - cumulative[segment]) / length
    return points[segment] + (points[segment + 1] - points[segment]) * t


def plan_prm(checker: CollisionChecker, start: ArrayLike, goal: ArrayLike,
             settings: PrmSettings | None = None) -> PrmResult:
    """Build a roadmap on ``checker``'s scene and query it once (see ``Roadmap.query``).

    Args:
        checker: Collision checker of the scene.
        start: Start configuration [rad].
        goal: Goal configuration [rad].
        settings: Roadmap settings; default ``PrmSettings()``.

    Returns:
        The path, or the reason there is none.
    """
    return Roadmap(checker, settings).query(start, goal)


def _configuration(value: ArrayLike, robot: Robot, name: str) -> np.ndarray:
    try:
        q = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as error:
        raise InvalidInput(name, f"must be {robot.nq} joint positions [rad]") from error
    if q.shape != (robot.nq,):
        raise InvalidInput(name, f"needs {robot.nq} joint positions [rad] for {robot.name} "
                                 f"(got {q.size})")
    if not np.all(np.isfinite(q)):
        raise NonFiniteInput(name)
    return q


def _sampling_box(robot: Robot, settings: PrmSettings) -> tuple[np.ndarray, np.ndarray]:
    lower = np.array(robot.lower, dtype=float)
    upper = np.array(robot.upper, dtype=float)
    for name, value in (("lower", settings.lower), ("upper", settings.upper)):
        if value is not None and value.shape != (robot.nq,):
            raise InvalidInput(name, f"needs {robot.nq} joint positions [rad] for {robot.name} "
                                     f"(got {value.size})")
    if settings.lower is not None:
        lower = np.clip(settings.lower, robot.lower, robot.upper)
    if settings.upper is not None:
        upper = np.clip(settings.upper, robot.lower, robot.upper)
    if np.any(lower >= upper):
        raise InvalidInput("lower", "must be below upper in every joint, inside the limits")
    return lower, upper
