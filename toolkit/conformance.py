"""Conformance checks a plugin author can run on a plugin class or an IQP solver.

Like scikit-learn's ``check_estimator``: each check returns None when the plugin conforms
and raises :class:`ConformanceError` (an ``AssertionError``, so test runners report it as a
failure) naming what was expected and what came. The checks use explicit raises, not
``assert``, so they also work under ``python -O``::

    from hiercorr.conformance import check_plugin_class, check_iqp_solver
    check_plugin_class(MySolver)
    check_iqp_solver(MySolver())
"""

from __future__ import annotations

import inspect
import itertools
import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ConfigError, ConformanceError, SolverError
from .iqp import IQPProblem, IQPSolution

__all__ = [
    "ConformanceError",
    "brute_force_optimum",
    "random_iqp",
    "check_plugin_class",
    "check_iqp_solver",
    "check_iqp_solver_timeout",
    "DEFAULT_SIZES",
    "check_plugin",
    "check_keypoint_detector",
    "check_descriptor",
    "check_geodesic_solver",
    "check_clusterer",
    "check_executor",
    "conformance_mesh",
    "icosphere",
    "check_refiner",
    "refiner_fixture",
]

DEFAULT_SIZES: tuple[tuple[int, int], ...] = ((1, 1), (1, 4), (2, 2), (3, 3), (3, 5), (4, 4), (4, 6), (5, 5))
"""(n, m) of the random problems :func:`check_iqp_solver` tries."""



def brute_force_optimum(problem: IQPProblem) -> tuple[NDArray[np.int64], float]:
    """The optimum of a small IQP by trying every feasible assignment, one at a time.

    Deliberately naive (a reference for the solvers, sharing no code with them).

    Parameters
    ----------
    problem : IQPProblem
        Small: m!/(m-n)! assignments are evaluated.

    Returns
    -------
    assignment : (n,) int64
    value : float

    Raises
    ------
    SolverError
        If no feasible assignment exists.
    """
    n, m = problem.shape
    best: tuple[int, ...] | None = None
    best_value = math.inf
    for perm in itertools.permutations(range(m), n):
        if not all(problem.allowed[i, j] for i, j in enumerate(perm)):
            continue
        value = sum(problem.linear[i, j] for i, j in enumerate(perm))
        for (i, j), (i2, j2) in itertools.permutations(enumerate(perm), 2):
            value += problem.pair_cost(i, j, i2, j2)
        if value < best_value:
            best, best_value = perm, value
    if best is None:
        raise SolverError("no feasible assignment")
    return np.array(best, dtype=np.int64), float(best_value)


def random_iqp(n: int, m: int, *, seed: int = 0, pruned: bool = False, alpha: float | None = None) -> IQPProblem:
    """A random IQP: points in the plane (so distances are metric), uniform linear costs.

    Parameters
    ----------
    n, m : int
        Rows and columns, ``n <= m``.
    seed : int
    pruned : bool
        Allow only about half of the pairs (always including one random full matching).
    alpha : float, optional
        Quadratic weight; random in [0.2, 1] when omitted.

    Returns
    -------
    IQPProblem
    """
    rng = np.random.default_rng(seed)
    pa = rng.random((n, 2))
    pb = rng.random((m, 2))
    dist_a = np.linalg.norm(pa[:, None] - pa[None], axis=-1)
    dist_b = np.linalg.norm(pb[:, None] - pb[None], axis=-1)
    linear = rng.random((n, m))
    allowed = np.ones((n, m), dtype=bool)
    if pruned:
        allowed = rng.random((n, m)) < 0.5
        allowed[np.arange(n), rng.permutation(m)[:n]] = True
    a = float(rng.uniform(0.2, 1.0)) if alpha is None else alpha
    return IQPProblem(linear=linear, dist_a=dist_a, dist_b=dist_b, alpha=a, allowed=allowed)


def _fail(message: str) -> None:
    raise ConformanceError(message)


