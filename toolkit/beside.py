"""Run one computation in a forked child process while another runs here.

Preparation spends most of its time in two independent solves: the Laplace-Beltrami eigenpairs
(ARPACK with one BLAS thread, so that the answer does not depend on the machine's load) and the
geodesic distances from the keypoints (potpourri3d's heat method, one source at a time, which
holds the GIL, so a thread beside the eigensolver would stall it). A second *process* runs them
side by side on two cores. The child is a ``fork`` of this process (no imports to repeat, the
mesh already in memory), computes its part, sends it back pickled through a pipe and exits; the
result is the same to the bit as one after the other.

Only on Linux (``fork`` is the cheap default there), with at least two usable cores,
``processes >= 2`` and no other Python thread running (a fork copies the locks other threads
hold, and the child could wait on one forever: a program that prepares shapes from several threads
gets them one after the other); otherwise, or when the child cannot be started or dies, the side
computation runs here after the main one (the same answer; the log says why). An exception raised by the
side computation in the child is raised again here, as it was.
"""

from __future__ import annotations

import logging
import os
import pickle
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["usable_cores", "can_fork", "run_beside"]

log = logging.getLogger(__name__)

S = TypeVar("S")
M = TypeVar("M")


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def can_fork(processes: int = 2) -> bool:
    """Whether :func:`run_beside` would use a second process here and now."""
    return (processes >= 2 and sys.platform.startswith("linux") and usable_cores() >= 2
            and threading.active_count() == 1)


def _read_all(fd: int) -> bytes:
    chunks: list[bytes] = []
    while True:
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            return b"".join(chunks)
        chunks.append(chunk)


def _child(side: Callable[[], Any], write_fd: int) -> None:
    """In the forked child: run ``side``, send ``(ok, value or exception, seconds)``, exit."""
    code = 0
    try:
        t0 = time.perf_counter()
        try:
            payload = (True, side(), time.perf_counter() - t0)
        except Exception as exc:  # sent back to be raised in the parent
            payload = (False, exc, time.perf_counter() - t0)
        try:
            data = pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # an unpicklable result or exception: the parent computes it itself
            data = pickle.dumps((None, repr(exc), 0.0))
        view = memoryview(data)
        while view:
            view = view[os.write(write_fd, view):]
    except BaseException:  # never return into the parent's code
        code = 1
    finally:
        os._exit(code)


def run_beside(side: Callable[[], S], main: Callable[[], M], *, processes: int = 2) -> tuple[S, M, float, bool]:
    """``side()`` in a forked child while ``main()`` runs in this process.

    Parameters
    ----------
    side : callable
        The computation for the child; its result (or the exception it raises) must pickle.
    main : callable
        The computation for this process.
    processes : int
        At most this many processes at once (1: no child).

    Returns
    -------
    side_result, main_result
    side_seconds : float
        How long ``side`` took (in the child, or here).
    parallel : bool
        Whether the child computed it.

    Raises
    ------
    Exception
        Whatever ``main`` raises, or ``side`` (from the child, as it was raised there).
    """
    if not can_fork(processes):
        return _one_after_the_other(side, main)
    try:
        read_fd, write_fd = os.pipe()
    except OSError as exc:
        log.info("no second process (%s): one computation after the other", exc)
        return _one_after_the_other(side, main)
    try:
        pid = os.fork()
    except OSError as exc:
        os.close(read_fd)
        os.close(write_fd)
        log.info("no second process (%s): one computation after the other", exc)
        return _one_after_the_other(side, main)
    if pid == 0:  # pragma: no cover - the child never returns (coverage cannot follow it)
        os.close(read_fd)
        _child(side, write_fd)
    os.close(write_fd)
    try:
        main_result = main()
        data = _read_all(read_fd)
    finally:
        os.close(read_fd)
        _, status = os.waitpid(pid, 0)
    try:
        ok, value, seconds = pickle.loads(data)
    except Exception:  # the child died before it could answer (killed, out of memory)
        log.warning("the second process ended without an answer (wait status %d): computing its part here", status)
        side_result, seconds = _timed(side)
        return side_result, main_result, seconds, False
    if ok is None:
        log.info("the second process could not send its answer (%s): computing its part here", value)
        side_result, seconds = _timed(side)
        return side_result, main_result, seconds, False
    if not ok:
        raise value
    return value, main_result, seconds, True


def _timed(fn: Callable[[], S]) -> tuple[S, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _one_after_the_other(side: Callable[[], S], main: Callable[[], M]) -> tuple[S, M, float, bool]:
    main_result = main()
    side_result, seconds = _timed(side)
    return side_result, main_result, seconds, False
