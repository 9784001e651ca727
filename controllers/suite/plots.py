"""A PNG per reach: joint rates against their caps, and the singular values, over time.

Drawn with matplotlib's Agg canvas on a bare ``Figure`` (no pyplot, no display),
so it works headless and in worker processes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rrc.control.names import PEER_NAMES
from rrc.loop.closed_loop import ReachRun
from rrc.models import Robot
from rrc.suite.gate import Bounds, Violation

if TYPE_CHECKING:
    from matplotlib.figure import Figure

CLIP = 50.0  # the rate panels stop at this ratio; the peak is printed on the panel


#: The panel that shows each bound (the others are listed in words on the figure).
PANEL_OF_BOUND = {"commanded_speed": 0, "measured_speed": 1, "acceleration": 2}


def plot_reach(run: ReachRun, robot: Robot, title: str, violations: Sequence[Violation],
               bounds: Bounds, path: Path) -> None:
    """Write the reach's PNG (``reach_figure``) to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    reach_figure(run, robot, title, violations, bounds).savefig(path)


def reach_figure(run: ReachRun, robot: Robot, title: str, violations: Sequence[Violation],
                 bounds: Bounds) -> Figure:
    """The reach's figure (a matplotlib ``Figure`` on an Agg canvas).

    Four panels sharing the time axis [s]: commanded ``|q_dot_i| / cap_i`` against 1;
    MuJoCo-measured ``|q_dot_i| / cap_i`` against ``1 + tolerance``; the commanded
    acceleration ``|q_dot_k - q_dot_k-1| / (a_max_i dt)`` against ``1 + slack``; the
    singular values of the masked Jacobian (log scale), with the guarded law's
    ``sigma_guard``. Each violation is marked on the panel of its bound, a red line at
    its worst step with a legend entry; a violation no panel shows (an expectation, a
    claim, contacts, MuJoCo warnings...) is written on the figure.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from rrc.loop.metrics import accel_ratios

    trace = run.trace
    t = trace.t
    figure = Figure(figsize=(9.0, 10.0), dpi=90, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(4, 1, sharex=True)
    verdict = "FAIL" if violations else "ok"
    figure.suptitle(f"{title} [{run.controller}]: {run.end_reason}, {verdict}")
    with np.errstate(invalid="ignore"):
        panels = (
            (axes[0], np.abs(trace.qdot) / run.velocity_caps, 1.0,
             r"commanded $|\dot q_i|$ / cap$_i$"),
            (axes[1], np.abs(trace.qdot_measured) / run.velocity_caps,
             1.0 + bounds.measured_tolerance, r"measured $|\dot q_i|$ / cap$_i$"),
            (axes[2], accel_ratios(trace.qdot, run.acceleration_caps, run.dt),
             1.0 + bounds.accel_slack, r"$|\Delta \dot q_i|$ / ($a_{max,i}$ dt)"),
        )
    for axis, ratios, limit, label in panels:
        for j, name in enumerate(robot.joint_names):
            axis.plot(t, ratios[:, j], lw=1.0,
                      label=f"{name} (cap {run.velocity_caps[j]:.3g} rad/s)")
        axis.axhline(limit, color="k", ls="--", lw=1.0, label=f"bound {limit:.3g}")
        axis.set_ylabel(label)
        top = float(np.nanmax(ratios)) if np.isfinite(ratios).any() else limit
        axis.set_ylim(0.0, max(1.1 * limit, min(1.05 * top, CLIP)))
        axis.text(0.01, 0.92, f"peak {top:.4g}" + (" (axis clipped)" if top > CLIP else ""),
                  transform=axis.transAxes, fontsize=8, va="top")
    sigma = np.maximum(trace.sigma, 1e-12)
    for i in range(sigma.shape[1]):
        axes[3].semilogy(t, sigma[:, i], lw=1.0, label=rf"$\sigma_{i + 1}$")
    if run.params.guarded and run.controller not in PEER_NAMES:  # the guard acts below it
        axes[3].axhline(run.params.sigma_guard, color="k", ls="--", lw=1.0,
                        label=f"sigma_guard {run.params.sigma_guard:.3g}")
    axes[3].set_ylabel("singular values")
    axes[3].set_xlabel("t [s]")
    unshown = []
    for violation in violations:
        panel = PANEL_OF_BOUND.get(violation.bound)
        if panel is None or violation.step is None or violation.step >= t.shape[0]:
            unshown.append(violation.message)
            continue
        where = f"joint {violation.joint}, " if violation.joint is not None else ""
        axes[panel].axvline(t[violation.step], color="r", lw=1.0, alpha=0.8,
                            label=f"violation: {where}step {violation.step}")
    axes[0].legend(fontsize=7, ncols=2, loc="upper right")
    for axis in axes[1:3]:
        if any(line.get_color() == "r" for line in axis.get_lines()):
            axis.legend(fontsize=7, ncols=2, loc="upper right")
    axes[3].legend(fontsize=7, ncols=3, loc="lower right")
    if unshown:  # below the panels, in a strip kept free of them
        text = "\n".join(f"violation: {m}" for m in unshown)[:600]
        strip = min(0.25, 0.012 + 0.014 * (text.count("\n") + 1))
        figure.get_layout_engine().set(rect=(0.0, strip, 1.0, 1.0 - strip))
        figure.text(0.01, 0.005, text, fontsize=7, color="r", va="bottom", wrap=True)
    return figure
