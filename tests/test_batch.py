"""Batch matching: local processes and a Dask cluster give the same results; a killed worker
loses no pair; a rerun resumes."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hiercorr import Mesh
from hiercorr.bench.batch import RESULTS, PairTask, pairs_from_file, pairs_of_folder, read_done, run_pairs, task_key
from hiercorr.registry import make_registry

# a generous time limit: every IQP is solved to proven optimality, so runs are reproducible
FAST = {"preprocess": {"target_vertices": 2500}, "spectrum": {"n_eigenpairs": 40},
        "keypoints": {"n_points": 60}, "solver": {"use": "pulp", "time_limit": 60.0}}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    from hiercorr.bench.demo import demo_pair
    from hiercorr.meshfiles import write_mesh

    d = tmp_path_factory.mktemp("shapes")
    pair = demo_pair()
    write_mesh(pair.target, d / "a.off")
    write_mesh(pair.source, d / "b.off")
    rng = np.random.default_rng(3)
    noisy = pair.source.vertices + rng.normal(scale=0.002 * np.sqrt(pair.source.area), size=pair.source.vertices.shape)
    write_mesh(Mesh(noisy, pair.source.faces), d / "c.off")
    (d / "notes.txt").write_text("not a mesh")
    return d


def tasks_of(folder: Path) -> list[PairTask]:
    return [PairTask(task_key("m", s, t), "m", s, t) for s, t in pairs_of_folder(folder)]


def correspondences(rows):
    return {r["key"]: r["correspondences"] for r in rows}


@pytest.fixture(scope="module")
def local_rows(folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    ex = make_registry().create("executor", "local", {"workers": 1})
    return run_pairs(tasks_of(folder), {"m": FAST}, out, ex, keep_correspondences=True), out


def test_all_pairs_of_a_folder(folder):
    pairs = pairs_of_folder(folder)
    assert len(pairs) == 6 and all(s != t for s, t in pairs)
    assert all(not p.endswith(".txt") for pair in pairs for p in pair)
    assert len(pairs_of_folder(folder, template=str(folder / "a.off"))) == 2


def test_pair_list_file(folder, tmp_path):
    lst = tmp_path / "pairs.txt"
    lst.write_text(f"# my pairs\n{folder / 'b.off'} {folder / 'a.off'}\n\n{folder / 'c.off'} {folder / 'a.off'}\n")
    assert len(pairs_from_file(lst)) == 2
    lst.write_text("only-one-path\n")
    from hiercorr.errors import ConfigError

    with pytest.raises(ConfigError, match="expected 'SOURCE TARGET'"):
        pairs_from_file(lst)


@pytest.mark.slow
def test_local_run_prepares_each_shape_once_and_records_every_pair(local_rows):
    rows, out = local_rows
    assert len(rows) == 6 and all(r["status"] == "ok" for r in rows), [r.get("message") for r in rows]
    assert len(list((out / "cache").glob("*.npz"))) == 3  # three shapes, each prepared once
    assert all(len(r["correspondences"][0]) == r["M"] > 0 for r in rows)


@pytest.mark.slow
def test_rerun_resumes_only_the_missing_pairs(local_rows, folder):
    rows, out = local_rows
    lines = (out / RESULTS).read_text().splitlines()
    (out / RESULTS).write_text("\n".join(lines[:4]) + "\n" + lines[4][:20])  # interrupted mid-write
    assert len(read_done(out)) == 4
    ex = make_registry().create("executor", "local", {"workers": 1})
    again = run_pairs(tasks_of(folder), {"m": FAST}, out, ex, keep_correspondences=True)
    assert correspondences(again) == correspondences(rows)
    assert len(read_done(out)) == 6


@pytest.mark.slow
def test_a_bad_pair_is_recorded_and_the_batch_goes_on(folder, tmp_path):
    bad = tmp_path / "broken.off"
    bad.write_text("OFF\n3 1 0\n0 0 0\n")
    tasks = tasks_of(folder)[:1] + [PairTask(task_key("m", str(bad), str(folder / "a.off")), "m", str(bad),
                                             str(folder / "a.off"))]
    ex = make_registry().create("executor", "local", {"workers": 1})
    rows = run_pairs(tasks, {"m": FAST}, tmp_path / "out", ex)
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert "MeshIOError" in rows[1]["message"]


@pytest.mark.slow
def test_dask_cluster_matches_local_and_survives_a_killed_worker(folder, local_rows, tmp_path):
    distributed = pytest.importorskip("distributed")
    rows, _ = local_rows
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    client = distributed.Client(cluster)
    try:
        pids = list(client.run(os.getpid).values())
        out = tmp_path / "dask"
        killed = threading.Event()

        def kill_one_when_matching_starts():
            deadline = time.time() + 240
            while time.time() < deadline:
                if (out / RESULTS).exists() and (out / RESULTS).read_text().count("\n") >= 1:
                    os.kill(pids[0], signal.SIGKILL)
                    killed.set()
                    return
                time.sleep(0.05)

        watcher = threading.Thread(target=kill_one_when_matching_starts, daemon=True)
        watcher.start()
        ex = make_registry().create("executor", "dask", {"scheduler": cluster.scheduler_address})
        got = run_pairs(tasks_of(folder), {"m": FAST}, out, ex, keep_correspondences=True)
        watcher.join(timeout=5)
        assert killed.is_set(), "the worker was not killed during the run"
        assert len(got) == 6 and all(r["status"] == "ok" for r in got)
        assert correspondences(got) == correspondences(rows)  # identical to the local run
        # and a rerun on the cluster has nothing left to do
        again = run_pairs(tasks_of(folder), {"m": FAST}, out, ex, keep_correspondences=True)
        assert correspondences(again) == correspondences(rows)
        assert sum(1 for _ in (out / RESULTS).read_text().splitlines()) == 6
    finally:
        client.close()
        cluster.close()


def test_dask_executor_parameters_are_validated():
    from hiercorr.errors import ConfigError

    with pytest.raises(ConfigError, match="n_workers"):
        make_registry().create("executor", "dask", {"n_workers": 0})
