"""Rerun recordings: read back exactly, events, blueprint, failures, the CLI flags, the bench."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from rrc.cli import arguments as cli
from rrc.cli import main
from rrc.control import factory as controller
from rrc.control.factory import make_controller
from rrc.law.task import Target
from rrc.loop import closed_loop
from rrc.loop.closed_loop import ReachTrace
from rrc.loop.events import detect_events
from rrc.models import load_robot
from rrc.recording import blueprint as paths
from rrc.recording import recording
from rrc.recording.arm_geometry import arm_geometry, link_poses
from rrc.recording.reach_frames import frame_steps
from tests.failing_controller import FailAt, HugeCommandAt

ROOT = Path(__file__).resolve().parents[1]
SINGULAR_REACH = ["reach", "--robot", "planar2", "--start-name", "stretched", "--target", "1",
                  "1", "--quiet"]


@pytest.fixture(autouse=True)
def strict_rerun():
    """Bad input to rerun raises instead of warning."""
    previous = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(previous)


def _series(path: Path, entity: str, component: str = "Scalars:scalars"
            ) -> tuple[np.ndarray, np.ndarray, list]:
    """Steps, sim_time [ns] and values (rows) of one temporal entity, sorted by step."""
    steps, times, values = [], [], []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        steps.append(batch.column("step").to_numpy())
        times.append(batch.column("sim_time").cast(pa.int64()).to_numpy())
        values += batch.column(component).to_pylist()
    if not steps:
        return np.zeros(0, int), np.zeros(0, int), []
    step = np.concatenate(steps)
    order = np.argsort(step, kind="stable")
    return step[order], np.concatenate(times)[order], [values[i] for i in order]


def _static_entities(path: Path) -> set[str]:
    return {chunk.entity_path for chunk in RrdReader(path).stream() if chunk.is_static}


def _scalars(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    steps, _, values = _series(path, entity)
    return steps, np.array(values, dtype=float)


def _events(path: Path) -> list[tuple[int, str, str]]:
    steps, _, texts = _series(path, paths.EVENTS, "TextLog:text")
    _, _, levels = _series(path, paths.EVENTS, "TextLog:level")
    return [(int(s), level[0], text[0]) for s, level, text in zip(steps, levels, texts,
                                                                  strict=True)]


def _record(tmp_path: Path, name: str, start: str | None, target, **kwargs):
    robot = load_robot("planar2")
    law = make_controller(name, robot, "planar_xy")
    path = tmp_path / f"{name}-{start}.rrd"
    start_q = robot.named_configurations[start] if start else None
    run = recording.record_reach(path, law, Target(np.append(target, 0.0)), start_q, **kwargs)
    return path, run, law


@pytest.fixture(scope="module")
def singular_pinv(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("pinv"), "pinv", "stretched", [1.0, 1.0])


@pytest.fixture(scope="module")
def singular_guarded(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("guarded"), "guarded", "stretched", [1.0, 1.0])


@pytest.fixture(scope="module")
def far_guarded(tmp_path_factory):
    robot = load_robot("planar2")
    return _record(tmp_path_factory.mktemp("far"), "guarded", None, robot.demo_target[:2])


def _blocks(run, fields) -> list[tuple[str, slice]]:
    """Each trace field of an entity's columns and where it sits in them."""
    blocks, start = [], 0
    for field in fields:
        array = getattr(run.trace, field)
        width = 1 if array.ndim == 1 else array.shape[1]
        blocks.append((field, slice(start, start + width)))
        start += width
    return blocks


@pytest.mark.parametrize("which", ["singular_pinv", "singular_guarded"])
def test_recorded_series_equal_the_trace_step_for_step(which, request):
    path, run, _ = request.getfixturevalue(which)
    for entity, fields in paths.STEP_SERIES.items():
        steps, times, values = _series(path, entity)
        np.testing.assert_array_equal(steps, np.arange(run.steps), err_msg=entity)
        np.testing.assert_array_equal(times, np.round(run.trace.t * 1e9).astype(int))
        got = np.array(values, dtype=float)
        blocks = _blocks(run, fields)
        assert got.shape == (run.steps, blocks[-1][1].stop), entity
        for field, columns in blocks:
            expected = getattr(run.trace, field)
            assert np.array_equal(got[:, columns].reshape(expected.shape), expected), field


