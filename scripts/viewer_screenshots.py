"""Record the reference reaches and save the real rerun viewer's screenshots of them in docs/."""

from __future__ import annotations

import ctypes.util
import glob
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from rrc.cli.arguments import Parser, positive_integer, positive_number

ROOT = Path(__file__).resolve().parents[1]
#: The reference runs: name -> what it shows (``record``).
RUNS = {
    "pinv": "planar2, pinv, stretched -> (1, 1): the spike",
    "guarded": "planar2, guarded, stretched -> (1, 1): the spike prevented",
    "ur5_wrist_cross": "UR5, guarded, singular_ur5.toml wrist-cross: sigma_min dips, guard acts",
    "panda": "Panda demo reach (rrc reach --robot panda)",
}
DEFAULT_RUNS = ("pinv", "guarded", "ur5_wrist_cross")
#: Where Vulkan drivers (ICD files) are looked for, besides VK_ICD_FILENAMES / VK_DRIVER_FILES.
ICD_FOLDERS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")


def main(argv: list[str] | None = None) -> int:
    """Record each run, screenshot it in the viewer under Xvfb, save it downscaled."""
    parser = Parser(description=__doc__)
    parser.add_argument("--out", type=Path, default=ROOT / "docs",
                        help="folder of the PNGs (viewer_<run>.png; default docs/)")
    parser.add_argument("--runs", nargs="+", choices=sorted(RUNS), default=list(DEFAULT_RUNS),
                        help=f"which runs (default: {' '.join(DEFAULT_RUNS)})")
    parser.add_argument("--width", type=positive_integer, default=1920,
                        help="width of the saved PNGs [px] (the viewer renders at 2x)")
    parser.add_argument("--window", default="1920x1080",
                        help="the viewer's window size in logical points, WxH")
    parser.add_argument("--keep-rrd", type=Path, default=None, metavar="DIR",
                        help="also keep the recordings in this folder")
    parser.add_argument("--timeout", type=positive_number, default=300.0,
                        help="seconds one screenshot may take (software Vulkan is slow)")
    args = parser.parse_args(argv)
    try:
        window = tuple(int(v) for v in args.window.lower().split("x"))
        if len(window) != 2 or min(window) < 200 or args.width < 100:
            raise ValueError
    except ValueError:
        print(f"viewer_screenshots: error: --window must be WxH (at least 200x200) and --width "
              f">= 100 (got {args.window!r}, {args.width})", file=sys.stderr)
        return 2
    missing = missing_tools()
    if missing is not None:
        print(f"viewer_screenshots: error: {missing}", file=sys.stderr)
        return 2

    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rrc-viewer-") as temporary:
        folder = Path(temporary)
        environment = viewer_environment(folder)
        for name in args.runs:
            rrd = (args.keep_rrd or folder) / f"{name}.rrd"
            rrd.parent.mkdir(parents=True, exist_ok=True)
            record(name, rrd)
            raw = folder / f"{name}_raw.png"
            error = screenshot(rrd, raw, window, args.timeout, environment)
            if error is not None:
                print(f"viewer_screenshots: error: {name}: {error}", file=sys.stderr)
                return 1
            out = args.out / f"viewer_{name}.png"
            size = save_downscaled(raw, out, args.width)
            print(f"{out}: {RUNS[name]} ({size[0]}x{size[1]}, {out.stat().st_size / 1e3:.0f} kB)")
    return 0


def missing_tools() -> str | None:
    """What the screenshots need and this machine lacks, in one line; None when nothing."""
    if shutil.which("xvfb-run") is None:
        return "xvfb-run not found (Debian: apt-get install xvfb)"
    if rerun_executable() is None:
        return "the rerun viewer is not installed (pip install rerun-sdk)"
    if ctypes.util.find_library("vulkan") is None:
        return "no Vulkan loader (libvulkan.so.1; Debian: apt-get install libvulkan1)"
    listed = [f for var in ("VK_ICD_FILENAMES", "VK_DRIVER_FILES")
              for f in os.environ.get(var, "").split(os.pathsep) if f]
    if not any(Path(f).is_file() for f in listed) and not any(
            glob.glob(f"{folder}/*.json") for folder in ICD_FOLDERS):
        return ("no Vulkan driver (no ICD file in /usr/share/vulkan/icd.d; the software one: "
                "apt-get install mesa-vulkan-drivers)")
    return None