def _check_solution(solver: Any, problem: IQPProblem, sol: Any, label: str) -> None:
    name = type(solver).__name__
    if not isinstance(sol, IQPSolution):
        _fail(f"{name}.solve must return an IQPSolution, got {type(sol).__name__} ({label})")
    x = np.asarray(sol.assignment)
    if not problem.is_feasible(x):
        _fail(f"{name} returned an infeasible assignment {x.tolist()} for {label}: expected each row "
              "assigned once to a distinct allowed column")
    expected = problem.objective(x)
    if not math.isclose(sol.objective, expected, rel_tol=1e-9, abs_tol=1e-9):
        _fail(f"{name} reports objective {sol.objective!r} for {label}, but problem.objective of its "
              f"assignment is {expected!r}")
    solver_name = getattr(type(solver), "name", None)
    if sol.solver != solver_name:
        _fail(f"{name} labels its solution solver={sol.solver!r}, expected its registry name {solver_name!r}")


def check_iqp_solver(solver: Any, *, sizes: Iterable[tuple[int, int]] = DEFAULT_SIZES, seed: int = 0,
                     trials: int = 2) -> None:
    """Check an IQP solver instance against brute force on random small problems.

    Checked: a feasible assignment that respects ``allowed``; the objective as
    ``problem.objective`` computes it; the brute-force optimum whenever the status is
    "optimal"; the same answer twice (determinism); the problem's arrays unchanged; n == m,
    n < m and single-row problems, dense and pruned; SolverError on an infeasible problem.

    Parameters
    ----------
    solver : object with ``solve(problem) -> IQPSolution``
    sizes : iterable of (n, m)
    seed : int
    trials : int
        Random problems per size and density.

    Raises
    ------
    ConformanceError
        On the first violation, naming the problem.
    """
    name = type(solver).__name__
    if not callable(getattr(solver, "solve", None)):
        _fail(f"{name} must have a solve(problem) method")
    k = 0
    for n, m in sizes:
        for pruned in (False, True):
            for _ in range(trials):
                k += 1
                problem = random_iqp(n, m, seed=seed * 1000 + k, pruned=pruned)
                label = f"random {n}x{m} {'pruned' if pruned else 'dense'} problem #{k}"
                before = [np.array(a, copy=True) for a in (problem.linear, problem.dist_a, problem.dist_b,
                                                           problem.allowed)]
                sol = solver.solve(problem)
                _check_solution(solver, problem, sol, label)
                after = (problem.linear, problem.dist_a, problem.dist_b, problem.allowed)
                if not all(np.array_equal(b, a) for b, a in zip(before, after)):
                    _fail(f"{name} modified the problem's arrays on {label}")
                again = solver.solve(problem)
                if not np.array_equal(np.asarray(again.assignment), np.asarray(sol.assignment)) \
                        or again.status != sol.status:
                    _fail(f"{name} is not deterministic on {label}: {np.asarray(sol.assignment).tolist()} "
                          f"({sol.status}) then {np.asarray(again.assignment).tolist()} ({again.status})")
                _, best = brute_force_optimum(problem)
                if sol.status == "optimal" and sol.objective > best + 1e-6 * max(1.0, abs(best)):
                    _fail(f"{name} reports 'optimal' with objective {sol.objective!r} on {label}, but the "
                          f"brute-force optimum is {best!r}")
                if sol.objective < best - 1e-9 * max(1.0, abs(best)):
                    _fail(f"{name} reports objective {sol.objective!r} below the optimum {best!r} on {label}")
    # an infeasible problem: two rows that can only use column 0
    infeasible = IQPProblem(linear=np.zeros((2, 3)), dist_a=np.array([[0.0, 1.0], [1.0, 0.0]]),
                            dist_b=np.ones((3, 3)) - np.eye(3), alpha=0.5,
                            allowed=np.array([[True, False, False], [True, False, False]]))
    try:
        sol = solver.solve(infeasible)
    except SolverError:
        pass
    else:
        _fail(f"{name} returned {sol!r} for an infeasible problem; expected SolverError")


