"""``rrc bench``: speed of every controller, measured side by side in one run.

Absolute times vary with the machine and its load; ratios measured in the same
run are the figures to compare. Timings are medians of repeated batches, the
controllers interleaved batch by batch so that a load spike hits them all.

Sections:

1. One controller step [us] on planar2, ur5 and panda, or on the arm of ``--robot``
   (FK + Jacobian + SVD +
   guards + null space), along the configurations of a real reach, and each
   controller's ratio to ``mink.solve_ik`` alone (the QP peer's own cost). A
   step is what the closed loop calls (``row_solver``: the guarded law's packed
   row, a peer's ``solve`` + ``pack``); ``guarded.solve`` is the guarded law's
   ``solve``, which also builds the ``Solution`` record.
2. Closed-loop control steps per second (MuJoCo step + controller + the trace),
   for the guarded controller, with the rerun recording off and on.
3. Wall time of the committed suites through the gate (``--jobs 2``).
4. Behaviour on the gauntlet (the committed singular-crossing suites) per
   controller: success rate, peak commanded and measured |q_dot|/cap, peak
   |q_ddot|/a_max, time to reach, time halted, final error, cap violations and
   the peak excess over the cap. The peers are judged fairly: their success
   leaves the suites' ``sigma_below``/``limit_within`` claims out (they say the
   guarded law's path crosses a singularity or nears a limit; a peer that arrives
   by another path has not failed); a QP peer (mink, pink) is over the cap only
   beyond its solver's tolerance (``QP_PRIMAL_TOLERANCE``); servo's reaches that
   start past its hard stop are "refused by design" and left out of its rate.
5. On request (``--random-reaches``), the random-reach benchmark
   (``rrc.bench.random_bench``): every controller on the same seeded reaches.
"""

from __future__ import annotations

import datetime
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mink
import numpy as np

from rrc.common.errors import InvalidInput
from rrc.control.controller import row_solver
from rrc.control.factory import make_controller
from rrc.control.names import CONTROLLER_NAMES, PEER_NAMES
from rrc.law.task import Target
from rrc.loop.closed_loop import run_reach
from rrc.models import Robot, load_robot
from rrc.scenes import SUITES_FOLDER
from rrc.scenes.simulation import Simulation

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


def _robot(robot: str | Robot) -> Robot:
    """A built-in's name loaded, or the robot itself (a robot file's, a URDF's)."""
    return load_robot(robot) if isinstance(robot, str) else robot


def cases_of(robot: Robot) -> tuple[tuple[Robot, str], ...]:
    """The cases of one robot: planar_xy for a planar arm, else position and pose."""
    masks = ("planar_xy",) if robot.planar else ("position", "pose")
    return tuple((robot, mask) for mask in masks)


#: Reach configurations a step batch takes by default: more than a demo reach's steps, so
#: every step, in order.
CONFIGURATIONS = 5000


def _target(robot: str | Robot, mask: str) -> Target:
    robot = _robot(robot)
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


def step_times(robot_name: str | Robot, mask: str, repeats: int = 15,
               configurations: int = CONFIGURATIONS) -> dict[str, float]:
    """Median us of one loop step per controller, ``guarded.solve``, ``mink.solve_ik`` alone.

    The configurations come from a guarded reach to the demo target, so every
    controller is timed on the same, realistic states, in the order the loop met
    them: every step of the reach when ``configurations`` is at least its length
    (the default), else that many evenly spaced. The order matters to a controller
    with state across steps: the guarded law's collision dampers re-measure a pair
    only once the joints have moved enough to bring it within reach
    (``controllers/control/collision.py``); states far apart make them measure more
    than the loop does.
    """
    robot = _robot(robot_name)
    target = _target(robot, mask)
    run = run_reach(make_controller("guarded", robot, mask), target)
    picks = np.linspace(0, run.steps - 1, min(configurations, run.steps)).astype(int)
    states = [(run.trace.q[i].copy(), run.trace.qdot[i - 1].copy() if i else
               np.zeros(robot.nq)) for i in picks]
    calls: dict[str, Callable[[], None]] = {}
    for name in CONTROLLER_NAMES:
        controller = make_controller(name, robot, mask)
        calls[name] = _cycle(row_solver(controller), target, states)
        if name == "guarded":
            calls["guarded.solve"] = _cycle(controller.solve, target, states)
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


#: The committed suites, and the gauntlet: the ones that cross or start at singularities.
SUITES = SUITES_FOLDER
GAUNTLET = ("singular_planar2.toml", "singular_panda.toml", "singular_ur5.toml")


