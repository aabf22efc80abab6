"""Refiners: turn the sparse hierarchical matches into a dense map of the working meshes.

``none`` is the paper's output (no dense map). ``fmap`` (the default) fits a functional map on
the prepared spectra with the matched keypoint pairs as landmark constraints (heat kernels
centred at each landmark, in the spectral basis, plus Laplacian commutativity), then grows it
by ZoomOut on evenly spread samples of both shapes; when part of that map reverses the
surface's orientation (a region sent onto its mirror twin), ZoomOut restarts from the part that
keeps it and from the part that reverses it (a clean whole-shape mirror is the symmetric
ambiguity; a map half on each side is the error). All this runs from two starts, the matcher's
target keypoints and the same targets snapped to the nearby vertex of nearest WKS
(:mod:`hiercorr.seeds`), and the start whose map has the smaller defect is kept. When that map
is the clean mirror image (most samples reversed), the target's own reflection
(:mod:`hiercorr.symmetry`) turns it into the direct map. Its
point-to-point map is then read for every working-mesh vertex of the source and sharpened by
ZoomOut steps on that dense map. Its constants and the experiments that chose them:
docs/paper-reading.md, "Issue 12" (and its third to seventh sessions).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from hiercorr.errors import ConfigError, DescriptorInputError, OrientationError, RefinementError
from hiercorr.fmap import (
    candidate_lists,
    fit_functional_map,
    functional_map_from_pointwise,
    grid_sample,
    landmark_coefficients,
    nearest_rows,
    pointwise_map,
    sample_spacing,
    sampled_pointwise_map,
    uncovered_share,
    zoomout,
)
from hiercorr.hookspecs import hookimpl
from hiercorr.orientation import map_orientation, outward_sign, sample_triangles
from hiercorr.params import check_bool, check_float, check_int, check_int_tuple
from hiercorr.plugins.spectral_descriptors import WaveKernelSignature
from hiercorr.seeds import snap_targets
from hiercorr.symmetry import reflection_map

if TYPE_CHECKING:
    from hiercorr.prepared import PreparedShape
    from hiercorr.results import KeypointMatches

__all__ = ["NoRefiner", "FunctionalMapRefiner", "landmark_vertices", "SpectralRefinerParameters"]

log = logging.getLogger(__name__)


def landmark_vertices(source: "PreparedShape", target: "PreparedShape",
                      matches: "KeypointMatches") -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Working-mesh vertices of the matched keypoint pairs: ``(source (M,), target (M,))``."""
    pairs = matches.pairs
    return (source.keypoints.indices[pairs.source].astype(np.int64),
            target.keypoints.indices[pairs.target].astype(np.int64))


@dataclass(frozen=True, kw_only=True)
class SpectralRefinerParameters:
    """The parameters every landmark-seeded functional-map refiner shares (``fmap``,
    ``partial_fmap``), their defaults and their checks; each refiner documents them."""

    k_init: int = 15
    k_final: int = 80
    step: int = 5
    n_times: int = 3
    time_min: float = 1.0
    time_max: float = 16.0
    w_lap: float = 1.0
    sample: int = 2000
    n_cells: int = 16

    def _check_spectral(self) -> str:
        """Validate the shared parameters; return the owner name for further checks.

        Raises
        ------
        ConfigError
            A parameter out of its range, ``k_final < k_init`` or ``time_max < time_min``.
        """
        owner = f"refiner {getattr(self, 'name', type(self).__name__)!r}"
        for name, value, low in (("k_init", self.k_init, 2), ("k_final", self.k_final, 2), ("step", self.step, 1),
                                 ("n_times", self.n_times, 1), ("sample", self.sample, 10),
                                 ("n_cells", self.n_cells, 1)):
            check_int(owner, name, value, low=low)
        check_float(owner, "time_min", self.time_min, low=0.0, closed="neither")
        check_float(owner, "time_max", self.time_max, low=0.0, closed="neither")
        check_float(owner, "w_lap", self.w_lap, low=0.0)
        if self.k_final < self.k_init:
            raise ConfigError(f"{owner}: k_final must be >= k_init ({self.k_init}), got {self.k_final}")
        if self.time_max < self.time_min:
            raise ConfigError(f"{owner}: time_max must be >= time_min ({self.time_min}), got {self.time_max}")
        return owner


