"""The three readers fuzzed with hypothesis: task files, obstacle files, baselines (issue 11).

Every reader must either return a valid object or raise the project's ``RrcError``
with a one-line message that names the file and a field -- never anything else
(no ``OverflowError``, ``RecursionError``, ``TypeError``...). The documents are
TOML (or JSON for baselines) of arbitrary shape and value, and near-valid files
with one field replaced by a wrong type, a huge or deeply nested value, or unicode.
Derandomized and bounded: the same examples every run, a few seconds in all.

The readers are imported here only (``READERS`` below), so the file moves with them.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from rrc.common.errors import RrcError
from rrc.scenes.obstacles import KIND_KEYS, TASK_KEYS, load_obstacle_file
from rrc.suite.baseline import REGRESSION_TOLERANCES, compare, read_baseline
from rrc.suite.task_file import PARAM_KEYS, REACH_KEYS, SETTINGS_KEYS, load_suite

#: ``RRC_FUZZ_EXAMPLES`` and ``RRC_FUZZ_NO_SHRINK`` are for surveys of many examples (the
#: default is what CI runs: the same examples every run, a few seconds in all).
FUZZ = settings(derandomize=True, deadline=None, database=None,
                max_examples=int(os.environ.get("RRC_FUZZ_EXAMPLES", "60")),
                phases=(tuple(p for p in Phase if p is not Phase.shrink)
                        if os.environ.get("RRC_FUZZ_NO_SHRINK") else tuple(Phase)),
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])

_FOLDER = Path(tempfile.mkdtemp(prefix="rrc-fuzz-"))


# ---------------------------------------------------------------------------------------------
# A TOML writer for arbitrary values (tomllib reads; the standard library writes no TOML).


class Raw(str):
    """A TOML token written verbatim: what no Python value prints as (5000 digits, deep nests)."""


def _string(text: str) -> str:
    out = []
    for char in text:
        code = ord(char)
        if char in '"\\':
            out.append("\\" + char)
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04x}")
        elif 0xD800 <= code <= 0xDFFF:  # not a Unicode scalar value: TOML cannot hold it
            out.append("\\ufffd")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def toml_value(value: Any) -> str:
    """``value`` as an inline TOML value."""
    if isinstance(value, Raw):
        return str(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, dt.datetime | dt.date | dt.time):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_string(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def toml_document(data: dict[str, Any]) -> str:
    """A TOML document: plain keys first, then tables as ``[t]`` and arrays of tables ``[[t]]``."""
    lines, sections = [], []
    for key, value in data.items():
        if isinstance(value, dict) and not isinstance(value, Raw):
            sections.append(f"[{_string(key)}]")
            sections += [f"{_string(k)} = {toml_value(v)}" for k, v in value.items()]
        elif (isinstance(value, list) and value
              and all(isinstance(v, dict) for v in value)):
            for table in value:
                sections.append(f"[[{_string(key)}]]")
                sections += [f"{_string(k)} = {toml_value(v)}" for k, v in table.items()]
        else:
            lines.append(f"{_string(key)} = {toml_value(value)}")
    return "\n".join(lines + sections) + "\n"


def test_the_writer_round_trips():
    import tomllib

    data = {"a": 1, "b": [1.5, "x\u0001\"y"], "t": {"k": {"n": [True]}},
            "r": [{"name": "a", "v": -0.0}, {"name": "b"}], "d": dt.date(2020, 1, 2)}
    assert tomllib.loads(toml_document(data)) == data


# ---------------------------------------------------------------------------------------------
# Values


_ints = st.one_of(st.integers(-10, 10), st.integers(), st.integers(-(10 ** 400), 10 ** 400),
                  st.sampled_from([2 ** 63, -(2 ** 63) - 1, 10 ** 309, -(10 ** 309)]))
_floats = st.one_of(st.floats(), st.floats(-10.0, 10.0),
                    st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e300, 1.7976931348623157e308]))
_texts = st.one_of(st.text(max_size=12), st.sampled_from(
    ["", " ", "home", "stretched", "guarded", "pinv", "box", "prism", "reach", "hold", "closest",
     "prm", "ünïcödé", "名前", "a\u0000b", "\u202e", "x" * 300, "../x", "/dev/null"]))
_dates = st.one_of(st.datetimes(timezones=st.none() | st.just(dt.UTC)), st.dates(), st.times())
_scalars = st.one_of(st.booleans(), _ints, _floats, _texts, _dates)
#: Tokens no Python value prints as: tomllib must turn each into a value or an error.
RAW_TOKENS = [Raw("9" * 5000), Raw("-" + "9" * 4301), Raw("0x" + "f" * 5000),
              Raw("0b" + "1" * 20000), Raw("1" + "0" * 400), Raw("1." + "1" * 5000),
              Raw("[" * 600 + "]" * 600), Raw("[" * 5000 + "]" * 5000),
              Raw("{a = " * 600 + "1" + "}" * 600), Raw("[" * 200 + "1" + "]" * 200)]
_raw = st.sampled_from(RAW_TOKENS)
_keys = st.text(min_size=1, max_size=8)


def _containers(children: st.SearchStrategy) -> st.SearchStrategy:
    return st.lists(children, max_size=4) | st.dictionaries(_keys, children, max_size=4)


values = st.recursive(_scalars | _raw, _containers, max_leaves=8)
#: Wrong values for one field: any value, numbers of every size, nests, tokens.
wrong_values = st.one_of(values, _raw, _ints, _floats, st.lists(_ints | _floats, max_size=8),
                         st.lists(st.lists(_floats, max_size=3), max_size=3))


def _tree(keys: st.SearchStrategy, children: st.SearchStrategy = values,
          max_size: int = 6) -> st.SearchStrategy:
    return st.dictionaries(keys, children, max_size=max_size)


def _with_unknown(known: tuple[str, ...]) -> st.SearchStrategy:
    return st.sampled_from(known) | _keys


# ---------------------------------------------------------------------------------------------
# The contract


READERS: dict[str, Callable[[Path], Any]] = {"task": load_suite, "obstacles": load_obstacle_file,
                                             "baseline": read_baseline}


def _write(text: str, suffix: str) -> Path:
    handle = tempfile.NamedTemporaryFile("w", encoding="utf-8", suffix=suffix, dir=_FOLDER,
                                         delete=False)
    with handle:
        handle.write(text)
    return Path(handle.name)


def read_or_refuse(kind: str, text: str, suffix: str = ".toml") -> tuple[Any, RrcError | None]:
    """Run one reader on ``text``: its result, or the ``RrcError`` it raised (checked)."""
    path = _write(text, suffix)
    try:
        return READERS[kind](path), None
    except RrcError as error:
        message = str(error)
        assert "\n" not in message and message.strip(), f"not one line: {message!r}"
        assert path.name in message, f"the file is not named: {message!r}"
        field = getattr(error, "field", None)
        assert field and field in message, f"no field named: {message!r}"
        return None, error
    finally:
        path.unlink(missing_ok=True)


def _finite_numbers(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_finite_numbers(v) for v in value.values())
    if isinstance(value, list | tuple):
        return all(_finite_numbers(v) for v in value)
    return True


def check_suite(suite: Any) -> None:
    """What a returned ``SuiteFile`` must hold."""
    assert suite.reaches
    assert len({r.name for r in suite.reaches}) == len(suite.reaches)
    assert _finite_numbers(dict(suite.params))
    for reach in suite.reaches:
        assert _finite_numbers([reach.start, reach.target, reach.rpy, reach.residual,
                                reach.sigma_below, reach.limit_within])
        assert reach.target is None or all(abs(x) <= 100.0 for x in reach.target)


def check_obstacles(loaded: Any) -> None:
    """What a returned ``ObstacleFile`` must hold."""
    for obstacle in loaded.obstacles:
        numbers = ([*obstacle.center, *obstacle.size] if obstacle.kind == "box"
                   else [x for point in obstacle.polygon for x in point] + list(obstacle.z))
        assert all(isinstance(x, float) and math.isfinite(x) and abs(x) <= 100 for x in numbers)
    if loaded.task is not None:
        assert isinstance(loaded.task.robot, str)
        assert _finite_numbers(list(loaded.task.target))


#: Metrics a baseline entry is compared with (any finite numbers).
SAMPLE_METRICS = dict.fromkeys(REGRESSION_TOLERANCES, 0.5)


def what(value: Any) -> str:
    """A value's kind, as the assertion messages (and the survey) name it."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer beyond float range" if abs(value) > 1.7e308 else "an integer"
    if isinstance(value, float):
        return "a float" if math.isfinite(value) else "a non-finite float"
    return {str: "a string", list: "a list", dict: "a table", type(None): "null"}.get(
        type(value), type(value).__name__)