def loop_rate(robot_name: str | Robot = "panda", repeats: int = 5) -> dict[str, float]:
    """Closed-loop control steps per second, recording off and on (median of demo reaches).

    The reaches without recording run first, each followed by MuJoCo's step
    alone over as many steps (``mujoco_step_us``, the reference that tells a
    slow machine from a slow loop); then the recorded ones, where the time
    counted is the whole ``record_reach`` call: the loop plus logging the trace
    to a ``.rrd`` file. (Interleaving them would let rerun's background threads
    from one recording slow the next unrecorded loop.)
    """
    from rrc.recording.recording import record_reach, release_threads

    robot = _robot(robot_name)
    controller = make_controller("guarded", robot, "planar_xy" if robot.planar else "position")
    target = Target(robot.demo_target)
    simulation = Simulation(robot, control_dt=controller.params.dt)
    off, mujoco_step, on = [], [], []
    for _ in range(repeats):
        run = run_reach(controller, target)
        off.append(run.steps / run.wall_time_s)
        simulation.reset(robot.home)
        start = time.perf_counter()
        for _ in range(run.steps):
            simulation.step()
        mujoco_step.append((time.perf_counter() - start) / run.steps * 1e6)
    with tempfile.TemporaryDirectory() as folder:
        for i in range(repeats):
            start = time.perf_counter()
            recorded = record_reach(Path(folder) / f"{i}.rrd", controller, target)
            on.append(recorded.steps / (time.perf_counter() - start))
    release_threads()
    return {"steps_per_s": statistics.median(off), "steps_per_s_recording": statistics.median(on),
            "mujoco_step_us": statistics.median(mujoco_step), "steps": float(run.steps),
            "robot": robot.name}


def suite_wall_time(jobs: int = 2, progress: Callable[[int, int, str], None] | None = None
                    ) -> dict[str, float]:
    """Wall time [s] of every committed suite through the gate, and its reach count."""
    from rrc.suite.runner import run_suites
    from rrc.suite.task_file import load_suites

    suites = load_suites(sorted(str(p) for p in SUITES.glob("*.toml")))
    start = time.perf_counter()
    outcomes = run_suites(suites, jobs=jobs, progress=progress)
    return {"wall_time_s": time.perf_counter() - start, "reaches": float(len(outcomes)),
            "jobs": float(jobs)}


def behaviour(controllers: tuple[str, ...] = CONTROLLER_NAMES, jobs: int = 2,
              progress: Callable[[int, int, str], None] | None = None
              ) -> dict[str, dict[str, float | None]]:
    """Each controller on the gauntlet suites (the file's controller overridden)."""
    from rrc.suite.runner import run_suites
    from rrc.suite.task_file import load_suites

    table: dict[str, dict[str, float | None]] = {}
    for name in controllers:
        suites = load_suites([str(SUITES / f) for f in GAUNTLET], controller=name)
        outcomes = run_suites(suites, jobs=jobs, progress=progress)
        table[name] = _behaviour_row(outcomes, suites, name)
    return table


#: The QP peers' solver tolerance on the joint step dq [rad] (daqp's default ``primal_tol``,
#: qpsolvers ``solvers/daqp_.py``): 5e-4 rad/s at dt = 2 ms.
QP_PRIMAL_TOLERANCE = 1e-6
#: The QP peers.
QP_PEERS = ("mink", "pink")


def _behaviour_row(outcomes: list, suites: list, name: str = "guarded"
                   ) -> dict[str, float | None]:
    """Controller ``name``'s gauntlet row (the module docstring says how peers are judged)."""
    dts = {suite.path: _dt(suite) for suite in suites}
    specs = {suite.key(reach): (suite, reach) for suite in suites for reach in suite.reaches}
    expects = {key: reach.expect for key, (_, reach) in specs.items()}
    failing = ("expectation", "simulation", "error") if name in PEER_NAMES else \
        ("expectation", "claim", "simulation", "error")
    ran = [o for o in outcomes if o.metrics]
    met = [o for o in ran if not any(v.bound in failing for v in o.violations)]
    # A failure from a start past servo's hard stop is its design, not a miss.
    refused = {o.key for o in outcomes if name == "servo" and o not in met
               and _servo_refuses(*specs[o.key])}
    reached = [o.metrics["time_to_reach_s"] for o in ran
               if expects[o.key] == "reach" and o.metrics.get("time_to_reach_s") is not None]
    excess = {o.key: _excess(o.metrics) for o in ran}
    if name in QP_PEERS:
        over = sum(excess[o.key] > QP_PRIMAL_TOLERANCE / dts[o.file] for o in ran)
    else:
        over = sum(any(v.bound == "commanded_speed" for v in o.violations) for o in outcomes)

    def peak(key: str) -> float | None:
        values = [o.metrics[key] for o in ran if o.metrics.get(key) is not None]
        return max(values) if values else None

    return {
        "reaches": float(len(outcomes)),
        "refused": float(len(refused)),
        "success_rate": len(met) / (len(outcomes) - len(refused))
        if len(outcomes) > len(refused) else None,
        "peak_commanded_speed_ratio": peak("peak_commanded_speed_ratio"),
        "peak_measured_speed_ratio": peak("peak_measured_speed_ratio"),
        "peak_accel_ratio": peak("peak_accel_ratio"),
        "median_time_to_reach_s": statistics.median(reached) if reached else None,
        "reached_count": float(len(reached)),
        "reach_count": float(sum(expects[o.key] == "reach" for o in outcomes)),
        "halted_s": sum(o.metrics["halted_steps"] * dts[o.file] for o in ran),
        "median_final_error_m": statistics.median(o.metrics["final_position_error_m"]
                                                  for o in ran) if ran else None,
        "cap_violations": float(over),
        "peak_cap_excess_rad_s": max(excess.values()) if excess else None,
    }