@dataclass(frozen=True, eq=False)
class _Judge:
    """The defect of a map of the source samples (each one's target vertex): ``judge(m) ->
    (defect, share of samples on the minority orientation, orientation scores)``. The defect is
    that share plus the share of target samples no image comes near
    (:func:`hiercorr.fmap.uncovered_share`); with ``mirror_restarts`` the minority orientation is
    ``min(reversed, 1 - reversed)``, else the reversed share. The shapes' vertices and outward
    normals are kept for the refiner's later steps (the unmirror check reads the target's).

    Attributes
    ----------
    source, target : (n_a, 3), (n_b, 3) float64
        The working meshes' vertices.
    source_normals, target_normals : (n_a, 3), (n_b, 3) float64
        Their outward unit normals.
    samples, samples_b : (s_a,), (s_b,) int64
        The source's and the target's samples.
    source_side : ((s_a, k) int64, (s_a, k (k - 1) / 2) float64)
        :func:`hiercorr.orientation.sample_triangles` of the source samples (the same for every map).
    spacing : float
        :func:`hiercorr.fmap.sample_spacing` of the target samples.
    mirror_restarts : bool
    """

    source: NDArray[np.float64]
    source_normals: NDArray[np.float64]
    target: NDArray[np.float64]
    target_normals: NDArray[np.float64]
    samples: NDArray[np.int64]
    samples_b: NDArray[np.int64]
    source_side: tuple[NDArray[np.int64], NDArray[np.float64]]
    spacing: float
    mirror_restarts: bool

    def __call__(self, m: NDArray[np.int64]) -> tuple[float, float, NDArray[np.float64]]:
        score = map_orientation(self.source, self.source_normals, self.target, self.target_normals, self.samples, m,
                                source_side=self.source_side)
        wrong = float(np.mean(score < 0))
        if self.mirror_restarts:
            wrong = min(wrong, 1.0 - wrong)
        return wrong + uncovered_share(self.target, self.samples_b, m, self.spacing), wrong, score


@dataclass(frozen=True, kw_only=True)
class NoRefiner:
    """No refinement: the paper's sparse correspondences only (``MatchResult.dense`` is None)."""

    name: ClassVar[str] = "none"

    def refine(self, source: "PreparedShape", target: "PreparedShape",
               matches: "KeypointMatches") -> NDArray[np.int64] | None:
        """Return None: no dense map."""
        return None


