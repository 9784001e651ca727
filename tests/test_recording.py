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
from PIL import Image
from rerun.chunk import RrdReader
from rerun.error_utils import RerunWarning

from rrc.cli import arguments as cli
from rrc.cli import main
from rrc.control import factory as controller
from rrc.control.factory import make_controller
from rrc.law.task import Target
from rrc.loop import closed_loop
from rrc.loop.closed_loop import ReachTrace
from rrc.loop.events import detect_events
from rrc.models import load_robot
from rrc.models.names import ROBOT_NAMES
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


#: The per-step entities: logged without the rows equal to both neighbours.
PER_STEP = set(paths.step_series(False)) | set(paths.step_series(True))


def _scalars(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """An entity's steps and values; a per-step entity's at every step (``_dense``)."""
    steps, times, values = _series(path, entity)
    values = np.array(values, dtype=float)
    return _dense(steps, values) if entity in PER_STEP else (steps, values)


def _dense(steps: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows logged only where they change, at every step: each the last logged at or before.

    Checks what ``recording.changing_rows`` promises: the first step is logged, and no
    row logged equals both its neighbours.
    """
    assert steps.size and steps[0] == 0 and np.all(np.diff(steps) > 0)
    bits = values.reshape(len(values), -1).view(np.int64)
    same = np.all(bits[1:] == bits[:-1], axis=1)
    assert not np.any(same[:-1] & same[1:]), "a row logged that repeats both neighbours"
    every = np.arange(steps[-1] + 1)
    return every, values[np.searchsorted(steps, every, side="right") - 1]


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


def _expected(run, entry: str) -> np.ndarray:
    """What a ``paths.step_series`` entry holds, derived here from the trace as documented."""
    trace, caps = run.trace, run.velocity_caps
    if entry == "speed_ratio":  # |qdot_i| / cap_i, max_i |qdot_demanded_i| / cap_i, 1
        return np.column_stack([np.abs(trace.qdot) / caps,
                                (np.abs(trace.qdot_demanded) / caps).max(axis=1),
                                np.ones(run.steps)])
    if entry.startswith("log10:"):
        return np.log10(np.maximum(getattr(trace, entry[6:]), paths.LOG_FLOOR))
    if entry.startswith("log10_positive:"):  # NaN where 0 (not drawn)
        values = getattr(trace, entry[15:])
        return np.array([np.log10(max(v, paths.LOG_FLOOR)) if v > 0 else np.nan
                         for v in values])
    if entry.startswith("denoised:"):  # rounding noise of the projector drawn as 0
        values = getattr(trace, entry[9:]).copy()
        values[np.abs(values) < 1e-12] = 0.0
        return values
    if entry == "nan_idle:scales":  # drawn while < 1 and on the idle step either side
        scales = trace.scales.astype(float)
        acting = np.pad(scales < 1.0, ((1, 1), (0, 0)))
        near = acting[1:-1] | acting[:-2] | acting[2:]
        return np.where(near, scales, np.nan)
    return getattr(trace, entry)


def _width(array: np.ndarray) -> int:
    return 1 if array.ndim == 1 else array.shape[1]


@pytest.mark.parametrize("which", ["singular_pinv", "singular_guarded"])
def test_recorded_series_equal_the_trace_step_for_step(which, request):
    path, run, _ = request.getfixturevalue(which)
    for entity, entries in paths.step_series(orientation=False).items():
        steps, times, values = _series(path, entity)
        assert steps[-1] == run.steps - 1, entity  # the last step is always logged
        np.testing.assert_array_equal(times, np.round(run.trace.t[steps] * 1e9).astype(int))
        _, got = _dense(steps, np.array(values, dtype=float))
        expected = np.column_stack([_expected(run, entry) for entry in entries])
        assert got.shape == expected.shape, entity
        np.testing.assert_array_equal(got, expected, err_msg=entity)  # exact; NaN where NaN


def test_changing_rows_keeps_what_the_line_needs():
    nan = np.nan
    values = np.array([[1.0, nan], [1.0, nan], [1.0, nan], [2.0, nan], [2.0, 0.5], [2.0, 0.5],
                       [2.0, 0.5], [-0.0, 0.5], [0.0, 0.5], [0.0, 0.5]])
    keep = recording.changing_rows(values)
    assert keep.tolist() == [True, False, True, True, True, False, True, True, True, True]
    steps = np.flatnonzero(keep)
    assert np.array_equal(_dense(steps, values[keep])[1], values, equal_nan=True)
    rng = np.random.default_rng(3)
    for _ in range(200):  # runs of repeats, NaN among them: forward filling gives them back
        values = rng.choice([0.0, 1.0, nan], size=(rng.integers(1, 30), 2))
        keep = recording.changing_rows(values)
        assert keep[0] and keep[-1]
        np.testing.assert_array_equal(_dense(np.flatnonzero(keep), values[keep])[1], values)


def test_an_idle_signal_costs_two_rows(singular_pinv):
    """pinv has no guards: the guard scales are NaN (not drawn) at every step, logged twice."""
    path, run, _ = singular_pinv
    steps, _, _ = _series(path, paths.GUARD_SCALES)
    assert steps.tolist() == [0, run.steps - 1]
    assert _series(path, paths.QDOT)[0].size == run.steps  # a moving arm: every step


def test_raw_signals_are_logged_as_they_are(singular_guarded):
    """The joint rates are the trace's own arrays, bit for bit; so are q_dot_null and the leak
    above the projector's rounding noise, zero below it (planar2 here: its null space is not
    empty only at the stretched start, where the secondary motion's bound, null_fraction of
    the caps times sigma_min / sigma_guard, is 0)."""
    path, run, _ = singular_guarded
    got = _scalars(path, paths.QDOT)[1]
    assert np.array_equal(got, np.hstack([run.trace.qdot, run.trace.qdot_demanded,
                                          run.trace.qdot_measured]))
    got = _scalars(path, paths.NULL_SPACE)[1]
    raw = np.column_stack([run.trace.qdot_null, run.trace.leak])
    above = np.abs(raw) >= paths.NULL_NOISE
    assert np.array_equal(got[above], raw[above]) and np.all(got[~above] == 0.0)
    assert np.all(run.trace.qdot_null[0] == 0.0)  # the stretched start: sigma_min = 0
    sigma = _scalars(path, paths.SIGMA)[1]  # the damping: drawn only while it acts
    assert np.all(np.isnan(sigma[run.trace.damping == 0, -1]))
    assert np.any(run.trace.damping > 0) and not np.any(np.isnan(sigma[:, :-1]))


def test_speed_ratio_shows_demanded_past_the_cap_and_commanded_under_it(singular_guarded):
    path, run, law = singular_guarded
    n = law.robot.nq
    values = _scalars(path, paths.SPEED_RATIO)[1]
    assert values[:, :n].max() <= 1.0 + 1e-9 < values[:, n].max()  # commanded within its cap
    assert np.all(values[:, n + 1] == 1.0)  # the one cap line
    guarded = _scalars(path, paths.GUARD_SCALES)[1]
    idle = np.all(run.trace.scales >= 1.0, axis=1)
    deep_idle = idle & np.roll(idle, 1) & np.roll(idle, -1)
    assert np.all(np.isnan(guarded[deep_idle[1:-1].nonzero()[0] + 1]))
    assert np.nanmin(guarded[:, 0]) == run.trace.scales[:, 0].min() < 1.0


def test_task_error_has_an_orientation_column_only_when_orientation_is_controlled(tmp_path):
    robot = load_robot("ur5")
    for mask, width in (("position", 1), ("pose", 2)):
        law = make_controller("guarded", robot, mask)
        path = tmp_path / f"{mask}.rrd"
        target = Target.from_rpy(robot.demo_target, [np.pi, 0.0, 0.0] if width == 2 else None)
        run = recording.record_reach(path, law, target,
                                     settings=closed_loop.ReachSettings(duration=0.02))
        values = _scalars(path, paths.TASK_ERROR)[1]
        assert values.shape == (run.steps, width)
        names = _static_batch(path, paths.TASK_ERROR).column("SeriesLines:names").to_pylist()[0]
        assert names == ["position [m]", "orientation [rad]"][:width]
        if mask == "pose":  # 6 joints, 6 rows: no null space, only the projector's rounding
            null = _scalars(path, paths.NULL_SPACE)[1]
            raw = np.column_stack([run.trace.qdot_null, run.trace.leak])
            assert 0 < np.abs(raw).max() < paths.NULL_NOISE and np.all(null == 0.0)


def _static_batch(path: Path, entity: str):
    (batch,) = [chunk.to_record_batch() for chunk in RrdReader(path).stream()
                if chunk.entity_path == entity and chunk.is_static]
    return batch


def test_every_series_is_named(singular_guarded):
    path, run, law = singular_guarded
    static = {chunk.entity_path: chunk.to_record_batch() for chunk in RrdReader(path).stream()
              if chunk.is_static}
    for entity in paths.step_series(orientation=False):
        names = static[entity].column("SeriesLines:names").to_pylist()[0]
        assert len(names) == len(_series(path, entity)[2][0]), entity
    names = static[paths.QDOT].column("SeriesLines:names").to_pylist()[0]
    assert names[:2] == [f"{name} commanded" for name in law.robot.joint_names]
    assert names[-1] == f"{law.robot.joint_names[-1]} measured"
    names = static[paths.SPEED_RATIO].column("SeriesLines:names").to_pylist()[0]
    assert names[-2:] == ["demanded (largest joint)", "cap (every joint)"]
    # Marker entities: one legend entry each, in words (not the event kinds' identifiers).
    legends = {entity: {name[0] for name in _series(path, entity, "SeriesPoints:names")[2]}
               for entity in (paths.SPEED_MARKERS, paths.GUARD_MARKERS,
                              paths.SIGMA_CROSSING_MARKERS)}
    assert legends == {paths.SPEED_MARKERS: {"spike prevented"},
                       paths.GUARD_MARKERS: {"guard engaged / released"},
                       paths.SIGMA_CROSSING_MARKERS: {"σ below σ_guard / above"}}


def test_caps_and_threshold_lines_span_the_run(singular_guarded):
    path, run, law = singular_guarded
    steps, values = _scalars(path, paths.CAPS)  # +cap_i, then -cap_i
    assert steps.tolist() == [0, run.steps - 1]
    caps = run.velocity_caps
    assert np.array_equal(values, np.tile(np.concatenate([caps, -caps]), (2, 1)))
    names = _series(path, paths.CAPS, "SeriesLines:names")[2]
    assert names == [[f"{name} {sign}cap" for sign in "+-" for name in law.robot.joint_names]] * 2
    steps, values = _scalars(path, paths.SIGMA_GUARD)  # log10, like the singular values
    assert values.ravel().tolist() == [np.log10(law.params.sigma_guard)] * 2


def _blueprint_rows(path: Path) -> dict[str, dict[str, list]]:
    """The stored blueprint: entity -> component -> its rows."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    rows: dict[str, dict[str, list]] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                rows.setdefault(chunk.entity_path, {}).setdefault(name, []).extend(
                    batch.column(name).to_pylist())
    return rows


