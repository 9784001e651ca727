"""Obstacles declared for a scene: boxes and vertical prisms over polygons, read from TOML.

An obstacle file holds an array of tables ``[[obstacles]]`` and, optionally, a
``[task]`` table naming a reach that the obstacles are meant to block::

    [[obstacles]]
    kind = "box"
    name = "wall"                 # optional; default "box0", "prism1", ...
    center = [0.45, 0.15, 0.3]    # [m], world frame
    size = [0.3, 0.04, 0.4]       # full edge lengths along x, y, z [m]

    [[obstacles]]
    kind = "prism"
    polygon = [[1.7, -0.1], [2.0, -0.1], [2.0, 0.1], [1.7, 0.1]]  # (x, y) [m]
    z = [-0.1, 0.1]               # bottom and top [m]

    [task]                        # optional
    robot = "planar2"
    target = [1.75, 0.5, 0.0]     # [m]
    start = [0.15, -0.55]         # [rad]; or a named configuration, e.g. "home"
    planners = ["visibility", "vcd"]

In MuJoCo every obstacle is a geom on one static body ``obstacles`` (so contacts
name the body, and the geom names the obstacle): a box is a box geom
``obstacle/<name>``; a prism is one convex mesh geom ``obstacle/<name>/<k>`` per
convex piece of its polygon (MuJoCo collides meshes through their convex hulls,
so a non-convex polygon is cut into convex pieces first). The geoms collide with
the robot like the table does; being static, they never collide with the table,
the floor or each other.

Every error is a ``DataFileError`` (an ``InvalidInput``) whose ``field`` names the
offending key (``obstacles[1].size``) and whose one-line message starts with the file
(``rrc.common.toml_file``, as for suite files).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import mujoco
import numpy as np

from rrc.common.toml_file import Fields, read_toml, shown
from rrc.common.toml_file import kind as kind_of

if TYPE_CHECKING:  # shapely loads where footprints are made (a reach without obstacles skips it)
    from shapely.geometry import Polygon

#: The static body every obstacle geom sits on.
OBSTACLE_BODY = "obstacles"
#: Obstacle geom names start with this.
GEOM_PREFIX = "obstacle/"
#: Obstacle kinds and the keys each one takes.
KIND_KEYS: dict[str, tuple[str, ...]] = {
    "box": ("kind", "name", "center", "size"),
    "prism": ("kind", "name", "polygon", "z"),
}
#: Keys of the optional ``[task]`` table.
TASK_KEYS = ("robot", "target", "start", "planners", "description")
#: Planners a ``[task]`` may name (``rrc.loop.planned_reach.PLANNER_NAMES``).
TASK_PLANNERS = ("visibility", "vcd", "prm")
#: Top-level keys of an obstacle file.
FILE_KEYS = ("obstacles", "task", "description")
#: Largest allowed absolute coordinate [m].
MAX_COORDINATE = 100.0
#: Smallest allowed edge length, height and polygon area ([m], [m], [m^2]).
MIN_SIZE = 1e-4
MIN_AREA = 1e-8

_NAME = re.compile(r"[A-Za-z0-9_-]{1,100}")
_RGBA = (0.8, 0.25, 0.2, 1.0)


@dataclass(frozen=True)
class BoxObstacle:
    """An axis-aligned box.

    Attributes:
        name: Unique label (letters, digits, ``_``, ``-``).
        center: Centre (x, y, z) in the world frame [m].
        size: Full edge lengths along x, y, z [m], each > 0.
    """

    name: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    kind: ClassVar[str] = "box"

    @property
    def z_range(self) -> tuple[float, float]:
        """Bottom and top heights [m]."""
        return self.center[2] - self.size[2] / 2, self.center[2] + self.size[2] / 2

    def footprint(self) -> Polygon:
        """The box seen from above, a rectangle in the world x-y plane [m]."""
        (x, y, _), (sx, sy, _) = self.center, self.size
        from shapely.geometry import box

        return box(x - sx / 2, y - sy / 2, x + sx / 2, y + sy / 2)


@dataclass(frozen=True)
class PrismObstacle:
    """A vertical prism: a simple polygon in the x-y plane extruded from ``z[0]`` to ``z[1]``.

    Attributes:
        name: Unique label (letters, digits, ``_``, ``-``).
        polygon: Vertices (x, y) of a simple polygon of positive area [m], either winding.
        z: Bottom and top heights [m], bottom < top.
    """

    name: str
    polygon: tuple[tuple[float, float], ...]
    z: tuple[float, float]
    kind: ClassVar[str] = "prism"

    @property
    def z_range(self) -> tuple[float, float]:
        """Bottom and top heights [m]."""
        return self.z

    def footprint(self) -> Polygon:
        """The polygon, counter-clockwise [m]."""
        from shapely.geometry import Polygon
        from shapely.geometry.polygon import orient

        return orient(Polygon(self.polygon), sign=1.0)

    def convex_pieces(self) -> list[np.ndarray]:
        """The footprint cut into convex polygons, each an ``(m, 2)`` vertex array [m].

        A convex footprint is one piece; otherwise its constrained Delaunay
        triangles are merged greedily while the union stays convex.
        """
        footprint = self.footprint()
        if _is_convex(footprint):
            return [_vertices(footprint)]
        import shapely
        from shapely.geometry import Polygon

        triangles = list(shapely.get_parts(shapely.constrained_delaunay_triangles(footprint)))
        pieces: list[Polygon] = []
        for triangle in triangles:
            for k, piece in enumerate(pieces):
                union = shapely.union(piece, triangle, grid_size=1e-12)
                if (isinstance(union, Polygon) and piece.intersection(triangle).length > 0
                        and _is_convex(union)):
                    pieces[k] = union
                    break
            else:
                pieces.append(triangle)
        return [_vertices(piece) for piece in pieces]


SceneObstacle = BoxObstacle | PrismObstacle
"""Any obstacle a scene can hold."""


@dataclass(frozen=True)
class ObstacleTask:
    """The reach an obstacle file is meant for (its optional ``[task]`` table).

    Attributes:
        robot: Robot name (checked against the registry by the caller).
        target: TCP target (x, y, z) [m].
        start: Initial joint positions [rad], a named configuration, or None (home).
        planners: Planners the task is meant for (``visibility``, ``vcd``, ``prm``).
        description: Free text.
    """

    robot: str
    target: tuple[float, float, float]
    start: tuple[float, ...] | str | None = None
    planners: tuple[str, ...] = ()
    description: str = ""


@dataclass(frozen=True)
class ObstacleFile:
    """A parsed obstacle file.

    Attributes:
        path: The file as named by the user.
        obstacles: Its obstacles, in file order.
        task: Its ``[task]`` table, or None.
        description: Free text.
    """

    path: str
    obstacles: tuple[SceneObstacle, ...]
    task: ObstacleTask | None = None
    description: str = ""


def load_obstacle_file(path: str | Path) -> ObstacleFile:
    """Read and validate an obstacle file (see the module docstring for the format).

    Args:
        path: A TOML file.

    Returns:
        The obstacles and the optional task.

    Raises:
        InvalidInput: The file is missing or not TOML (field ``obstacles file``), or a
            key is missing, unknown or malformed (field e.g. ``obstacles[2].z``).
    """
    source = str(path)
    data = read_toml(path)
    fields = Fields(source)
    fields.known_keys(data, FILE_KEYS)
    if "obstacles" not in data:
        raise fields.error("obstacles", "is required: add at least one [[obstacles]] table "
                                        "(or obstacles = [] for none)")
    obstacles = parse_obstacles(data["obstacles"], source)
    task = _task(fields, data["task"]) if "task" in data else None
    description = fields.string("description", data.get("description", ""))
    return ObstacleFile(path=source, obstacles=obstacles, task=task, description=description)


def load_obstacles(path: str | Path) -> tuple[SceneObstacle, ...]:
    """The obstacles of an obstacle file (``load_obstacle_file(path).obstacles``)."""
    return load_obstacle_file(path).obstacles


def parse_obstacles(tables: object, source: str = "obstacles") -> tuple[SceneObstacle, ...]:
    """Validate a list of obstacle tables (as TOML parses ``[[obstacles]]``).

    Args:
        tables: A list of mappings, one per obstacle.
        source: Where they came from, the start of every error message.

    Returns:
        The obstacles, in order; unnamed ones are called ``<kind><index>``.

    Raises:
        InvalidInput: A table is malformed; the field names it, e.g. ``obstacles[0].size``.
    """
    fields = Fields(source)
    if not isinstance(tables, list):
        raise fields.error("obstacles", "must be an array of tables [[obstacles]] "
                                        f"(got {kind_of(tables)})")
    obstacles: list[SceneObstacle] = []
    names: set[str] = set()
    for i, raw in enumerate(tables):
        where = f"obstacles[{i}]"
        table = fields.table(where, raw)
        kind = fields.choice(f"{where}.kind", fields.required(table, "kind", f"{where}."),
                             tuple(KIND_KEYS))
        fields.known_keys(table, KIND_KEYS[kind], f"{where}.")
        name = table.get("name", f"{kind}{i}")
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            raise fields.error(f"{where}.name", "must be 1-100 letters, digits, _ or - "
                                                f"(got {shown(name)})")
        if name in names:
            raise fields.error(f"{where}.name", f"{name!r} is used twice")
        names.add(name)
        if kind == "box":
            center = _coordinates(fields, f"{where}.center",
                                  fields.required(table, "center", f"{where}."), 3)
            size = _coordinates(fields, f"{where}.size",
                                fields.required(table, "size", f"{where}."), 3)
            if min(size) < MIN_SIZE:
                raise fields.error(f"{where}.size", f"every edge length must be >= "
                                                    f"{MIN_SIZE:g} m (got {list(size)})")
            obstacles.append(BoxObstacle(name=name, center=center, size=size))
        else:
            polygon = _polygon(fields, f"{where}.polygon",
                               fields.required(table, "polygon", f"{where}."))
            z = _coordinates(fields, f"{where}.z", fields.required(table, "z", f"{where}."), 2)
            if not z[1] - z[0] >= MIN_SIZE:
                raise fields.error(f"{where}.z", f"needs bottom < top, at least {MIN_SIZE:g} "
                                                 f"m apart (got {list(z)})")
            obstacles.append(PrismObstacle(name=name, polygon=polygon, z=z))
    return tuple(obstacles)


def add_obstacles(spec: mujoco.MjSpec, obstacles: Sequence[SceneObstacle]) -> None:
    """Add ``obstacles`` to a scene spec: geoms on a new static body ``obstacles``.

    Args:
        spec: The scene (``rrc.scenes.scene.build_scene`` calls this).
        obstacles: The obstacles; nothing is added when empty.
    """
    if not obstacles:
        return
    body = spec.worldbody.add_body(name=OBSTACLE_BODY)
    for obstacle in obstacles:
        if isinstance(obstacle, BoxObstacle):
            body.add_geom(name=GEOM_PREFIX + obstacle.name, type=mujoco.mjtGeom.mjGEOM_BOX,
                          pos=list(obstacle.center), size=[s / 2 for s in obstacle.size],
                          rgba=list(_RGBA))
            continue
        bottom, top = obstacle.z
        for k, piece in enumerate(obstacle.convex_pieces()):
            name = f"{GEOM_PREFIX}{obstacle.name}/{k}"
            vertices = np.vstack([np.column_stack([piece, np.full(len(piece), bottom)]),
                                  np.column_stack([piece, np.full(len(piece), top)])])
            spec.add_mesh(name=name, uservert=vertices.ravel().tolist())
            body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                          rgba=list(_RGBA))


def obstacle_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Boolean mask over ``model``'s geoms: True for the obstacle geoms."""
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, OBSTACLE_BODY) < 0:
        return np.zeros(model.ngeom, dtype=bool)
    body = model.body(OBSTACLE_BODY).id
    return np.asarray(model.geom_bodyid) == body