def check_baseline(entries: Any) -> None:
    """What a returned baseline must hold: entries the gate can compare, numbers finite."""
    assert isinstance(entries, dict), f"reaches is {what(entries)}"
    for key, entry in entries.items():
        assert isinstance(entry, dict), f"entry is {what(entry)}: {key!r} = {entry!r}"[:300]
        for metric in REGRESSION_TOLERANCES:
            value = entry.get(metric)
            assert value is None or what(value) in ("an integer", "a float"), (
                f"metric is {what(value)}: {key!r} {metric} = {value!r}"[:300])
        compare(entry, SAMPLE_METRICS)  # must not raise


# ---------------------------------------------------------------------------------------------
# Task files


PLANAR = {"robot": "planar2", "reach": [{"name": "a", "target": [1.2, 0.9]}]}
PANDA = {"robot": "panda", "controller": "guarded", "start": "home",
         "params": {"sigma_guard": 0.04}, "settings": {"duration": 2.0},
         "reach": [{"name": "a", "target": [0.5, 0.2, 0.3], "rpy": [3.14, 0.0, 0.0]},
                   {"name": "b", "expect": "closest", "target": [1.3, 0.0, 0.4],
                    "residual": 0.35}]}
#: Every place of a task file a value can sit: (table, key); table None is the top level.
TASK_FIELDS = ([(None, k) for k in ("description", "robot", "controller", "start", "obstacles",
                                    "params", "settings", "reach")]
               + [("params", k) for k in PARAM_KEYS] + [("settings", k) for k in SETTINGS_KEYS]
               + [("reach", k) for k in REACH_KEYS])


