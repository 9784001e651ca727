"""The README's picture: pinv and guarded joint rates through planar2's stretched singularity."""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rrc.control.factory import make_controller  # noqa: E402
from rrc.law.task import Target  # noqa: E402
from rrc.loop.closed_loop import run_reach  # noqa: E402
from rrc.loop.events import detect_events  # noqa: E402
from rrc.models import load_robot  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Run both reaches and save the figure (what the recording's plots show)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/spike.png", help="PNG to write")
    args = parser.parse_args(argv)

    robot = load_robot("planar2")
    target = Target(np.array([1.0, 1.0, 0.0]))
    start = robot.named_configurations["stretched"]
    figure, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True, constrained_layout=True)
    for ax, name in zip(axes[:2], ("pinv", "guarded"), strict=True):
        # One reach per controller; the same events the recording logs.
        law = make_controller(name, robot, "planar_xy")
        run = run_reach(law, target, start)
        trace, caps = run.trace, run.velocity_caps
        events = detect_events(trace, caps, law.params.sigma_guard, robot.joint_names,
                               run.end_reason)
        for j, joint in enumerate(robot.joint_names):
            color = f"C{j}"
            ax.plot(trace.t, np.abs(trace.qdot[:, j]), color=color, lw=1.8,
                    label=f"|{joint}| commanded")
            if name == "guarded":
                ax.plot(trace.t, np.abs(trace.qdot_demanded[:, j]), color=color, lw=0.8,
                        ls="--", label=f"|{joint}| demanded")
        ax.axhline(caps.max(), color="k", lw=0.8, label="cap")
        for event in events:
            if event.kind in ("spike", "spike_prevented"):
                spike = event.kind == "spike"
                ax.plot(trace.t[event.step], abs(event.value), "x" if spike else "D",
                        color="red" if spike else "orange", ms=8,
                        label=event.kind.replace("_", " "))
        ax.set_yscale("log")
        ax.set_ylabel("|q_dot| [rad/s]")
        ax.set_title(f"{name}: {run.end_reason} after {run.steps} steps")
        ax.legend(fontsize=7, loc="upper right", ncols=2)
        if name == "guarded":
            axes[2].plot(trace.t, trace.sigma[:, -1], color="C2", label="sigma_2 (guarded run)")
            axes[2].axhline(law.params.sigma_guard, color="k", lw=0.8, ls=":",
                            label="sigma_guard")
            axes[2].plot(trace.t, trace.scales[:, 0], color="C3", label="singularity guard scale")
    axes[2].set_xlim(0, 0.8)
    axes[2].set_xlabel("sim_time [s]")
    axes[2].legend(fontsize=7, loc="lower right")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