def test_every_series_is_named(singular_guarded):
    path, run, law = singular_guarded
    static = {chunk.entity_path: chunk.to_record_batch() for chunk in RrdReader(path).stream()
              if chunk.is_static}
    for entity in paths.STEP_SERIES:
        if entity == paths.CONDITION:  # one series, named after its entity
            continue
        names = static[entity].column("SeriesLines:names").to_pylist()[0]
        assert len(names) == len(_series(path, entity)[2][0]), entity
    names = static[paths.QDOT].column("SeriesLines:names").to_pylist()[0]
    assert names[:2] == [f"{name} commanded" for name in law.robot.joint_names]
    assert names[-1] == f"{law.robot.joint_names[-1]} measured"


def test_caps_and_threshold_lines_span_the_run(singular_guarded):
    path, run, law = singular_guarded
    steps, values = _scalars(path, paths.CAPS)  # +cap_i, then -cap_i
    assert steps.tolist() == [0, run.steps - 1]
    caps = run.velocity_caps
    assert np.array_equal(values, np.tile(np.concatenate([caps, -caps]), (2, 1)))
    names = _series(path, paths.CAPS, "SeriesLines:names")[2]
    assert names == [[f"{name} {sign}cap" for sign in "+-" for name in law.robot.joint_names]] * 2
    steps, values = _scalars(path, paths.SIGMA_GUARD)
    assert values.ravel().tolist() == [law.params.sigma_guard] * 2


def test_blueprint_is_stored_with_every_panel(singular_pinv):
    path = singular_pinv[0]
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    names = set()
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:display_name" in batch.schema.names:
            names.update(row[0] for row in batch.column("ViewBlueprint:display_name").to_pylist())
    assert names == {"3D", "Events", "Joint rates [rad/s]", "Singular values",
                     "Condition number", "Task error [m], [rad]", "Guard scales",
                     "Null space [rad/s]"}


def test_event_log_is_the_detected_events(singular_guarded):
    path, run, law = singular_guarded
    expected = detect_events(run.trace, run.velocity_caps, law.params.sigma_guard,
                             law.robot.joint_names, run.end_reason)
    assert _events(path) == [(e.step, e.level, e.text) for e in expected]


def test_pinv_through_the_singularity_logs_spikes(singular_pinv):
    path, run, _ = singular_pinv
    events = _events(path)
    spikes = [e for e in events if e[2].startswith("spike:")]
    assert spikes and all(level == "ERROR" for _, level, _ in spikes)
    assert not [e for e in events if "guard engaged" in e[2]]
    # The marker sits on the commanded rate at the peak, beyond the cap.
    steps, values = _scalars(path, paths.SPIKE_MARKERS)
    assert steps.tolist() == [s for s, _, _ in spikes]
    peak = np.abs(run.trace.qdot) / run.velocity_caps
    assert np.isclose(np.abs(values).max() / run.velocity_caps.max(), peak.max())
    assert f"{peak.max():.4g}x its cap" in spikes[0][2]


def test_guarded_singular_crossing_engages_the_guard_instead(singular_guarded):
    path, run, _ = singular_guarded
    texts = [text for _, _, text in _events(path)]
    assert any(text.startswith("singularity guard engaged") for text in texts)
    assert any(text.startswith("singularity guard released") for text in texts)
    assert any(text.startswith("sigma_2 ") for text in texts)
    assert not any(text.startswith("spike:") for text in texts)
    prevented = [text for text in texts if text.startswith("spike prevented")]
    ratio = (np.abs(run.trace.qdot_demanded) / run.velocity_caps).max()
    assert prevented and f"{ratio:.4g}x its cap" in prevented[0]
    steps, _ = _scalars(path, paths.GUARD_MARKERS)
    engaged = np.flatnonzero(np.diff((run.trace.scales[:, 0] < 1).astype(int)) == 1) + 1
    assert set(engaged) <= set(steps.tolist())


def test_guarded_reach_far_from_singularities_logs_no_spike(far_guarded):
    path, run, _ = far_guarded
    texts = [text for _, _, text in _events(path)]
    assert run.reached
    assert texts == [text for text in texts if not text.startswith(("spike", "singularity"))]
    assert texts[-1].startswith("run ended: reached")
    assert _series(path, paths.SPIKE_MARKERS)[0].size == 0


