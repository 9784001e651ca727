"""A PNG per reach: joint rates against their caps, and the singular values, over time.

Drawn with matplotlib's Agg canvas on a bare ``Figure`` (no pyplot, no display),
so it works headless and in worker processes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rrc.control.names import PEER_NAMES
from rrc.loop.closed_loop import ReachRun
from rrc.models import Robot
from rrc.suite.gate import Bounds, Violation

CLIP = 50.0  # the rate panels stop at this ratio; the peak is printed on the panel


def plot_reach(run: ReachRun, robot: Robot, title: str, violations: Sequence[Violation],
               bounds: Bounds, path: Path) -> None:
    """Write the reach's PNG to ``path``.

    Three panels sharing the time axis [s]: commanded ``|q_dot_i| / cap_i``
    against 1; MuJoCo-measured ``|q_dot_i| / cap_i`` against ``1 + tolerance``;
    the singular values of the masked Jacobian (log scale), with the guarded
    law's ``sigma_guard``. The worst step of each violation is marked with a red
    line.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    trace = run.trace
    t = trace.t
    figure = Figure(figsize=(9.0, 8.0), dpi=90, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(3, 1, sharex=True)
    verdict = "FAIL" if violations else "ok"
    figure.suptitle(f"{title} [{run.controller}]: {run.end_reason}, {verdict}")
    with np.errstate(invalid="ignore"):
        panels = (
            (axes[0], np.abs(trace.qdot) / run.velocity_caps, 1.0,
             r"commanded $|\dot q_i|$ / cap$_i$"),
            (axes[1], np.abs(trace.qdot_measured) / run.velocity_caps,
             1.0 + bounds.measured_tolerance, r"measured $|\dot q_i|$ / cap$_i$"),
        )
    for axis, ratios, limit, label in panels:
        for j, name in enumerate(robot.joint_names):
            axis.plot(t, ratios[:, j], lw=1.0,
                      label=f"{name} (cap {run.velocity_caps[j]:.3g} rad/s)")
        axis.axhline(limit, color="k", ls="--", lw=1.0)
        axis.set_ylabel(label)
        top = float(np.nanmax(ratios)) if np.isfinite(ratios).any() else limit
        axis.set_ylim(0.0, max(1.1 * limit, min(1.05 * top, CLIP)))
        axis.text(0.01, 0.92, f"peak {top:.4g}" + (" (axis clipped)" if top > CLIP else ""),
                  transform=axis.transAxes, fontsize=8, va="top")
    axes[0].legend(fontsize=7, ncols=2, loc="upper right")
    sigma = np.maximum(trace.sigma, 1e-12)
    for i in range(sigma.shape[1]):
        axes[2].semilogy(t, sigma[:, i], lw=1.0, label=rf"$\sigma_{i + 1}$")
    if run.params.guarded and run.controller not in PEER_NAMES:  # the guard acts below it
        axes[2].axhline(run.params.sigma_guard, color="k", ls="--", lw=1.0,
                        label=f"sigma_guard {run.params.sigma_guard:.3g}")
    axes[2].set_ylabel("singular values")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(fontsize=7, ncols=3, loc="lower right")
    for violation in violations:
        if violation.step is not None and violation.step < t.shape[0]:
            for axis in axes:
                axis.axvline(t[violation.step], color="r", lw=0.8, alpha=0.6)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
