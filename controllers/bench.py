"""``rrc bench``: speed of every controller, measured side by side in one run.

Absolute times vary with the machine and its load; ratios measured in the same
run are the figures to compare. Timings are medians of repeated batches, the
controllers interleaved batch by batch so that a load spike hits them all.

Sections:

1. One controller step [us] on planar2, ur5 and panda (FK + Jacobian + SVD +
   guards + null space), along the configurations of a real reach, and each
   controller's ratio to ``mink.solve_ik`` alone (the QP peer's own cost).
2. Closed-loop control steps per second (MuJoCo step + controller + recording
   into the trace), for the guarded controller.
"""

from __future__ import annotations

import datetime
import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import mink
import numpy as np

from controllers.closed_loop import run_reach
from controllers.controller import CONTROLLER_NAMES, make_controller
from controllers.task import Target
from models import get_robot

#: Robots and task masks measured, in table order.
CASES = (("planar2", "planar_xy"), ("ur5", "position"), ("ur5", "pose"),
         ("panda", "position"), ("panda", "pose"))


def machine() -> dict[str, Any]:
    """The machine the figures were measured on."""
    model = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "python": platform.python_version(),
            "date": datetime.date.today().isoformat()}


def _target(robot_name: str, mask: str) -> Target:
    robot = get_robot(robot_name)
    if mask == "pose":
        return Target.from_rpy(robot.demo_target, np.array([np.pi, 0.0, 0.0]))
    return Target(robot.demo_target)


def _median_us(calls: dict[str, Callable[[], None]], repeats: int, batch: int
               ) -> dict[str, float]:
    """Median microseconds per call of each callable, batches interleaved."""
    samples: dict[str, list[float]] = {name: [] for name in calls}
    for fn in calls.values():  # warm up (compilation, caches)
        fn()
    for _ in range(repeats):
        for name, fn in calls.items():
            start = time.perf_counter()
            for _ in range(batch):
                fn()
            samples[name].append((time.perf_counter() - start) / batch * 1e6)
    return {name: statistics.median(values) for name, values in samples.items()}


def step_times(robot_name: str, mask: str, repeats: int = 15, configurations: int = 200
               ) -> dict[str, float]:
    """Median us of one ``solve`` per controller, plus ``mink.solve_ik`` alone.

    The configurations come from a guarded reach to the demo target, so every
    controller is timed on the same, realistic states.
    """
    robot = get_robot(robot_name)
    target = _target(robot_name, mask)
    run = run_reach(make_controller("guarded", robot, mask), target)
    picks = np.linspace(0, run.steps - 1, configurations).astype(int)
    states = [(run.trace.q[i].copy(), run.trace.qdot[i - 1].copy() if i else
               np.zeros(robot.nq)) for i in picks]
    calls: dict[str, Callable[[], None]] = {}
    for name in CONTROLLER_NAMES:
        controller = make_controller(name, robot, mask)
        calls[name] = _cycle(controller.solve, target, states)
    peer = make_controller("mink", robot, mask)
    peer.solve(states[0][0], target, states[0][1])  # sets the frame task's target
    calls["mink.solve_ik"] = _mink_qp_only(peer, states)
    return _median_us(calls, repeats, batch=len(states))


def _cycle(solve: Callable, target: Target, states: list) -> Callable[[], None]:
    index = [0]

    def call() -> None:
        q, qdot_prev = states[index[0]]
        index[0] = (index[0] + 1) % len(states)
        solve(q, target, qdot_prev)

    return call


def _mink_qp_only(controller: Any, states: list) -> Callable[[], None]:
    """``configuration.update`` + ``mink.solve_ik`` only: the QP peer's own cost."""
    configuration, tasks = controller.configuration, controller.tasks
    qpos = controller._qpos.copy()
    index_q = controller._qpos_index
    params, mink_params = controller.params, controller.mink_params
    index = [0]

    def call() -> None:
        q, _ = states[index[0]]
        index[0] = (index[0] + 1) % len(states)
        qpos[index_q] = q
        configuration.update(qpos)
        mink.solve_ik(configuration, tasks, params.dt, mink_params.solver,
                      damping=mink_params.qp_damping, limits=controller.mink_limits)

    return call


def loop_rate(robot_name: str = "panda", repeats: int = 5) -> dict[str, float]:
    """Closed-loop control steps per second (median over repeated demo reaches)."""
    robot = get_robot(robot_name)
    controller = make_controller("guarded", robot, "position")
    target = Target(robot.demo_target)
    rates = []
    for _ in range(repeats):
        run = run_reach(controller, target)
        rates.append(run.steps / run.wall_time_s)
    return {"steps_per_s": statistics.median(rates), "steps": float(run.steps)}


def run_bench(repeats: int = 15, configurations: int = 200) -> dict[str, Any]:
    """Every section; the JSON-ready result."""
    steps = {f"{robot}/{mask}": step_times(robot, mask, repeats, configurations)
             for robot, mask in CASES}
    return {"machine": machine(), "step_us": steps, "loop": loop_rate(repeats=max(1, repeats // 3))}


def markdown(result: dict[str, Any]) -> str:
    """The result as markdown tables (what the README includes)."""
    m = result["machine"]
    names = [*CONTROLLER_NAMES, "mink.solve_ik"]
    lines = [f"Measured {m['date']} on {m['cpu']} ({m['cores']} cores), Python {m['python']}. "
             "Absolute times vary with the machine and its load; the ratios, measured "
             "side by side in one run, are the figures to compare.", "",
             "One controller step, median [us], and how many times faster than "
             "`mink.solve_ik` alone (the QP peer's own cost) in the same run:", "",
             "| robot / task | " + " | ".join(names) + " |",
             "|---|" + "---:|" * len(names)]
    for case, times in result["step_us"].items():
        qp = times["mink.solve_ik"]
        cells = [f"{times[n]:.1f} ({qp / times[n]:.1f}x)" for n in names]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    loop = result["loop"]
    lines += ["", f"Closed loop (panda, guarded, position task, recording off): "
                  f"{loop['steps_per_s']:,.0f} control steps/s "
                  f"(MuJoCo step + controller + trace)."]
    return "\n".join(lines) + "\n"


def add_parser(commands: Any) -> None:
    """Register ``rrc bench`` on the ``rrc`` sub-command parser."""
    bench = commands.add_parser("bench", help="controller and closed-loop speed, side by side")
    bench.add_argument("--repeats", type=int, default=15, help="timed batches per controller")
    bench.add_argument("--configurations", type=int, default=200,
                       help="reach configurations per batch")
    bench.add_argument("--json", metavar="PATH", help="write the figures here (atomically)")
    bench.add_argument("--markdown", metavar="PATH", help="write the tables here (atomically)")
    bench.set_defaults(run=_bench_command)


def _bench_command(args: Any) -> int:
    from pathlib import Path

    from controllers.cli import write_json_atomic, write_text_atomic
    from models.exceptions import InvalidInput

    for name in ("repeats", "configurations"):
        if getattr(args, name) < 1:
            raise InvalidInput(f"--{name}", f"must be >= 1 (got {getattr(args, name)})")
    result = run_bench(args.repeats, args.configurations)
    text = markdown(result)
    print(text, end="")
    if args.json:
        write_json_atomic(Path(args.json), result)
    if args.markdown:
        write_text_atomic(Path(args.markdown), text)
    return 0