@dataclass(frozen=True, kw_only=True)
class FunctionalMapRefiner(SpectralRefinerParameters):
    """Landmark-seeded functional map, then ZoomOut on samples (Melzi et al. 2019; Magnet and
    Ovsjanikov 2023).

    Parameters
    ----------
    k_init : int
        Basis size of the first functional map, fitted to the landmarks. 20 repairs tosca5k
        centaur1 (dense 0.072 -> 0.019; the set 0.0196 -> 0.0147) but loses on the SHREC'10-style
        set (168 pairs, dense 0.0178 -> 0.0212: shot noise, holes, micro-holes), so 15 stays
        (docs/paper-reading.md, "Issue 12, fifth session").
    k_final : int
        Basis size ZoomOut grows to (clipped to the prepared spectra's size).
    step : int
        Basis growth per ZoomOut iteration.
    n_times : int
        Heat-kernel diffusion times per landmark, geometric from ``time_min`` to ``time_max``.
    time_min : float
        Smallest diffusion time, times 1 / lambda_k_init of the source (dimensionless).
    time_max : float
        Largest diffusion time, in the same unit.
    w_lap : float
        Weight of Laplacian commutativity in the first fit (eigenvalues divided by the largest).
    sample : int
        Evenly spread samples per shape (one per voxel) for the ZoomOut iterations.
    n_cells : int
        Final extraction: each source vertex is compared with the target vertices of the
        ``n_cells`` samples nearest (in 3-D) to its best target sample.
    inlier_factor : float
        Landmark pairs whose residual under the first map exceeds this many times the median
        are dropped and the map refitted once; 0 keeps every pair.
    consensus : int
        Random landmark subsets tried (seeded, deterministic) to find the largest set of
        mutually consistent seed pairs before the fit; 0 fits on every pair. A pair is
        consistent with a map when, among the seed's target keypoints, the map sends its source
        keypoint nearest to its own target keypoint.
    consensus_size : int
        Pairs per random subset.
    pin_landmarks : bool
        Send each seed pair the consensus kept to its own target keypoint in the dense map
        (hard constraints); the pairs it dropped, and all pairs when False, are re-read from
        the spectral map.
    orientation_rounds : int
        Orientation checks of the dense map (:func:`hiercorr.orientation.map_orientation` on
        the ZoomOut samples). While more than ``reversed_share`` of the samples see their
        orientation reversed (a region sent onto its mirror twin), ZoomOut is restarted from
        the samples whose orientation is kept (score > ``trusted_orientation``), once per size
        in ``restart_k``; the restart with the smallest defect (share of reversed source
        samples plus share of target samples no image comes near,
        :func:`hiercorr.fmap.uncovered_share`) replaces the map if its defect is smaller.
        0 turns the check off (the second session's refiner).
    reversed_share : float
        Share of reversed samples (orientation score < 0) a map may keep without a new round.
        Ground-truth maps of TOSCA reverse 0.3-0.7% of the samples, good refined maps 7-13%,
        maps with a region on its mirror twin 35-37% (docs/paper-reading.md, "Issue 12, third
        session").
    trusted_orientation : float
        Samples whose orientation score exceeds this seed the restart.
    restart_k : tuple of int
        Basis sizes of the functional maps fitted, by least squares, to the map on the trusted
        samples before ZoomOut runs again, one restart each (the one with the smallest defect
        is kept): small, so that the trusted part decides the whole shape (a large basis can fit
        the reversed region separately and keeps it). Neither size alone repairs every pair.
    mirror_restarts : bool
        Also restart from the samples whose orientation is reversed (score <
        ``-trusted_orientation``): the hypothesis that the seed is mostly a whole-shape mirror
        (the symmetric ambiguity of a bilaterally symmetric shape, which the SHREC'10 protocol
        accepts). The defect then counts the minority orientation, ``min(reversed, 1 -
        reversed)``, so a clean mirror map beats a map half on each side. False: only
        orientation-keeping restarts, judged by the reversed share (the third session's refiner).
    restart_judge_k : int
        The restarts are grown by ZoomOut to this basis size and compared there; only the best
        one is grown on to ``k_final`` and judged against the current map (ZoomOut's cost per
        iteration grows with the basis size, so judging small takes about a third of the time).
        0 (or >= ``k_final``) grows every restart to ``k_final``, as the third session did.
    polish_k : tuple of int
        After the final extraction, ZoomOut steps on the dense map itself: for each size (in
        increasing order, clipped to the spectra), the functional map is fitted by least
        squares to the map of every source vertex and the map read again (with the same
        candidate lists). Steps above ``k_final`` add detail the samples cannot carry; each
        step searches around the last map's image (the 16 cells of the sample nearest it), no
        coarse search. (120, 160) needs the prepared basis of ``[spectrum] refine_eigenpairs =
        160``: dense error 0.0209 -> 0.0196 on tosca5k (10 of 11 pairs better) and 0.0164 ->
        0.0145 on tosca (16 of 17) against the fourth session's (90, 100) on 100 eigenpairs
        (docs/paper-reading.md, "Issue 12, fifth session"). () turns it off (the third
        session's refiner).
    adjoint : bool
        Read point-to-point maps in ZoomOut's adjoint form (rows of ``Phi_a`` against rows of
        ``Phi_b C^T``); False reads the direct form (rows of ``Phi_a C`` against ``Phi_b``), the
        second session's refiner, measured worse on whole shapes (4x on good seeds) and on
        partial ones too (docs/paper-reading.md, "Issue 12, third session").
    snap_radius : float
        Seed snapping: a second start whose seed targets are moved to the vertex within this
        3-D radius (unit-area working meshes) whose WKS is nearest the source keypoint's
        (:func:`hiercorr.seeds.snap_targets`; the descriptors' eigenpairs, Aubry et al.'s 100
        energies and width 6). Both starts (the matcher's targets and the snapped ones) run the
        consensus, the first ZoomOut and the orientation rounds; the one with the smaller defect
        is extracted, polished and pinned. Under noise, holes and resampling the matcher's
        target keypoints sit 0.05-0.08 from the true images, and a fit to them can put whole
        regions on the wrong side. 0 turns it off (the fifth session's refiner). 0.03 and the
        two-start rule: docs/paper-reading.md, "Issue 12, sixth session".
    polish_area_weights : bool
        Fit each polish step by least squares weighted by the source vertices' areas (the lumped
        mass the basis is orthonormal in, so that a finely meshed region does not count more
        than its area). Dense error: tosca5k 0.01482 -> 0.01463 (8 of 11 pairs better), the
        SHREC'10-style set 0.0158 -> 0.0156 (168 pairs, 84 better and 44 worse; wolf + centaur
        0.01371 -> 0.01354, dog + horse 0.01790 -> 0.01765), tosca 0.01452 -> 0.01461 (9 of 17
        better), TOPKIDS level; weighting the samples' ZoomOut as well was worse
        (docs/paper-reading.md, "Issue 12, seventh session"). False: unweighted, the sixth
        session's refiner.
    threads : int
        Threads for the two starts (at most the machine's cores), each with one BLAS thread; the
        map is the same to the bit for any value (the starts are independent and compared in
        order). 2: 0.72-0.80 s a pair against 0.93-1.05 s with 1 (four tosca pairs at 10k
        vertices, timed alone: docs/benchmarks.md, "Seventh session").
    unmirror : bool
        When the chosen map reverses the orientation of more than half the samples (the clean
        mirror image of the truth on a bilaterally symmetric pair: every left limb on the right
        one, which SHREC'10's protocol scores as right), find the target's reflection
        (:func:`hiercorr.symmetry.reflection_map`), send the map through it, refit at
        ``unmirror_k`` and grow by ZoomOut again: the direct map. False keeps the mirror (the
        sixteenth session's refiner). Mirrored dense maps: tosca 1 of 17 -> 0, tosca5k 2 of 11
        -> 0, TOPKIDS 3 of 15 -> 1 (kid15, a failing glued pair the partial refiner maps),
        docs/benchmarks.md, "Seventeenth session".
    unmirror_score : float
        The reflection must reverse at least this much more of the samples than it leaves
        uncovered (``Reflection.score``; 0.78-0.90 on TOSCA's and TOPKIDS' null shapes).
    unmirror_signature : float
        ... and change the heat kernel signature by at most this much
        (:func:`hiercorr.symmetry.signature_error` at the refiner's 2000 samples: 0.0002-0.0018 on
        TOSCA wolf0, cat0, horse0, gorilla1, tosca5k centaur0 and TOPKIDS kid00; 0.14-0.22 on
        generated parts without a mirror symmetry, a cat and a horse with a ball removed and a dog
        view; 0.0005-0.006 on plane cuts, which keep it). Coarse toy meshes sit higher (a
        symmetric 600-sample blob 0.02, an asymmetric one 0.16): 0.05 leaves a margin both ways.
    unmirror_k : int
        Basis size of the functional map refitted to the reflected map before ZoomOut grows it.
        Dense error of the turned maps (tosca cat2, tosca5k centaur1 and centaur2, where 15, 25
        and 40 were tried; checked on TOPKIDS kid09 and kid11): 40 at least as good as 25 on each,
        and 15 worst (kid09 stays a mirror at 15: its defect rises by 0.08).
    unmirror_tolerance : float
        The turned map is kept when its defect (the orientation rounds' judge) is at most this
        much above the mirror's and it keeps the orientation of most samples. Turning moved the
        defect by -0.156 to +0.053 on the 15 mirrored pairs of tosca, tosca5k, TOPKIDS and the
        SHREC'10-style set (+0.017 on the README's example); at 0.05 the two centaur micro-hole
        pairs at +0.051 and +0.053 stayed mirrors, though turned they are better (dense 0.0130 ->
        0.0077 with the flip). No turned map was worse than its mirror by more than 0.0008.
    """

    name: ClassVar[str] = "fmap"
    inlier_factor: float = 0.0
    consensus: int = 300
    consensus_size: int = 4
    pin_landmarks: bool = True
    orientation_rounds: int = 1
    reversed_share: float = 0.05
    trusted_orientation: float = 0.5
    restart_k: tuple[int, ...] = (4, 6)
    mirror_restarts: bool = True
    restart_judge_k: int = 40
    polish_k: tuple[int, ...] = (120, 160)
    adjoint: bool = True
    snap_radius: float = 0.03
    threads: int = 2
    polish_area_weights: bool = True
    unmirror: bool = True
    unmirror_score: float = 0.6
    unmirror_signature: float = 0.05
    unmirror_k: int = 40
    unmirror_tolerance: float = 0.1

    def __post_init__(self) -> None:
        owner = self._check_spectral()
        check_float(owner, "inlier_factor", self.inlier_factor, low=0.0)
        check_int(owner, "consensus", self.consensus, low=0)
        check_int(owner, "consensus_size", self.consensus_size, low=2)
        check_bool(owner, "pin_landmarks", self.pin_landmarks)
        check_int(owner, "orientation_rounds", self.orientation_rounds, low=0)
        check_float(owner, "reversed_share", self.reversed_share, low=0.0, high=1.0)
        check_float(owner, "trusted_orientation", self.trusted_orientation, low=-1.0, high=1.0)
        object.__setattr__(self, "restart_k", check_int_tuple(owner, "restart_k", self.restart_k, low=1))
        check_bool(owner, "mirror_restarts", self.mirror_restarts)
        check_int(owner, "restart_judge_k", self.restart_judge_k, low=0)
        object.__setattr__(self, "polish_k", check_int_tuple(owner, "polish_k", self.polish_k, low=2,
                                                                allow_empty=True))
        check_bool(owner, "adjoint", self.adjoint)
        check_float(owner, "snap_radius", self.snap_radius, low=0.0)
        check_int(owner, "threads", self.threads, low=1)
        check_bool(owner, "polish_area_weights", self.polish_area_weights)
        check_bool(owner, "unmirror", self.unmirror)
        check_float(owner, "unmirror_score", self.unmirror_score, low=-1.0, high=1.0)
        check_float(owner, "unmirror_signature", self.unmirror_signature, low=0.0)
        check_int(owner, "unmirror_k", self.unmirror_k, low=2)
        check_float(owner, "unmirror_tolerance", self.unmirror_tolerance, low=0.0)

    def refine(self, source: "PreparedShape", target: "PreparedShape",
               matches: "KeypointMatches") -> NDArray[np.int64]:
        """Return ``(n_source_working,) int64``: a target working-mesh vertex per source vertex.

        Raises
        ------
        RefinementError
            With no matched pair to seed from, or spectra too small for ``k_init``.
        """
        pa, pb = landmark_vertices(source, target, matches)
        if pa.size == 0:
            raise RefinementError("the fmap refiner needs at least one matched pair as a seed, got none")
        sa, sb = source.refine_spectrum, target.refine_spectrum  # the larger basis, computed on first use
        kmax = min(sa.k, sb.k)
        if kmax < 2:
            raise RefinementError(f"the fmap refiner needs spectra of >= 2 eigenpairs, got {sa.k} and {sb.k}")
        k0, kf = min(self.k_init, kmax), min(self.k_final, kmax)
        phi_a, phi_b = sa.eigenvectors, sb.eigenvectors
        with threadpool_limits(1):  # one BLAS thread: the same answer and time on any machine load
            samp_a = grid_sample(source.mesh.vertices, self.sample)
            samp_b = grid_sample(target.mesh.vertices, self.sample)
            rows_a, rows_b = phi_a[samp_a], phi_b[samp_b]  # the bases at the samples, gathered once

            def grow(c: NDArray[np.float64], to: int = kf) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
                """ZoomOut on the samples up to size ``to``: C and each source sample's target sample."""
                c = zoomout(c, rows_a, rows_b, max(to, c.shape[0]), self.step, adjoint=self.adjoint)
                return c, samp_b[pointwise_map(c, rows_a, rows_b, self.adjoint)]

            def restart(images: NDArray[np.int64], trusted: NDArray[np.bool_],
                        k: int) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
                k = min(k, kf)
                src = samp_a[trusted]
                judge_k = self.restart_judge_k if 0 < self.restart_judge_k < kf else kf
                return grow(functional_map_from_pointwise(phi_a[src, :k], phi_b[images[trusted], :k]), judge_k)

            starts = [pb]
            snapped = self._snapped(source, target, pa, pb)
            if not np.array_equal(snapped, pb):
                starts.append(snapped)
            judge = self._judge(source, target, samp_a, samp_b) if len(starts) > 1 or self.orientation_rounds else None

            def run(targets: NDArray[np.int64]) -> tuple[float, NDArray[np.float64], bool, NDArray[np.bool_],
                                                         NDArray[np.float64] | None]:
                """One start: consensus, first ZoomOut, orientation rounds; (defect, C, restarted, kept,
                the samples' orientation scores under C, None without a judge)."""
                fit, keep = self._initial_map(pa, targets, sa.eigenvalues, sb.eigenvalues, phi_a, phi_b, k0)
                c, images = grow(fit(keep))
                restarted, defect, score = False, 0.0, None
                if judge is not None:
                    judged = judge(images)
                    defect, score = judged[0], judged[2]
                    if self.orientation_rounds > 0:
                        c, restarted, defect, score = self._orientation_rounds(judge, judged, samp_a, c, images,
                                                                               restart, grow)
                return defect, c, restarted, keep, score

            workers = min(self.threads, len(starts), os.cpu_count() or 1)
            if workers > 1:  # independent starts, one BLAS thread each: the same bits as one after the other
                with ThreadPoolExecutor(max_workers=workers) as pool:
                    runs = list(pool.map(run, starts))
            else:
                runs = [run(targets) for targets in starts]
            best: tuple[float, NDArray[np.float64], bool, NDArray[np.int64], NDArray[np.bool_],
                        NDArray[np.float64] | None] | None = None
            for targets, (defect, c, restarted, keep, score) in zip(starts, runs):  # the first smallest defect wins
                if len(starts) > 1:
                    log.debug("fmap refiner: start from the %s targets: defect %.3f",
                              "snapped" if targets is snapped else "matcher's", defect)
                if best is None or defect < best[0]:
                    best = (defect, c, restarted, targets, keep, score)
            assert best is not None  # starts is never empty
            defect, c, restarted, pb, keep, score = best
            if self.unmirror and judge is not None and score is not None:
                c, flipped = self._unmirror(target, judge, defect, score, c, rows_a, rows_b, grow)
                restarted = restarted or flipped
            cand = candidate_lists(target.mesh.vertices, samp_b, self.n_cells)
            out = sampled_pointwise_map(c, phi_a, phi_b, samp_b, cand, self.adjoint)
            if self.polish_k:
                near = cKDTree(target.mesh.vertices[samp_b])
                weights = source.mesh.vertex_areas if self.polish_area_weights else None  # the basis' inner product
            for k in sorted({min(k, kmax) for k in self.polish_k}):  # ZoomOut steps on every source vertex,
                c = functional_map_from_pointwise(phi_a[:, :k], phi_b[out, :k], weights)  # searched around the
                start = np.asarray(near.query(target.mesh.vertices[out])[1], dtype=np.int64)  # last map's image
                out = sampled_pointwise_map(c, phi_a, phi_b, samp_b, cand, self.adjoint, start=start)
        if restarted:  # trust only the seed pairs the new map agrees with (3-D, within 5% of sqrt(area))
            xb = target.mesh.vertices
            keep = keep & (np.linalg.norm(xb[out[pa]] - xb[pb], axis=1) <= 0.05 * np.sqrt(target.mesh.area))
        if self.pin_landmarks:  # only the pairs the consensus kept: the others are re-read
            out[pa[keep]] = pb[keep]
        return out

    def _judge(self, source: "PreparedShape", target: "PreparedShape", samples: NDArray[np.int64],
               samples_b: NDArray[np.int64]) -> "_Judge":
        """The judge of this pair's maps of the source samples (:class:`_Judge`)."""
        xa, xb = source.mesh.vertices, target.mesh.vertices
        na = source.mesh.vertex_normals * outward_sign(xa, source.mesh.faces)
        nb = target.mesh.vertex_normals * outward_sign(xb, target.mesh.faces)
        return _Judge(xa, na, xb, nb, samples, samples_b, sample_triangles(xa, na, samples),
                      sample_spacing(xb, samples_b), self.mirror_restarts)

    def _orientation_rounds(self, judge: "_Judge",
                            judged: tuple[float, float, NDArray[np.float64]], samples: NDArray[np.int64],
                            c: NDArray[np.float64], images: NDArray[np.int64],
                            restart: Callable[[NDArray[np.int64], NDArray[np.bool_], int],
                                              tuple[NDArray[np.float64], NDArray[np.int64]]],
                            finish: Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.int64]]]
                            ) -> tuple[NDArray[np.float64], bool, float, NDArray[np.float64]]:
        """Restart ZoomOut from the part of the map that keeps the orientation (and, with
        ``mirror_restarts``, from the part that reverses it), and keep a restart when it lowers
        the map's defect (``judge``; ``judged`` is the current map's), judged on the samples
        (``images``: each source sample's target sample). The restarts are compared at
        ``restart_judge_k`` (``restart``); the best is grown to the final size (``finish``) and
        judged again against the current map. Return the functional map, whether a restart
        replaced it, its defect and the samples' orientation scores under it."""
        defect, reversed_now, score = judged
        restarted = False
        for _ in range(self.orientation_rounds):
            if reversed_now <= self.reversed_share:
                break
            seeds = [score > self.trusted_orientation]
            if self.mirror_restarts:
                seeds.append(score < -self.trusted_orientation)
            best: tuple[float, float, NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]] | None = None
            for trusted in seeds:
                for k in self.restart_k:
                    if int(trusted.sum()) < 3 * k:
                        continue
                    new_c, new_images = restart(images, trusted, k)
                    judged = judge(new_images)
                    log.debug("fmap refiner: restart at k=%d from %d of %d samples: defect %.3f -> %.3f "
                              "(minority orientation %.3f -> %.3f)", k, int(trusted.sum()), samples.size, defect,
                              judged[0], reversed_now, judged[1])
                    if best is None or judged[0] < best[0]:
                        best = (*judged, new_c, new_images)
            if best is not None and best[3].shape[0] < c.shape[0]:  # judged small: grow the winner, judge again
                new_c, new_images = finish(best[3])
                best = (*judge(new_images), new_c, new_images)
                log.debug("fmap refiner: the best restart grown to k=%d: defect %.3f (minority orientation %.3f)",
                          new_c.shape[0], best[0], best[1])
            if best is None or best[0] >= defect:
                break
            defect, reversed_now, score, c, images = best
            restarted = True
        return c, restarted, defect, score

    def _unmirror(self, target: "PreparedShape",
                  judge: "_Judge", defect: float,
                  score: NDArray[np.float64], c: NDArray[np.float64], rows_a: NDArray[np.float64],
                  rows_b: NDArray[np.float64],
                  grow: Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.int64]]]
                  ) -> tuple[NDArray[np.float64], bool]:
        """Turn a map that reverses the orientation of most samples (the clean mirror image of
        the truth on a symmetric pair) into the direct one: the target's reflection
        (:func:`hiercorr.symmetry.reflection_map`) after the map, refitted at ``unmirror_k`` and
        grown again by ZoomOut. Kept when the reflection is clean (score >= ``unmirror_score``,
        signature error <= ``unmirror_signature``),
        the new map keeps most samples' orientation and its defect is at most
        ``unmirror_tolerance`` above the mirror's (``defect`` and ``score``: the judge's of ``c``).
        Return the functional map and whether it changed."""
        reversed_now = float(np.mean(score < 0))
        if reversed_now <= 0.5:
            return c, False
        at = pointwise_map(c, rows_a, rows_b, self.adjoint)  # positions in the target samples
        k = min(self.k_final, rows_a.shape[1], rows_b.shape[1])
        xb, nb, samples_b = judge.target, judge.target_normals, judge.samples_b
        try:  # once per target (a template met by many sources): kept beside its refine basis
            refl = target.basis.memo(target, ("reflection", self.sample, k), lambda: reflection_map(
                xb, nb, samples_b, rows_b[:, :k], target.refine_spectrum.eigenvalues, k_final=min(40, k)))
        except OrientationError as err:  # too small a basis or too few samples: keep the map
            log.info("fmap refiner: the mirror map stays (%s)", err)
            return c, False
        if refl.score < self.unmirror_score or refl.signature_error > self.unmirror_signature:
            log.warning("fmap refiner: the dense map reverses the orientation of %.2f of the samples (a mirror "
                        "image), and the target shows no clean reflection to turn it by (score %.3f, unmirror_score "
                        "%g; signature error %.4f, unmirror_signature %g): kept as it is", reversed_now, refl.score,
                        self.unmirror_score, refl.signature_error, self.unmirror_signature)
            return c, False
        k0 = min(self.unmirror_k, k)
        new_c, images = grow(functional_map_from_pointwise(rows_a[:, :k0], rows_b[refl.images[at], :k0]))
        new_defect, _, new_score = judge(images)
        kept = float(np.mean(new_score < 0)) < 0.5 and new_defect <= defect + self.unmirror_tolerance
        (log.info if kept else log.warning)(
            "fmap refiner: the map reverses %.2f of the samples; through the target's reflection (score %.3f) it "
            "reverses %.2f, defect %.3f -> %.3f: %s", reversed_now, refl.score, float(np.mean(new_score < 0)), defect,
            new_defect, "turned direct" if kept else "the mirror image kept (the turned map was worse)")
        return (new_c, True) if kept else (c, False)

    def _snapped(self, source: "PreparedShape", target: "PreparedShape", pa: NDArray[np.int64],
                 pb: NDArray[np.int64]) -> NDArray[np.int64]:
        """The seeds' target vertices moved by :func:`hiercorr.seeds.snap_targets` (the ``wks``
        descriptor plugin with its defaults, Aubry et al.'s 100 energies and width 6, at the
        descriptors' eigenpairs)."""
        if self.snap_radius == 0:
            return pb
        wks = WaveKernelSignature()

        def signatures(shape: "PreparedShape") -> Callable[[NDArray[np.int64]], NDArray[np.float64]]:
            return lambda rows: wks.compute(shape.descriptor_spectrum, rows).values

        try:
            return snap_targets(signatures(source)(pa), signatures(target), target.mesh.vertices, pb,
                                self.snap_radius)
        except DescriptorInputError as err:  # a spectrum the WKS cannot be read from: one start
            log.info("fmap refiner: no seed snapping (%s)", err)
            return pb

    def _initial_map(self, pa: NDArray[np.int64], pb: NDArray[np.int64], lam_a: NDArray[np.float64],
                     lam_b: NDArray[np.float64], phi_a: NDArray[np.float64], phi_b: NDArray[np.float64],
                     k0: int) -> tuple[Callable[[NDArray[np.bool_]], NDArray[np.float64]], NDArray[np.bool_]]:
        """The fit of a landmark-constrained functional map of size k0 to a subset of the seed
        pairs, and the subset the consensus (and the inlier test) kept."""
        unit = 1.0 / max(float(lam_a[k0 - 1]), 1e-12)
        times = unit * np.geomspace(self.time_min, self.time_max, self.n_times)
        # every landmark's heat-kernel columns once (each column is normalised on its own): column
        # ti * M + j is landmark j at time ti, the order landmark_coefficients gives a subset
        cols_a = landmark_coefficients(lam_a[:k0], phi_a[pa, :k0], times)
        cols_b = landmark_coefficients(lam_b[:k0], phi_b[pb, :k0], times)
        offsets = np.arange(times.size)[:, None] * pa.size

        def fit_rows(rows: NDArray[np.int64]) -> NDArray[np.float64]:
            """Maps fitted to the seed pairs ``rows``: (p,) sorted gives (k0, k0), (R, p) gives (R, k0, k0)."""
            cix = (offsets + rows[..., None, :]).reshape(*rows.shape[:-1], -1)
            desc_a, desc_b = np.moveaxis(cols_a[:, cix], 0, -2), np.moveaxis(cols_b[:, cix], 0, -2)
            return fit_functional_map(desc_a, desc_b, lam_a[:k0], lam_b[:k0], self.w_lap)

        def fit(keep: NDArray[np.bool_]) -> NDArray[np.float64]:
            return fit_rows(np.flatnonzero(keep))

        keep = np.ones(pa.size, dtype=bool)
        if self.consensus > 0 and pa.size > self.consensus_size:
            keep = self._consensus(pa, pb, phi_a, phi_b, k0, fit_rows)
        if self.inlier_factor > 0 and pa.size >= 8:
            c0 = fit(keep)
            res = np.linalg.norm(phi_a[pa, :k0] @ c0 - phi_b[pb, :k0], axis=1)
            inliers = res <= self.inlier_factor * float(np.median(res))
            if 4 <= int(inliers.sum()) < pa.size:
                log.debug("fmap refiner: refitting on %d of %d landmark pairs", int(inliers.sum()), pa.size)
                keep = inliers
        return fit, keep

    def _consensus(self, pa: NDArray[np.int64], pb: NDArray[np.int64], phi_a: NDArray[np.float64],
                   phi_b: NDArray[np.float64], k0: int, fit_rows: Callable[[NDArray[np.int64]], NDArray[np.float64]]
                   ) -> NDArray[np.bool_]:
        """The largest set of seed pairs consistent with a map fitted on a random subset (the
        subsets' maps fitted in one stacked solve)."""
        rng = np.random.default_rng(0)
        subsets = np.sort([rng.choice(pa.size, size=self.consensus_size, replace=False)
                           for _ in range(self.consensus)], axis=1)
        maps = fit_rows(subsets)
        emb_a, emb_b = phi_a[pa, :k0], phi_b[pb, :k0]
        own = np.arange(pa.size)
        best = np.ones(pa.size, dtype=bool)
        best_count = -1
        for c in maps:
            consistent = nearest_rows(emb_a, emb_b @ c.T) == own  # the adjoint form, as fmap reads maps
            count = int(consistent.sum())
            if count > best_count:
                best, best_count = consistent, count
        if best_count < self.consensus_size:
            return np.ones(pa.size, dtype=bool)
        log.debug("fmap refiner: %d of %d seed pairs are consistent", best_count, pa.size)
        return best


@hookimpl
def hiercorr_register_refiners(register: Callable[[type], None]) -> None:
    """Register the built-in refiners."""
    register(NoRefiner)
    register(FunctionalMapRefiner)
