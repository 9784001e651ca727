"""The same reach with and without its rerun recording: medians and the cost per control step."""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import rerun as rr

from rrc.control.factory import make_controller
from rrc.law.task import Target, task_mask
from rrc.loop.closed_loop import ReachRun, ReachSettings, run_reach
from rrc.models import load_robot
from rrc.recording.recording import (
    close_recording,
    log_reach,
    log_setup,
    open_recording,
    record_reach,
    recording_id,
    release_threads,
)

PHASES = ("open", "setup", "columns+events+3D", "close")


def main(argv: list[str] | None = None) -> int:
    """Print the median wall time of both, (with - without) / steps, and where it goes."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robot", default="planar2")
    parser.add_argument("--controller", default="guarded")
    parser.add_argument("--start-name", default="stretched")
    parser.add_argument("--target", nargs="+", type=float, default=[1.0, 1.0],
                        help="TCP target [m] (planar2: x y)")
    parser.add_argument("--duration", type=float, default=5.0, help="reach timeout [s]")
    parser.add_argument("--repeats", type=int, default=15, help="timed pairs, interleaved")
    args = parser.parse_args(argv)

    robot = load_robot(args.robot)
    position = np.array(args.target + [0.0] * (3 - len(args.target)))
    law = make_controller(args.controller, robot, task_mask(robot.planar, False))
    target = Target(position)
    start = robot.named_configurations[args.start_name]
    settings = ReachSettings(duration=args.duration)

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.rrd"
        # Warm up both paths (imports, numba, rerun's first stream), then time interleaved
        # pairs: the reach alone, the same reach recorded (what `rrc reach --rerun` runs).
        run = run_reach(law, target, start, settings)
        record_reach(path, law, target, start, settings)
        without, with_recording, loop_without, loop_with = [], [], [], []
        for _ in range(args.repeats):
            begin = time.perf_counter()
            plain = run_reach(law, target, start, settings)
            middle = time.perf_counter()
            recorded = record_reach(path, law, target, start, settings)
            with_recording.append(time.perf_counter() - middle)
            without.append(middle - begin)
            # The control loop alone (its own clock, ``ReachRun.wall_time_s``).
            loop_without.append(plain.wall_time_s)
            loop_with.append(recorded.wall_time_s)
        size = path.stat().st_size
        # The recording alone, on the finished run and on the same run cut at a quarter of
        # its steps (a timeout): two lengths split it into a fixed and a per-step part.
        short = run_reach(law, target, start,
                          ReachSettings(duration=max(run.steps // 4, 1) * law.params.dt))
        # And rerun's own floor per file, interleaved with those: an empty recording (stream,
        # file sink, footer) and the same with our blueprint (open_recording + close_recording).
        full_phases, short_phases, empty, blueprint_only = [], [], [], []
        for _ in range(args.repeats):
            full_phases.append(_phases(path, law, target, start, settings, run))
            short_phases.append(_phases(path, law, target, start, settings, short))
            empty.append(_empty_recording(path))
            blueprint_only.append(_blueprint_only(path, law, target, start, settings))

    steps = run.steps
    wall_without, wall_with = statistics.median(without), statistics.median(with_recording)
    full = statistics.median(sum(phases) for phases in full_phases)
    cut = statistics.median(sum(phases) for phases in short_phases)
    per_step = (full - cut) / (steps - short.steps) if steps > short.steps else float("nan")
    print(f"{args.robot} / {args.controller} from {args.start_name} to {position.tolist()}: "
          f"{steps} steps ({run.end_reason}), {args.repeats} interleaved pairs, "
          f"{size / 1e3:.0f} kB .rrd")
    print(f"  without recording: median {wall_without * 1e3:8.2f} ms "
          f"({wall_without / steps * 1e6:6.2f} us per step)")
    print(f"  with recording:    median {wall_with * 1e3:8.2f} ms "
          f"({wall_with / steps * 1e6:6.2f} us per step)")
    loop_off, loop_on = statistics.median(loop_without), statistics.median(loop_with)
    print(f"  the control loop alone: {loop_off / steps * 1e6:.2f} us per step without, "
          f"{loop_on / steps * 1e6:.2f} with the recording open "
          f"({(loop_on - loop_off) / steps * 1e6:+.2f} us; nothing is logged in the loop, "
          f"rerun's threads work beside it on the blueprint)")
    print(f"  overhead: (with - without) / steps = "
          f"{(wall_with - wall_without) / steps * 1e6:.2f} us per step")
    print(f"  the recording alone: median {full * 1e3:.2f} ms for {steps} steps, "
          f"{cut * 1e3:.2f} ms for {short.steps}: {per_step * 1e6:.2f} us per step + "
          f"{(full - per_step * steps) * 1e3:.2f} ms per recording")
    fixed = full - per_step * steps
    if per_step < 2e-6:
        print(f"  at that split, the overhead is 2 us per step for reaches of "
              f"{fixed / (2e-6 - per_step):.0f} steps or more "
              f"({fixed / (2e-6 - per_step) * law.params.dt:.1f} s at {1 / law.params.dt:.0f} Hz)")
    print("  its phases (medians): " + ", ".join(
        f"{name} {statistics.median(p[i] for p in full_phases) * 1e3:.2f} ms"
        for i, name in enumerate(PHASES)))
    print(f"  rerun's floor per file: empty recording (stream, file, footer) "
          f"{statistics.median(empty) * 1e3:.2f} ms; with the blueprint (open + close, "
          f"nothing logged) {statistics.median(blueprint_only) * 1e3:.2f} ms")
    return 0


def _empty_recording(path: Path) -> float:
    """Time [s] of a recording with nothing in it: a stream saved to ``path``, closed."""
    begin = time.perf_counter()
    stream = rr.RecordingStream("bench", recording_id="00000000-0000-4000-8000-000000000000")
    stream.set_log_time_enabled(False)
    stream.set_log_tick_enabled(False)
    stream.save(path)
    stream.disconnect()
    del stream
    release_threads()
    return time.perf_counter() - begin


def _blueprint_only(path: Path, law, target: Target, start: np.ndarray,
                    settings: ReachSettings) -> float:
    """Time [s] of ``open_recording`` (stream, file, blueprint) and ``close_recording``."""
    begin = time.perf_counter()
    stream = open_recording(path, recording_id(law, target, start, settings),
                            float(np.max(law.limits.velocity)))
    close_recording(stream)
    del stream
    release_threads()
    return time.perf_counter() - begin


def _phases(path: Path, law, target: Target, start: np.ndarray, settings: ReachSettings,
            run: ReachRun) -> list[float]:
    """Time [s] of each phase of ``record_reach`` (``PHASES``) on an already-finished run."""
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
    return [end - begin for begin, end in zip(marks, marks[1:], strict=False)]


if __name__ == "__main__":
    raise SystemExit(main())
