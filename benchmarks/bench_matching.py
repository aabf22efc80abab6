"""Hierarchical vs flat matching and every IQP solver, side by side in one run.

For TOSCA pose pairs (simplified to 10k vertices, 100 Harris keypoints, as in the paper) each
method matches the same prepared shapes; the table gives the mean normalised geodesic error
(Eq. 14), M and the matching time (preparation excluded), also as a ratio to the in-process
baseline and to the game-theoretic comparator (``flat + game``; ``hierarchical + game`` when
the flat one is not run) in the same run. Run:
``.venv/bin/python benchmarks/bench_matching.py [--pairs cat1:cat0 ...]``.
Issue 13's goals: the default >= 5x faster than the game comparator, <= 0.03 s a pair.

It also counts, for the default solver, which path closed each IQP (``trivial``: no quadratic
term or enumerated; ``presolve``: the branch and bound of :mod:`hiercorr.qap`; ``ilp``: the
PuLP model; status ``feasible``: stopped by the node budget or the time limit), the sizes it
closed and the presolve's nodes, from the solver's DEBUG log records. ``hierarchical + pulp (gl
bound)`` is the default with the presolve bound of before issue 13's fourth part.
"""

from __future__ import annotations

import argparse
import logging
import re
import tempfile
import time
from collections import defaultdict

import numpy as np
from _common import DATA, baseline_seconds, table

from hiercorr.evaluation import evaluate
from hiercorr.mapfiles import read_vertex_map
from hiercorr.meshfiles import read_mesh
from hiercorr.pipeline import Pipeline

METHODS = {
    "hierarchical + pulp (default)": {},
    "hierarchical + pulp (gl bound)": {"solver": {"presolve_bound": "gl"}},
    "hierarchical + game": {"solver": {"use": "game"}},
    "hierarchical + lap": {"solver": {"use": "lap"}},
    "flat + pulp": {"matching": {"use": "flat"}},
    "flat + game": {"matching": {"use": "flat"}, "solver": {"use": "game"}},
    "flat + lap": {"matching": {"use": "flat"}, "solver": {"use": "lap"}},
}


class PathCounter(logging.Handler):
    """Collects the pulp solver's "IQP n x m closed by PATH (STATUS)" records."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.sizes: dict[str, list[tuple[int, int]]] = defaultdict(list)
        self.nodes: dict[str, list[int]] = defaultdict(list)

    def emit(self, record: logging.LogRecord) -> None:
        if record.msg.startswith("IQP %dx%d closed by"):
            n, m, path, status, message = record.args[:5]  # type: ignore[index, misc]
            key = path if status == "optimal" else "stopped"
            self.sizes[key].append((int(n), int(m)))
            found = re.search(r"(?:in|after) (\d+) nodes", str(message))
            if found:
                self.nodes[key].append(int(found.group(1)))

    def table(self) -> str:
        rows = []
        for path in ("trivial", "presolve", "ilp", "stopped"):
            got = self.sizes.get(path, [])
            nodes = self.nodes.get(path, [])
            largest = max(got, key=lambda s: s[0] * s[1]) if got else None
            rows.append([path, len(got), f"{largest[0]}x{largest[1]}" if largest else "-",
                         float(np.median([n * m for n, m in got])) if got else 0.0,
                         float(np.median(nodes)) if nodes else 0.0, max(nodes) if nodes else 0])
        return table(["path", "IQPs closed", "largest (n x m)", "median n*m", "median nodes", "most nodes"], rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pairs", nargs="+", default=["cat1:cat0", "centaur1:centaur0", "dog1:dog0", "horse5:horse0"])
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--cache", default=None,
                    help="prepared-shape cache to reuse (e.g. a `hiercorr bench --out` folder's cache)")
    ap.add_argument("--manifest", default=None, help="take every pair of this manifest instead of --pairs")
    args = ap.parse_args()
    base = baseline_seconds()
    print(f"baseline: {base * 1e3:.2f} ms")
    cache = args.cache or tempfile.mkdtemp(prefix="hiercorr-bench-")
    counter = PathCounter()
    solver_log = logging.getLogger("hiercorr.plugins.solver_pulp")
    solver_log.setLevel(logging.DEBUG)
    solver_log.addHandler(counter)
    stats: dict[str, list[tuple[float, int, float]]] = {m: [] for m in args.methods}
    specs = []
    for spec in args.pairs:
        src, tgt = spec.split(":")
        cls = "".join(ch for ch in tgt if not ch.isdigit())
        specs.append((spec, DATA / "meshes" / "tosca" / f"{src}.off", DATA / "meshes" / "tosca" / f"{tgt}.off",
                      DATA / "maps" / "tosca" / f"{cls}.sym.txt"))
    if args.manifest:
        from hiercorr.bench.manifest import load_manifest

        man = load_manifest(args.manifest)
        specs = [(f"{p.source.name}:{p.target.name}", p.source.mesh, p.target.mesh, p.target.symmetry, p)
                 for p in man.pairs]
    else:
        specs = [(*s, None) for s in specs]
    for spec, src_p, tgt_p, sym_p, entry in specs:
        target = read_mesh(tgt_p)
        sym = read_vertex_map(sym_p) if sym_p is not None else None
        truth = None
        if entry is not None:
            from hiercorr.bench.manifest import pair_ground_truth

            truth, _ = pair_ground_truth(entry, read_mesh(src_p).n_vertices, target.n_vertices)
        for method in args.methods:
            pipe = Pipeline(METHODS[method], cache_dir=cache)
            a, b = pipe.prepare(src_p), pipe.prepare(tgt_p)
            counter.setLevel(logging.DEBUG if method == "hierarchical + pulp (default)" else logging.CRITICAL + 1)
            t0 = time.perf_counter()
            result = pipe.match(a, b)
            secs = time.perf_counter() - t0
            c = result.correspondences
            gt = np.arange(a.original.n_vertices) if truth is None else truth
            rep = evaluate(target, c.source, c.target, gt, target_symmetry=sym)
            stats[method].append((rep.mean_error_normalized, len(result), secs))
            print(f"{spec:20s} {method:30s} err {rep.mean_error_normalized:.4f}  M {len(result):3d}  {secs:.3f} s")
    rows = []
    game = stats.get("flat + game") or stats.get("hierarchical + game")  # the comparator, if it ran
    for method, vals in stats.items():
        err, m, secs = (np.mean([v[i] for v in vals]) for i in range(3))
        med = float(np.median([v[2] for v in vals]))
        vs_game = float(np.median([v[2] / g[2] for v, g in zip(vals, game)])) if game else float("nan")
        rows.append([method, float(err), float(m), float(secs), med, float(med / base), vs_game])
    print()
    print(table(["method", "mean error / sqrt(area)", "M", "mean matching s", "median matching s",
                 "median / baseline", "median time / game (flat if run)"], rows))
    print()
    print("IQPs of the default solver, by the path that closed them:")
    print(counter.table())


if __name__ == "__main__":
    main()