def check_iqp_solver_timeout(make_solver: Callable[[float], Any], *, time_limit: float = 0.05,
                             size: int = 14, seed: int = 0) -> None:
    """Check that a solver built with a tiny time limit still returns a feasible incumbent.

    Parameters
    ----------
    make_solver : callable time_limit -> solver
        E.g. ``lambda t: PulpSolver(time_limit=t)``.
    time_limit : float
        Seconds given to the solver.
    size : int
        The problem is ``size`` x ``size``, dense.
    seed : int

    Raises
    ------
    ConformanceError
        If the answer is infeasible, its objective wrong, or its status is neither "optimal"
        nor "feasible" with a message that says the time limit was reached.
    """
    solver = make_solver(time_limit)
    problem = random_iqp(size, size, seed=seed)
    sol = solver.solve(problem)
    label = f"a {size}x{size} problem with time_limit={time_limit}"
    _check_solution(solver, problem, sol, label)
    if sol.status == "optimal":
        return
    if sol.status != "feasible":
        _fail(f"{type(solver).__name__} returned status {sol.status!r} on {label}; expected 'feasible' "
              "(stopped at the limit) or 'optimal'")
    if "time limit" not in sol.message.lower():
        _fail(f"{type(solver).__name__} stopped early on {label} but its message {sol.message!r} does not "
              "say that the time limit was reached")


def check_plugin_class(cls: type) -> None:
    """Check the plugin-class contract shared by every plugin kind.

    Checked: a non-empty str class attribute ``name``; constructible with no arguments;
    every parameter keyword-only with a default, stored verbatim on the instance and
    documented in the numpydoc Parameters section; for every parameter, a value of a
    nonsense type (``object()``) raises :class:`hiercorr.errors.ConfigError`.

    Parameters
    ----------
    cls : type

    Raises
    ------
    ConformanceError
    """
    from .registry import PluginInfo  # local: registry imports every plugin kind's machinery

    label = getattr(cls, "__name__", repr(cls))
    name = getattr(cls, "name", None)
    if not isinstance(cls, type) or not isinstance(name, str) or not name:
        _fail(f"{label} must be a class with a non-empty str class attribute 'name', got {name!r}")
    try:
        instance = cls()
    except Exception as exc:  # any failure is a conformance failure
        _fail(f"{label} must be constructible with no arguments; {type(exc).__name__}: {exc}")
    params = [p for p in inspect.signature(cls).parameters.values()]
    positional = [p.name for p in params if p.kind is not p.KEYWORD_ONLY]
    if positional:
        _fail(f"{label}: every parameter must be keyword-only, got {positional} as positional")
    docs = {p.name: p.doc for p in PluginInfo("?", str(name), cls, "", "", "").parameters()}
    for p in params:
        if getattr(instance, p.name, object()) != p.default:
            _fail(f"{label}: parameter {p.name!r} must be stored verbatim as an attribute "
                  f"(default {p.default!r}), got {getattr(instance, p.name, '<missing>')!r}")
        if not docs.get(p.name):
            _fail(f"{label}: parameter {p.name!r} is not documented in the class docstring's "
                  "numpydoc 'Parameters' section")
        try:
            cls(**{p.name: object()})
        except ConfigError:
            continue
        except Exception as exc:
            _fail(f"{label}({p.name}=object()) raised {type(exc).__name__}: {exc}; expected ConfigError")
        _fail(f"{label}({p.name}=object()) was accepted; expected ConfigError for a bad value")


# -- every plugin kind ------------------------------------------------------------------------------
def _square(x: Any) -> Any:
    """A module-level task for :func:`check_executor` (executors pickle their functions)."""
    return x * x