def _mutate(base: dict[str, Any], where: str | None, key: str, value: Any) -> dict[str, Any]:
    data = json.loads(json.dumps(base))  # a deep copy
    if where is None:
        data[key] = value
    elif where == "reach":
        data["reach"][0][key] = value
    else:
        data.setdefault(where, {})[key] = value
    return data


@FUZZ
@given(data=_tree(_with_unknown(("description", "robot", "controller", "start", "params",
                                 "settings", "reach"))))
@example(data={"robot": "planar2", "reach": Raw("[" * 5000 + "]" * 5000)})
def test_task_file_of_any_shape(data):
    suite, _ = read_or_refuse("task", toml_document(data))
    if suite is not None:
        check_suite(suite)


@FUZZ
@given(robot=st.sampled_from(["planar2", "panda", "ur5"]),
       params=_tree(_with_unknown(PARAM_KEYS), max_size=3),
       settings_=_tree(_with_unknown(SETTINGS_KEYS), max_size=3),
       reaches=st.lists(_tree(_with_unknown(REACH_KEYS), max_size=8), min_size=1, max_size=3))
def test_task_file_of_known_keys_and_any_values(robot, params, settings_, reaches):
    data = {"robot": robot, "params": params, "settings": settings_, "reach": reaches}
    suite, _ = read_or_refuse("task", toml_document(data))
    if suite is not None:
        check_suite(suite)


@FUZZ
@given(base=st.sampled_from([PLANAR, PANDA]), place=st.sampled_from(TASK_FIELDS),
       value=wrong_values)
@example(base=PLANAR, place=("settings", "duration"), value=10 ** 400)
@example(base=PLANAR, place=("settings", "duration"), value=Raw("9" * 5000))
@example(base=PLANAR, place=("reach", "target"), value=[10 ** 400, 0.9])
@example(base=PLANAR, place=(None, "description"), value=Raw("[" * 5000 + "]" * 5000))
@example(base=PLANAR, place=("params", "dt"), value=0.0015)
@example(base=PANDA, place=("reach", "start"), value=[1e300] * 7)
@example(base=PLANAR, place=("reach", "target"), value=[Raw("0x" + "f" * 5000), 0.9])
def test_task_file_with_one_field_wrong(base, place, value):
    where, key = place
    suite, error = read_or_refuse("task", toml_document(_mutate(base, where, key, value)))
    if suite is not None:
        check_suite(suite)


