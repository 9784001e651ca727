"""Where a reach recording puts each signal (entity paths) and how the viewer lays it out.

The paths are shared by the recorder (``controllers/recording/recording.py``) and the
blueprint below; the README's "Recordings (rerun)" section lists them. Every
time series is logged on two timelines, ``step`` (control step index) and
``sim_time`` (simulated time [s]).
"""

from __future__ import annotations

import rerun.blueprint as rrb

#: Timelines every per-step signal is logged on.
STEP_TIMELINE = "step"
SIM_TIME_TIMELINE = "sim_time"

# Every per-step signal is a column block of one entity per panel (``STEP_SERIES``): each
# entity costs its own row ids and timelines in the file (~0.2 ms a recording at 1879 steps),
# so the signals of a panel share one, told apart by their series names.

# Joint rates [rad/s]: commanded, demanded (before the guards), measured, n series each.
QDOT = "/joints/qdot/rates"
#: The joints' velocity caps, +cap_i then -cap_i: 2 n series, on the first and last step.
CAPS = "/joints/qdot/caps"
SPIKE_MARKERS = "/joints/qdot/spike"
SPIKE_PREVENTED_MARKERS = "/joints/qdot/spike_prevented"
HALT_MARKERS = "/joints/qdot/halt"

# SVD of the masked Jacobian: the singular values, the manipulability, the damping applied.
SVD_VALUES = "/svd/values"
SIGMA_GUARD = "/svd/sigma_guard"
SIGMA_CROSSING_MARKERS = "/svd/sigma_crossing"
CONDITION = "/svd/condition"

# Guards: one scale per guard, in ``GUARD_NAMES`` order.
GUARD_SCALES = "/guards/scale"
GUARD_MARKERS = "/guards/singularity_events"

# Null space: q_dot_null per joint, then the leak |J q_dot_null|.
NULL_SPACE = "/null_space/motion"

# Task error: position [m], orientation [rad].
TASK_ERROR = "/task/error"

#: Each per-step entity and the ``ReachTrace`` fields it holds, in column order.
STEP_SERIES = {
    QDOT: ("qdot", "qdot_demanded", "qdot_measured"),
    SVD_VALUES: ("sigma", "manipulability", "damping"),
    CONDITION: ("condition",),
    GUARD_SCALES: ("scales",),
    NULL_SPACE: ("qdot_null", "leak"),
    TASK_ERROR: ("position_error", "orientation_error"),
}

# Event log (rr.TextLog).
EVENTS = "/events"

# 3D, world frame (z up), decimated.
WORLD = "/world"
#: One entity per link under it: the link's simulated geometry (static, link frame), moved by
#: its world pose (``Transform3D``, every frame): ``link_entity``.
ROBOT_GEOMETRY = "/world/robot/geometry"
JOINTS = "/world/robot/joints"
TCP = "/world/tcp/position"
TCP_TRAIL = "/world/tcp/trail"
TARGET = "/world/target"
ELLIPSOID = "/world/tcp/manipulability"
NULL_SELF_MOTION = "/world/null_space/self_motion"
NULL_UNPROJECTED = "/world/null_space/unprojected"


def link_entity(body: str) -> str:
    """The entity of one link's geometry (``body``: the MuJoCo body, i.e. the URDF link)."""
    return f"{ROBOT_GEOMETRY}/{body}"


def reach_blueprint(velocity_cap_max: float | None = None) -> rrb.Blueprint:
    """The viewer layout stored in every reach recording.

    Left: the 3D view over the event log. Right, top to bottom: joint rates with
    their caps and spike markers; singular values (tabs: condition number, task
    error); guard scales beside the null-space motion.

    Args:
        velocity_cap_max: Largest joint velocity cap [rad/s]; when given the
            joint-rate plot opens on +-3 times it, so a spike runs off the top
            while the caps stay readable (double-click the plot to fit all).
    """
    axis = (rrb.ScalarAxis(range=(-3.0 * velocity_cap_max, 3.0 * velocity_cap_max))
            if velocity_cap_max is not None else None)
    joint_rates = rrb.TimeSeriesView(name="Joint rates [rad/s]", origin="/joints",
                                     axis_y=axis)
    svd = rrb.Tabs(
        rrb.TimeSeriesView(name="Singular values", origin="/svd",
                           contents=["+ /svd/**", f"- {CONDITION}"]),
        rrb.TimeSeriesView(name="Condition number", origin=CONDITION),
        rrb.TimeSeriesView(name="Task error [m], [rad]", origin="/task"),
    )
    guards_and_null = rrb.Horizontal(
        rrb.TimeSeriesView(name="Guard scales", origin="/guards"),
        rrb.TimeSeriesView(name="Null space [rad/s]", origin="/null_space"),
    )
    left = rrb.Vertical(
        rrb.Spatial3DView(name="3D", origin=WORLD),
        rrb.TextLogView(name="Events", origin=EVENTS),
        row_shares=[3, 1],
    )
    right = rrb.Vertical(joint_rates, svd, guards_and_null, row_shares=[2, 2, 1])
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[2, 3]),
                         collapse_panels=False)
