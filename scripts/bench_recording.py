"""The same reach with and without its rerun recording: medians and the cost per control step."""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from controllers.closed_loop import ReachSettings, run_reach
from controllers.controller import make_controller
from controllers.recording import (
    close_recording,
    log_reach,
    log_setup,
    open_recording,
    record_reach,
    recording_id,
    release_threads,
)
from controllers.task import Target, task_mask
from models import get_robot


def main(argv: list[str] | None = None) -> int:
    """Print the median wall time of both and (with - without) / steps."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robot", default="planar2")
    parser.add_argument("--controller", default="guarded")
    parser.add_argument("--start-name", default="stretched")
    parser.add_argument("--target", nargs="+", type=float, default=[1.0, 1.0],
                        help="TCP target [m] (planar2: x y)")
    parser.add_argument("--duration", type=float, default=5.0, help="reach timeout [s]")
    parser.add_argument("--repeats", type=int, default=15, help="timed pairs, interleaved")
    args = parser.parse_args(argv)

    robot = get_robot(args.robot)
    position = np.array(args.target + [0.0] * (3 - len(args.target)))
    law = make_controller(args.controller, robot, task_mask(robot.planar, False))
    target = Target(position)
    start = robot.named_configurations[args.start_name]
    settings = ReachSettings(duration=args.duration)

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.rrd"
        # The reach, and the same reach cut at a quarter of its steps (a timeout): two
        # lengths split the overhead into a fixed part and a part per step.
        run = run_reach(law, target, start, settings)
        short = ReachSettings(duration=max(run.steps // 4, 1) * law.params.dt)
        full_pair = _pair(path, law, target, start, settings, args.repeats)
        short_pair = _pair(path, law, target, start, short, args.repeats)
        phases = _phases(path, law, target, start, settings, run, args.repeats)
        size = path.stat().st_size

    steps = run.steps
    short_steps = run_reach(law, target, start, short).steps
    wall_without, wall_with = full_pair
    overhead = wall_with - wall_without
    short_overhead = short_pair[1] - short_pair[0]
    per_step = ((overhead - short_overhead) / (steps - short_steps) if steps > short_steps
                else float("nan"))
    print(f"{args.robot} / {args.controller} from {args.start_name} to {position.tolist()}: "
          f"{steps} steps ({run.end_reason}), {args.repeats} interleaved pairs, "
          f"{size / 1e3:.0f} kB .rrd")
    print(f"  without recording: median {wall_without * 1e3:8.2f} ms "
          f"({wall_without / steps * 1e6:6.2f} us per step)")
    print(f"  with recording:    median {wall_with * 1e3:8.2f} ms "
          f"({wall_with / steps * 1e6:6.2f} us per step)")
    print(f"  overhead: (with - without) / steps = {overhead / steps * 1e6:.2f} us per step")
    print(f"  split (same reach cut at {short_steps} steps: overhead "
          f"{short_overhead * 1e3:.2f} ms): {per_step * 1e6:.2f} us per step + "
          f"{(overhead - per_step * steps) * 1e3:.2f} ms per recording")
    print("  recording phases (medians): " + ", ".join(
        f"{name} {seconds * 1e3:.2f} ms" for name, seconds in phases.items()))
    return 0


def _pair(path: Path, law, target: Target, start: np.ndarray, settings: ReachSettings,
          repeats: int) -> tuple[float, float]:
    """Median wall time [s] of the reach without and with its recording, runs interleaved."""
    # Warm up both paths (imports, numba, rerun's first stream) first.
    run_reach(law, target, start, settings)
    record_reach(path, law, target, start, settings)
    without, with_recording = [], []
    for _ in range(repeats):
        begin = time.perf_counter()
        run_reach(law, target, start, settings)
        middle = time.perf_counter()
        record_reach(path, law, target, start, settings)
        with_recording.append(time.perf_counter() - middle)
        without.append(middle - begin)
    return statistics.median(without), statistics.median(with_recording)


def _phases(path: Path, law, target: Target, start: np.ndarray, settings: ReachSettings, run,
            repeats: int) -> dict[str, float]:
    """Median time of each phase of ``record_reach`` on an already-finished run [s]."""
    times: dict[str, list[float]] = {"open": [], "setup": [], "columns+events+3D": [],
                                     "close": []}
    for _ in range(repeats):
        marks = [time.perf_counter()]
        stream = open_recording(path, recording_id(law, target, start, settings),
                                float(np.max(law.limits.velocity)))
        marks.append(time.perf_counter())
        log_setup(stream, law, target)
        marks.append(time.perf_counter())
        log_reach(stream, run, law)
        marks.append(time.perf_counter())
        close_recording(stream)
        del stream
        release_threads()
        marks.append(time.perf_counter())
        for name, begin, end in zip(times, marks, marks[1:], strict=False):
            times[name].append(end - begin)
    return {name: statistics.median(values) for name, values in times.items()}


if __name__ == "__main__":
    raise SystemExit(main())
