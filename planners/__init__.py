"""2-D roadmap planners on polygonal worlds: visibility graph and vertical cell decomposition.

Pure geometry (shapely + networkx), no simulator. Lengths are in metres.
"""

from planners.path import NoPathReason, PlanResult, path_length
from planners.vertical_cell_decomposition import CellDecomposition, decompose, plan_vcd
from planners.visibility_graph import plan_visibility
from planners.world2d import Obstacle, World2D

__all__ = [
    "CellDecomposition",
    "NoPathReason",
    "Obstacle",
    "PlanResult",
    "World2D",
    "decompose",
    "path_length",
    "plan_vcd",
    "plan_visibility",
]
