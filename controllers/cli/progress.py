"""Progress of long commands on stderr: a bar on a terminal, a line per phase otherwise.

stdout keeps the command's result (tables, JSON) whatever the progress does, so
``rrc bench > figures.md`` still shows where the run is, and a CI log gets one
line per phase instead of carriage returns.
"""

from __future__ import annotations

import shutil
import sys
import time
from typing import Any, TextIO

#: On a non-terminal, item progress is written each time this many tenths of the phase finish.
LINE_TENTHS = 1


class Progress:
    """Reports phases (``phase``) and items within a phase (calling the object).

    Args:
        command: Prefix of every line (``"rrc bench"``).
        stream: Where to write (default ``sys.stderr``).
        lines: Write lines when the stream is not a terminal (``False``: stay silent there).
    """

    def __init__(self, command: str, stream: TextIO | None = None, lines: bool = True):
        self.command = command
        self.stream = stream or sys.stderr
        self.bar = _isatty(self.stream)
        self.lines = lines
        self.start = time.perf_counter()
        self.label = ""
        self.index = 0
        self.count = 0
        self.next_tenth = 0

    def phase(self, label: str, index: int, count: int) -> None:
        """Phase ``index`` of ``count`` (1-based) starts."""
        self.label, self.index, self.count = label, index, count
        self.next_tenth = LINE_TENTHS
        if self.bar:
            self._draw(f"[{index}/{count}] {label}")
        elif self.lines:
            self._line(f"[{index}/{count}] {label}")

    def __call__(self, done: int, total: int, key: str = "") -> None:
        """``done`` of the phase's ``total`` items have finished (the last one ``key``)."""
        if total <= 0:
            return
        elapsed = time.perf_counter() - self.start
        prefix = f"[{self.index}/{self.count}] {self.label}" if self.count else self.label
        if self.bar:
            width = 30
            filled = round(width * done / total)
            self._draw(f"{prefix} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} "
                       f"{elapsed:5.1f} s  {key}".strip())
        elif self.lines and self.count and 10 * done >= self.next_tenth * total:
            while 10 * done >= self.next_tenth * total:
                self.next_tenth += LINE_TENTHS
            self._line(f"{prefix}: {done}/{total}")

    def close(self) -> None:
        """Clear the bar (lines stay)."""
        if self.bar:
            columns = shutil.get_terminal_size().columns
            self.stream.write("\r" + " " * (columns - 1) + "\r")
            self.stream.flush()

    def _draw(self, text: str) -> None:
        columns = shutil.get_terminal_size().columns
        self.stream.write("\r" + f"{self.command}: {text}"[: columns - 1].ljust(columns - 1))
        self.stream.flush()

    def _line(self, text: str) -> None:
        elapsed = time.perf_counter() - self.start
        self.stream.write(f"{self.command}: {text} ({elapsed:.0f} s)\n")
        self.stream.flush()


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
