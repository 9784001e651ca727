"""Where a reach recording puts each signal (entity paths) and how the viewer lays it out.

The paths are shared by the recorder (``controllers/recording/recording.py``) and the
blueprint below; docs/recordings.md lists them. Every
time series is logged on two timelines, ``step`` (control step index) and
``sim_time`` (simulated time [s]), at the steps where it changes (``recording.changing_rows``).

The layout is what a person sees on opening a file, without touching anything
(checked on screenshots of the real viewer: ``scripts/viewer_screenshots.py``):
every plot fits its data (no fixed range clips a spike), legends sit in a
corner away from the early steps, quantities spanning decades are plotted as
log10 (rerun 0.41 has no log axis), and the side panels start collapsed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import rerun.blueprint as rrb
from rerun.blueprint.encodings import TextLogColumn, TimelineColumn

#: Timelines every per-step signal is logged on.
STEP_TIMELINE = "step"
SIM_TIME_TIMELINE = "sim_time"

# Every per-step signal is a column block of one entity per panel (``step_series``): each
# entity costs its own row ids and timelines in the file (~0.2 ms a recording at 1879 steps),
# so the signals of a panel share one, told apart by their series names.

# Joint speed against its cap [1]: |q_dot_i| / cap_i commanded (n series), then the largest
# demanded one (before the guards: max_i |q_dot_demanded_i| / cap_i), then the cap itself (1),
# one line for every joint.
SPEED_RATIO = "/speed/ratio"
#: Markers of spikes (commanded over the cap), prevented spikes (demanded over it) and halts,
#: one entity (one legend entry), each row styled as its kind.
SPEED_MARKERS = "/speed/events"

# Joint rates [rad/s]: commanded, demanded (before the guards), measured, n series each.
QDOT = "/joints/qdot/rates"
#: The joints' velocity caps, +cap_i then -cap_i: 2 n series, on the first and last step.
CAPS = "/joints/qdot/caps"

# Singular values of the masked Jacobian, log10 (floored at ``LOG_FLOOR``), then the damping
# the inverse policy applied, log10 (only while it is > 0: it is compared with sigma); the
# guard threshold (log10), the crossing markers.
SIGMA = "/svd/log10_sigma"
SIGMA_GUARD = "/svd/log10_sigma_guard"
SIGMA_CROSSING_MARKERS = "/svd/sigma_crossing"
#: Condition number sigma_max / sigma_min (saturated), then the manipulability (the product
#: of the singular values), both log10.
CONDITION = "/conditioning/log10"

# Guards: one scale per guard, in ``GUARD_NAMES`` order, drawn only while the guard acts.
GUARD_SCALES = "/guards/scale"
GUARD_MARKERS = "/guards/singularity_events"

# Null space: q_dot_null per joint [rad/s], then the leak |J q_dot_null| (task units per
# second: [m/s] for position tasks), its own unit in its series name.
NULL_SPACE = "/null_space/motion"

# Task error: position [m], then orientation [rad] when the mask controls it.
TASK_ERROR = "/task/error"

#: log10 of a value at or below this is drawn at log10(LOG_FLOOR) (an exact 0 has no log).
LOG_FLOOR = 1e-6
#: Null-space values below this are rounding noise of the projector (~1e-15 where J has full
#: rank and no spare joint, e.g. the UR5 on a pose task): logged as 0, or the plot's own
#: range would magnify the noise into what looks like motion.
NULL_NOISE = 1e-12

# Event log (rr.TextLog).
EVENTS = "/events"
#: The recording's name as the event log's first row (step 0): the viewer shows a
#: recording's name only in its collapsed side panel. A child of ``EVENTS``, so the
#: Events view shows it and ``EVENTS`` itself holds only the detected events.
RUN_NAME = "/events/run"

# 3D, world frame (z up), decimated.
#: The world frame: z up, and its axes (x red, y green, z blue) a quarter of the reach long.
WORLD = "/world"
#: One entity per link under it: the link's simulated geometry (static, link frame), moved by
#: its world pose (``Transform3D``, every frame): ``link_entity``.
ROBOT_GEOMETRY = "/world/robot/geometry"
JOINTS = "/world/robot/joints"
TCP = "/world/tcp/position"
TCP_TRAIL = "/world/tcp/trail"
TARGET = "/world/target"
#: The target's label, on a small point beside it (the TCP's ellipsoid covers the target).
TARGET_LABEL = "/world/target_label"
ELLIPSOID = "/world/tcp/manipulability"
NULL_SELF_MOTION = "/world/null_space/self_motion"
NULL_UNPROJECTED = "/world/null_space/unprojected"


def step_series(orientation: bool) -> dict[str, tuple[str, ...]]:
    """Each per-step entity and what it holds, in column order.

    Entries are ``ReachTrace`` fields, logged as they are, or a derived quantity:
    ``speed_ratio`` (|qdot_i| / cap_i per joint, then max_i |qdot_demanded_i| / cap_i,
    then 1),
    ``log10:<field>`` (log10 of the field, floored at ``LOG_FLOOR``),
    ``log10_positive:<field>`` (the same, NaN where the field is 0: drawn only while > 0)
    ``denoised:<field>`` (0 where |field| < ``NULL_NOISE``)
    and ``nan_idle:scales`` (the guard scales, NaN where a guard is idle at 1 and so is
    the step either side, so an idle guard draws nothing).

    Seven entities: each costs its row ids and two time columns on every step (most of
    a recording's bytes per step).

    Args:
        orientation: The task mask controls orientation (the task error then has
            an orientation column).
    """
    return {
        SPEED_RATIO: ("speed_ratio",),
        QDOT: ("qdot", "qdot_demanded", "qdot_measured"),
        SIGMA: ("log10:sigma", "log10_positive:damping"),
        CONDITION: ("log10:condition", "log10:manipulability"),
        GUARD_SCALES: ("nan_idle:scales",),
        NULL_SPACE: ("denoised:qdot_null", "denoised:leak"),
        TASK_ERROR: ("position_error", "orientation_error") if orientation
        else ("position_error",),
    }


def link_entity(body: str) -> str:
    """The entity of one link's geometry (``body``: the MuJoCo body, i.e. the URDF link)."""
    return f"{ROBOT_GEOMETRY}/{body}"


class Eye(NamedTuple):
    """A 3D view's eye, world frame [m]: where it is, what it looks at, which way is up."""

    position: tuple[float, float, float]
    look_target: tuple[float, float, float]
    up: tuple[float, float, float]


#: Vertical field of view of rerun's 3D eye [rad] (``re_view_spatial``'s default, 55 deg).
EYE_FOV_Y = np.radians(55.0)


def arm_reach(chain: np.ndarray) -> float:
    """An upper bound of the reach from the first joint [m]: the chain's length.

    Args:
        chain: (m, 3) the base, every joint origin and the TCP [m], at any configuration.
    """
    chain = np.asarray(chain, dtype=float)
    return max(float(np.sum(np.linalg.norm(np.diff(chain[1:], axis=0), axis=1))), 1e-3)


def eye_for_arm(chain: np.ndarray, planar: bool) -> Eye:
    """An eye that frames the arm's whole workspace, from its size.

    ``chain`` is the arm at any configuration: the base, every joint origin and
    the TCP (m, 3) [m]; its length (the sum of the segments) bounds the reach
    ``R`` from the first joint. A planar arm (moving in z = 0) is seen from
    straight above (+y up on screen), its reach disc filling the view. A spatial arm is
    seen from the front-right and above (azimuth -60 deg from the way it faces,
    elevation 22 deg) looking at the middle of its reach, so that the base, the floor under it
    and the reach above the shoulder are all in view.

    Args:
        chain: (m, 3) base, joint origins and TCP [m].
        planar: The arm moves in the plane z = 0.
    """
    chain = np.asarray(chain, dtype=float)
    shoulder = chain[1] if chain.shape[0] > 1 else chain[0]
    reach = arm_reach(chain)
    if planar:
        distance = 1.05 * reach / np.tan(EYE_FOV_Y / 2.0)
        centre = (float(shoulder[0]), float(shoulder[1]), 0.0)
        return Eye((centre[0], centre[1], distance), centre, (0.0, 1.0, 0.0))
    height = float(shoulder[2]) + reach  # the highest point the TCP reaches
    facing = _facing(chain)
    ahead, aside = 0.35 * reach, 0.1 * reach
    centre = np.array([ahead * np.cos(facing) - aside * np.sin(facing),
                       ahead * np.sin(facing) + aside * np.cos(facing), 0.45 * height])
    azimuth, elevation = facing + np.radians(-60.0), np.radians(22.0)
    direction = np.array([np.cos(azimuth) * np.cos(elevation),
                          np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
    distance = 0.42 * max(height, reach) / np.sin(EYE_FOV_Y / 2.0)
    position = centre + distance * direction
    return Eye(tuple(float(v) for v in position), tuple(float(v) for v in centre),
               (0.0, 0.0, 1.0))


def _facing(chain: np.ndarray) -> float:
    """The base axis the arm faces at ``chain`` [rad about z]: its TCP's bearing, to 90 deg.

    Arms are modelled facing along a base axis (+x for the Panda and the URs, -y for
    the SO-100); snapping keeps a small bend at home from turning the view.
    """
    horizontal = chain[-1, :2] - chain[0, :2]
    if float(np.hypot(*horizontal)) < 1e-9:  # TCP straight above the base
        return 0.0
    quarter = np.pi / 2.0
    return float(np.round(np.arctan2(horizontal[1], horizontal[0]) / quarter) * quarter)


#: The three main plots' titles (with their units).
SPEED_VIEW = "Joint speed / cap  |q̇ᵢ| / capᵢ  [1]: commanded per joint, the largest demanded"
GUARDS_VIEW = "Guards acting: each one's scale on the command [1]  (drawn only below 1)"


def sigma_view(orientation: bool) -> str:
    """The singular-value plot's title: J maps [rad/s] to [m/s] (and [rad/s] when orienting)."""
    units = "m/rad; rad/rad" if orientation else "m/rad"
    return (f"Singular values σᵢ of J, damping λ: log₁₀ [{units}]  (white: σ_guard; "
            f"below 1e-6 drawn at -6)")


def detail_views(orientation: bool) -> tuple[str, ...]:
    """The tabbed plots' titles, in order: joint rates, task error, conditioning, null space."""
    leak = "[m/s; rad/s]" if orientation else "[m/s]"
    return ("Joint rates [rad/s]",
            "Task error [m], [rad]" if orientation else "Task error [m]",
            "log₁₀ condition number [1], log₁₀ manipulability ∏σᵢ",
            f"Null space: q̇_null [rad/s] (joint colours), leak |J q̇_null| {leak} (white)")


def reach_blueprint(eye: Eye | None = None, orientation: bool = False) -> rrb.Blueprint:
    """The viewer layout stored in every reach recording.

    Left: the 3D view (``eye``) over the event log. Right, top to bottom: joint
    speed / cap with the cap at 1 and the spike markers; log10 of the singular
    values and the damping with the guard threshold; the guard scales while they
    act; a tab group with the joint rates [rad/s], the task error, the condition
    number and manipulability, the null space. The blueprint, selection and time
    panels start collapsed; time follows the data (the cursor at the last step).

    Args:
        eye: The 3D eye (``eye_for_arm``); default: rerun's own (fits the scene).
        orientation: The task controls orientation (the titles' units say so).
    """
    legend_top = rrb.PlotLegend(corner="RightTop")
    legend_bottom = rrb.PlotLegend(corner="RightBottom")
    speed = rrb.TimeSeriesView(name=SPEED_VIEW, origin="/speed", plot_legend=legend_top)
    sigma = rrb.TimeSeriesView(name=sigma_view(orientation), origin="/svd",
                               plot_legend=legend_bottom)
    guards = rrb.TimeSeriesView(name=GUARDS_VIEW, origin="/guards", plot_legend=legend_bottom)
    names = detail_views(orientation)
    details = rrb.Tabs(
        rrb.TimeSeriesView(name=names[0], origin="/joints",
                           plot_legend=rrb.PlotLegend(visible=False)),
        rrb.TimeSeriesView(name=names[1], origin="/task", plot_legend=legend_top),
        rrb.TimeSeriesView(name=names[2], origin="/conditioning", plot_legend=legend_top),
        rrb.TimeSeriesView(name=names[3], origin="/null_space",
                           plot_legend=rrb.PlotLegend(visible=False)),
        active_tab=0,
    )
    eye_controls = (rrb.EyeControls3D(kind="Orbital", position=eye.position,
                                      look_target=eye.look_target, eye_up=eye.up)
                    if eye is not None else None)
    view_3d = rrb.Spatial3DView(name="3D", origin=WORLD, eye_controls=eye_controls)
    events = rrb.TextLogView(
        name="Events", origin=EVENTS,
        columns=rrb.TextLogColumns(
            timeline_columns=[TimelineColumn(SIM_TIME_TIMELINE)],
            text_log_columns=[TextLogColumn("LogLevel"), TextLogColumn("Body"),
                              TextLogColumn("EntityPath", visible=False)]))
    left = rrb.Vertical(view_3d, events, row_shares=[3, 2])
    right = rrb.Vertical(speed, sigma, guards, details, row_shares=[4, 4, 3, 2])
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[5, 7]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=STEP_TIMELINE, play_state="following"),
    )
