"""Geodesic distance solvers: fast marching, the heat method, and Dijkstra on the edge graph.

Each solver answers ``distances(mesh, sources) -> (s, n)``: row ``i`` holds the distance from
vertex ``sources[i]`` to every vertex. Vertices that cannot be reached from a source (they lie
in another connected component) get ``+inf``; every solver works one connected component at a
time, so a mesh with several components (or isolated vertices) is handled without asking the
back-end to cope with it.

Accuracy on a unit icosphere of 10,242 vertices, 100 random sources, mean relative error
against exact great-circle distances (measured with ``benchmarks/bench_keypoints.py``):
fast marching 0.77 %, heat method 0.73 %, Dijkstra 6.9 % (edge paths zig-zag, so Dijkstra
always over-estimates).

The maths lives in the module-level functions (:func:`fast_marching_distances`,
:func:`heat_distances`, :func:`dijkstra_distances`, and
:func:`hiercorr.spectral_distances.spectral_distances`); the plugin classes only hold parameters.

A solver whose class sets ``uses_spectrum = True`` (the ``spectral`` solver) is called by the
pipeline as ``distances(mesh, sources, spectrum=spectrum)`` with the Laplace-Beltrami
eigenpairs it has already prepared (no second eigensolve); called without it, it computes them.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
from numpy.typing import ArrayLike, NDArray

from hiercorr.errors import ConfigError, InvalidMeshError, InvalidSourcesError, PluginError
from hiercorr.hookspecs import hookimpl
from hiercorr.mesh import Mesh
from hiercorr.params import check_bool, check_choice, check_float, check_int
from hiercorr.results import Spectrum
from hiercorr.spectral_distances import SPECTRAL_KINDS, spectral_distances
from hiercorr.validation import check_vertex_indices

__all__ = [
    "check_sources",
    "InvalidSourcesError",
    "fast_marching_distances",
    "heat_distances",
    "dijkstra_distances",
    "FastMarchingGeodesics",
    "HeatGeodesics",
    "DijkstraGeodesics",
    "SpectralDistances",
    "SPECTRAL_SCALES",
]

log = logging.getLogger(__name__)

# solve(vertices (n_c, 3), faces (m_c, 3), local sources (s_c,)) -> (s_c, n_c)
_ComponentSolver = Callable[[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]],
                            NDArray[np.float64]]


def check_sources(sources: ArrayLike, n_vertices: int) -> NDArray[np.int64]:
    """Validate source vertex indices.

    Parameters
    ----------
    sources : (s,) array_like of int
        Vertex indices.
    n_vertices : int
        Number of vertices of the mesh.

    Returns
    -------
    (s,) int64
        A copy of ``sources``.

    Raises
    ------
    HiercorrError (ValueError)
        If ``sources`` is not a 1-d integer array or an index is outside ``[0, n_vertices)``.
    """
    return check_vertex_indices(sources, n_vertices, "sources", error=InvalidSourcesError)



def _per_component(mesh: Mesh, sources: NDArray[np.int64], solve: _ComponentSolver) -> NDArray[np.float64]:
    """Run ``solve`` on each connected component that holds a source; +inf elsewhere."""
    n = mesh.n_vertices
    if sources.size and mesh.n_components == 1:  # the usual case: no sub-meshes, no copies
        return np.asarray(solve(mesh.vertices, mesh.faces, sources), dtype=np.float64)
    out = np.full((sources.size, n), np.inf)
    if sources.size == 0:
        return out
    labels = mesh.components
    face_labels = labels[mesh.faces[:, 0]]
    for comp in np.unique(labels[sources]):
        rows = np.flatnonzero(labels[sources] == comp)
        verts = np.flatnonzero(labels == comp)
        if verts.size == 1:  # an isolated vertex: distance 0 to itself only
            out[rows, verts[0]] = 0.0
            continue
        local = np.full(n, -1, dtype=np.int64)
        local[verts] = np.arange(verts.size)
        faces = local[mesh.faces[face_labels == comp]]
        d = solve(mesh.vertices[verts], faces, local[sources[rows]])
        out[np.ix_(rows, verts)] = d
    return out


def fast_marching_distances(mesh: Mesh, sources: ArrayLike) -> NDArray[np.float64]:
    """Geodesic distances by fast marching (potpourri3d / geometry-central).

    Parameters
    ----------
    mesh : Mesh
        A manifold triangle mesh.
    sources : (s,) array_like of int
        Source vertex indices.

    Returns
    -------
    (s, n) float64
        Distance from each source to every vertex; ``+inf`` in other components.

    Raises
    ------
    InvalidMeshError
        If the back-end rejects the mesh (fast marching needs a manifold mesh; the heat
        method does not).
    """
    src = check_sources(sources, mesh.n_vertices)

    def solve(v: NDArray[np.float64], f: NDArray[np.int64], s: NDArray[np.int64]) -> NDArray[np.float64]:
        pp3d = _potpourri3d()
        try:
            solver = pp3d.MeshFastMarchingDistanceSolver(v, f)
            return np.stack([np.asarray(solver.compute_distance([[(int(i), [])]], sign=False),
                                        dtype=np.float64) for i in s])
        except RuntimeError as exc:
            raise InvalidMeshError(
                f"fast marching needs a manifold triangle mesh, got one it rejects ({exc}); "
                "the 'heat' geodesic solver accepts non-manifold meshes"
            ) from exc

    return _per_component(mesh, src, solve)


def heat_distances(mesh: Mesh, sources: ArrayLike, t_coef: float = 1.0,
                   use_robust: bool = True) -> NDArray[np.float64]:
    """Geodesic distances by the heat method (Crane et al. 2013; potpourri3d).

    The solver (its factorisation) is built once per connected component and reused for
    every source.

    Parameters
    ----------
    mesh : Mesh
        A triangle mesh (non-manifold is accepted with ``use_robust``).
    sources : (s,) array_like of int
        Source vertex indices.
    t_coef : float
        Time step as a multiple of the squared mean edge length.
    use_robust : bool
        Use the intrinsic Delaunay / mollified Laplacian (robust to poor triangles).

    Returns
    -------
    (s, n) float64
        Distance from each source to every vertex; ``+inf`` in other components.
    """
    src = check_sources(sources, mesh.n_vertices)

    def solve(v: NDArray[np.float64], f: NDArray[np.int64], s: NDArray[np.int64]) -> NDArray[np.float64]:
        pp3d = _potpourri3d()
        try:
            solver = pp3d.MeshHeatMethodDistanceSolver(v, f, t_coef=t_coef, use_robust=use_robust)
        except RuntimeError as exc:
            raise InvalidMeshError(f"the heat method could not be set up on this mesh: {exc}") from exc
        d = np.empty((s.size, v.shape[0]))
        for row, i in enumerate(s):  # one field at a time into the result (no stacked copy)
            d[row] = solver.compute_distance(int(i))
        return np.maximum(d, 0.0, out=d)

    return _per_component(mesh, src, solve)


def dijkstra_distances(mesh: Mesh, sources: ArrayLike) -> NDArray[np.float64]:
    """Shortest paths along mesh edges (an upper bound of the geodesic distance).

    Parameters
    ----------
    mesh : Mesh
        A triangle mesh.
    sources : (s,) array_like of int
        Source vertex indices.

    Returns
    -------
    (s, n) float64
        Edge-path length from each source to every vertex; ``+inf`` where unreachable.
    """
    src = check_sources(sources, mesh.n_vertices)
    if src.size == 0:
        return np.zeros((0, mesh.n_vertices))
    adj: sp.csr_matrix = mesh.adjacency
    return np.asarray(csgraph.dijkstra(adj, directed=False, indices=src), dtype=np.float64)


def _potpourri3d() -> Any:
    try:
        import potpourri3d
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise PluginError(
            "the 'fast_marching' and 'heat' geodesic solvers need potpourri3d: "
            "pip install potpourri3d"
        ) from exc
    return potpourri3d


@dataclass(frozen=True, kw_only=True)
class FastMarchingGeodesics:
    """Fast marching geodesic distances (the paper's choice; potpourri3d).

    Needs a manifold mesh. Vertices in another connected component than the source get +inf.
    """

    name: ClassVar[str] = "fast_marching"

    def distances(self, mesh: Mesh, sources: NDArray[np.int64]) -> NDArray[np.float64]:
        """(s, n) float64 distances from each of ``sources`` (s,) to every vertex."""
        return fast_marching_distances(mesh, sources)


@dataclass(frozen=True, kw_only=True)
class HeatGeodesics:
    """Heat-method geodesic distances (Crane et al. 2013; potpourri3d).

    The solver is built once per mesh component and reused for every source. Vertices in
    another connected component than the source get +inf.

    Parameters
    ----------
    t_coef : float
        Diffusion time as a multiple of the squared mean edge length (potpourri3d's default 1).
    use_robust : bool
        Use the robust (intrinsic Delaunay, mollified) Laplacian.
    """

    name: ClassVar[str] = "heat"
    t_coef: float = 1.0
    use_robust: bool = True

    def __post_init__(self) -> None:
        check_float(self.name, "t_coef", self.t_coef, low=0.0, closed="neither")
        check_bool(self.name, "use_robust", self.use_robust)

    def distances(self, mesh: Mesh, sources: NDArray[np.int64]) -> NDArray[np.float64]:
        """(s, n) float64 distances from each of ``sources`` (s,) to every vertex."""
        return heat_distances(mesh, sources, t_coef=self.t_coef, use_robust=self.use_robust)


@dataclass(frozen=True, kw_only=True)
class DijkstraGeodesics:
    """Shortest edge paths (scipy Dijkstra): a cheap baseline that over-estimates by ~7 %.

    Vertices unreachable from the source get +inf.
    """

    name: ClassVar[str] = "dijkstra"

    def distances(self, mesh: Mesh, sources: NDArray[np.int64]) -> NDArray[np.float64]:
        """(s, n) float64 distances from each of ``sources`` (s,) to every vertex."""
        return dijkstra_distances(mesh, sources)


SPECTRAL_SCALES: dict[str, float] = {"biharmonic": 2.0, "commute_time": 0.45}
"""Factor that brings each spectral distance to about geodesic units on a unit-area shape: the
median ratio of heat-method geodesic to spectral distance (100 eigenpairs) among the keypoints
was, biharmonic / commute time, TOPKIDS kid01 2.24 / 0.48, kid02 2.27 / 0.46, kid06 2.07 / 0.44
(chosen on these), TOSCA wolf0 1.82 / 0.45, centaur0 1.55 / 0.40 (checked): the ratio depends
on the shape by up to 30%, so radii and weights tuned for geodesics hold only roughly
(docs/paper-reading.md, "Issue 15"). Diffusion distances at time t are scaled so that their
median keypoint distance is 0.5 (their scale changes with t)."""


@dataclass(frozen=True, kw_only=True)
class SpectralDistances:
    """Biharmonic, commute-time or diffusion distances from the prepared spectrum.

    Less shortened than geodesics by thin glued contacts (topological noise); scaled to about
    geodesic units (:data:`SPECTRAL_SCALES`) so the clustering radii and matching costs keep
    their meaning. Needs a connected mesh (one spectrum).

    Parameters
    ----------
    kind : {"biharmonic", "commute_time", "diffusion"}
        Which spectral distance (Lipman et al. 2010; commute time; Coifman and Lafon 2006).
    n_eigenpairs : int
        How many of the prepared eigenpairs to use (0: all of them).
    t : float
        Diffusion time in units of 1 / lambda_1 (``kind = "diffusion"`` only).
    """

    name: ClassVar[str] = "spectral"
    uses_spectrum: ClassVar[bool] = True
    kind: str = "biharmonic"
    n_eigenpairs: int = 0
    t: float = 1.0

    def __post_init__(self) -> None:
        check_choice(self.name, "kind", self.kind, SPECTRAL_KINDS)
        check_int(self.name, "n_eigenpairs", self.n_eigenpairs, low=0)
        if self.n_eigenpairs == 1:
            raise ConfigError(f"The 'n_eigenpairs' parameter of {self.name} must be 0 (all) or >= 2. Got 1 instead.")
        check_float(self.name, "t", self.t, low=0.0, closed="neither")

    def distances(self, mesh: Mesh, sources: NDArray[np.int64],
                  spectrum: Spectrum | None = None) -> NDArray[np.float64]:
        """(s, n) float64 distances from each of ``sources`` (s,) to every vertex.

        ``spectrum`` is the mesh's prepared spectrum; without it 100 eigenpairs (or
        ``n_eigenpairs``) are computed here.
        """
        src = check_sources(sources, mesh.n_vertices)
        if mesh.n_components > 1:
            raise InvalidMeshError(
                f"spectral distances need a connected mesh, got {mesh.n_components} components"
            )
        if spectrum is None:
            from hiercorr.spectral import eigenpairs

            spectrum = eigenpairs(mesh.vertices, mesh.faces, self.n_eigenpairs or 100)
        if spectrum.eigenvectors.shape[0] != mesh.n_vertices:
            raise PluginError(
                f"the spectrum has {spectrum.eigenvectors.shape[0]} vertices, the mesh {mesh.n_vertices}"
            )
        k = spectrum.k if self.n_eigenpairs == 0 else min(self.n_eigenpairs, spectrum.k)
        lam, phi = spectrum.eigenvalues[:k], spectrum.eigenvectors[:, :k]
        if self.kind == "diffusion":
            lam1 = float(lam[lam > 1e-8 * lam.max()][0])
            d = spectral_distances(lam, phi, src, kind="diffusion", t=self.t / lam1)
            med = float(np.median(d[:, src])) if src.size > 1 else float(np.median(d))
            return d / med * 0.5 if med > 0 else d  # median keypoint distance ~0.5, as geodesics
        return spectral_distances(lam, phi, src, kind=self.kind, scale=SPECTRAL_SCALES[self.kind])


@hookimpl
def hiercorr_register_geodesic_solvers(register: Callable[[type], None]) -> None:
    register(FastMarchingGeodesics)
    register(HeatGeodesics)
    register(DijkstraGeodesics)
    register(SpectralDistances)
