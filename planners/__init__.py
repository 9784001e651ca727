"""Planners: 2-D roadmaps on polygons, and a probabilistic roadmap in joint space.

The visibility graph and the vertical cell decomposition plan on polygonal worlds
(pure geometry: shapely, networkx); ``prm.py`` plans the whole arm in joint space,
checked by MuJoCo. Lengths are in metres.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rrc.common.lazy import lazy_names

if TYPE_CHECKING:
    from rrc.planners.path import NoPathReason, PlanResult, path_length
    from rrc.planners.vertical_cell_decomposition import CellDecomposition, decompose, plan_vcd
    from rrc.planners.visibility_graph import plan_visibility
    from rrc.planners.world2d import Obstacle, World2D

__all__ = ["CellDecomposition", "NoPathReason", "Obstacle", "PlanResult", "World2D",
           "decompose", "path_length", "plan_vcd", "plan_visibility"]
__getattr__, __dir__ = lazy_names(__name__, {
    "NoPathReason": "rrc.planners.path", "PlanResult": "rrc.planners.path",
    "path_length": "rrc.planners.path",
    "CellDecomposition": "rrc.planners.vertical_cell_decomposition",
    "decompose": "rrc.planners.vertical_cell_decomposition",
    "plan_vcd": "rrc.planners.vertical_cell_decomposition",
    "plan_visibility": "rrc.planners.visibility_graph",
    "Obstacle": "rrc.planners.world2d", "World2D": "rrc.planners.world2d",
})