def test_3d_frames_are_decimated_and_follow_the_trace(singular_guarded):
    path, run, _ = singular_guarded
    expected = frame_steps(run.steps, recording.FRAME_EVERY)
    steps, _, tcp = _series(path, paths.TCP, "Points3D:positions")
    assert np.array_equal(steps, expected)
    np.testing.assert_allclose(np.array(tcp).reshape(-1, 3), run.trace.tcp_position[expected],
                               atol=1e-6)  # float32 in 3D
    geometry = arm_geometry(load_robot("planar2"))
    positions, quaternions = link_poses(geometry, run.trace.q[expected])
    for i, link in enumerate(geometry.links):  # each link moved by its pose, every frame
        entity = paths.link_entity(link.body)
        steps, _, translations = _series(path, entity, "Transform3D:translation")
        assert np.array_equal(steps, expected)
        np.testing.assert_allclose(np.reshape(translations, (-1, 3)), positions[:, i], atol=1e-6)
        rotations = np.reshape(_series(path, entity, "Transform3D:quaternion")[2], (-1, 4))
        np.testing.assert_allclose(rotations, quaternions[:, i], atol=1e-6)
    steps, _, joints = _series(path, paths.JOINTS, "Points3D:positions")
    assert np.array_equal(steps, expected) and len(joints[0]) == run.trace.q.shape[1]
    for entity, component in ((paths.ELLIPSOID, "Ellipsoids3D:half_sizes"),
                              (paths.NULL_SELF_MOTION, "Arrows3D:vectors"),
                              (paths.NULL_UNPROJECTED, "Arrows3D:vectors")):
        assert np.array_equal(_series(path, entity, component)[0], expected), entity


def test_link_geometry_is_stored_once_in_the_link_frame(singular_guarded):
    """planar2's capsules: rerun's run from their origin along +z, MuJoCo's are centred."""
    path = singular_guarded[0]
    geometry = arm_geometry(load_robot("planar2"))
    static = {chunk.entity_path: chunk.to_record_batch() for chunk in RrdReader(path).stream()
              if chunk.is_static}
    for link in geometry.links:
        batch = static[paths.link_entity(link.body)]
        capsules = link.primitives["capsule"]
        start = np.array(batch.column("Capsules3D:translations").to_pylist()[0])
        length = np.array(batch.column("Capsules3D:lengths").to_pylist()[0])
        x, y, z, w = np.array(batch.column("Capsules3D:quaternions").to_pylist()[0]).T
        axis = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], -1)
        x, y, z, w = capsules.quaternions.T
        mujoco_axis = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x),
                                1 - 2 * (x * x + y * y)], -1)
        half = capsules.sizes[:, 1:2]
        np.testing.assert_allclose(start, capsules.centers - half * mujoco_axis, atol=1e-6)
        np.testing.assert_allclose(start + axis * length[:, None],
                                   capsules.centers + half * mujoco_axis, atol=1e-6)
        np.testing.assert_allclose(batch.column("Capsules3D:radii").to_pylist()[0],
                                   capsules.sizes[:, 0], rtol=1e-6)
        assert batch.column("Capsules3D:fill_mode").to_pylist()[0] is not None