# A value of the wrong type in a numeric field must be refused naming that very field.
# (Not the lists, nor pose_path, a name, nor collision, a bool: a survey of 8 x the examples
# drew collision = false, which is valid.)
NUMBER_FIELDS = ([("params", k) for k in PARAM_KEYS if k not in ("velocity_caps",
                                                                 "acceleration_caps", "posture",
                                                                 "pose_path", "collision")]
                 + [("settings", k) for k in SETTINGS_KEYS]
                 + [("reach", k) for k in ("duration", "position_tolerance", "sigma_below",
                                           "limit_within")])
_not_numbers = st.one_of(_texts, st.booleans(), _dates, st.lists(_floats, max_size=3),
                         st.dictionaries(_keys, _floats, max_size=2))


@FUZZ
@given(place=st.sampled_from(NUMBER_FIELDS), value=_not_numbers)
def test_a_number_field_of_another_type_is_named(place, value):
    where, key = place
    suite, error = read_or_refuse("task", toml_document(_mutate(PLANAR, where, key, value)))
    assert suite is None
    assert error.field == (f"{where}.{key}" if where in ("params", "settings") else key)


# ---------------------------------------------------------------------------------------------
# Obstacle files


BOX = {"kind": "box", "name": "wall", "center": [0.45, 0.15, 0.3], "size": [0.3, 0.04, 0.4]}
PRISM = {"kind": "prism", "polygon": [[1.7, -0.1], [2.0, -0.1], [2.0, 0.1], [1.7, 0.1]],
         "z": [-0.1, 0.1]}
TASK = {"robot": "planar2", "target": [1.75, 0.5, 0.0], "start": [-0.7, 0.85],
        "planners": ["visibility"]}
OBSTACLE_FIELDS = ([("box", k) for k in KIND_KEYS["box"]]
                   + [("prism", k) for k in KIND_KEYS["prism"]]
                   + [("task", k) for k in TASK_KEYS] + [(None, k) for k in ("description",
                                                                              "obstacles",
                                                                              "task")])


@FUZZ
@given(data=_tree(_with_unknown(("obstacles", "task", "description"))))
def test_obstacle_file_of_any_shape(data):
    loaded, _ = read_or_refuse("obstacles", toml_document(data))
    if loaded is not None:
        check_obstacles(loaded)


@FUZZ
@given(obstacles=st.lists(_tree(_with_unknown(("kind", "name", "center", "size", "polygon",
                                               "z"))) .map(lambda t: {"kind": "box", **t}),
                          max_size=3))
def test_obstacle_tables_of_any_values(obstacles):
    loaded, _ = read_or_refuse("obstacles", toml_document({"obstacles": obstacles}))
    if loaded is not None:
        check_obstacles(loaded)


@FUZZ
@given(place=st.sampled_from(OBSTACLE_FIELDS), value=wrong_values)
@example(place=("box", "kind"), value=[1])
@example(place=("box", "kind"), value={"a": 1})
@example(place=("box", "center"), value=[10 ** 400, 0.0, 0.0])
@example(place=("box", "center"), value=[Raw("9" * 5000), 0.0, 0.0])
@example(place=(None, "description"), value=Raw("[" * 5000 + "]" * 5000))
def test_obstacle_file_with_one_field_wrong(place, value):
    where, key = place
    data: dict[str, Any] = {"obstacles": [dict(BOX), dict(PRISM)], "task": dict(TASK)}
    if where is None:
        data[key] = value
    elif where == "task":
        data["task"][key] = value
    else:
        data["obstacles"][0 if where == "box" else 1][key] = value
    loaded, _ = read_or_refuse("obstacles", toml_document(data))
    if loaded is not None:
        check_obstacles(loaded)


# ---------------------------------------------------------------------------------------------
# Baselines (JSON)


_json_scalars = st.one_of(st.none(), st.booleans(), _ints.filter(lambda i: abs(i) < 10 ** 4000),
                          _floats, _texts)
json_values = st.recursive(_json_scalars, lambda ch: st.lists(ch, max_size=4)
                           | st.dictionaries(_keys, ch, max_size=4), max_leaves=12)
_metric_values = st.one_of(_json_scalars, json_values)
ENTRY = {"controller": "guarded", **dict.fromkeys(REGRESSION_TOLERANCES, 0.25)}


def _baseline_text(data: Any) -> str:
    return json.dumps(data, allow_nan=True)  # NaN and Infinity as Python writes them


@FUZZ
@given(data=json_values | _tree(st.sampled_from(["schema", "reaches", "tolerances"]) | _keys,
                                json_values))