def rerun_executable() -> str | None:
    """The ``rerun`` command next to this Python, else on the PATH."""
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.is_file() else shutil.which("rerun")


def viewer_environment(folder: Path) -> dict[str, str]:
    """A fresh viewer state: own HOME (no remembered layout, analytics off), runtime dir."""
    home, runtime = folder / "home", folder / "runtime"
    home.mkdir()
    runtime.mkdir(mode=0o700)
    environment = {**os.environ, "HOME": str(home), "XDG_RUNTIME_DIR": str(runtime)}
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "XDG_CONFIG_HOME", "XDG_DATA_HOME"):
        environment.pop(var, None)
    subprocess.run([rerun_executable(), "analytics", "disable"], env=environment,
                   capture_output=True, check=False)
    return environment


def record(name: str, path: Path) -> None:
    """Write the recording of reference run ``name`` (``RUNS``) to ``path``."""
    from rrc.control.factory import make_controller
    from rrc.law.task import Target
    from rrc.models import load_robot
    from rrc.recording.recording import record_reach

    if name in ("pinv", "guarded"):  # rrc reach --robot planar2 --start-name stretched ...
        robot = load_robot("planar2")
        law = make_controller(name, robot, "planar_xy")
        record_reach(path, law, Target(np.array([1.0, 1.0, 0.0])),
                     robot.named_configurations["stretched"])
    elif name == "panda":  # rrc reach --robot panda
        robot = load_robot("panda")
        record_reach(path, make_controller("guarded", robot, "position"),
                     Target(robot.demo_target))
    else:  # the suite's reach, recorded as rrc suite --rerun records it
        from rrc.suite.gate import Bounds
        from rrc.suite.runner import Job, run_job
        from rrc.suite.task_file import load_suite

        suite = load_suite(ROOT / "scenes" / "suites" / "singular_ur5.toml")
        (index,) = [i for i, reach in enumerate(suite.reaches) if reach.name == "wrist-cross"]
        with tempfile.TemporaryDirectory(prefix="rrc-suite-") as folder:
            outcome = run_job(Job(suite, index, Bounds(), rerun=folder))
            if outcome.metrics == {}:
                raise RuntimeError(f"{outcome.key}: {outcome.violations[0].message}")
            shutil.move(Path(folder) / f"{suite.name}__wrist-cross.rrd", path)


def screenshot(rrd: Path, png: Path, window: tuple[int, int], timeout: float,
               environment: dict[str, str]) -> str | None:
    """The viewer's screenshot of ``rrd`` in ``png`` (2x the window); None, or what failed.

    The X screen is more than twice the window's height: its pointer, at the
    screen's centre, is then below the window and hovers nothing.
    """
    width, height = window
    command = ["xvfb-run", "-a", "-s", f"-screen 0 {width}x{2 * height + 240}x24",
               rerun_executable(), "--window-size", f"{width}x{height}", "--screenshot-to",
               str(png), str(rrd)]
    try:
        process = subprocess.run(command, env=environment, capture_output=True, text=True,
                                 timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        return f"the viewer took more than {timeout:g} s (see --timeout)"
    if process.returncode != 0 or not png.is_file():
        lines = [line for line in (process.stderr + process.stdout).splitlines()
                 if "ERROR" in line or "rror" in line] or process.stderr.splitlines()[-1:]
        return (f"the viewer exited {process.returncode} without a screenshot"
                f"{': ' + lines[-1].strip() if lines else ''}")
    from PIL import Image, ImageStat

    with Image.open(png) as image:  # a transparent window gives an all-black picture
        if max(ImageStat.Stat(image.convert("L")).stddev) < 1.0:
            return "the screenshot is blank (no Vulkan adapter, or a transparent window)"
    return None


def save_downscaled(raw: Path, out: Path, width: int) -> tuple[int, int]:
    """``raw`` resized to ``width`` (Lanczos), as an optimised PNG at ``out``; its size."""
    from PIL import Image

    with Image.open(raw) as opened:
        image = opened.convert("RGB")
    height = round(image.height * width / image.width)
    image.resize((width, height), Image.Resampling.LANCZOS).save(out, optimize=True)
    return width, height


if __name__ == "__main__":
    raise SystemExit(main())