def test_blueprint_is_stored_with_every_panel(singular_pinv):
    rows = _blueprint_rows(singular_pinv[0])
    names = {row[0] for components in rows.values()
             for row in components.get("ViewBlueprint:display_name", [])}
    assert names == {"3D", "Events", paths.SPEED_VIEW, paths.sigma_view(False),
                     paths.GUARDS_VIEW, *paths.detail_views(False)}
    assert "[m/s]" in paths.detail_views(False)[3] and "Task error [m]" in names


def test_blueprint_opens_readable(singular_pinv):
    """What a person sees without touching anything (seen on the real viewer's screenshots)."""
    path, _, law = singular_pinv
    rows = _blueprint_rows(path)
    components = {name for entity in rows.values() for name in entity}
    assert "ScalarAxis:range" not in components  # every plot fits its data
    corners = [row[0] if isinstance(row, list) else row
               for entity in rows.values() for row in entity.get("PlotLegend:corner", [])]
    assert corners and set(corners) <= {2, 4}  # RightTop, RightBottom: away from step 0
    assert rows["/blueprint_panel"]["PanelBlueprint:state"] == [[2]]  # collapsed
    assert rows["/selection_panel"]["PanelBlueprint:state"] == [[2]]
    assert rows["/time_panel"]["TimePanelBlueprint:play_state"] == [[3]]  # following: the end
    (eye,) = [entity for entity in rows.values() if "EyeControls3D:position" in entity]
    expected = recording.arm_eye(law.robot)
    np.testing.assert_allclose(eye["EyeControls3D:position"][0][0], expected.position)
    np.testing.assert_allclose(eye["EyeControls3D:look_target"][0][0], expected.look_target)
    (columns,) = [entity["TextLogColumns:text_log_columns"] for entity in rows.values()
                  if "TextLogColumns:text_log_columns" in entity]
    assert {"kind": 1, "visible": False} in columns[0]  # no entity-path column


