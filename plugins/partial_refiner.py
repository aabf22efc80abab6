"""The ``partial_fmap`` refiner: a dense map from a part to a whole (issue 15).

The default ``fmap`` refiner grows a square functional map, which spreads a partial source
over the whole target, and keeps only the seed pairs its own consensus agrees with; the
sparse pairs re-read from that dense map then move off the pairs the partial filter had
verified (measured: docs/paper-reading.md, "Issue 15, partial shapes (fourth session)").
This refiner fits a *slanted* map (:mod:`hiercorr.partial_fmap`, Rodola et al. 2017), grows
it by ZoomOut with the source basis at ``area ratio x`` the target's, and pins every seed pair
(the partial filter has already kept only mutually consistent pairs), so the sparse output is
the filter's. The pipeline uses it in partial mode (``[partial] refiner``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from hiercorr.errors import ConfigError, RefinementError
from hiercorr.evaluation import geodesic_solver
from hiercorr.fmap import candidate_lists, grid_sample, sampled_pointwise_map
from hiercorr.hookspecs import hookimpl
from hiercorr.params import check_bool, check_float, check_int
from hiercorr.partial_fmap import (
    landmark_distance_map,
    round_trip_landmarks,
    slanted_landmark_map,
    slanted_size,
    slanted_zoomout,
)
from hiercorr.plugins.refiners import SpectralRefinerParameters, landmark_vertices

if TYPE_CHECKING:
    from hiercorr.prepared import PreparedShape
    from hiercorr.results import KeypointMatches

__all__ = ["PartialFunctionalMapRefiner", "LandmarkDistanceRefiner"]

log = logging.getLogger(__name__)


def _area_ratio(source: "PreparedShape", target: "PreparedShape", given: float) -> float:
    """``given`` if positive, else the ratio of the shapes' noise-robust areas in the user's units
    (``PreparedShape.comparable_scale``), clipped to 1: the area ratio both partial refiners use."""
    if given > 0:
        return float(given)
    return min(source.area_share(target), 1.0)


@dataclass(frozen=True, kw_only=True)
class PartialFunctionalMapRefiner(SpectralRefinerParameters):
    """Slanted functional map from a partial source to a whole target, grown by ZoomOut.

    Parameters
    ----------
    k_init : int
        Target basis size of the landmark-fitted map (the source's is ``area ratio`` times).
    k_final : int
        Target basis size ZoomOut grows to (clipped to the spectra).
    step : int
        Target basis growth per ZoomOut iteration.
    n_times : int
        Heat-kernel diffusion times per landmark, geometric from ``time_min`` to ``time_max``.
    time_min : float
        Smallest diffusion time, in units of 1 / lambda_k_init of the target.
    time_max : float
        Largest diffusion time, in the same unit.
    w_lap : float
        Weight of Laplacian commutativity in the landmark fit.
    sample : int
        Evenly spread samples per shape for the ZoomOut iterations.
    n_cells : int
        Final extraction: target vertices near the ``n_cells`` samples nearest the best sample.
    area_ratio : float
        ``area_source / area_target``; 0 takes it from the shapes' areas in the user's units
        (``PreparedShape.comparable_scale``: both meshes in one unit, as partial functional maps
        assume; noise does not inflate it), clipped to 1.
    slant : bool
        Source basis ``area_ratio`` times the target's (True, the slope of Rodola et al.'s
        slanted map) or as large (False, measured better on 3 of 4 wolf pairs and on the cut
        demo figure: docs/paper-reading.md, "Issue 15, partial shapes (fourth session)"). Either way the source's diffusion times and
        eigenvalues are carried to the target's units with the area ratio.
    pin_landmarks : bool
        Send every seed pair's source keypoint to its own target keypoint.
    """

    name: ClassVar[str] = "partial_fmap"
    area_ratio: float = 0.0
    slant: bool = False
    pin_landmarks: bool = True

    def __post_init__(self) -> None:
        owner = self._check_spectral()
        check_float(owner, "area_ratio", self.area_ratio, low=0.0, high=1.0)
        check_bool(owner, "slant", self.slant)
        check_bool(owner, "pin_landmarks", self.pin_landmarks)

    def ratio(self, source: "PreparedShape", target: "PreparedShape") -> float:
        """The area ratio used: ``area_ratio``, or from the shapes' scales when 0 (<= 1)."""
        return _area_ratio(source, target, self.area_ratio)

    def refine(self, source: "PreparedShape", target: "PreparedShape",
               matches: "KeypointMatches") -> NDArray[np.int64]:
        """Return ``(n_source_working,) int64``: a target working-mesh vertex per source vertex.

        Raises
        ------
        RefinementError
            With no matched pair to seed from, or spectra too small.
        """
        pa, pb = landmark_vertices(source, target, matches)
        if pa.size == 0:
            raise RefinementError("the partial_fmap refiner needs at least one matched pair as a seed, got none")
        sa, sb = source.refine_spectrum, target.refine_spectrum  # the larger basis, computed on first use
        if min(sa.k, sb.k) < 2:
            raise RefinementError(f"the partial_fmap refiner needs spectra of >= 2 eigenpairs, got {sa.k} and {sb.k}")
        f = self.ratio(source, target)
        slope = f if self.slant else 1.0  # the source basis per target function
        kb0, kbf = min(self.k_init, sb.k), min(self.k_final, sb.k)
        ka0 = slanted_size(kb0, slope, sa.k)
        phi_a, phi_b = sa.eigenvectors, sb.eigenvectors
        times = np.geomspace(self.time_min, self.time_max, self.n_times) / max(float(sb.eigenvalues[kb0 - 1]), 1e-12)
        with threadpool_limits(1):  # one BLAS thread: the same answer on any machine load
            c = slanted_landmark_map(sa.eigenvalues[:ka0], phi_a[pa, :ka0], sb.eigenvalues[:kb0], phi_b[pb, :kb0],
                                     ratio=f, times=times, w_lap=self.w_lap)
            samp_a = grid_sample(source.mesh.vertices, self.sample)
            samp_b = grid_sample(target.mesh.vertices, self.sample)
            c = slanted_zoomout(c, phi_a[samp_a], phi_b[samp_b], ratio=slope, kb_final=kbf, step=self.step)
            cand = candidate_lists(target.mesh.vertices, samp_b, self.n_cells)
            out = sampled_pointwise_map(c, phi_a, phi_b, samp_b, cand, adjoint=True)
        log.info("partial_fmap refiner: %d x %d map (area ratio %.3f), %d seed pairs", c.shape[0], c.shape[1], f, pa.size)
        if self.pin_landmarks:
            out[pa] = pb
        return out


