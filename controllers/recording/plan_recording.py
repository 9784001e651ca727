"""Rerun recordings of a planned reach: the run as ``recording.py`` logs it, plus the plan.

On top of the reach's signals and 3D frames (``rrc.recording.recording.log_reach``
on the joined run) this logs, all static, under ``/world/plan``:

- ``obstacles``: each obstacle's edges (box or prism) as line strips [m];
- ``tcp_path``: the planned TCP polyline, ``waypoints``: the controller's targets;
- ``roadmap``: the planner's graph. For visibility and VCD, its nodes and edges
  in the plane (at the target's height); for PRM, the TCP position of every
  roadmap configuration and a straight line per edge between the two TCPs (the
  edge itself is straight in joint space, not in the world: the lines only show
  which configurations are joined);
- ``roadmap/cells``: for VCD, the outline of every 2-cell (trapezoid or
  triangle) in the plane.

The 3D null-space arrows use the final segment's controller (its posture is
the goal configuration), also for the earlier segments.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from rrc.control.controller import Controller
from rrc.law.task import Target
from rrc.loop.planned_reach import PlannedRun
from rrc.models import Kinematics
from rrc.planners.path import PlanResult
from rrc.planners.prm import PrmResult
from rrc.recording import blueprint as paths
from rrc.recording.recording import (
    close_recording,
    log_reach,
    log_setup,
    open_reach_recording,
    release_threads,
)
from rrc.scenes.obstacles import BoxObstacle, SceneObstacle

PLAN = f"{paths.WORLD}/plan"
OBSTACLES = f"{PLAN}/obstacles"
TCP_PATH = f"{PLAN}/tcp_path"
WAYPOINTS = f"{PLAN}/waypoints"
ROADMAP_NODES = f"{PLAN}/roadmap/nodes"
ROADMAP_EDGES = f"{PLAN}/roadmap/edges"
ROADMAP_CELLS = f"{PLAN}/roadmap/cells"


def record_planned_reach(path: Path, planned: PlannedRun, controller: Controller,
                         target: Target, obstacles: Sequence[SceneObstacle]) -> None:
    """Write the recording of a planned reach (run or not) to ``path``.

    The file gets its footer whatever happens (the stream is closed in ``finally``).

    Args:
        path: The ``.rrd`` file.
        planned: The planned reach (``rrc.loop.planned_reach.run_plan``).
        controller: The final segment's controller (``PlannedRun.controller``), or any
            controller of the robot when nothing was run (names, limits, kinematics).
        target: The reach's target.
        obstacles: The scene's obstacles.
    """
    run = planned.run
    start = run.start if run is not None else None
    stream = open_reach_recording(Path(path), controller, target, start, title="planned")
    try:
        log_setup(stream, controller, target)
        if run is not None:
            log_reach(stream, run, controller)
        log_plan(stream, planned, obstacles, Kinematics(controller.robot))
    finally:
        close_recording(stream)
        del stream
        release_threads()


def log_plan(stream: rr.RecordingStream, planned: PlannedRun,
             obstacles: Sequence[SceneObstacle], kinematics: Kinematics) -> None:
    """Log the obstacles, the planned path, the waypoints and the roadmap (all static)."""
    strips = [strip for obstacle in obstacles for strip in _edges(obstacle)]
    if strips:
        stream.log(OBSTACLES, rr.LineStrips3D(strips, radii=[0.003], colors=[(204, 64, 51)]),
                   static=True)
    plan = planned.plan
    if plan.success:
        stream.log(TCP_PATH, rr.LineStrips3D([plan.tcp_path], radii=[0.005],
                                             colors=[(44, 160, 44)]), static=True)
        stream.log(WAYPOINTS, rr.Points3D([w.target.position for w in plan.waypoints],
                                          radii=[0.01], colors=[(44, 160, 44)]), static=True)
    nodes, edges = _roadmap(plan.roadmap, plan.tcp_path, kinematics)
    if len(nodes):
        stream.log(ROADMAP_NODES, rr.Points3D(nodes, radii=[0.006], colors=[(120, 120, 120)]),
                   static=True)
    if edges:
        stream.log(ROADMAP_EDGES, rr.LineStrips3D([nodes[[a, b]] for a, b in edges],
                                                  radii=[0.001], colors=[(160, 160, 160)]),
                   static=True)
    cells = _cells(plan.roadmap, plan.tcp_path)
    if cells:
        stream.log(ROADMAP_CELLS, rr.LineStrips3D(cells, radii=[0.0015],
                                                  colors=[(90, 120, 200)]), static=True)


def _cells(roadmap: PlanResult | PrmResult | None, tcp_path: np.ndarray) -> list[np.ndarray]:
    """Closed outlines [m] of a VCD's 2-cells, in the plane of the TCP path."""
    if not isinstance(roadmap, PlanResult) or not roadmap.cells:
        return []
    height = tcp_path[-1, 2] if len(tcp_path) else 0.0
    outlines = []
    for cell in roadmap.cells:
        ring = np.asarray(cell.exterior.coords)
        outlines.append(np.column_stack([ring[:, :2], np.full(len(ring), height)]))
    return outlines


def _roadmap(roadmap: PlanResult | PrmResult | None, tcp_path: np.ndarray,
             kinematics: Kinematics) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """World positions [m] of the roadmap's nodes and its edges (index pairs)."""
    if roadmap is None or len(roadmap.nodes) == 0:
        return np.zeros((0, 3)), []
    if isinstance(roadmap, PrmResult):
        nodes = np.array([kinematics.tcp_pose(q)[0] for q in roadmap.nodes])
    else:
        height = tcp_path[-1, 2] if len(tcp_path) else 0.0
        nodes = np.column_stack([roadmap.nodes, np.full(len(roadmap.nodes), height)])
    return nodes, list(roadmap.edges)


def _edges(obstacle: SceneObstacle) -> list[np.ndarray]:
    """An obstacle's outline: bottom ring, top ring and the vertical edges [m]."""
    bottom, top = obstacle.z_range
    if isinstance(obstacle, BoxObstacle):
        ring = np.asarray(obstacle.footprint().exterior.coords)[:-1]
    else:
        ring = np.asarray(obstacle.polygon, dtype=float)
    lower = np.column_stack([ring, np.full(len(ring), bottom)])
    upper = np.column_stack([ring, np.full(len(ring), top)])
    strips = [np.vstack([lower, lower[:1]]), np.vstack([upper, upper[:1]])]
    strips.extend(np.array([a, b]) for a, b in zip(lower, upper, strict=True))
    return strips

