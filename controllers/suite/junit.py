"""JUnit XML for a suite run: one testsuite a file, one testcase a reach.

CI servers (GitLab, Jenkins, GitHub test reporters) show each testcase; a
failing one carries the first problem as its message (naming the bound, the
joint and the step) and every violation and regression in its text. A reach
that could not run at all is an ``<error>``.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rrc.suite.report import ReachResult


#: Characters XML 1.0 does not allow (control characters, lone surrogates, U+FFFE/F).
_NOT_XML = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def xml_safe(text: str) -> str:
    r"""``text`` with every character XML 1.0 forbids escaped (``\x1b``, ``\ud800``)."""
    return _NOT_XML.sub(lambda m: m.group(0).encode("unicode_escape").decode("ascii"), text)


def junit_tree(results: Sequence[ReachResult]) -> ET.ElementTree:
    """The JUnit document of ``results``, files and reaches in run order.

    Every name and message goes through ``xml_safe``: a file name holding a control
    character still gives well-formed XML.
    """
    root = ET.Element("testsuites", name="rrc suite")
    suites: dict[str, ET.Element] = {}
    counts: dict[str, list[int]] = {}
    total_time = 0.0
    for result in results:
        name = result.suite.name
        if name not in suites:
            suites[name] = ET.SubElement(root, "testsuite", name=xml_safe(name),
                                         file=xml_safe(result.suite.path))
            counts[name] = [0, 0, 0, 0]  # tests, failures, errors; time in ms
        outcome = result.outcome
        case = ET.SubElement(suites[name], "testcase", name=xml_safe(result.spec.name),
                             classname=xml_safe(f"rrc.suite.{name}"),
                             file=xml_safe(result.suite.path), time=f"{outcome.wall_time_s:.3f}")
        lines = [xml_safe(v.message) for v in outcome.violations]
        lines += [xml_safe(f"regression {r.message}") for r in result.regressions]
        errors = [v for v in outcome.violations if v.bound == "error"]
        counts[name][0] += 1
        if errors:
            element = ET.SubElement(case, "error", message=xml_safe(errors[0].message),
                                    type="error")
            element.text = "\n".join(lines)
            counts[name][2] += 1
        elif lines:
            first = outcome.violations[0] if outcome.violations else None
            kind = first.bound if first else "regression"
            element = ET.SubElement(case, "failure", message=lines[0], type=kind)
            element.text = "\n".join(lines)
            counts[name][1] += 1
        metrics = outcome.metrics
        if metrics:
            ET.SubElement(case, "system-out").text = (
                f"{result.spec.expect}: {metrics['end_reason']}, final error "
                f"{_number(metrics['final_position_error_m'], 1e3)} mm, peak |qdot|/cap "
                f"{_number(metrics['peak_commanded_speed_ratio'])} commanded, "
                f"{_number(metrics['peak_measured_speed_ratio'])} measured, min sigma "
                f"{_number(metrics['min_sigma'])}")
        counts[name][3] += round(outcome.wall_time_s * 1000)
        total_time += outcome.wall_time_s
    for name, element in suites.items():
        tests, failures, errors, millis = counts[name]
        element.set("tests", str(tests))
        element.set("failures", str(failures))
        element.set("errors", str(errors))
        element.set("time", f"{millis / 1000:.3f}")
    root.set("tests", str(sum(c[0] for c in counts.values())))
    root.set("failures", str(sum(c[1] for c in counts.values())))
    root.set("errors", str(sum(c[2] for c in counts.values())))
    root.set("time", f"{total_time:.3f}")
    ET.indent(root)
    return ET.ElementTree(root)


def _number(value: float | None, scale: float = 1.0) -> str:
    return "nan" if value is None else f"{value * scale:.4g}"


def junit_text(results: Sequence[ReachResult]) -> str:
    """The JUnit XML of ``results`` as text (UTF-8, with its declaration)."""
    xml = ET.tostring(junit_tree(results).getroot(), encoding="utf-8", xml_declaration=True)
    return xml.decode("utf-8")


def write_junit(path: Path, results: Sequence[ReachResult]) -> None:
    """Write the JUnit XML of ``results`` to ``path`` atomically."""
    from rrc.common.files import write_text_atomic

    write_text_atomic(path, junit_text(results), "--junit")
