"""Reading a robot's source file (URDF or MJCF) once, for Pinocchio and for MuJoCo.

A URDF is rewritten once, in memory, into the text both libraries parse:

- ``continuous`` joints become ``revolute`` ones with the range
  ``[-CONTINUOUS_RANGE, CONTINUOUS_RANGE]`` (Pinocchio would otherwise store them
  as (cos, sin) with nq = 2, nv = 1; the controller and the user speak angles);
  their effort and velocity limits are kept;
- every mesh file name (``package://...``, relative or absolute) becomes an
  absolute path that exists, else the robot is bad input naming the mesh;
- a file without any ``<collision>`` element gets its ``<visual>`` elements as
  collision geometry too (MuJoCo collides with collision geometry only).

In either kind, a number that is NaN or inf (a mass, a keyframe...) is bad input naming it,
before MuJoCo (which would warn on stderr) or Pinocchio (which would misreport it) reads it.

COLLADA meshes (``.dae``), which MuJoCo cannot read, are loaded through coal
(Pinocchio's collision library, assimp inside) and handed to MuJoCo as vertices
and faces (`dae_mesh`). An MJCF is read by both libraries from its own file.
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from rrc.models.names import MJCF_SUFFIXES, URDF_SUFFIXES

PACKAGE_SCHEME = "package://"
FILE_SCHEME = "file://"
#: Range given to a URDF ``continuous`` joint (and to an MJCF hinge without range) [rad]:
#: one full turn either way from any angle in [-pi, pi], as UR's own URDFs do.
CONTINUOUS_RANGE = 2.0 * math.pi


class SourceError(Exception):
    """A source that cannot be read; ``key`` is the robot-file key to blame."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(message)


@dataclass(frozen=True, eq=False)
class Source:
    """A URDF or MJCF file, read and (for a URDF) rewritten for both libraries.

    Attributes:
        path: The file.
        kind: ``"urdf"`` or ``"mjcf"``.
        text: The rewritten URDF text both libraries parse (None for an MJCF).
        continuous: Names of the URDF's ``continuous`` joints (now revolute).
        mimic: Names of the joints that mimic another (URDF ``<mimic>``).
        joint_child: URDF joint name -> its child link (to accept a joint as TCP).
        collision_from_visual: True when the file had no collision geometry.
        meshes: The absolute mesh paths the file uses.
    """

    path: Path
    kind: str
    text: str | None
    continuous: tuple[str, ...] = ()
    mimic: tuple[str, ...] = ()
    joint_child: tuple[tuple[str, str], ...] = ()
    collision_from_visual: bool = False
    meshes: tuple[Path, ...] = ()


def source_kind(path: Path) -> str:
    """``"urdf"`` or ``"mjcf"`` from the file name, else SourceError."""
    suffix = path.suffix.lower()
    if suffix in URDF_SUFFIXES:
        return "urdf"
    if suffix in MJCF_SUFFIXES:
        return "mjcf"
    raise SourceError("source", f"{path.name}: expected a .urdf or an MJCF .xml file")


@functools.lru_cache(maxsize=64)
def read_source(path: Path, package_dirs: tuple[Path, ...]) -> Source:
    """Read `path` (cached per path and package folders; call `clear_caches` after edits).

    Raises:
        SourceError: The file is missing, does not parse as XML, or names a mesh
            that is not found.
    """
    kind = source_kind(path)
    if not path.is_file():
        raise SourceError("source", f"{path} not found")
    if kind == "mjcf":
        try:
            _check_finite(path, ElementTree.parse(path).getroot())
        except ElementTree.ParseError:
            pass  # MuJoCo's own message says why (rrc.models.build.raw_mujoco_spec)
        return Source(path=path, kind=kind, text=None)
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError as error:
        raise SourceError("source", f"{path.name} is not valid XML: {error}") from None
    _check_finite(path, root)
    if root.tag != "robot":
        raise SourceError("source", f"{path.name}: a URDF's root element is <robot>, "
                                    f"not <{root.tag}>")
    continuous, mimic, joint_child = [], [], []
    for joint in root.iter("joint"):
        name = joint.get("name", "")
        child = joint.find("child")
        if child is not None:
            joint_child.append((name, child.get("link", "")))
        if joint.find("mimic") is not None:
            mimic.append(name)
        if joint.get("type") == "continuous":
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ElementTree.SubElement(joint, "limit", effort="0", velocity="0")
            limit.set("lower", repr(-CONTINUOUS_RANGE))
            limit.set("upper", repr(CONTINUOUS_RANGE))
            continuous.append(name)
    meshes = []
    for mesh in root.iter("mesh"):
        resolved = resolve_mesh(mesh.get("filename", ""), path.parent, package_dirs)
        mesh.set("filename", str(resolved))
        meshes.append(resolved)
    from_visual = not any(True for _ in root.iter("collision"))
    if from_visual:
        for link in root.iter("link"):
            for visual in link.findall("visual"):
                collision = ElementTree.SubElement(link, "collision")
                for element in visual:
                    if element.tag in ("origin", "geometry"):
                        collision.append(copy.deepcopy(element))
    return Source(path=path, kind=kind, text=ElementTree.tostring(root, encoding="unicode"),
                  continuous=tuple(continuous), mimic=tuple(mimic),
                  joint_child=tuple(joint_child), collision_from_visual=from_visual,
                  meshes=tuple(meshes))


