"""2-D roadmap planners on polygonal worlds: visibility graph and vertical cell decomposition.

Pure geometry (shapely + networkx), no simulator. Lengths are in metres.
"""

from rrc.planners.path import NoPathReason, PlanResult, path_length
from rrc.planners.vertical_cell_decomposition import CellDecomposition, decompose, plan_vcd
from rrc.planners.visibility_graph import plan_visibility
from rrc.planners.world2d import Obstacle, World2D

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