@dataclass(frozen=True, kw_only=True)
class LandmarkDistanceRefiner:
    """Dense map by distances to the seed landmarks (:func:`hiercorr.partial_fmap.landmark_distance_map`).

    Each source vertex goes to the target vertex whose geodesic distances to the seed's target
    keypoints best match (L2) its own distances to the seed's source keypoints, carried to the
    target's units with the area ratio. Every seed pair is pinned.

    Parameters
    ----------
    geodesics : str
        Geodesic-solver plugin (any registered: ``heat``, ``dijkstra``, ``fast_marching``,
        ``spectral``, or a third party's), with its defaults, run from the seed keypoints on
        both working meshes (a solver that sets ``uses_spectrum`` gets the prepared spectrum).
    area_ratio : float
        ``area_source / area_target``; 0 takes it from the shapes' areas in the user's units
        (as ``partial_fmap``), clipped to 1.
    pin_landmarks : bool
        Send every seed pair's source keypoint to its own target keypoint.
    weld_cut : bool
        When one shape has more handles than the other (glued contacts), measure its distances
        with those handles cut (:func:`hiercorr.welds.cut_handles`; a vertex on a cut band takes
        the field of the nearest kept vertex), as the partial mode's matching does; not applied
        with a solver that needs the spectrum. False: the fifth session's refiner.
    grow_rounds : int
        Rounds of :func:`hiercorr.partial_fmap.round_trip_landmarks`: landmarks added where the
        map sent there and back comes home, then the map again (0: the seeds alone, the tenth
        session's refiner). 1 and 2 are level (docs/calibration.md, "Eleventh session").
    grow_landmarks : int
        Landmarks added per round, at most.
    grow_tolerance : float
        Round-trip distance (unit-area units) below which a vertex may become a landmark.
    """

    name: ClassVar[str] = "partial_geodesic"
    geodesics: str = "heat"
    area_ratio: float = 0.0
    pin_landmarks: bool = True
    weld_cut: bool = True
    grow_rounds: int = 1
    grow_landmarks: int = 40
    grow_tolerance: float = 0.02

    def __post_init__(self) -> None:
        owner = f"refiner {self.name!r}"
        if not isinstance(self.geodesics, str):
            raise ConfigError(f"{owner}: geodesics must name a geodesic solver plugin, got {self.geodesics!r}")
        try:
            geodesic_solver(self.geodesics)  # through the registry, as every other plugin
        except ConfigError as exc:
            raise ConfigError(f"{owner}: geodesics must name a geodesic solver plugin: {exc}") from None
        check_float(owner, "area_ratio", self.area_ratio, low=0.0, high=1.0)
        check_bool(owner, "pin_landmarks", self.pin_landmarks)
        check_bool(owner, "weld_cut", self.weld_cut)
        check_int(owner, "grow_rounds", self.grow_rounds, low=0)
        check_int(owner, "grow_landmarks", self.grow_landmarks, low=1)
        check_float(owner, "grow_tolerance", self.grow_tolerance, low=0.0, closed="neither")

    def refine(self, source: "PreparedShape", target: "PreparedShape",
               matches: "KeypointMatches") -> NDArray[np.int64]:
        """Return ``(n_source_working,) int64``: a target working-mesh vertex per source vertex.

        Raises
        ------
        RefinementError
            With no matched pair to seed from, or distances that are not finite.
        """
        from hiercorr.errors import FunctionalMapError
        from hiercorr.welds import cut_handles, surface_genus

        pa, pb = landmark_vertices(source, target, matches)
        if pa.size == 0:
            raise RefinementError("the partial_geodesic refiner needs at least one matched pair as a seed, got none")
        solver = geodesic_solver(self.geodesics)
        spectral = bool(getattr(solver, "uses_spectrum", False))

        def fields(shape: "PreparedShape", sources: NDArray[np.int64]) -> NDArray[np.float64]:
            if spectral:
                return np.asarray(solver.distances(shape.mesh, sources, shape.refine_spectrum), dtype=np.float64)
            return np.asarray(solver.distances(shape.mesh, sources), dtype=np.float64)

        def cut_fields(shape: "PreparedShape", other: "PreparedShape") -> Callable[[NDArray[np.int64]], NDArray[np.float64]]:
            """The distance fields of ``shape`` from given vertices (its handles ``other`` lacks cut)."""
            genus = surface_genus(other.mesh)
            if spectral or not self.weld_cut or surface_genus(shape.mesh) <= genus:
                return lambda sources: fields(shape, sources)
            from scipy.spatial import cKDTree

            cut = cut_handles(shape.mesh, genus)
            nearest = cKDTree(cut.mesh.vertices).query(shape.mesh.vertices)[1]  # kept vertices: themselves
            return lambda sources: np.asarray(solver.distances(cut.mesh, nearest[sources]), dtype=np.float64)[:, nearest]

        f = _area_ratio(source, target, self.area_ratio)
        with threadpool_limits(1):
            field_a, field_b = cut_fields(source, target), cut_fields(target, source)
            da, db = field_a(pa) * np.sqrt(f), field_b(pb)
            try:
                for _ in range(self.grow_rounds):  # more landmarks where the map is sure of itself
                    new_a, new_b = round_trip_landmarks(da, db, source.mesh.vertices, self.grow_landmarks,
                                                        self.grow_tolerance, np.sqrt(f))
                    if new_a.size == 0:
                        break
                    da, db = np.vstack([da, field_a(new_a) * np.sqrt(f)]), np.vstack([db, field_b(new_b)])
                out = landmark_distance_map(da, db)
            except FunctionalMapError as exc:
                raise RefinementError(f"partial_geodesic refiner: {exc}") from None
        log.info("partial_geodesic refiner: %d landmarks, %d of them grown (area ratio %.3f)", da.shape[0],
                 da.shape[0] - pa.size, f)
        if self.pin_landmarks:
            out[pa] = pb
        return out


@hookimpl
def hiercorr_register_refiners(register: Callable[[type], None]) -> None:
    """Register the partial-shape refiners."""
    register(PartialFunctionalMapRefiner)
    register(LandmarkDistanceRefiner)