def icosphere(subdivisions: int = 3) -> Any:
    """A unit icosphere (closed, manifold, 10 * 4**s + 2 vertices): the test sphere of hiercorr's
    own tests and of these checks."""
    from .mesh import Mesh

    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        mid = v[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = inv.reshape(3, -1).T + len(v)  # midpoints of edges (01, 12, 20) of each face
        v = np.vstack([v, mid])
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        f = np.vstack([np.column_stack([a, m[:, 0], m[:, 2]]), np.column_stack([b, m[:, 1], m[:, 0]]),
                       np.column_stack([c, m[:, 2], m[:, 1]]), m])
    return Mesh(v, f)


def conformance_mesh() -> Any:
    """A small closed test surface with some relief (a bumpy ellipsoid, 642 vertices), for the
    behaviour checks of detectors, descriptors and distance solvers."""
    from .mesh import Mesh

    sphere = icosphere(3)
    v = sphere.vertices
    bumps = 1 + 0.15 * np.sin(3 * v[:, 0]) * np.cos(2 * v[:, 1]) + 0.1 * v[:, 2] ** 3
    return Mesh(v * bumps[:, None] * np.array([1.6, 1.0, 0.8]), sphere.faces)


def check_keypoint_detector(detector: Any) -> None:
    """A detector returns distinct, in-range vertex ids of the test surface."""
    mesh = conformance_mesh()
    kp = detector.detect(mesh)
    idx = np.asarray(getattr(kp, "indices", None))
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
        _fail(f"{type(detector).__name__}.detect must return Keypoints with a non-empty (k,) int array, got {idx!r}")
    if idx.min() < 0 or idx.max() >= mesh.n_vertices or np.unique(idx).size != idx.size:
        _fail(f"{type(detector).__name__}.detect returned ids outside [0, {mesh.n_vertices}) or repeated ids")


def check_descriptor(descriptor: Any) -> None:
    """A descriptor gives one finite row per requested point, rows of equal length."""
    from .spectral import eigenpairs

    mesh = conformance_mesh()
    spectrum = eigenpairs(mesh.vertices, mesh.faces, 20)
    points = np.array([0, 7, 100, 300], dtype=np.int64)
    values = np.asarray(getattr(descriptor.compute(spectrum, points), "values", None), dtype=float)
    if values.ndim != 2 or values.shape[0] != points.size or values.shape[1] == 0:
        _fail(f"{type(descriptor).__name__}.compute must give ({points.size}, d) values, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        _fail(f"{type(descriptor).__name__}.compute gave values that are not finite")


def check_geodesic_solver(solver: Any) -> None:
    """Distances from two sources: shape (2, n), finite, >= 0, 0 at the source, nearly symmetric."""
    mesh = conformance_mesh()
    src = np.array([0, 200], dtype=np.int64)
    d = np.asarray(solver.distances(mesh, src), dtype=float)
    label = type(solver).__name__
    if d.shape != (2, mesh.n_vertices):
        _fail(f"{label}.distances must return (2, {mesh.n_vertices}), got {d.shape}")
    if not np.all(np.isfinite(d)) or d.min() < -1e-9:
        _fail(f"{label}.distances gave values that are negative or not finite")
    if np.abs(d[[0, 1], src]).max() > 1e-6 * max(d.max(), 1.0) + 1e-9:
        _fail(f"{label}.distances is not 0 at its sources: {d[[0, 1], src]}")
    if abs(d[0, src[1]] - d[1, src[0]]) > 0.1 * max(d[0, src[1]], 1e-12):
        _fail(f"{label}.distances is not symmetric within 10%: {d[0, src[1]]} vs {d[1, src[0]]}")


def check_clusterer(clusterer: Any) -> None:
    """Clusters of two well-separated groups are disjoint in-range index arrays."""
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.normal(0, 0.05, (15, 2)), rng.normal((2, 0), 0.05, (15, 2))])
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    clusters = clusterer.cluster(d, 1.0)
    seen: set[int] = set()
    for c in clusters:
        c = np.asarray(c)
        if c.ndim != 1 or (c.size and (c.min() < 0 or c.max() >= d.shape[0])):
            _fail(f"{type(clusterer).__name__}.cluster returned a cluster outside [0, {d.shape[0]}): {c!r}")
        if seen & set(c.tolist()):
            _fail(f"{type(clusterer).__name__}.cluster returned overlapping clusters")
        seen |= set(c.tolist())


