"""A block of work that Ctrl-C (and SIGTERM) waits for: a file is closed whole, or not begun.

Python raises ``KeyboardInterrupt`` between any two bytecodes, so Ctrl-C in the middle of
closing a recording or of renaming a set of outputs would leave a half-written file.
``deferred()`` holds SIGINT, SIGTERM and SIGUSR1 (the suite workers' stop request) back for
the duration of its block: their handlers only note the signal meanwhile, and when the block
ends each noted signal is raised again, so its usual handler acts then. (Blocking them with
``pthread_sigmask`` would not do: it blocks the calling thread only, and a signal sent to
the process goes to another thread, rerun's or numba's, whose handler then interrupts the
main thread anyway.)
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: The signals that stop work: Ctrl-C, ``kill``/``timeout``, a suite's stop request.
STOPPING = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold back the stopping signals until the block is done (main thread; else a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    noted: list[int] = []
    previous = {number: signal.signal(number, lambda number, frame: noted.append(number))
                for number in STOPPING}
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        for number in dict.fromkeys(noted):  # each once, in order
            signal.raise_signal(number)
