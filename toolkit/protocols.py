"""What an instance of each plugin kind must do (structural types; no base class is needed).

A plugin class has a class attribute ``name`` (its registry name) and keyword-only
constructor parameters with defaults; validation happens in the constructor and raises
:class:`hiercorr.errors.ConfigError`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .iqp import IQPProblem, IQPSolution
    from .matching import KeypointMatches
    from .mesh import Mesh
    from .prepared import PreparedShape
    from .results import Descriptors, Keypoints, Spectrum

__all__ = [
    "KeypointDetector",
    "Descriptor",
    "GeodesicSolver",
    "Clusterer",
    "IQPSolver",
    "Matcher",
    "Executor",
    "Refiner",
]


@runtime_checkable
class KeypointDetector(Protocol):
    """Finds keypoints on a mesh."""

    name: ClassVar[str]

    def detect(self, mesh: "Mesh") -> "Keypoints":
        """Return keypoints (vertex indices, strongest first) of ``mesh``."""
        ...


@runtime_checkable
class Descriptor(Protocol):
    """Spectral point descriptor (HKS, WKS, ...)."""

    name: ClassVar[str]

    def compute(self, spectrum: "Spectrum", points: NDArray[np.int64]) -> "Descriptors":
        """Return descriptors (k, d) at the vertices ``points`` (k,)."""
        ...


@runtime_checkable
class GeodesicSolver(Protocol):
    """Geodesic distances on a mesh."""

    name: ClassVar[str]

    def distances(self, mesh: "Mesh", sources: NDArray[np.int64]) -> NDArray[np.float64]:
        """Return (s, n) distances from each of the ``sources`` (s,) to every vertex.

        A solver class that sets ``uses_spectrum: ClassVar[bool] = True`` is called by the
        pipeline as ``distances(mesh, sources, spectrum=spectrum)`` with the prepared
        Laplace-Beltrami :class:`~hiercorr.results.Spectrum` of ``mesh`` (spectral distances
        without a second eigensolve); it must still work when called without ``spectrum``.
        """
        ...


@runtime_checkable
class Clusterer(Protocol):
    """Groups keypoints by their geodesic distances (one level of the decomposition tree)."""

    name: ClassVar[str]

    def cluster(self, distances: NDArray[np.float64], area_ratio: float) -> list[NDArray[np.int64]]:
        """Cluster k keypoints.

        Parameters
        ----------
        distances : (k, k) float64
            Geodesic distances among the node's keypoints, divided by sqrt(original area).
        area_ratio : float
            Area of the node's region divided by the area of the whole shape, in (0, 1].

        Returns
        -------
        list of (c,) int64
            Disjoint clusters as indices into ``distances``; keypoints in no cluster are
            dropped from this level.
        """
        ...


@runtime_checkable
class IQPSolver(Protocol):
    """Solves the IQP of Eq. 10/13."""

    name: ClassVar[str]

    def solve(self, problem: "IQPProblem") -> "IQPSolution":
        """Return a feasible assignment of ``problem``."""
        ...


@runtime_checkable
class Matcher(Protocol):
    """Matches the keypoints of two prepared shapes."""

    name: ClassVar[str]

    def match(self, source: "PreparedShape", target: "PreparedShape",
              solver: IQPSolver) -> "KeypointMatches":
        """Return keypoint pairs (indices into each shape's keypoints)."""
        ...


@runtime_checkable
class Executor(Protocol):
    """Runs independent tasks of a batch (preparations, pair matches), here or on a cluster."""

    name: ClassVar[str]

    def map_unordered(self, func: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Apply the module-level function ``func`` to each item; yield ``(index, result)`` as
        each finishes. ``func`` must catch its own errors (batch tasks return failure rows)."""
        ...


@runtime_checkable
class Refiner(Protocol):
    """Turns a matcher's sparse keypoint pairs into a dense map of the working meshes."""

    name: ClassVar[str]

    def refine(self, source: "PreparedShape", target: "PreparedShape",
               matches: "KeypointMatches") -> NDArray[np.int64] | None:
        """Return ``(n_source_working,) int64``: for every vertex of ``source.mesh`` a vertex of
        ``target.mesh``; or None for no dense map. Must be deterministic and work from any
        seed (even a poor one); raise :class:`hiercorr.errors.RefinementError` when it cannot."""
        ...