def test_recording_is_named_after_the_run(singular_pinv, singular_guarded):
    names = []
    for path, _, _ in (singular_pinv, singular_guarded):
        (name,) = [row for chunk in RrdReader(path).stream() if chunk.entity_path == "/__properties"
                   for row in chunk.to_record_batch().to_pydict().get("RecordingInfo:name", [])]
        names.append(name[0])
        assert RrdReader(path).recordings()[0].application_id == "rrc_planar2"
        # The name is also the event log's first row (the Events view shows /events/**):
        # visible without opening the collapsed side panel that lists recordings.
        steps, times, texts = _series(path, paths.RUN_NAME, "TextLog:text")
        _, _, levels = _series(path, paths.RUN_NAME, "TextLog:level")
        assert (steps.tolist(), times.tolist(), texts, levels) == ([0], [0], [[name[0]]],
                                                                   [["INFO"]])
    assert names == ["planar2 pinv: stretched -> (1, 1)", "planar2 guarded: stretched -> (1, 1)"]


def test_recording_name_says_the_start_and_an_orientation_task():
    robot = load_robot("ur5")
    law = make_controller("guarded", robot, "pose")
    target = Target.from_rpy(np.array([0.4, 0.3, 0.3]), [np.pi, 0.0, 0.0])
    assert (recording.recording_name(law, target, robot.named_configurations["wrist_singular"],
                                     "suite/reach")
            == "suite/reach: ur5 guarded: wrist_singular -> (0.4, 0.3, 0.3) + orientation")
    assert recording.recording_name(law, target, np.zeros(6)).startswith(
        "ur5 guarded: q = (0, 0, 0, 0, 0, 0) -> ")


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
    # The marker sits on the commanded speed / cap at the peak, beyond the cap (1).
    steps, values = _scalars(path, paths.SPEED_MARKERS)
    assert steps.tolist() == [s for s, _, _ in spikes]
    peak = np.abs(run.trace.qdot) / run.velocity_caps
    assert values.max() == peak.max() > 1.0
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