def test_a_mujoco_warning_ends_the_event_log_as_an_error(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to ./MUJOCO_LOG.TXT
    robot = load_robot("planar2")
    law = make_controller("guarded", robot, "planar_xy")
    path = tmp_path / "warned.rrd"
    run = recording.record_reach(path, HugeCommandAt(law, 5), Target([1.2, 0.8, 0.0]),
                                 settings=closed_loop.ReachSettings(duration=0.2))
    step, level, text = _events(path)[-1]
    assert run.mujoco_warnings == ("mjWARN_BADCTRL",) and step == run.steps - 1
    assert level == "ERROR" and text.startswith("run ended:")
    assert "MuJoCo warned: mjWARN_BADCTRL" in text


def test_a_panda_recording_holds_its_meshes_and_a_fixed_base(tmp_path):
    robot = load_robot("panda")
    law = make_controller("guarded", robot, "position")
    path = tmp_path / "panda.rrd"
    run = recording.record_reach(path, law, Target(robot.demo_target),
                                 settings=closed_loop.ReachSettings(duration=0.05))
    geometry = arm_geometry(robot)
    positions, quaternions = link_poses(geometry, run.trace.q[:1])
    chunks = list(RrdReader(path).stream())
    for i, link in enumerate(geometry.links):
        entity = paths.link_entity(link.body)
        static = [chunk.to_record_batch() for chunk in chunks
                  if chunk.entity_path == entity and chunk.is_static]
        assert len(static) == 1, entity
        vertices = np.reshape(static[0].column("Mesh3D:vertex_positions").to_pylist()[0], (-1, 3))
        np.testing.assert_allclose(vertices, link.mesh.vertices, atol=1e-6)  # float32
        steps = _series(path, entity, "Transform3D:translation")[0]
        if link.fixed:  # the base: one static pose, no per-frame transform
            assert steps.size == 0
            np.testing.assert_allclose(static[0].column("Transform3D:translation").to_pylist()[0],
                                       positions[:, i], atol=1e-6)
            np.testing.assert_allclose(static[0].column("Transform3D:quaternion").to_pylist()[0],
                                       quaternions[:, i], atol=1e-6)
        else:
            assert np.array_equal(steps, frame_steps(run.steps, recording.FRAME_EVERY))
    assert "Boxes3D:half_sizes" in [  # the hand's fingers ride on panda_link7
        name for chunk in chunks if chunk.entity_path == paths.link_entity("panda_link7")
        for name in chunk.to_record_batch().schema.names]


def _run_spy(monkeypatch) -> list:
    """Collect every ReachRun the CLI makes, with or without --rerun."""
    runs = []

    def spy(*args, **kwargs):
        run = original(*args, **kwargs)
        runs.append(run)
        return run

    original = closed_loop.run_reach
    monkeypatch.setattr(closed_loop, "run_reach", spy)
    monkeypatch.setattr(recording, "run_reach", spy)
    return runs


def test_recording_does_not_change_the_numbers(tmp_path, monkeypatch):
    runs = _run_spy(monkeypatch)
    summaries = []
    for extra in ([], ["--rerun", str(tmp_path / "r.rrd")]):
        out = tmp_path / f"r{len(extra)}.json"
        assert main([*SINGULAR_REACH, "--controller", "guarded", "--json", str(out), *extra]) == 0
        summary = json.loads(out.read_text())
        del summary["wall_time_s"]
        summaries.append(summary)
    assert summaries[0] == summaries[1]
    without, with_recording = runs
    for field in ReachTrace._fields:
        assert np.array_equal(getattr(without.trace, field), getattr(with_recording.trace, field))
    steps, values = _scalars(tmp_path / "r.rrd", paths.QDOT)  # commanded, demanded, measured
    assert np.array_equal(values[:, :with_recording.trace.qdot.shape[1]],
                          with_recording.trace.qdot)


def _failing_cli(monkeypatch, error: type[BaseException]) -> None:
    real = controller.make_controller
    monkeypatch.setattr(controller, "make_controller",
                        lambda *a, **k: FailAt(real(*a, **k), 300, error))


def test_ctrl_c_mid_run_leaves_a_complete_recording(tmp_path, monkeypatch):
    _failing_cli(monkeypatch, KeyboardInterrupt)
    path = tmp_path / "interrupted.rrd"
    assert main([*SINGULAR_REACH, "--rerun", str(path)]) == cli.EXIT_NOT_REACHED
    RrdReader(path).store()  # needs the footer
    steps, _ = _scalars(path, paths.QDOT)
    assert np.array_equal(steps, np.arange(300))
    assert _events(path)[-1][2].startswith("run ended: interrupted after 300 steps")


def test_exception_mid_run_leaves_a_complete_recording(tmp_path, monkeypatch):
    _failing_cli(monkeypatch, RuntimeError)
    path = tmp_path / "failed.rrd"
    with pytest.raises(RuntimeError, match="step 300"):
        main([*SINGULAR_REACH, "--rerun", str(path)])
    RrdReader(path).store()
    assert paths.TARGET in _static_entities(path)  # the setup logged before the run
    steps, _ = _scalars(path, paths.QDOT)  # the 300 steps run before the failure
    assert np.array_equal(steps, np.arange(300))
    assert _events(path)[-1] == (299, "ERROR",
                                 "recording failed: RuntimeError: simulated at step 300")


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_failure_while_logging_leaves_a_complete_recording(tmp_path, monkeypatch, error):
    def broken(*args):
        raise error("disk on fire")

    monkeypatch.setattr(recording, "_log_frames", broken)
    with pytest.raises(error):
        _record(tmp_path, "pinv", "stretched", [1.0, 1.0])
    path = tmp_path / "pinv-stretched.rrd"
    RrdReader(path).store()
    steps, _ = _scalars(path, paths.QDOT)
    assert steps.size == 258  # the columns sent before the failure are kept
    last = _events(path)[-1]
    assert last[:2] == (257, "ERROR") and error.__name__ in last[2]


def test_spawn_without_a_display_says_so_and_still_writes(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = tmp_path / "spawned.rrd"
    assert main([*SINGULAR_REACH, "--controller", "pinv", "--rerun", str(path), "--spawn"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no display" in err[0] and str(path) in err[0]
    RrdReader(path).store()


def test_spawn_with_a_display_opens_the_viewer_on_the_file(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(recording.subprocess, "Popen", lambda argv, **kw: calls.append(argv))
    path = tmp_path / "spawned.rrd"
    main([*SINGULAR_REACH, "--controller", "pinv", "--rerun", str(path), "--spawn"])
    assert calls == [[sys.executable, "-m", "rerun", str(path)]]


def test_spawn_needs_rerun(capsys):
    assert main([*SINGULAR_REACH, "--spawn"]) == cli.EXIT_BAD_INPUT
    assert "--spawn: needs --rerun" in capsys.readouterr().err


def test_unwritable_path_is_one_line_and_exit_2(tmp_path, capsys):
    assert main([*SINGULAR_REACH, "--rerun", str(tmp_path)]) == cli.EXIT_BAD_INPUT  # a folder
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rrc reach: error: --rerun: cannot write")


def test_a_file_that_cannot_be_created_is_one_line_on_the_real_stderr(capfd):
    # /proc exists but takes no new files (even for root): caught before rerun's own
    # sinks exist, which would warn on the process's stderr when dropped.
    assert main([*SINGULAR_REACH, "--rerun", "/proc/rrc-test.rrd"]) == cli.EXIT_BAD_INPUT
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rrc reach: error: --rerun: cannot write")


def test_recording_id_is_deterministic():
    robot = load_robot("planar2")
    law = make_controller("guarded", robot, "planar_xy")
    target = Target(np.array([1.0, 1.0, 0.0]))
    first = recording.recording_id(law, target, None, None)
    assert first == recording.recording_id(make_controller("guarded", robot, "planar_xy"),
                                            Target(np.array([1.0, 1.0, 0.0])), None, None)
    assert first != recording.recording_id(law, Target(np.array([1.0, 0.9, 0.0])), None, None)
    assert first != recording.recording_id(make_controller("pinv", robot, "planar_xy"),
                                            target, None, None)


def test_recordings_release_their_threads(tmp_path):
    def threads() -> int:
        return len(os.listdir("/proc/self/task"))

    _record(tmp_path, "pinv", "stretched", [1.0, 1.0])
    before = threads()
    for _ in range(4):
        _record(tmp_path, "pinv", "stretched", [1.0, 1.0])
    assert threads() <= before


def test_bench_script_runs(capsys):
    from scripts.bench_recording import main as bench

    bench(["--repeats", "2", "--duration", "0.1"])
    out = capsys.readouterr().out
    assert "per step" in out and "us" in out


def test_spike_figure_script_runs(tmp_path):
    from scripts.spike_figure import main as figure

    out = tmp_path / "spike.png"
    assert figure(["--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_arm_figure_script_draws_the_recorded_geometry(tmp_path):
    from scripts.arm_figure import main as figure

    out = tmp_path / "arm3d.png"
    assert figure(["--robot", "ur5", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_ruff_is_clean_on_the_recording_files():
    import subprocess

    files = ["controllers/recording/recording.py", "controllers/recording/blueprint.py",
             "controllers/loop/events.py",
             "controllers/recording/reach_frames.py", "controllers/recording/batch_kinematics.py",
             "controllers/recording/arm_geometry.py", "scripts/bench_recording.py",
             "scripts/spike_figure.py", "scripts/arm_figure.py", "tests/test_recording.py",
             "tests/test_recording_frames.py", "tests/test_arm_geometry.py"]
    ruff = Path(sys.executable).with_name("ruff")
    process = subprocess.run([str(ruff), "check", *files], cwd=ROOT, capture_output=True,
                             text=True, check=False)
    assert process.returncode == 0, process.stdout + process.stderr
