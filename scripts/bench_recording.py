"""What a rerun recording adds to a reach: per control step (slope) and per file (intercept)."""

from __future__ import annotations

import argparse
import gc
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rrc.cli.arguments import Parser, positive_integer, positive_number
from rrc.control.factory import make_controller
from rrc.law.task import Target, task_mask
from rrc.loop.closed_loop import ReachSettings, run_reach
from rrc.models import load_robot
from rrc.recording.recording import record_reach

#: The targets the overhead must stay within: per control step [s] and per file [s].
TARGET_PER_STEP = 2e-6
TARGET_PER_FILE = 20e-3
PHASES = ("open", "setup", "columns+events+3D", "close")


def main(argv: list[str] | None = None) -> int:
    """Time the same reach with and without recording at several lengths; fit the overhead."""
    parser = Parser(description=__doc__)
    parser.add_argument("--robot", default="planar2")
    parser.add_argument("--controller", default="guarded")
    parser.add_argument("--start-name", default="stretched")
    parser.add_argument("--target", nargs="+", type=float, default=[1.0, 1.0],
                        help="TCP target [m] (planar2: x y)")
    parser.add_argument("--durations", nargs="+", type=positive_number,
                        default=[0.5, 1.0, 2.0, 4.0, 8.0],
                        help="reach lengths [s]: each reach runs to this timeout")
    parser.add_argument("--repeats", type=positive_integer, default=15,
                        help="rounds; each times every length with and without recording")
    parser.add_argument("--phases", action=argparse.BooleanOptionalAction, default=True,
                        help="also split the recording of the longest reach into its phases")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 when the slope or the intercept exceeds its target")
    args = parser.parse_args(argv)
    if len(args.durations) < 2:  # (each > 0 and --repeats >= 1: their argparse types)
        print("bench_recording: error: --durations: give at least two [s], for the slope",
              file=sys.stderr)
        return 2

    robot = load_robot(args.robot)
    position = np.array(args.target + [0.0] * (3 - len(args.target)))
    law = make_controller(args.controller, robot, task_mask(robot.planar, False))
    target = Target(position)
    start = robot.named_configurations[args.start_name]
    # Every reach runs to its timeout (nothing reaches 1e-300 m, nothing stalls): exact lengths.
    longest = max(args.durations)
    settings = [ReachSettings(duration=d, position_tolerance=1e-300, stall_time=longest + 1.0)
                for d in args.durations]

    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as folder:
        paths = [Path(folder) / f"{i}.rrd" for i in range(len(settings))]
        # Warm up both (imports, numba, rerun's first stream and blueprint), then rounds: in
        # each, every length recorded and not, in alternating order (ABBA), one after the other.
        for path, setting in zip(paths, settings, strict=True):
            run_reach(law, target, start, setting)
            record_reach(path, law, target, start, setting)
        steps = np.array([run_reach(law, target, start, s).steps for s in settings])
        # [clock, round, length]: what recording adds, wall time and the process's CPU time
        # (all its threads: rerun encodes and writes on its own; on a shared machine the CPU
        # time is the steadier of the two).
        overhead = np.zeros((2, args.repeats, len(settings)))
        off_times = np.zeros((args.repeats, len(settings)))
        for r in range(args.repeats):
            for i, (path, setting) in enumerate(zip(paths, settings, strict=True)):
                gc.collect()
                with_first = (r + i) % 2 == 0
                times = {}
                for recorded in ((True, False) if with_first else (False, True)):
                    wall, cpu = time.perf_counter(), time.process_time()
                    if recorded:
                        record_reach(path, law, target, start, setting)
                    else:
                        run_reach(law, target, start, setting)
                    times[recorded] = (time.perf_counter() - wall, time.process_time() - cpu)
                overhead[:, r, i] = np.subtract(times[True], times[False])
                off_times[r, i] = times[False][0]
        sizes = [path.stat().st_size for path in paths]
        verified = verify(paths)
        phases = (_phases(paths[-1], law, target, start, settings[-1], args.repeats)
                  if args.phases else None)

    print(f"{args.robot} / {args.controller} from {args.start_name} to {position.tolist()}, "
          f"run to timeouts of {args.durations} s; {args.repeats} rounds, each length with and "
          f"without recording (record_reach against run_reach, ABBA order); load average "
          f"{load_before:.1f} before, {os.getloadavg()[0]:.1f} after")
    medians = np.median(overhead, axis=1)  # [clock, length]
    print("   steps  loop alone [us/step]  recording adds [ms]: wall (IQR)       CPU  .rrd [kB]")
    for i, n in enumerate(steps):
        q1, q3 = np.percentile(overhead[0, :, i], [25, 75])
        print(f"  {n:6d}  {np.median(off_times[:, i] / n) * 1e6:20.2f}  "
              f"{medians[0, i] * 1e3:19.2f} ({q1 * 1e3:.1f}-{q3 * 1e3:.1f})  "
              f"{medians[1, i] * 1e3:8.2f}  {sizes[i] / 1e3:8.0f}")
    fits = {}
    for c, clock in enumerate(("wall", "CPU")):
        slope, intercept = np.polyfit(steps, medians[c], 1)  # through the medians
        per_round = np.array([np.polyfit(steps, overhead[c, r], 1)
                              for r in range(args.repeats)])
        fits[clock] = slope, intercept
        print(f"  {clock:4s} fit through the medians: {slope * 1e6:5.2f} us per step + "
              f"{intercept * 1e3:6.2f} ms per file   (per round: slope IQR "
              f"{np.percentile(per_round[:, 0], 25) * 1e6:.2f}-"
              f"{np.percentile(per_round[:, 0], 75) * 1e6:.2f} us, intercept IQR "
              f"{np.percentile(per_round[:, 1], 25) * 1e3:.1f}-"
              f"{np.percentile(per_round[:, 1], 75) * 1e3:.1f} ms)")
    slope, intercept = fits["wall"]
    ok = slope <= TARGET_PER_STEP and intercept <= TARGET_PER_FILE
    print(f"  target <= {TARGET_PER_STEP * 1e6:g} us per step and <= {TARGET_PER_FILE * 1e3:g} "
          f"ms per file: {'met' if ok else 'NOT met'}")
    print(f"  rerun rrd verify on the {len(paths)} files: {verified}")
    if phases is not None:
        print(f"  recording the {steps[-1]}-step run alone, its phases (medians): " + ", ".join(
            f"{name} {statistics.median(p[k] for p in phases) * 1e3:.2f} ms"
            for k, name in enumerate(PHASES)))
    return 1 if args.check and not ok else 0