def _excess(metrics: dict[str, Any]) -> float:
    """Largest ``|q_dot_i| - cap_i`` of a reach [rad/s] (negative: below every cap)."""
    return max((ratio - 1.0) * cap for ratio, cap in zip(
        metrics["peak_commanded_speed_ratio_per_joint"], metrics["velocity_caps_rad_s"],
        strict=True))


def _servo_refuses(suite: Any, reach: Any) -> bool:
    """MoveIt Servo halts at once from this reach's start, by design (``refuses``)."""
    servo = make_controller("servo", load_robot(suite.robot), reach.mask)
    return servo.full_jacobian and servo.refuses(np.array(reach.start))


def _dt(suite: Any) -> float:
    from rrc.law.params import ControllerParams

    return float(suite.params.get("dt", ControllerParams().dt))


def random_reach_robot(robot: Robot) -> str:
    """How the random reaches name ``robot``: a shipped arm's name, else its robot file.

    Raises:
        InvalidInput: A robot loaded from a bare URDF/MJCF (its TCP lives on the command
            line only): the reaches' records could not name it again; or a home that
            touches anything (``random_reaches.check_home``).
    """
    from rrc.bench.random_reaches import canonical, check_home

    if robot.robot_file is None:  # (a shipped arm is loaded from its own robot file)
        raise InvalidInput("--robot", "random reaches need a shipped arm or a .toml robot "
                                      "file (a URDF/MJCF gets one in three lines: "
                                      "docs/robots.md)")
    name = canonical(str(robot.robot_file))
    check_home(name, "--robot")
    return name


def run_bench(repeats: int = 15, configurations: int = CONFIGURATIONS, jobs: int = 2,
              gauntlet: bool = True, random_reaches: bool = False, seed: int | None = None,
              progress: Any = None, robot: Robot | None = None) -> dict[str, Any]:
    """Every section; the JSON-ready result (the random-reach benchmark on request).

    Args:
        repeats: Timed batches per controller (step times; the loop rate takes at least 3).
        configurations: Reach configurations per batch (`step_times`).
        jobs: Worker processes for the suites and the random reaches.
        gauntlet: Also the committed suites' wall time and the gauntlet behaviour table.
        random_reaches: Also the random-reach benchmark.
        seed: Its seed (``None``: the benchmark's own).
        progress: Told where the run is, or ``None``: ``progress.phase(label, index,
            count)`` as each phase starts and ``progress(done, total, key)`` as the items
            of a phase with many (suite reaches, random reaches) finish
            (``rrc.cli.progress.Progress``).
        robot: Time this robot's steps (its masks, `cases_of`) and loop rate instead
            of `CASES` and the panda's, and run its random reaches (a shipped arm's or a
            robot file's, `random_reach_robot`) instead of the benchmark's three arms.
    """
    phases: list[tuple[str, Callable[[], None]]] = []
    result: dict[str, Any] = {"machine": machine(), "step_us": {}}

    def items(done: int, total: int, key: str = "") -> None:
        if progress is not None:
            progress(done, total, key)

    def step(arm: str | Robot, mask: str) -> None:
        result["step_us"][f"{_robot(arm).name}/{mask}"] = step_times(arm, mask, repeats,
                                                                      configurations)

    for arm, mask in (CASES if robot is None else cases_of(robot)):
        phases.append((f"step times {_robot(arm).name}/{mask}",
                       lambda arm=arm, mask=mask: step(arm, mask)))
    phases.append(("closed-loop rate", lambda: result.update(
        loop=loop_rate(repeats=max(3, repeats)) if robot is None
        else loop_rate(robot, repeats=max(3, repeats)))))
    if gauntlet:
        phases.append((f"committed suites, --jobs {jobs}", lambda: result.update(
            suite=suite_wall_time(jobs, items))))
        for name in CONTROLLER_NAMES:
            phases.append((f"gauntlet behaviour, {name}", lambda name=name: result.setdefault(
                "behaviour", {}).update(behaviour((name,), jobs, items))))
    if random_reaches:
        from rrc.bench.random_bench import DEFAULT_SEED, compact, run_random_bench

        def random_section() -> None:
            section = run_random_bench(jobs=jobs, seed=DEFAULT_SEED if seed is None else seed,
                                       progress=items,
                                       **({} if robot is None else
                                          {"robots": (random_reach_robot(robot),)}))
            result["random_reaches"] = {
                **section, "reaches": [reach.as_json() for reach in section["reaches"]],
                "records": [compact(record) for record in section["records"]]}

        phases.append(("random reaches (generation, then every controller)", random_section))
    for index, (label, run) in enumerate(phases, start=1):
        if progress is not None:
            progress.phase(label, index, len(phases))
        run()
    return result