def test_a_long_run_gets_at_most_max_frames_3d_frames(tmp_path):
    robot = load_robot("planar2")
    law = make_controller("guarded", robot, "planar_xy")
    settings = closed_loop.ReachSettings(duration=12.0, position_tolerance=1e-300,
                                         stall_time=20.0)  # 6000 steps, to the timeout
    path = tmp_path / "long.rrd"
    run = recording.record_reach(path, law, Target(np.array([1.2, 0.9, 0.0])), None, settings)
    assert run.steps == 6000
    every = recording.frame_interval(run.steps)
    assert every == 24 and recording.frame_interval(2500) == recording.FRAME_EVERY
    expected = frame_steps(run.steps, every)
    assert len(expected) <= recording.MAX_FRAMES + 1 and expected[-1] == run.steps - 1
    steps, _, tcp = _series(path, paths.TCP, "Points3D:positions")
    assert np.array_equal(steps, expected)
    np.testing.assert_allclose(np.array(tcp).reshape(-1, 3), run.trace.tcp_position[expected],
                               atol=1e-6)
    assert np.array_equal(_series(path, paths.link_entity("link2"), "Transform3D:translation")[0],
                          expected)
    assert _scalars(path, paths.QDOT)[0].size == run.steps  # the plots keep every step


def test_guarded_reach_far_from_singularities_logs_no_spike(far_guarded):
    path, run, _ = far_guarded
    texts = [text for _, _, text in _events(path)]
    assert run.reached
    assert texts == [text for text in texts if not text.startswith(("spike", "singularity"))]
    assert texts[-1].startswith("run ended: reached")
    assert _series(path, paths.SPEED_MARKERS)[0].size == 0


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


