"""The README's 3D picture, drawn from a recording's own data: the arm, its TCP path, the target."""

from __future__ import annotations

import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402
from rerun.chunk import RrdReader  # noqa: E402

from rrc.cli.arguments import Parser, positive_integer
from rrc.control.factory import make_controller  # noqa: E402
from rrc.law.task import Target, task_mask  # noqa: E402
from rrc.models import load_robot  # noqa: E402
from rrc.recording import blueprint as paths  # noqa: E402
from rrc.recording.arm_geometry import rotation_matrices  # noqa: E402
from rrc.recording.recording import record_reach  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Record a reach, read the .rrd back and draw its 3D content at a few frames."""
    parser = Parser(description=__doc__)
    parser.add_argument("--robot", default="panda")
    parser.add_argument("--out", default="docs/arm3d.png", help="PNG to write")
    parser.add_argument("--frames", type=positive_integer, default=2,
                        help="arm poses drawn (first, ..., last)")
    args = parser.parse_args(argv)

    robot = load_robot(args.robot)
    law = make_controller("guarded", robot, task_mask(robot.planar, False))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "reach.rrd"
        run = record_reach(path, law, Target(robot.demo_target))
        links, poses, trail, target = _read(path)

    # Draw each link's mesh at a few recorded frames, earlier ones fainter.
    figure = plt.figure(figsize=(7, 6), constrained_layout=True)
    ax = figure.add_subplot(projection="3d")
    steps = sorted({step for frames in poses.values() for step in frames if step is not None})
    chosen = [steps[i] for i in np.linspace(0, len(steps) - 1, args.frames).round().astype(int)]
    for rank, step in enumerate(chosen):
        alpha = 0.25 + 0.75 * (rank + 1) / len(chosen)
        for entity, (vertices, triangles, colors) in links.items():
            translation, rotation = poses[entity].get(step, poses[entity].get(None))
            corners = (vertices @ rotation.T + translation)[triangles]
            faces = Poly3DCollection(corners, facecolors=_shaded(corners, colors[triangles[:, 0]]),
                                     edgecolors="none", alpha=alpha)
            ax.add_collection3d(faces)
    ax.plot(*trail.T, color="tab:orange", lw=2, label="TCP path (/world/tcp/trail)")
    ax.scatter(*target, color="tab:green", s=60, label="target (/world/target)")
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", xlim=(-0.4, 0.8), ylim=(-0.6, 0.6),
           zlim=(0.0, 1.2), box_aspect=(1, 1, 1))
    ax.set_title(f"{robot.name}: /world/robot/geometry at steps {', '.join(map(str, chosen))} "
                 f"of {run.steps}\n(drawn from the .rrd's link meshes and transforms; "
                 f"primitives such as the fingers' boxes left out)", fontsize=9)
    ax.legend(fontsize=8, loc="upper left")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


def _read(path: Path):
    """Each link's static mesh (vertices, triangles, colours) and poses {step: (t, R)}."""
    links, poses, trail, target = {}, {}, None, None
    for chunk in RrdReader(path).stream():
        entity, batch = chunk.entity_path, chunk.to_record_batch()
        names = batch.schema.names
        if entity == paths.TCP_TRAIL:
            trail = np.reshape(batch.column("LineStrips3D:strips").to_pylist()[0][0], (-1, 3))
        elif entity == paths.TARGET:
            target = np.reshape(batch.column("Points3D:positions").to_pylist()[0], 3)
        if not entity.startswith(paths.ROBOT_GEOMETRY + "/"):
            continue
        if "Mesh3D:vertex_positions" in names:
            links[entity] = (
                np.reshape(batch.column("Mesh3D:vertex_positions").to_pylist()[0], (-1, 3)),
                np.reshape(batch.column("Mesh3D:triangle_indices").to_pylist()[0], (-1, 3)),
                _colors(batch.column("Mesh3D:vertex_colors").to_pylist()[0]))
        if "Transform3D:translation" in names:
            steps = batch.column("step").to_pylist() if "step" in names else [None]
            for row, step in enumerate(steps):
                translation = np.reshape(batch.column("Transform3D:translation")[row].as_py(), 3)
                quaternion = np.reshape(batch.column("Transform3D:quaternion")[row].as_py(), 4)
                poses.setdefault(entity, {})[step] = (translation, rotation_matrices(quaternion))
    return links, poses, trail, target


def _shaded(corners: np.ndarray, colors: np.ndarray) -> np.ndarray:
    """Face colours [0-1] lit from the viewer's upper left (matplotlib does not shade)."""
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    light = np.array([-0.4, -0.6, 0.7]) / np.linalg.norm([-0.4, -0.6, 0.7])
    intensity = 0.35 + 0.65 * np.clip(normals @ light, 0.0, 1.0)
    return np.clip(colors[:, :3] / 255.0 * intensity[:, None], 0.0, 1.0)


def _colors(packed: list[int]) -> np.ndarray:
    """rerun's 0xRRGGBBAA colours as (V, 4) [0-255]."""
    packed = np.asarray(packed, dtype=np.uint32)
    return np.stack([(packed >> shift) & 0xFF for shift in (24, 16, 8, 0)], axis=1)


if __name__ == "__main__":
    raise SystemExit(main())