#: Attributes that hold names or paths, never numbers ("inf" may name a link).
TEXT_ATTRIBUTES = frozenset({
    "name", "link", "filename", "file", "type", "joint", "joint1", "joint2", "body", "body1",
    "body2", "site", "class", "childclass", "mesh", "material", "texture", "target", "tendon",
    "actuator", "geom", "geom1", "geom2", "hfield", "prefix", "model", "meshdir", "texturedir",
    "assetdir", "content_type", "reason", "version", "objname", "objtype"})


def _check_finite(path: Path, root: ElementTree.Element) -> None:
    """No number of the file is NaN or inf (MuJoCo would warn on stderr, Pinocchio misread).

    Raises:
        SourceError: One is, named by its element, attribute and nearest named element.
    """
    stack: list[tuple[ElementTree.Element, str | None]] = [(root, None)]
    while stack:
        element, owner = stack.pop()
        owner = element.get("name") or owner
        for attribute, value in element.attrib.items():
            if attribute in TEXT_ATTRIBUTES:
                continue
            for token in value.split():
                try:
                    number = float(token)
                except ValueError:
                    continue
                if not math.isfinite(number):
                    where = f" (in {owner!r})" if owner else ""
                    raise SourceError("source", f"{path.name}: <{element.tag} {attribute}="
                                                f"\"{value.strip()}\">{where} is not a "
                                                f"finite number")
        stack.extend((child, owner) for child in reversed(element))


def resolve_mesh(uri: str, base: Path, package_dirs: Sequence[Path]) -> Path:
    """The existing file a URDF mesh URI names, else SourceError listing where it looked.

    ``package://NAME/rest`` is looked up as ``DIR/NAME/rest`` for every folder of
    `package_dirs`, in order; ``file://`` and plain paths are taken relative to
    `base` (the URDF's folder) unless absolute.
    """
    if uri.startswith(PACKAGE_SCHEME):
        relative = uri.removeprefix(PACKAGE_SCHEME)
        tried = [Path(folder) / relative for folder in package_dirs]
        for candidate in tried:
            if candidate.is_file():
                return candidate.resolve()
        where = ", ".join(str(folder) for folder in package_dirs) or "no package_dirs"
        raise SourceError("package_dirs", f"mesh {uri} not found in {where}")
    path = Path(uri.removeprefix(FILE_SCHEME))
    candidate = path if path.is_absolute() else base / path
    if not candidate.is_file():
        raise SourceError("source", f"mesh {uri} not found (looked for {candidate})")
    return candidate.resolve()


@functools.lru_cache(maxsize=256)
def dae_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) [file units, the COLLADA unit applied] and faces (F, 3) of a .dae.

    Loaded by coal's assimp mesh loader (the one Pinocchio uses for its geometry),
    unscaled: the URDF's ``scale`` is MuJoCo's mesh scale.

    Raises:
        SourceError: coal cannot read the file or finds no triangles in it.
    """
    import coal

    try:
        bvh = coal.MeshLoader().load(str(path), np.ones(3))
    except Exception as error:  # coal raises plain RuntimeError/ValueError
        raise SourceError("source", f"mesh {path} could not be read by coal: "
                                    f"{str(error).splitlines()[0]}") from None
    vertices = np.array(bvh.vertices(), dtype=float)
    count = bvh.num_tris
    faces = np.empty((count, 3), dtype=np.int64)
    for i in range(count):
        triangle = bvh.tri_indices(i)
        faces[i] = triangle[0], triangle[1], triangle[2]
    if count == 0 or len(vertices) < 4:
        raise SourceError("source", f"mesh {path} holds no triangles")
    vertices.setflags(write=False)
    faces.setflags(write=False)
    return vertices, faces


def clear_caches() -> None:
    """Forget every source and mesh read so far (after a file changed on disk)."""
    read_source.cache_clear()
    dae_mesh.cache_clear()