def verify(paths: list[Path]) -> str:
    """``rerun rrd verify`` on ``paths``: its last line, or why it could not run."""
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(rerun).exists():
        return "not run (no rerun executable)"
    process = subprocess.run([rerun, "rrd", "verify", *map(str, paths)], capture_output=True,
                             text=True, check=False)
    lines = (process.stdout + process.stderr).strip().splitlines()
    status = "ok" if process.returncode == 0 else f"FAILED (exit {process.returncode})"
    return f"{status}: {lines[-1] if lines else ''}"


def _phases(path: Path, law, target: Target, start: np.ndarray, settings: ReachSettings,
            repeats: int) -> list[list[float]]:
    """Time [s] of each phase of ``record_reach`` (``PHASES``) on an already-finished run."""
    from rrc.recording.recording import (
        close_recording,
        log_reach,
        log_setup,
        open_reach_recording,
        release_threads,
    )

    run = run_reach(law, target, start, settings)
    out = []
    for _ in range(repeats):
        gc.collect()
        marks = [time.perf_counter()]
        stream = open_reach_recording(path, law, target, start, settings)
        marks.append(time.perf_counter())
        log_setup(stream, law, target)
        marks.append(time.perf_counter())
        log_reach(stream, run, law)
        marks.append(time.perf_counter())
        close_recording(stream)
        del stream
        release_threads()
        marks.append(time.perf_counter())
        out.append([end - begin for begin, end in zip(marks, marks[1:], strict=False)])
    return out


if __name__ == "__main__":
    raise SystemExit(main())
