"""Start-up of the command line: rrc --help, rrc --version and a cached Panda reach, as processes.

Each command runs ``--runs`` times, the commands interleaved run by run so that a load spike
hits them all; the figures are medians of wall-clock and CPU time (user + system, from the
operating system's accounting of the finished child). ``--install`` also installs the
package non-editable (``pip install --no-deps --target``) into a scratch folder and times its
first reach (the numba compile, announced in one line) and the next one (the kernels loaded
from the cache the first one wrote).
"""

from __future__ import annotations

import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rrc.cli.arguments import Parser, positive_integer

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "rrc --help": ["--help"],
    "rrc --version": ["--version"],
    "rrc reach --robot panda (cached)": ["reach", "--robot", "panda", "--quiet"],
}


def timed(argv: list[str], environment: dict[str, str] | None = None
          ) -> tuple[float, float, subprocess.CompletedProcess]:
    """Wall-clock and CPU seconds of one run of ``argv``, and its result."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    process = subprocess.run(argv, capture_output=True, text=True, env=environment,
                             check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if process.returncode != 0:
        raise SystemExit(f"bench_startup: {' '.join(argv)} exited {process.returncode}: "
                         f"{process.stderr.strip().splitlines()[-1:]}")
    return wall, cpu, process


def machine() -> str:
    """One line about the machine the figures were measured on."""
    from rrc.bench.bench import machine as facts

    info = facts()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{info['date']}, {info['cpu']}, {info['cores']} cores, Python {info['python']}, "
            f"load average {load:.2f}")


def main(argv: list[str] | None = None) -> int:
    """Print the median start-up figures of every command."""
    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=positive_integer, default=7,
                        help="timed runs of each command")
    parser.add_argument("--install", action="store_true",
                        help="also time a non-editable install's first and second reach")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error(f"--runs must be >= 1 (got {args.runs})")
    rrc = [sys.executable, "-m", "rrc"]
    timed([*rrc, *COMMANDS["rrc reach --robot panda (cached)"]])  # the cache is filled
    samples: dict[str, list[tuple[float, float]]] = {name: [] for name in COMMANDS}
    for _ in range(args.runs):  # interleaved, run by run
        for name, arguments in COMMANDS.items():
            wall, cpu, _process = timed([*rrc, *arguments])
            samples[name].append((wall, cpu))
    print(f"measured {machine()}; median of {args.runs} runs each")
    for name, runs in samples.items():
        wall = statistics.median(w for w, _ in runs)
        cpu = statistics.median(c for _, c in runs)
        print(f"  {name:34s} wall {wall:6.3f} s   cpu {cpu:6.3f} s")
    if args.install:
        install_figures()
    return 0


def install_figures() -> None:
    """A non-editable install into a scratch folder: its first reach, then its second."""
    with tempfile.TemporaryDirectory() as folder:
        target, source = Path(folder) / "site", Path(folder) / "source"
        # setuptools builds in the source tree (``build/``): a copy of it keeps the checkout clean
        shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
            ".git", ".venv", "build", "results", "__pycache__", "*.egg-info", ".*_cache",
            ".hypothesis", "*.rrd"))
        install = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                                  "--target", str(target), str(source)],
                                 capture_output=True, text=True, check=False)
        if install.returncode != 0:
            sys.stderr.write(install.stderr)
            raise SystemExit("bench_startup: pip install of the package failed (above)")
        environment = {**os.environ, "PYTHONPATH": str(target)}
        reach = [sys.executable, "-m", "rrc", *COMMANDS["rrc reach --robot panda (cached)"]]
        where = subprocess.run([sys.executable, "-c", "import rrc; print(rrc.__file__)"],
                               env=environment, capture_output=True, text=True, check=True)
        assert where.stdout.strip().startswith(str(target)), where.stdout
        for label in ("first reach (compiles)", "second reach (cached)"):
            wall, cpu, process = timed(reach, environment)
            notice = "compiling" in process.stderr
            print(f"  non-editable install, {label:24s} wall {wall:6.3f} s   cpu {cpu:6.3f} s"
                  f"   compile announced: {'yes' if notice else 'no'}")


if __name__ == "__main__":
    raise SystemExit(main())
