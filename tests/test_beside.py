"""A computation in a forked second process beside another: the same answers, errors raised
again, and a child that dies or cannot answer replaced by the computation here."""

from __future__ import annotations

import os
import signal
import sys

import numpy as np
import pytest

from hiercorr.beside import can_fork, run_beside, usable_cores
from hiercorr.errors import InvalidMeshError

FORKS = sys.platform.startswith("linux") and usable_cores() >= 2  # and no other thread: can_fork()


def test_both_results_come_back():
    parent = os.getpid()
    forks = can_fork()
    side, main, seconds, parallel = run_beside(lambda: (os.getpid(), np.arange(300_000)), lambda: os.getpid())
    assert main == parent and np.array_equal(side[1], np.arange(300_000))  # larger than a pipe's buffer
    assert parallel is forks and (side[0] != parent) is forks and seconds >= 0.0


def test_no_second_process_while_another_thread_runs():
    import threading

    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert not can_fork()
        side, _, _, parallel = run_beside(os.getpid, lambda: 0)
        assert side == os.getpid() and parallel is False
    finally:
        stop.set()
        other.join()


def test_one_process_runs_both_here():
    parent = os.getpid()
    side, main, _, parallel = run_beside(os.getpid, os.getpid, processes=1)
    assert side == main == parent and parallel is False


def test_an_error_of_the_side_computation_is_raised_here():
    def side():
        raise InvalidMeshError("geodesic distances are not finite")

    with pytest.raises(InvalidMeshError, match="not finite"):
        run_beside(side, lambda: 1)


def test_an_error_of_the_main_computation_waits_for_the_child():
    def main():
        raise ValueError("main failed")

    with pytest.raises(ValueError, match="main failed"):
        run_beside(lambda: np.zeros(1_000_000), main)


@pytest.mark.skipif(not FORKS, reason="no second process here")
def test_a_child_that_dies_or_cannot_answer_is_replaced(caplog):
    if not can_fork():
        pytest.skip("another thread is running: no second process")
    parent = os.getpid()

    def dies():
        if os.getpid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)
        return "computed here"

    side, main, _, parallel = run_beside(dies, lambda: 2)
    assert (side, main, parallel) == ("computed here", 2, False)
    assert any("without an answer" in r.getMessage() for r in caplog.records)

    def unpicklable():
        return (lambda: 0) if os.getpid() != parent else "computed here too"

    side, _, _, parallel = run_beside(unpicklable, lambda: 2)
    assert (side, parallel) == ("computed here too", False)


@pytest.mark.slow
def test_preparation_with_one_or_two_processes_is_the_same_to_the_bit():
    from hiercorr.bench.demo import demo_pair
    from hiercorr.pipeline import Pipeline

    mesh = demo_pair(resolution=2000).target
    one, two = (Pipeline({"parallel": {"processes": p}, "refine": "none"}).prepare(mesh) for p in (1, 2))
    assert one.config_digest == two.config_digest  # not part of the cache key
    for name in ("geodesics",):
        assert np.array_equal(getattr(one, name), getattr(two, name))
    assert np.array_equal(one.spectrum.eigenvectors, two.spectrum.eigenvectors)
    assert np.array_equal(one.keypoints.indices, two.keypoints.indices)
    assert np.array_equal(one.point_descriptors.values, two.point_descriptors.values)
    assert one.tree.summary() == two.tree.summary()
    assert {"spectrum", "geodesics", "spectrum_and_geodesics"} <= set(two.timings)


def test_the_processes_setting_is_checked():
    from hiercorr.config import resolve_config
    from hiercorr.errors import ConfigError
    from hiercorr.registry import make_registry

    reg = make_registry()
    assert resolve_config({}, reg)["parallel"] == {"processes": 2}
    with pytest.raises(ConfigError, match="processes"):
        resolve_config({"parallel": {"processes": 0}}, reg)
    with pytest.raises(ConfigError, match="unknown setting"):
        resolve_config({"parallel": {"threads": 2}}, reg)


@pytest.mark.skipif(not FORKS, reason="no second process here")
def test_the_second_process_in_a_fresh_interpreter():
    """The fork path end to end where no other test's thread can be alive (pytest's own process
    may hold one, and then :func:`run_beside` rightly runs one after the other)."""
    import subprocess
    import textwrap

    script = textwrap.dedent("""
        import os, signal
        import numpy as np
        from hiercorr.beside import can_fork, run_beside
        from hiercorr.errors import InvalidMeshError
        parent = os.getpid()
        assert can_fork()
        side, main, _, parallel = run_beside(lambda: (os.getpid(), np.arange(300_000)), os.getpid)
        assert parallel and side[0] != parent and main == parent and side[1].sum() == np.arange(300_000).sum()
        def dies():
            if os.getpid() != parent:
                os.kill(os.getpid(), signal.SIGKILL)
            return "here"
        assert run_beside(dies, lambda: 0)[::3] == ("here", False)
        def fails():
            raise InvalidMeshError("from the child")
        try:
            run_beside(fails, lambda: 0)
        except InvalidMeshError as exc:
            assert "from the child" in str(exc)
        else:
            raise AssertionError("no error")
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