def _is_convex(polygon: Polygon) -> bool:
    return bool(polygon.convex_hull.area - polygon.area <= 1e-9 * max(polygon.area, 1e-12))


def _vertices(polygon: Polygon) -> np.ndarray:
    from shapely.geometry.polygon import orient

    return np.asarray(orient(polygon, sign=1.0).exterior.coords)[:-1]


def _coordinates(fields: Fields, field: str, value: object, size: int) -> tuple[float, ...]:
    """``size`` finite coordinates or lengths within ``MAX_COORDINATE`` [m]."""
    return fields.numbers(field, value, (size,), "[m]", maximum=MAX_COORDINATE)


def _polygon(fields: Fields, field: str, value: object) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list) or len(value) < 3:
        raise fields.error(field, "must be an array of at least 3 points [x, y] [m] "
                                  f"(got {kind_of(value)})")
    points = tuple(_coordinates(fields, f"{field}[{k}]", point, 2)
                   for k, point in enumerate(value))
    if len(points) > 3 and points[0] == points[-1]:
        points = points[:-1]  # a closing repeat of the first vertex is tolerated
    import shapely
    from shapely.geometry import Polygon

    polygon = Polygon(points)
    if not polygon.is_valid:
        raise fields.error(field, f"is not a simple polygon "
                                  f"({shapely.is_valid_reason(polygon)})")
    if polygon.area < MIN_AREA:
        raise fields.error(field, f"has (almost) zero area ({polygon.area:.3g} m^2): "
                                  "collinear or repeated vertices?")
    return points  # type: ignore[return-value]


def _task(fields: Fields, value: object) -> ObstacleTask:
    table = fields.table("task", value)
    fields.known_keys(table, TASK_KEYS, "task.")
    robot = fields.string("task.robot", fields.required(table, "robot", "task."))
    target = _coordinates(fields, "task.target", fields.required(table, "target", "task."), 3)
    start = table.get("start")
    if start is not None and not isinstance(start, str):
        if not isinstance(start, list) or not start:
            raise fields.error("task.start", "must be joint positions [rad] or a named "
                                             f"configuration (got {kind_of(start)})")
        start = fields.numbers("task.start", start, (len(start),), "[rad]")
    planners = table.get("planners", [])
    if not isinstance(planners, list):
        raise fields.error("task.planners", f"must be an array of names (got "
                                            f"{kind_of(planners)})")
    planners = tuple(fields.choice("task.planners", name, TASK_PLANNERS) for name in planners)
    description = fields.string("task.description", table.get("description", ""))
    return ObstacleTask(robot=robot, target=target, start=start, planners=planners,
                        description=description)