#: A reach recorded by a child process that stops at step 300 (``SleepAt``): argv path ready.
_SLEEPING_REACH = """
import sys
import numpy as np
from rrc.control.factory import make_controller
from rrc.law.task import Target
from rrc.models import load_robot
from rrc.recording.recording import record_reach
from tests.failing_controller import SleepAt

robot = load_robot("planar2")
law = SleepAt(make_controller("guarded", robot, "planar_xy"), 300, sys.argv[2])
record_reach(sys.argv[1], law, Target(np.array([1.0, 1.0, 0.0])),
             robot.named_configurations["stretched"])
"""


def _sleeping_reach(path: Path, ready: Path):
    """A child recording a reach to ``path``, returned once it sleeps at step 300."""
    import subprocess
    import time

    process = subprocess.Popen([sys.executable, "-c", _SLEEPING_REACH, str(path), str(ready)],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    deadline = time.monotonic() + 300
    while not ready.exists() and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert ready.exists(), process.communicate(timeout=60)[1]
    return process


def _partials(folder: Path) -> list[Path]:
    return sorted(folder.glob(f".*{recording.PARTIAL_SUFFIX}"))


def test_kill_9_mid_run_leaves_an_existing_recording_untouched(tmp_path):
    """The file at the path is not opened until the recording is whole: kill -9 keeps it."""
    import signal

    path = tmp_path / "reach.rrd"
    path.write_bytes(b"an earlier recording")
    process = _sleeping_reach(path, tmp_path / "ready")
    (partial,) = _partials(tmp_path)  # the recording so far, under its temporary name
    assert partial.name.startswith(".reach.rrd.") and partial.stat().st_size > 0
    process.send_signal(signal.SIGKILL)
    process.communicate(timeout=60)
    assert process.returncode == -signal.SIGKILL
    assert path.read_bytes() == b"an earlier recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["reach.rrd", "ready", partial.name])  # no truncated file under any other name
    with pytest.warns(RerunWarning, match="no footer"), \
            pytest.raises(RuntimeError, match="without footer"):
        RrdReader(partial).store()  # what kill -9 left: the recording so far, no footer


def test_kill_9_mid_run_leaves_no_file_at_a_new_path(tmp_path):
    import signal

    path = tmp_path / "new.rrd"
    process = _sleeping_reach(path, tmp_path / "ready")
    process.send_signal(signal.SIGKILL)
    process.communicate(timeout=60)
    assert not path.exists()
    assert len(_partials(tmp_path)) == 1


def test_ctrl_c_mid_run_ends_in_a_complete_file_under_its_path(tmp_path):
    """SIGINT to a real process: the run ends interrupted, its file renamed into place whole."""
    import signal

    path = tmp_path / "reach.rrd"
    path.write_bytes(b"an earlier recording")
    os.chmod(path, 0o640)
    process = _sleeping_reach(path, tmp_path / "ready")
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 0, err  # record_reach returns the interrupted run
    RrdReader(path).store()  # the footer is there
    steps, _ = _scalars(path, paths.QDOT)
    assert np.array_equal(steps, np.arange(300))
    assert _events(path)[-1][2].startswith("run ended: interrupted after 300 steps")
    assert _partials(tmp_path) == []
    assert path.stat().st_mode & 0o777 == 0o640  # the mode of the file it replaced


def test_a_new_recording_gets_the_umask_mode(tmp_path):
    old = os.umask(0o027)
    try:
        robot = load_robot("planar2")
        recording.record_reach(tmp_path / "r.rrd", make_controller("guarded", robot, "planar_xy"),
                               Target(np.array([1.2, 0.9, 0.0])))
    finally:
        os.umask(old)
    assert (tmp_path / "r.rrd").stat().st_mode & 0o777 == 0o640
    assert _partials(tmp_path) == []


def test_a_rename_that_fails_names_the_temporary_file_which_keeps_the_recording(tmp_path):
    from rrc.common.errors import InvalidInput

    robot = load_robot("planar2")
    law = make_controller("guarded", robot, "planar_xy")
    path = tmp_path / "r.rrd"
    stream = recording.open_reach_recording(path, law, Target(np.array([1.2, 0.9, 0.0])))
    path.mkdir()  # the path became a folder meanwhile
    (partial,) = _partials(tmp_path)
    with pytest.raises(InvalidInput, match=f"the recording is in {partial}"):
        recording.close_recording(stream)
    RrdReader(partial).store()  # whole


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
    # The columns sent before the failure are kept: the whole run's (pinv reaches the
    # target through its spikes in 1678 steps).
    assert steps.size == 1678
    last = _events(path)[-1]
    assert last[:2] == (1677, "ERROR") and error.__name__ in last[2]


def test_spawn_without_a_display_says_so_and_still_writes(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = tmp_path / "spawned.rrd"
    assert main([*SINGULAR_REACH, "--controller", "pinv", "--rerun", str(path), "--spawn"]) == 0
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

    assert bench(["--repeats", "2", "--durations", "0.05", "0.1", "--no-phases"]) == 0
    out = capsys.readouterr().out
    assert "us per step" in out and "ms per file" in out
    assert "rerun rrd verify on the 2 files: ok" in out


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
             "scripts/spike_figure.py", "scripts/arm_figure.py",
             "scripts/viewer_screenshots.py", "tests/test_recording.py",
             "tests/test_recording_frames.py", "tests/test_arm_geometry.py"]
    ruff = Path(sys.executable).with_name("ruff")
    process = subprocess.run([str(ruff), "check", *files], cwd=ROOT, capture_output=True,
                             text=True, check=False)
    assert process.returncode == 0, process.stdout + process.stderr


@pytest.mark.parametrize("name", ROBOT_NAMES)
def test_the_eye_frames_the_arm_and_its_target(name):
    """Every joint, the TCP at home and the demo target are inside the eye's view cone."""
    robot = load_robot(name)
    eye = recording.arm_eye(robot)
    position, look = np.array(eye.position), np.array(eye.look_target)
    axis = (look - position) / np.linalg.norm(look - position)
    chain = recording._home_chain(robot)
    points = np.vstack([chain, robot.demo_target])
    if robot.planar:  # seen from straight above, +y up on screen, the whole reach disc in view
        assert np.allclose(axis, [0, 0, -1]) and eye.up == (0.0, 1.0, 0.0)
        reach = paths.arm_reach(chain)
        angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        points = np.vstack([points, np.column_stack([reach * np.cos(angles),
                                                     reach * np.sin(angles), 0 * angles])])
    directions = (points - position) / np.linalg.norm(points - position, axis=1)[:, None]
    assert np.degrees(np.arccos(np.clip(directions @ axis, -1, 1))).max() < 27.5  # fov_y / 2
    assert position[2] > look[2]  # from above


def test_viewer_screenshots_without_xvfb_run_is_one_line_and_exit_2(tmp_path):
    """As on CI (no Xvfb): the script says what is missing in one line, exit 2, writes nothing."""
    import subprocess

    out = tmp_path / "shots"
    environment = {**os.environ, "PATH": str(tmp_path / "empty")}  # no xvfb-run on it
    process = subprocess.run([sys.executable, "scripts/viewer_screenshots.py", "--out", str(out)],
                             cwd=ROOT, env=environment, capture_output=True, text=True,
                             timeout=120, check=False)
    assert process.returncode == 2, process.stderr
    assert process.stderr.splitlines() == [
        "viewer_screenshots: error: xvfb-run not found (Debian: apt-get install xvfb)"]
    assert not out.exists()


def test_viewer_screenshots_names_each_missing_tool_and_bad_options(monkeypatch, capsys):
    from scripts import viewer_screenshots as script

    monkeypatch.setattr(script.shutil, "which", lambda name: f"/usr/bin/{name}")
    monkeypatch.setattr(script.ctypes.util, "find_library", lambda name: None)
    assert script.main([]) == 2
    assert "no Vulkan loader" in capsys.readouterr().err
    assert script.main(["--window", "big"]) == 2
    assert "--window must be WxH" in capsys.readouterr().err


#: Stands in for ``xvfb-run ... rerun --window-size WxH --screenshot-to PNG RRD`` on a machine
#: without Xvfb: logs its arguments, checks the recording is whole, writes a 2x noisy PNG.
_FAKE_XVFB_RUN = """#!{python}
import json, os, sys
import numpy as np
from PIL import Image
from rerun.chunk import RrdReader
args = sys.argv[1:]
png, rrd = args[args.index("--screenshot-to") + 1], args[-1]
width, height = map(int, args[args.index("--window-size") + 1].split("x"))
RrdReader(rrd).store()
with open(os.environ["FAKE_LOG"], "a") as log:
    log.write(json.dumps({{"args": args, "home": os.environ["HOME"]}}) + "\\n")
noise = np.random.default_rng(0).integers(0, 255, (2 * height, 2 * width, 3), np.uint8)
Image.fromarray(noise).save(png)
"""


def test_viewer_screenshots_records_renders_and_saves_each_run(tmp_path, monkeypatch, capsys):
    """The whole script but the viewer (a stand-in for xvfb-run).

    The recordings it makes, the command it runs for each, the PNGs it saves.
    """
    from scripts import viewer_screenshots as script

    tools = tmp_path / "bin"
    tools.mkdir()
    fake = tools / "xvfb-run"
    fake.write_text(_FAKE_XVFB_RUN.format(python=sys.executable))
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", f"{tools}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("FAKE_LOG", str(tmp_path / "log.jsonl"))
    monkeypatch.setattr(script, "missing_tools", lambda: None)  # no Vulkan needed here
    out, kept = tmp_path / "docs", tmp_path / "rrd"
    assert script.main(["--out", str(out), "--keep-rrd", str(kept), "--width", "480",
                        "--window", "480x270"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert len(printed) == len(script.DEFAULT_RUNS)
    calls = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    for run, call in zip(script.DEFAULT_RUNS, calls, strict=True):
        args = call["args"]
        assert args[:3] == ["-a", "-s", "-screen 0 480x780x24"]  # the pointer below the window
        assert args[-1] == str(kept / f"{run}.rrd") and "--window-size" in args
        assert Path(call["home"]).name == "home" and str(Path.home()) != call["home"]
        with Image.open(out / f"viewer_{run}.png") as image:
            assert image.size == (480, 270)
    names = {run: _recording_name(kept / f"{run}.rrd") for run in script.DEFAULT_RUNS}
    assert names == {"pinv": "planar2 pinv: stretched -> (1, 1)",
                     "guarded": "planar2 guarded: stretched -> (1, 1)",
                     "ur5_wrist_cross": "singular_ur5/wrist-cross: ur5 guarded: home -> "
                                        "(0.4869, 0.1878, 0.5385) + orientation"}
    kinds = {run: " ".join(text for _, _, text in _events(kept / f"{run}.rrd"))
             for run in script.DEFAULT_RUNS}
    assert "spike: joint2" in kinds["pinv"] and "spike prevented" not in kinds["pinv"]
    assert "spike prevented: joint2" in kinds["guarded"] and "spike:" not in kinds["guarded"]
    assert kinds["ur5_wrist_cross"].count("singularity guard engaged") == 2


def _recording_name(path: Path) -> str:
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/__properties":
            batch = chunk.to_record_batch()
            if "RecordingInfo:name" in batch.schema.names:
                return batch.column("RecordingInfo:name").to_pylist()[0][0]
    raise AssertionError("no recording name")