def check_executor(executor: Any) -> None:
    """Every item comes back once, with its index and the function's result."""
    items = list(range(6))
    got = dict(executor.map_unordered(_square, items))
    if got != {i: i * i for i in items}:
        _fail(f"{type(executor).__name__}.map_unordered must yield (index, func(item)) once per item, got {got!r}")


_BEHAVIOUR: dict[str, Callable[[Any], None]] = {
    "keypoint_detector": check_keypoint_detector,
    "descriptor": check_descriptor,
    "geodesic_solver": check_geodesic_solver,
    "clusterer": check_clusterer,
    "iqp_solver": check_iqp_solver,
    "executor": check_executor,
    "refiner": lambda refiner: check_refiner(refiner),
}
"""Behaviour checks by kind; kinds without one (matcher: it needs prepared shapes, covered by
the end-to-end tests) get the class and protocol checks only."""


def check_plugin(kind: str, cls: type, *, behaviour: bool = True) -> None:
    """Every check for a plugin class of ``kind``: :func:`check_plugin_class`, the kind's
    protocol (:data:`hiercorr.hookspecs.KINDS`) on a default instance, and, with ``behaviour``,
    the kind's behaviour check on small generated inputs.

    Parameters
    ----------
    kind : str
        A plugin kind, e.g. ``"keypoint_detector"``.
    cls : type
        The plugin class.
    behaviour : bool
        Also run it (executors start their workers; detectors run on a ~640-vertex surface).

    Raises
    ------
    ConformanceError
    """
    from .hookspecs import KINDS

    if kind not in KINDS:
        _fail(f"unknown plugin kind {kind!r}; kinds: {sorted(KINDS)}")
    check_plugin_class(cls)
    instance = cls()
    spec = KINDS[kind]
    if not isinstance(instance, spec.protocol):
        _fail(f"{cls.__name__} does not follow {spec.protocol.__name__}: it needs {spec.contract}")
    if behaviour and kind in _BEHAVIOUR:
        _BEHAVIOUR[kind](instance)


def refiner_fixture(resolution: int = 1500) -> tuple[Any, Any, NDArray[np.int64]]:
    """A small prepared pair with a known exact map, for :func:`check_refiner`.

    The demo's procedural figure and its bent, re-indexed twin (:func:`hiercorr.bench.demo.demo_pair`),
    prepared with the default pipeline at ``resolution`` vertices.

    Returns
    -------
    source, target : PreparedShape
    truth : (n_source_working,) int64
        The target working-mesh vertex nearest each source working vertex's true image.
    """
    from hiercorr.bench.demo import demo_pair

    from .pipeline import Pipeline

    pair = demo_pair(resolution=resolution)
    pipe = Pipeline({"refine": "none", "preprocess": {"target_vertices": 10 * resolution}})
    a, b = pipe.prepare(pair.source), pipe.prepare(pair.target)
    truth = b.from_original[pair.ground_truth[a.to_original]]
    return a, b, np.asarray(truth, dtype=np.int64)


