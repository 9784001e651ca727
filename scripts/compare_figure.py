"""The README's comparison: pinv, servo, mink and guarded joint rates on a UR5 wrist crossing."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rrc.cli.arguments import Parser, positive_number
from rrc.control.factory import make_controller  # noqa: E402
from rrc.law.task import Target  # noqa: E402
from rrc.loop.closed_loop import ReachSettings, run_reach  # noqa: E402
from rrc.models import load_robot  # noqa: E402

#: The gauntlet's "wrist-cross" reach (scenes/suites/singular_ur5.toml): q5 crosses 0.
TARGET, RPY = np.array([0.4869, 0.1878, 0.5385]), np.array([0.0, 1.2708, 1.5708])
CONTROLLERS = ("pinv", "servo", "mink", "guarded")


def main(argv: list[str] | None = None) -> int:
    """Run the reach with each controller and save the figure."""
    parser = Parser(description=__doc__)
    parser.add_argument("--out", default="docs/compare_wrist_crossing.png", help="PNG to write")
    parser.add_argument("--duration", type=positive_number, default=3.0,
                        help="timeout per reach [s]")
    args = parser.parse_args(argv)

    robot = load_robot("ur5")
    target = Target.from_rpy(TARGET, RPY)
    figure, (rates, sigmas) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True,
                                           constrained_layout=True)
    for name in CONTROLLERS:
        # Same reach, same loop, same measurements; only the controller changes.
        run = run_reach(make_controller(name, robot, "pose"), target,
                        settings=ReachSettings(duration=args.duration))
        ratio = np.max(np.abs(run.trace.qdot) / run.velocity_caps, axis=1)
        label = f"{name} ({'reached' if run.reached else run.end_reason}, peak {ratio.max():.3g})"
        rates.semilogy(run.trace.t, np.maximum(ratio, 1e-6), label=label, linewidth=1.4)
        sigmas.semilogy(run.trace.t, np.maximum(run.trace.sigma[:, -1], 1e-12), label=name,
                        linewidth=1.2)
    rates.axhline(1.0, color="black", linestyle="--", linewidth=1.0, label="cap")
    rates.set_ylabel("max over joints |q̇ᵢ| / capᵢ (commanded)")
    rates.set_title("UR5 wrist crossing (q5 from -pi/2 through 0), full pose task")
    rates.legend(fontsize=8)
    sigmas.set_ylabel("smallest singular value")
    sigmas.set_xlabel("time [s]")
    sigmas.legend(fontsize=8)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=110)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
