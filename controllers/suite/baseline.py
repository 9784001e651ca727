"""Regressions: a few metrics per reach compared with a committed baseline file.

Each metric may grow by ``max(absolute, relative * baseline)`` (``REGRESSION_TOLERANCES``)
before it counts as a regression; the baseline file holds those metrics per reach key
(``<file stem>/<reach name>``) and is rewritten by ``rrc suite --update-baseline``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from rrc.common.errors import DataFileError, InvalidInput
from rrc.common.toml_file import as_finite, is_number, kind, read_text, shown

BASELINE_SCHEMA = 1


@dataclass(frozen=True)
class Tolerance:
    """How much a lower-is-better metric may grow: ``max(absolute, relative * |baseline|)``."""

    absolute: float
    relative: float = 0.0
    unit: str = ""

    def allowed(self, baseline: float) -> float:
        """The largest value that is not a regression."""
        return baseline + max(self.absolute, self.relative * abs(baseline))

    def describe(self) -> str:
        """E.g. ``+10% or +0.05 s, whichever is larger``."""
        absolute = f"+{self.absolute:g}{' ' + self.unit if self.unit else ''}"
        if not self.relative:
            return absolute
        return f"+{self.relative:.0%} or {absolute}, whichever is larger"


#: Baseline metrics and how much each may grow before it is a regression.
REGRESSION_TOLERANCES: dict[str, Tolerance] = {
    "peak_commanded_speed_ratio": Tolerance(0.02),
    "peak_measured_speed_ratio": Tolerance(0.02),
    "peak_accel_ratio": Tolerance(0.02),
    "time_to_reach_s": Tolerance(0.05, 0.10, "s"),
    "final_position_error_m": Tolerance(2e-4, unit="m"),
    "final_orientation_error_rad": Tolerance(2e-3, unit="rad"),
    "guard_engaged_steps": Tolerance(10, 0.20, "steps"),
}


class Regression(NamedTuple):
    """One metric of one reach worse than its baseline by more than its tolerance."""

    metric: str
    baseline: float | None
    value: float | None
    allowed: float | None
    message: str

    def as_json(self) -> dict[str, Any]:
        """JSON-ready."""
        return self._asdict()


def baseline_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The baselined subset of a reach's metrics, in ``REGRESSION_TOLERANCES`` order."""
    return {name: metrics[name] for name in REGRESSION_TOLERANCES}


def compare(baseline: Mapping[str, Any], metrics: Mapping[str, Any]) -> list[Regression]:
    """The regressions of ``metrics`` against one reach's ``baseline`` entry.

    A metric null in the baseline (e.g. ``time_to_reach_s`` of an unreached
    target) is not compared; a metric that was a number and is now null (no
    longer reached) is a regression.
    """
    regressions = []
    for metric, tolerance in REGRESSION_TOLERANCES.items():
        old, new = baseline.get(metric), metrics.get(metric)
        if old is None:
            continue
        if new is None:
            regressions.append(Regression(metric, old, None, None,
                                          f"{metric}: baseline {old:.6g}, now none"))
            continue
        allowed = tolerance.allowed(float(old))
        if not new <= allowed:
            regressions.append(Regression(
                metric, old, new, allowed,
                f"{metric}: baseline {old:.6g}, now {new:.6g} (allowed up to {allowed:.6g}: "
                f"{tolerance.describe()})"))
    return regressions


def read_baseline(path: Path, *, missing_ok: bool = False) -> dict[str, dict[str, Any]]:
    """The per-reach entries of a baseline file.

    Args:
        path: The baseline JSON.
        missing_ok: An absent file is an empty baseline (it is being created, as by
            ``--update-baseline``); else it is refused, so that a mistyped path cannot
            pass a gate unchecked.

    Raises:
        InvalidInput: The file is absent (without ``missing_ok``) or not a baseline.
    """
    if not os.path.lexists(path):
        if missing_ok:
            return {}
        raise InvalidInput("--baseline", f"{path}: no such file (a gate compares with an "
                                         f"existing baseline; create one with "
                                         f"--update-baseline)")
    text = read_text(path, _BaselineFileError)
    try:
        data = json.loads(text, parse_constant=_no_constant)
    except RecursionError:
        raise _error(path, "syntax", "arrays or objects nest too deep to read") from None
    except ValueError as error:  # not JSON, NaN or Infinity, too many digits
        raise _error(path, "syntax", f"not readable JSON ({shown(str(error))})") from None
    if not isinstance(data, dict) or data.get("schema") != BASELINE_SCHEMA \
            or not isinstance(data.get("reaches"), dict):
        raise _error(path, "schema", f"not a schema-{BASELINE_SCHEMA} baseline (needs "
                                     "'schema' and 'reaches')")
    for key, entry in data["reaches"].items():
        _check_entry(path, key, entry)
    return data["reaches"]


class _BaselineFileError(DataFileError):
    """A baseline file that cannot be read: named with its option, as the other errors."""

    def __init__(self, path: str, section: str | None, field: str, message: str):
        super().__init__(f"--baseline {path}", section, field, message)


#: Keys of one baseline entry: the controller, then the metrics.
ENTRY_KEYS = ("controller", *REGRESSION_TOLERANCES)
#: Baselined metrics that count control steps (integers); every metric is >= 0.
STEP_COUNTS = ("guard_engaged_steps",)


def _error(path: Path, field: str, message: str) -> DataFileError:
    """An error naming the option, the file and the field: ``--baseline b.json: reaches...``."""
    return DataFileError(f"--baseline {path}", None, field, message)


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number a baseline may hold")


def _check_entry(path: Path, key: str, entry: object) -> None:
    """One entry: the controller's name and every baselined metric, a number >= 0 or null.

    Every metric is a ratio, a time, an error or a count of steps (`STEP_COUNTS`, integers):
    none is negative.
    """
    where = f"reaches[{shown(key)}]"
    if not isinstance(entry, dict):
        raise _error(path, where, f"must be an object of metrics (got {kind(entry)})")
    unknown = [name for name in entry if name not in ENTRY_KEYS]
    if unknown:
        raise _error(path, f"{where}.{shown(unknown[0])}",
                     f"unknown key; allowed: {', '.join(ENTRY_KEYS)}")
    if not isinstance(entry.get("controller"), str):
        raise _error(path, f"{where}.controller", "must be a controller name")
    for metric in REGRESSION_TOLERANCES:
        if metric not in entry:
            raise _error(path, f"{where}.{metric}", "is required (a number, or null)")
        value = entry[metric]
        if value is not None and not (is_number(value) and as_finite(value) is not None):
            raise _error(path, f"{where}.{metric}", f"must be a finite number or null "
                                                    f"(got {kind(value)} {shown(value)})")
        if value is None:
            continue
        if metric in STEP_COUNTS and not isinstance(value, int):
            raise _error(path, f"{where}.{metric}", f"must be an integer >= 0 (a count of "
                                                    f"control steps) or null (got {shown(value)})")
        if value < 0:
            raise _error(path, f"{where}.{metric}", f"must be >= 0 or null (got {shown(value)})")


def baseline_payload(entries: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """A baseline file's content: sorted keys, no wall-clock times."""
    return {
        "schema": BASELINE_SCHEMA,
        "written_by": "rrc suite --update-baseline",
        "tolerances": {name: tolerance.describe()
                       for name, tolerance in REGRESSION_TOLERANCES.items()},
        "reaches": {key: dict(entries[key]) for key in sorted(entries)},
    }
