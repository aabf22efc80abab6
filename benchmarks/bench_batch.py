"""Batch throughput (pairs per minute) against worker count, split into preparation and
matching, for the local executor and a Dask local cluster (docs/batch.md).

A folder of shapes (the demo pair and perturbed copies of it) is matched all-pairs; every run
starts from an empty cache. Figures are also given as ratios to the in-process baseline.
Run: ``.venv/bin/python benchmarks/bench_batch.py [--shapes 4]``.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

from _common import baseline_seconds, table

from hiercorr.bench.batch import PairTask, pairs_of_folder, run_pairs, task_key
from hiercorr.bench.demo import demo_pair
from hiercorr.bench.perturb import perturb
from hiercorr.meshfiles import write_mesh
from hiercorr.registry import make_registry

CONFIG: dict = {}  # the default pipeline


def make_folder(n: int) -> Path:
    folder = Path(tempfile.mkdtemp(prefix="hiercorr-batch-"))
    pair = demo_pair()
    write_mesh(pair.target, folder / "s0.off")
    write_mesh(pair.source, folder / "s1.off")
    for k in range(2, n):
        write_mesh(perturb(pair.source, "noise", 1 + k % 3, seed=k).mesh, folder / f"s{k}.off")
    return folder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--shapes", type=int, default=4)
    args = ap.parse_args()
    folder = make_folder(args.shapes)
    pairs = pairs_of_folder(folder)
    tasks = [PairTask(task_key("m", s, t), "m", s, t) for s, t in pairs]
    base = baseline_seconds()
    reg = make_registry()
    rows = []
    for label, name, params in [("local, 1 worker", "local", {"workers": 1}),
                                ("local, 2 workers", "local", {"workers": 2}),
                                ("dask local cluster, 2 workers", "dask", {"n_workers": 2})]:
        out = Path(tempfile.mkdtemp(prefix="hiercorr-batch-out-"))
        msgs: list[str] = []
        run_pairs(tasks, {"m": CONFIG}, out, reg.create("executor", name, params), echo=msgs.append)
        m = next(re.search(r"prepared (\d+) shapes in ([\d.]+) s, matched (\d+) pairs in ([\d.]+) s", x) for x in msgs
                 if "prepared" in x and "matched" in x)
        n_shapes, prep, n_pairs, match = int(m[1]), float(m[2]), int(m[3]), float(m[4])
        total = prep + match
        rows.append([label, n_shapes, n_pairs, prep, match, 60 * n_pairs / total, total / base])
        print(rows[-1], flush=True)
    print()
    print(table(["executor", "shapes", "pairs", "preparation s", "matching s", "pairs / minute",
                 "total / baseline"], rows))


if __name__ == "__main__":
    main()