def _seed(source: Any, target: Any, truth: NDArray[np.int64], n: int, *, wrong: bool, seed: int) -> Any:
    """KeypointMatches of ``n`` source keypoints sent to the target keypoint nearest their true
    image (``wrong``: to a random target keypoint instead)."""
    from scipy.spatial import cKDTree

    from .results import Correspondences, KeypointMatches

    rng = np.random.default_rng(seed)
    k_a, k_b = len(source.keypoints), len(target.keypoints)
    src = np.sort(rng.choice(k_a, size=min(n, k_a), replace=False)).astype(np.int64)
    if wrong:
        tgt = rng.integers(0, k_b, size=src.size).astype(np.int64)
    else:
        images = target.mesh.vertices[truth[source.keypoints.indices[src]]]
        _, tgt = cKDTree(target.mesh.vertices[target.keypoints.indices]).query(images)
        tgt = np.asarray(tgt, dtype=np.int64)
    z = np.zeros(src.size)
    return KeypointMatches(Correspondences(src, tgt, z.astype(np.int64), z))


def check_refiner(refiner: Any, *, fixture: tuple[Any, Any, NDArray[np.int64]] | None = None,
                  max_error: float = 0.05) -> None:
    """Check a refiner instance against the refiner contract.

    Checked: the class contract (:func:`check_plugin_class`); ``refine`` returns None or a
    ``(n_source_working,)`` integer array of target working-mesh vertices; it is deterministic;
    from a correct seed its map's mean distance to the exact map is at most ``max_error``
    (unit-area working meshes, Euclidean); from a poor seed (3 pairs), a wrong seed (random
    pairs) and an empty seed it returns a valid map or raises
    :class:`hiercorr.errors.RefinementError`, nothing else.

    Parameters
    ----------
    refiner : Refiner
        An instance.
    fixture : (source, target, truth), optional
        From :func:`refiner_fixture` (built when None; a few seconds).
    max_error : float
        Bound on the correct-seed map's mean error, in units of sqrt(area).

    Raises
    ------
    ConformanceError
    """
    from .errors import RefinementError

    check_plugin_class(type(refiner))
    a, b, truth = fixture if fixture is not None else refiner_fixture()
    label = type(refiner).__name__

    def valid(out: Any, what: str) -> NDArray[np.int64] | None:
        if out is None:
            return None
        arr = np.asarray(out)
        if arr.shape != (a.mesh.n_vertices,) or arr.dtype.kind not in "iu":
            _fail(f"{label}.refine ({what}) must return None or ({a.mesh.n_vertices},) integers, "
                  f"got {arr.dtype} {arr.shape}")
        if arr.size and (arr.min() < 0 or arr.max() >= b.mesh.n_vertices):
            _fail(f"{label}.refine ({what}) returned vertices outside [0, {b.mesh.n_vertices - 1}]: "
                  f"[{int(arr.min())}, {int(arr.max())}]")
        return arr.astype(np.int64)

    good = _seed(a, b, truth, len(a.keypoints), wrong=False, seed=0)
    first = valid(refiner.refine(a, b, good), "correct seed")
    second = valid(refiner.refine(a, b, good), "correct seed, again")
    if (first is None) != (second is None) or (first is not None and not np.array_equal(first, second)):  # type: ignore[arg-type]  # numpy/matplotlib stubs are stricter than the code needs
        _fail(f"{label}.refine is not deterministic: two calls on the same input differ")
    if first is not None:
        err = float(np.linalg.norm(b.mesh.vertices[first] - b.mesh.vertices[truth], axis=1).mean())
        if not err <= max_error:
            _fail(f"{label}.refine from a correct seed: mean error {err:.4f} x sqrt(area), expected <= {max_error}")
    for what, matches in (("poor seed of 3 pairs", _seed(a, b, truth, 3, wrong=False, seed=1)),
                          ("wrong seed", _seed(a, b, truth, len(a.keypoints), wrong=True, seed=2)),
                          ("empty seed", _seed(a, b, truth, 0, wrong=False, seed=3))):
        try:
            valid(refiner.refine(a, b, matches), what)
        except RefinementError:
            continue
        except ConformanceError:
            raise
        except Exception as exc:
            _fail(f"{label}.refine ({what}) raised {type(exc).__name__}: {exc}; expected a valid map "
                  "or RefinementError")
