"""IQP solver time against problem size, as a ratio to the lap solver run in the same process.

For n = m in SIZES, a dense problem and a pruned one (5 candidates per row, the cheapest by
linear cost) from :func:`hiercorr.conformance.random_iqp`, and a near-isometric leaf-like
problem (n rows among 3n columns, 4 candidates per row, like the matcher's leaves); each solver
is timed on each, and its objective is compared with the best objective any solver found
(``gap``). ``pulp`` is the default (presolve, then the ILP for what is left); ``pulp-gl`` the
same with the presolve's bound before issue 13's fourth part (row minima, numpy; ``x gl``: the
default's time over it, < 1 means faster); ``pulp-ilp-*``
skip the presolve search (``presolve_nodes=0``): the ILP alone, from the local-search warm
start (before issue 13 the default solver was that ILP from the linear-assignment start). Solvers that would be hopeless are skipped (exact
above its max_rows, rlt1 above RLT1_MAX, the ILP-only variants above ILP_MAX).

    python benchmarks/bench_solvers.py [--sizes 4 6 8] [--time-limit 10] [--solvers pulp exact]
"""

from __future__ import annotations

import argparse
import logging
import re
import time
import warnings

import numpy as np

from hiercorr.conformance import random_iqp
from hiercorr.iqp import IQPProblem
from hiercorr.plugins.solver_game import GameSolver
from hiercorr.plugins.solver_pulp import PulpSolver
from hiercorr.plugins.solver_simple import ExactSolver, LinearAssignmentSolver

log = logging.getLogger("bench_solvers")

SIZES = (4, 6, 8, 10, 12, 15, 20, 30)
RLT1_MAX = 12
ILP_MAX = 15
CANDIDATES = 5


def near_isometric(n: int, seed: int, candidates: int = 4) -> IQPProblem:
    """n rows that are n of 3n column points, jittered; descriptor costs noisy; pruned."""
    rng = np.random.default_rng(seed)
    m = 3 * n
    pts = rng.random((m, 3))
    truth = rng.permutation(m)[:n]
    rows = pts[truth] + 0.02 * rng.normal(size=(n, 3))
    linear = np.linalg.norm(pts[truth][:, None] + 0.3 * rng.normal(size=(n, 1, 3)) - pts[None], axis=-1)
    base = IQPProblem(linear=linear, dist_a=np.linalg.norm(rows[:, None] - rows[None], axis=-1),
                      dist_b=np.linalg.norm(pts[:, None] - pts[None], axis=-1), alpha=1.0 / max(n - 1, 1))
    return pruned(base, candidates)


def pruned(problem: IQPProblem, k: int) -> IQPProblem:
    """The same problem with only the k cheapest columns of each row allowed (plus the LAP pairs)."""
    order = np.argsort(problem.linear, axis=1)[:, :k]
    allowed = np.zeros(problem.shape, dtype=bool)
    np.put_along_axis(allowed, order, True, axis=1)
    lap = LinearAssignmentSolver().solve(problem).assignment  # keeps the problem feasible
    allowed[np.arange(problem.shape[0]), lap] = True
    return IQPProblem(linear=problem.linear, dist_a=problem.dist_a, dist_b=problem.dist_b,
                      alpha=problem.alpha, allowed=allowed)


def timed(solver, problem: IQPProblem, repeat: int) -> tuple[float, object]:
    """Best wall time of ``repeat`` solves, and the last solution."""
    best = np.inf
    sol = None
    for _ in range(repeat):
        t = time.perf_counter()
        sol = solver.solve(problem)
        best = min(best, time.perf_counter() - t)
    return best, sol


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SIZES))
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--solvers", nargs="*", default=None)
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    solvers = {
        "lap": LinearAssignmentSolver(),
        "game": GameSolver(),
        "exact": ExactSolver(time_limit=args.time_limit),
        "pulp": PulpSolver(time_limit=args.time_limit),
        "pulp-gl": PulpSolver(time_limit=args.time_limit, presolve_bound="gl"),
        "pulp-ilp-glover": PulpSolver(time_limit=args.time_limit, presolve_nodes=0),
        "pulp-ilp-glover-cbc": PulpSolver(time_limit=args.time_limit, backend="cbc", presolve_nodes=0),
        "pulp-ilp-rlt1": PulpSolver(time_limit=args.time_limit, linearization="rlt1", presolve_nodes=0),
    }
    if args.solvers:
        solvers = {k: v for k, v in solvers.items() if k in args.solvers or k == "lap"}
    header = (f"{'n':>3} {'case':<8} {'solver':<20} {'seconds':>9} {'x lap':>9} {'x gl':>7} {'status':<9} {'gap':>8}"
              "  path")
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        dense = random_iqp(n, n, seed=n)
        for case, problem in (("dense", dense), (f"prune{CANDIDATES}", pruned(dense, CANDIDATES)),
                              ("near-iso", near_isometric(n, seed=n))):
            base, _ = timed(solvers["lap"], problem, repeat=20)
            rows = []
            for label, solver in solvers.items():
                if label == "exact" and n > solver.max_rows:
                    continue
                if "rlt1" in label and n > RLT1_MAX:
                    continue
                if "ilp" in label and n > ILP_MAX:
                    continue
                repeat = 5 if label in ("lap", "game") or (label == "exact" and n <= 6) else 1
                sec, sol = timed(solver, problem, repeat)
                rows.append((label, sec, sol))
            best = min(sol.objective for _, _, sol in rows)
            gl = next((sec for label, sec, _ in rows if label == "pulp-gl"), float("nan"))
            for label, sec, sol in rows:
                gap = (sol.objective - best) / max(abs(best), 1e-12)
                path = sol.message.split(":")[0] if label.startswith("pulp") else ""
                nodes = re.search(r"in (\d+) nodes", sol.message)
                path += f" ({nodes.group(1)} nodes)" if nodes else ""
                vs_gl = f"{sec / gl:>7.3f}" if label == "pulp" else " " * 7
                print(f"{n:>3} {case:<8} {label:<20} {sec:>9.4f} {sec / base:>9.1f} {vs_gl} {sol.status:<9} {gap:>8.2%}"
                      f"  {path}", flush=True)


if __name__ == "__main__":
    main()
