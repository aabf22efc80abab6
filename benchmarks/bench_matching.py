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

``--consistency-ab`` (with ``--manifest`` and ``--cache``) times instead, in one process and
alternated so that the machine's load cancels in the ratios, main's consistency step and triple
tables (``tests/consistency_reference.py``, commit b131dd6) against the current ones on the
default matcher's own inputs of every pair, checks that both give the same pairs to the bit, and
times the whole default matcher both ways (issue 13, fifth part).

``--iqp-ab`` (with ``--manifest`` and ``--cache``) times, the same way, main's IQP side (the
compiled presolve of ``tests/qap_compiled_reference.py``, commit a6655f5, and the numpy pair
weights) against the current one: every IQP of the default matcher solved both ways (assignment,
objective, nodes and root bound equal to the bit), then the whole default matcher both ways with
the triple-table cache emptied before every match (so that only the code differs), and the
current one again in passes over the manifest's pairs with the cache as such a pass leaves it
(issue 13, sixth part).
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


def _reference():
    """main's consistency step (``tests/consistency_reference.py``)."""
    return _reference_module("consistency_reference")


def _reference_module(name: str):
    """A reference module of ``tests/`` (main's code kept for the A/B runs)."""
    import importlib
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    return importlib.import_module(name)


def consistency_ab(manifest: str, cache: str, repeat: int) -> None:
    """Main's consistency step and tables against the current ones, alternated (module docstring)."""
    from threadpoolctl import threadpool_limits

    import hiercorr.matching as matching
    from hiercorr.bench.manifest import load_manifest
    from hiercorr.consistency import refine_pairs, triple_tables
    from hiercorr.plugins.matchers import _frames

    ref = _reference()
    pipe = Pipeline({}, cache_dir=cache)
    matcher, solver = pipe.plugin("matching"), pipe.plugin("solver")
    pairs = [(p, pipe.prepare(p.source.mesh), pipe.prepare(p.target.mesh)) for p in load_manifest(manifest).pairs]
    captured: list[tuple[tuple, dict]] = []

    def capture(*a, **k):  # the matcher's inputs to the step, pair by pair
        captured.append((a, k))
        return refine_pairs(*a, **k)

    def main_matcher(a, b):  # the default matcher with main's step, tables and thread limit
        with threadpool_limits(1):
            w = matcher.weights()
            return matching.match_trees(a.tree, b.tree, a.geodesics, b.geodesics, a.point_descriptors.values,
                                        b.point_descriptors.values, a.region_descriptors.values,
                                        b.region_descriptors.values, solver.solve, w,
                                        frames_s=_frames(a), frames_t=_frames(b))

    matching.refine_pairs = capture
    for _, a, b in pairs:
        matcher.match(a, b, solver)  # also loads numba's caches before any timing
    rows, same = [], 0
    with threadpool_limits(1):
        for (entry, a, b), (args, kw) in zip(pairs, captured):
            frames = (_frames(a), _frames(b))
            t_old, t_new, tab_old, tab_new = [], [], [], []
            for _ in range(repeat):
                t0 = time.perf_counter()
                old = ref.refine_pairs(*args, **kw)
                t1 = time.perf_counter()
                new = refine_pairs(*args, **kw)
                t2 = time.perf_counter()
                ref.triple_tables(*frames)
                t3 = time.perf_counter()
                triple_tables(*frames)
                t4 = time.perf_counter()
                t_old.append(t1 - t0)
                t_new.append(t2 - t1)
                tab_old.append(t3 - t2)
                tab_new.append(t4 - t3)
            same += all(np.array_equal(x, y) and x.dtype == y.dtype for x, y in zip(old, new))
            rows.append([f"{entry.source.name}:{entry.target.name}", np.median(t_old) * 1e3, np.median(t_new) * 1e3,
                         np.median(t_old) / np.median(t_new), np.median(tab_old) * 1e3, np.median(tab_new) * 1e3])
    m_old, m_new = [], []
    for _ in range(repeat):
        for k, (_, a, b) in enumerate(pairs):
            if len(m_old) <= k:
                m_old.append([])
                m_new.append([])
            matching.refine_pairs, matching.triple_tables = ref.refine_pairs, ref.triple_tables
            t0 = time.perf_counter()
            r_old = main_matcher(a, b)
            t1 = time.perf_counter()
            matching.refine_pairs, matching.triple_tables = refine_pairs, triple_tables
            r_new = matcher.match(a, b, solver)
            t2 = time.perf_counter()
            m_old[k].append(t1 - t0)
            m_new[k].append(t2 - t1)
            assert np.array_equal(r_old.pairs.source, r_new.pairs.source)
            assert np.array_equal(r_old.pairs.target, r_new.pairs.target)
    for row, mo, mn in zip(rows, m_old, m_new):
        row += [np.median(mo) * 1e3, np.median(mn) * 1e3, np.median(mo) / np.median(mn)]
    rows.append(["median"] + [float(np.median([r[i] for r in rows])) for i in range(1, 9)])
    print(table(["pair", "step main ms", "step now ms", "step main / now", "two tables main ms", "two tables now ms",
                 "matcher main ms", "matcher now ms", "matcher main / now"], rows))
    print(f"identical step outputs on {same} of {len(pairs)} pairs; identical matcher pairs on all (asserted)")