def test_baseline_of_any_shape(data):
    entries, _ = read_or_refuse("baseline", _baseline_text(data), ".json")
    if entries is not None:
        check_baseline(entries)


@FUZZ
@given(entries=st.dictionaries(st.sampled_from(["f/a", "f/b"]) | _keys,
                               json_values | _tree(st.sampled_from(sorted(ENTRY)) | _keys,
                                                   _metric_values), max_size=3))
def test_baseline_entries_of_any_values(entries):
    text = _baseline_text({"schema": 1, "reaches": entries})
    read, _ = read_or_refuse("baseline", text, ".json")
    if read is not None:
        check_baseline(read)


@FUZZ
@given(metric=st.sampled_from(sorted(ENTRY)), value=_metric_values)
@example(metric="peak_commanded_speed_ratio", value=math.inf)
@example(metric="peak_commanded_speed_ratio", value=True)
@example(metric="time_to_reach_s", value=math.nan)
@example(metric="guard_engaged_steps", value="10")
def test_baseline_with_one_metric_wrong(metric, value):
    text = _baseline_text({"schema": 1, "reaches": {"f/a": {**ENTRY, metric: value}}})
    read, _ = read_or_refuse("baseline", text, ".json")
    if read is not None:
        check_baseline(read)


@pytest.mark.parametrize("text", ["[" * 100000 + "]" * 100000,
                                  '{"schema": 1, "reaches": {"f/a": ' + "1" * 5000 + "}}",
                                  '{"schema": 1, "reaches": {"f/a": {}, "f/a": 3}}',
                                  '\ufeff{"schema": 1, "reaches": {}}'])
def test_baseline_texts_no_python_value_prints_as(text):
    read, _ = read_or_refuse("baseline", text, ".json")
    if read is not None:
        check_baseline(read)


def test_a_control_period_the_simulation_cannot_step_is_refused():
    """``dt = 0.0015`` is no whole number of 2 ms MuJoCo steps: refused when read (it was
    accepted, then every reach 'could not run', exit 1)."""
    suite, error = read_or_refuse("task", toml_document(_mutate(PLANAR, "params", "dt", 0.0015)))
    assert suite is None and error.field == "params.dt"


def test_a_key_holding_a_newline_is_still_one_line():
    """An unknown key is echoed escaped (it held a raw newline, making the message two lines)."""
    for kind, data in (("task", {**PLANAR, "bad\nkey": 1}),
                       ("obstacles", {"obstacles": [], "bad\nkey": 1})):
        result, error = read_or_refuse(kind, toml_document(data))
        assert result is None and error is not None


# ---------------------------------------------------------------------------------------------
# Files that are not regular files: each reader runs in a subprocess (memory capped at 3 GB,
# 10 s at most) since today's readers read /dev/zero until memory runs out and block on a FIFO.

_SPECIAL_READERS = {
    "task": "from rrc.suite.task_file import load_suite as read",
    "obstacles": "from rrc.scenes.obstacles import load_obstacle_file as read",
    "baseline": "from rrc.suite.baseline import read_baseline as read",
}
_CHILD = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
{imports}
from pathlib import Path
from rrc.common.errors import RrcError
try:
    read(Path(sys.argv[1]))
except RrcError as error:
    print("REFUSED", str(error).replace(chr(10), "\\\\n"))
else:
    print("ACCEPTED")
"""


@pytest.mark.parametrize("kind", sorted(_SPECIAL_READERS))
@pytest.mark.parametrize("special", ["/dev/zero", "fifo", "folder"])
def test_a_file_that_is_not_a_regular_file_is_refused_at_once(kind, special, tmp_path):
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    path = Path(special)
    if special == "fifo":
        path = tmp_path / "fifo.toml"
        os.mkfifo(path)
    elif special == "folder":
        path = tmp_path / "folder.toml"
        path.mkdir()
    code = _CHILD.format(imports=_SPECIAL_READERS[kind])
    try:
        child = subprocess.run([sys.executable, "-c", code, str(path)], cwd=root, timeout=10,
                               check=False, capture_output=True, text=True)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the {kind} reader blocked on {special} for 10 s")
    lines = child.stdout.strip().splitlines()
    assert child.returncode == 0 and len(lines) == 1 and lines[0].startswith("REFUSED"), (
        child.returncode, child.stdout[-300:], child.stderr[-300:])
    assert str(path) in lines[0]
