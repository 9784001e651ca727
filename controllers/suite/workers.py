"""Worker processes for a suite: they die with their parent, and Ctrl-C stops them at once.

A plain ``ProcessPoolExecutor`` leaves its workers running when the parent is killed
(adopted by init, holding the terminal's output open) and lets them start queued calls
after Ctrl-C. Here:

- each worker asks the kernel for SIGTERM when its parent dies (Linux
  ``PR_SET_PDEATHSIG``) and leaves at once if the parent is already gone; on that signal
  a running reach ends as ``interrupted`` (its recording is closed) and the worker exits;
- workers ignore SIGINT (a terminal sends Ctrl-C to the whole process group): the parent
  decides. On Ctrl-C it sets the pool's stop flag, which every call checks before it
  starts (a queued reach never starts), and sends each worker SIGUSR1, which a running
  reach takes as Ctrl-C: it ends ``interrupted`` within a control step. Then the parent
  waits for the workers to exit.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from typing import Any

#: Linux prctl option: the signal a process gets when its parent dies.
PR_SET_PDEATHSIG = 1

class _Worker:
    """State of this process when it is a worker (set by ``_start_worker``)."""

    stop: Any = None  # the pool's stop flag (a multiprocessing Event)
    in_call = False  # a call is running
    parent_gone = False  # the parent died during the call


class ParentGone(KeyboardInterrupt):
    """The suite's parent died: a running reach ends like Ctrl-C, then the worker exits."""


class StopRequested(KeyboardInterrupt):
    """The parent asked this worker to stop the running reach (Ctrl-C in the parent)."""


def _start_worker(stop: Any, pids: Any, parent: int) -> None:
    """Initializer of every worker process."""
    _Worker.stop = stop
    _die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGUSR1, _on_stop_request)
    pids.put(os.getpid())


def _die_with_parent(parent: int) -> None:
    signal.signal(signal.SIGTERM, _on_parent_gone)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: best effort
            pass
    if os.getppid() != parent:  # it died before the request took effect
        os._exit(1)


def _on_parent_gone(signum: int, frame: Any) -> None:
    if not _Worker.in_call:
        os._exit(1)
    _Worker.parent_gone = True
    raise ParentGone


def _on_stop_request(signum: int, frame: Any) -> None:
    if _Worker.in_call:  # idle workers are stopped by the flag and the pool's shutdown
        raise StopRequested


def _call(function: Callable[[Any], Any], item: Any) -> Any:
    """``function(item)`` in a worker, unless the pool was stopped first (then None)."""
    if _Worker.stop is not None and _Worker.stop.is_set():
        return None
    _Worker.in_call = True
    try:
        return function(item)
    finally:
        _Worker.in_call = False
        if _Worker.parent_gone:
            os._exit(1)


class StoppablePool:
    """Worker processes that run ``function`` on items and can be stopped at once.

    Args:
        workers: How many processes.
    """

    def __init__(self, workers: int):
        context = multiprocessing.get_context("fork" if sys.platform.startswith("linux")
                                              else None)
        self._stop = context.Event()
        self._pids = context.SimpleQueue()
        self._futures: dict[Future, int] = {}
        self._executor = ProcessPoolExecutor(workers, mp_context=context,
                                             initializer=_start_worker,
                                             initargs=(self._stop, self._pids, os.getpid()))

    def run(self, function: Callable[[Any], Any], items: Iterable[Any]
            ) -> Iterator[tuple[int, Any]]:
        """``(index, function(item))`` as each finishes, in any order.

        ``function`` must be a module-level function (it is sent to the workers).
        """
        self._futures = {self._executor.submit(_call, function, item): i
                         for i, item in enumerate(items)}
        for future in as_completed(self._futures):
            yield self._futures[future], future.result()

    def stop(self) -> None:
        """No queued call starts; running ones are interrupted; the workers exit."""
        self._stop.set()
        for future in self._futures:
            future.cancel()
        while not self._pids.empty():
            pid = self._pids.get()
            try:
                os.kill(pid, signal.SIGUSR1)
            except ProcessLookupError:
                pass
        self._executor.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        """Wait for the workers to exit (after every call finished)."""
        self._executor.shutdown(wait=True)


def run_each(function: Callable[[Any], Any], work: list[Any], jobs: int,
             finished: Callable[[int, Any], None]) -> None:
    """``finished(i, function(work[i]))`` for every item: here, or in ``jobs`` workers.

    With ``jobs <= 1`` (or a single item) the items run in this process, in order;
    otherwise in a ``StoppablePool``, results as they come. Whatever ``finished`` or
    the pool raises (``KeyboardInterrupt`` included) stops the pool first: no queued
    item starts and the running ones end, then it propagates.
    """
    if jobs <= 1 or len(work) <= 1:
        for i, item in enumerate(work):
            finished(i, function(item))
        return
    pool = StoppablePool(min(jobs, len(work)))
    try:
        for i, result in pool.run(function, work):
            finished(i, result)
    except BaseException:
        pool.stop()  # no queued item starts; the running ones end now
        raise
    pool.close()