def iqp_ab(manifest: str, cache: str, repeat: int) -> None:
    """Main's IQP side against the current one, alternated (module docstring)."""
    import hiercorr.consistency as consistency
    import hiercorr.iqp as iqp
    import hiercorr.qap as qap
    from hiercorr.bench.manifest import load_manifest

    ref = _reference_module("qap_compiled_reference")
    new_kernels, new_from, new_cache = qap.qap_compiled, iqp._COMPILED_FROM, consistency.TABLE_CACHE_SIZE
    assert ref.available() and new_kernels.available(), "--iqp-ab needs numba"

    def use(main: bool, table_cache: bool = False) -> None:
        qap.qap_compiled = ref if main else new_kernels
        iqp._COMPILED_FROM = 1 << 62 if main else new_from
        consistency.TABLE_CACHE_SIZE = new_cache if table_cache else 0
        consistency._tables.clear()

    pipe = Pipeline({}, cache_dir=cache)
    matcher, solver = pipe.plugin("matching"), pipe.plugin("solver")
    pairs = [(p, pipe.prepare(p.source.mesh), pipe.prepare(p.target.mesh)) for p in load_manifest(manifest).pairs]
    problems: list[list] = []

    class Capture:  # the default solver, keeping each pair's IQPs
        def solve(self, problem):
            problems[-1].append(problem)
            return solver.solve(problem)

    for _, a, b in pairs:
        problems.append([])
        use(True)
        matcher.match(a, b, Capture())  # also loads numba's caches before any timing
        use(False)
        matcher.match(a, b, solver)
    rows, n_iqp = [], 0
    for (entry, a, b), probs in zip(pairs, problems):
        s_old, s_new, m_old, m_new = [], [], [], []
        for _ in range(repeat):
            use(True)
            t0 = time.perf_counter()
            old = [solver.solve(p) for p in probs]
            t1 = time.perf_counter()
            r_old = matcher.match(a, b, solver)
            t2 = time.perf_counter()
            use(False)
            t3 = time.perf_counter()
            new = [solver.solve(p) for p in probs]
            t4 = time.perf_counter()
            r_new = matcher.match(a, b, solver)
            t5 = time.perf_counter()
            s_old.append(t1 - t0)
            m_old.append(t2 - t1)
            s_new.append(t4 - t3)
            m_new.append(t5 - t4)
            for x, y in zip(old, new):
                assert np.array_equal(x.assignment, y.assignment) and x.objective == y.objective, (x, y)
                assert x.status == y.status and x.message.split(" (")[0] == y.message.split(" (")[0]
            assert np.array_equal(r_old.pairs.source, r_new.pairs.source)
            assert np.array_equal(r_old.pairs.target, r_new.pairs.target)
            assert np.array_equal(r_old.pairs.cost, r_new.pairs.cost)
        n_iqp += len(probs)
        rows.append([f"{entry.source.name}:{entry.target.name}", len(probs), np.median(s_old) * 1e3,
                     np.median(s_new) * 1e3, np.median(s_old) / np.median(s_new), np.median(m_old) * 1e3,
                     np.median(m_new) * 1e3, np.median(m_old) / np.median(m_new)])
    warm: list[list[float]] = [[] for _ in pairs]
    for _ in range(repeat):  # the table cache as a pass over the pairs leaves it (emptied first)
        use(False, table_cache=True)
        for k, (_, a, b) in enumerate(pairs):
            t0 = time.perf_counter()
            matcher.match(a, b, solver)
            warm[k].append(time.perf_counter() - t0)
    for row, t in zip(rows, warm):
        row.append(float(np.median(t)) * 1e3)
    body = list(rows)
    rows.append(["median", float(np.median([r[1] for r in body]))]
                + [float(np.median([r[i] for r in body])) for i in range(2, 9)])
    total = [float(np.sum([r[i] for r in body])) for i in range(1, 9)]
    total[3], total[6] = total[1] / total[2], total[4] / total[5]  # ratios of the sums
    rows.append(["sum"] + total)
    print(table(["pair", "IQPs", "IQPs main ms", "IQPs now ms", "main / now", "matcher main ms",
                 "matcher now ms", "matcher main / now", "matcher now, table cache ms"], rows))
    print(f"{n_iqp} IQPs: identical assignments, objectives, paths; identical matcher pairs (asserted)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--pairs", nargs="+", default=["cat1:cat0", "centaur1:centaur0", "dog1:dog0", "horse5:horse0"])
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--cache", default=None,
                    help="prepared-shape cache to reuse (e.g. a `hiercorr bench --out` folder's cache)")
    ap.add_argument("--manifest", default=None, help="take every pair of this manifest instead of --pairs")
    ap.add_argument("--consistency-ab", action="store_true",
                    help="main's consistency step against the current one (needs --manifest and --cache)")
    ap.add_argument("--iqp-ab", action="store_true",
                    help="main's IQP side against the current one (needs --manifest and --cache)")
    ap.add_argument("--repeat", type=int, default=5, help="alternations per pair of --consistency-ab / --iqp-ab")
    args = ap.parse_args()
    if args.iqp_ab:
        if not (args.manifest and args.cache):
            ap.error("--iqp-ab needs --manifest and --cache")
        iqp_ab(args.manifest, args.cache, args.repeat)
        return
    if args.consistency_ab:
        if not (args.manifest and args.cache):
            ap.error("--consistency-ab needs --manifest and --cache")
        consistency_ab(args.manifest, args.cache, args.repeat)
        return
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