def markdown(result: dict[str, Any]) -> str:
    """The result as markdown tables (what the README includes)."""
    m = result["machine"]
    names = [*CONTROLLER_NAMES, "guarded.solve", "mink.solve_ik"]
    lines = [f"Measured {m['date']} on {m['cpu']} ({m['cores']} cores), Python {m['python']}. "
             "Absolute times vary with the machine and its load; the ratios, measured "
             "side by side in one run, are the figures to compare.", "",
             "One controller step as the closed loop calls it, median [us], and how many "
             "times faster than `mink.solve_ik` alone (the QP peer's own cost) in the same "
             "run; `guarded.solve` also builds the `Solution` record:", "",
             "| robot / task | " + " | ".join(names) + " |",
             "|---|" + "---:|" * len(names)]
    for case, times in result["step_us"].items():
        qp = times["mink.solve_ik"]
        cells = [f"{times[n]:.1f} ({qp / times[n]:.1f}x)" for n in names]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    loop = result["loop"]
    lines += ["", f"Closed loop ({loop.get('robot', 'panda')}, guarded, position task; MuJoCo "
                  f"step + controller + "
                  f"trace): {loop['steps_per_s']:,.0f} control steps/s with recording off "
                  f"({1e6 / loop['steps_per_s']:.1f} us a step, of which MuJoCo's step alone "
                  f"takes {loop.get('mujoco_step_us', float('nan')):.1f} us in the same run), "
                  f"{loop['steps_per_s_recording']:,.0f} with the rerun recording on."]
    if "suite" in result:
        suite = result["suite"]
        lines += ["", f"Committed suites through the gate: {suite['reaches']:.0f} reaches in "
                      f"{suite['wall_time_s']:.1f} s with --jobs {suite['jobs']:.0f}."]
    if "behaviour" in result:
        lines += ["", "Behaviour on the gauntlet (" + ", ".join(GAUNTLET) + "): "
                  "every reach crosses, approaches or starts at a singularity. A peer's "
                  "success leaves the suites' sigma_below/limit_within claims out; a QP "
                  "peer is over the cap only beyond its solver's tolerance (1e-6 on dq); "
                  "servo's failures from a start past its hard stop are refused by design, "
                  "out of its rate.", "",
                  "| controller | expectation met | refused by design | peak cmd \\|q̇\\|/cap | "
                  "peak measured | peak \\|q̈\\|/a_max | median time to reach [s] (reached) | "
                  "halted [s] | median final error [mm] | reaches over the cap | "
                  "peak cap excess [rad/s] |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name, row in result["behaviour"].items():
            lines.append(
                f"| {name} | {_pct(row['success_rate'])} | {row.get('refused', 0):.0f} | "
                f"{_num(row['peak_commanded_speed_ratio'])} | "
                f"{_num(row['peak_measured_speed_ratio'])} | {_num(row['peak_accel_ratio'])} | "
                f"{_num(row['median_time_to_reach_s'])} "
                f"({row['reached_count']:.0f}/{row['reach_count']:.0f}) | {row['halted_s']:.2f} | "
                f"{_num(row['median_final_error_m'], 1e3)} | "
                f"{row['cap_violations']:.0f} / {row['reaches']:.0f} | "
                f"{_excess_text(row.get('peak_cap_excess_rad_s'))} |")
    if "random_reaches" in result:
        section = result["random_reaches"]
        lines += ["", f"Random reaches (`rrc.bench.random_reaches`, seed {section['seed']}): "
                      f"every controller through the same run_reach, default caps and "
                      f"tolerances, 6 s (planar2 15 s); {len(section['reaches'])} reaches, "
                      f"{len(section['records'])} runs in {section['runs_s']:.0f} s "
                      f"(generation {section['generation_s']:.0f} s).", "",
                  section["markdown"].rstrip("\n")]
    return "\n".join(lines) + "\n"


def _excess_text(value: float | None) -> str:
    if value is None:
        return "–"
    return "≤ 0" if value <= 0.0 else f"{value:.2g}"


def _num(value: float | None, scale: float = 1.0) -> str:
    if value is None:
        return "–"
    value *= scale
    return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.2e}"


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100 * value:.0f}%"
