"""Built-in matchers: hierarchical (Algorithm 2, the default) and the flat baseline.

The maths lives in :mod:`hiercorr.matching`; these classes hold and check parameters.
Calibrated defaults and the experiment that chose them: docs/calibration.md.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from threadpoolctl import ThreadpoolController

from hiercorr.consistency import CHOICES, ConsistencyParams, Tables
from hiercorr.hookspecs import hookimpl
from hiercorr.matching import Frames, MatchWeights, match_flat, match_trees
from hiercorr.params import check_bool, check_bool_or_auto, check_choice, check_float, check_int
from hiercorr.results import KeypointMatches

if TYPE_CHECKING:
    from hiercorr.prepared import PreparedShape
    from hiercorr.protocols import IQPSolver

__all__ = ["HierarchicalMatcher", "FlatMatcher"]


def _check_common(owner: str, leaf_alpha: float, leaf_beta: float, n_candidates: int,
                  normalize_descriptors: bool, max_distortion: float, consistency: bool,
                  trust_geodesic: float, trust_orientation: float) -> None:
    check_bool(owner, "consistency", consistency)
    check_float(owner, "trust_geodesic", trust_geodesic, low=0.0)
    check_float(owner, "trust_orientation", trust_orientation, low=0.0)
    check_float(owner, "leaf_alpha", leaf_alpha, low=0.0)
    check_float(owner, "leaf_beta", leaf_beta, low=0.0)
    check_int(owner, "n_candidates", n_candidates, low=1)
    check_bool(owner, "normalize_descriptors", normalize_descriptors)
    check_float(owner, "max_distortion", max_distortion, low=0.0)


_CONTROLLER: list[ThreadpoolController] = []  # made on the first match


def _one_thread() -> AbstractContextManager[object]:
    """``threadpoolctl.threadpool_limits(1)`` through one controller made on the first match:
    ``threadpool_limits`` looks up the loaded native libraries on every call, ~1-3 ms a match
    once numba and scipy are loaded (issue 13, fifth part). The BLAS libraries are loaded with
    numpy and scipy, before any match."""
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0].limit(limits=1)


def _frames(shape: "PreparedShape") -> Frames | None:
    return (shape.directions, shape.normals) if shape.has_orientation else None  # type: ignore[return-value]


def _triples(source: "PreparedShape", target: "PreparedShape") -> Tables | None:
    """The two shapes' triple tables, computed once a shape (by its preparation)."""
    a, b = source.triples, target.triples
    return None if a is None or b is None else (a, b)


def consistency_params(matcher: "HierarchicalMatcher | FlatMatcher") -> ConsistencyParams | None:
    """The consistency step's parameters of a built-in matcher (None with ``consistency``
    off); ``assignment_seeds = "auto"`` reads as true here, where nothing follows the matcher
    (a :class:`hiercorr.Pipeline` has made it definite by then)."""
    if not matcher.consistency:
        return None
    return ConsistencyParams(max_geodesic=matcher.trust_geodesic, max_orientation=matcher.trust_orientation,
                             seeds=matcher.seed_search, assignment_seeds=matcher.assignment_seeds is not False,
                             choice=matcher.hypothesis_choice)


@dataclass(frozen=True, kw_only=True)
class HierarchicalMatcher:
    """Hierarchical matching of two decomposition trees (Algorithm 2).

    Internal nodes are matched through the IQP of Eq. 10 over their children, leaves (or a
    leaf against an internal node) through the IQP of Eq. 13 over their keypoints; the result
    is the union of the leaf matches. Descriptor distances are divided by the median
    source-to-target descriptor distance (unit-free ``beta``), and each quadratic weight by
    ``n - 1`` for an IQP with ``n`` rows (``alpha`` weighs an assignment's mean distortion).

    Parameters
    ----------
    alpha : float
        Eq. 10 quadratic weight on ``|d_reg(t_i, t_i') - d_reg(s_j, s_j')|`` (unit-area units).
    beta : float
        Eq. 10 weight of the region descriptor (HKS) distance.
    gamma : float
        Eq. 10 weight of the area difference (fractions of the shape's area).
    leaf_alpha : float
        Eq. 13 quadratic weight on ``|d_g(t_i, t_i') - d_g(s_j, s_j')|`` (unit-area units).
    leaf_beta : float
        Eq. 13 weight of the point descriptor (WKS) distance.
    n_candidates : int
        In a leaf IQP each row may only take its ``n_candidates`` cheapest columns by linear
        cost (plus its column in the optimal linear assignment, which keeps it feasible).
    normalize_descriptors : bool
        Divide descriptor distances by the median source-to-target distance of the two shapes.
    max_distortion : float
        Outlier rule: drop matched pairs whose median geodesic distortion against the other
        matched pairs exceeds this (unit-area units); 0 turns it off.
    anchor_weight : float
        Weight of the consistency of a candidate pair with the medoids of the regions matched
        at the levels above (:func:`hiercorr.matching.anchor_costs`); 0 is the paper's method.
    leaf_scope : int
        A leaf match takes the target's keypoints from the region this many levels above the
        matched target node: 0 is the paper's method (the node itself); 1 (the parent) lets a
        source region that spans two target regions still find all its keypoints.
    leaf_margin : float
        With ``leaf_scope > 0``, a leaf match keeps of that region only the target keypoints
        within this geodesic distance (unit-area units) of the matched target node's own
        keypoints: the node and its neighbourhood (issue 13). 0 (the default) keeps the whole
        region; 0.1 proves every leaf IQP of the shared TOSCA sets optimal and matches TOPKIDS
        27x faster, but with the refinement the whole pipeline's error is 5-10% higher on every
        shared set (docs/benchmarks.md, "Third session").
    orientation_weight : float
        Weight of the surface-orientation terms (issue 11) in the IQPs of Eq. 10 and 13 and
        against the anchors: what tells the left leg from the right one; 0 is the paper's
        method (blind to reflections). Needs prepared shapes with orientation frames.
    n_references : int
        Matched anchor pairs (nearest the node being matched) that orientation is measured
        against.
    consistency : bool
        After the matching, drop the pairs that disagree with the consensus of the others
        (geodesic and orientation distortion) and match every remaining keypoint against the
        trusted pairs (:func:`hiercorr.consistency.refine_pairs`); False is the paper's method.
    trust_geodesic : float
        A pair is trusted (and a new pair accepted) when its geodesic distortion against the
        trusted pairs is at most this (unit-area units).
    trust_orientation : float
        ... and its mean orientation distortion (triple orientations, in [0, 2]) at most this.
    seed_search : bool
        Find the trusted pairs by spectral matching over the matcher's pairs and each
        keypoint's nearest targets by descriptor (:func:`hiercorr.consistency.consistent_seeds`);
        False trusts the matcher's pairs that agree with the others.
    assignment_seeds : bool or "auto"
        With ``seed_search``, search a second seed set around the optimal linear assignment of
        the point descriptors instead of the matcher's pairs, and grow it as a third answer: one
        that a coherent mistake of the tree (a region matched to the other side, pulling the
        first seed set into a mix) cannot reach
        (:attr:`hiercorr.consistency.ConsistencyParams.assignment_seeds`). False is the step
        before the twenty-first session. "auto" (the default): a :class:`hiercorr.Pipeline`
        turns it on when the matcher's pairs are the answer (``[refine] use = "none"``: sparse
        errors 25-36% lower on the shared TOSCA sets) and off before a refiner, which repairs
        the mixed answers itself and whose maps follow the pairs' fine accuracy, which the third
        answer does not improve, and off for a part in partial mode, where it turned one
        generated part grossly wrong (docs/calibration.md, "Twenty-first session"); the matcher
        called on its own reads it as true.
    hypothesis_choice : {"size", "margin"}
        Which of the consistency step's grown answers (from the matcher's pairs, from the seed sets)
        is kept: "margin" (the default) the larger sum of its pairs' margins within the two
        tolerances (an MSAC score: how many pairs and how well each fits); "size" the one with
        more pairs (the rule before the eighteenth session: higher sparse errors, the dense maps
        no better; :attr:`hiercorr.consistency.ConsistencyParams.choice`).
    """

    name: ClassVar[str] = "hierarchical"
    alpha: float = 1.0
    beta: float = 1.0
    gamma: float = 1.0
    leaf_alpha: float = 1.0
    leaf_beta: float = 1.0
    n_candidates: int = 4
    normalize_descriptors: bool = True
    max_distortion: float = 0.0
    anchor_weight: float = 1.0
    leaf_scope: int = 1
    leaf_margin: float = 0.0
    orientation_weight: float = 1.0
    n_references: int = 8
    consistency: bool = True
    trust_geodesic: float = 0.05
    trust_orientation: float = 0.3
    seed_search: bool = True
    assignment_seeds: bool | str = "auto"
    hypothesis_choice: str = "margin"

    def __post_init__(self) -> None:
        check_float(self.name, "anchor_weight", self.anchor_weight, low=0.0)
        check_float(self.name, "orientation_weight", self.orientation_weight, low=0.0)
        check_int(self.name, "n_references", self.n_references, low=1)
        check_int(self.name, "leaf_scope", self.leaf_scope, low=0)
        check_float(self.name, "leaf_margin", self.leaf_margin, low=0.0)
        check_float(self.name, "alpha", self.alpha, low=0.0)
        check_float(self.name, "beta", self.beta, low=0.0)
        check_float(self.name, "gamma", self.gamma, low=0.0)
        _check_common(self.name, self.leaf_alpha, self.leaf_beta, self.n_candidates,
                      self.normalize_descriptors, self.max_distortion, self.consistency,
                      self.trust_geodesic, self.trust_orientation)
        check_bool(self.name, "seed_search", self.seed_search)
        check_bool_or_auto(self.name, "assignment_seeds", self.assignment_seeds)
        check_choice(self.name, "hypothesis_choice", self.hypothesis_choice, CHOICES)

    @property
    def reads_triples(self) -> bool:
        """Whether matching reads the shapes' triple tables (orientation terms or the
        consistency step): :meth:`hiercorr.Pipeline.prepare` then computes them up front."""
        return self.orientation_weight > 0 or self.consistency

    def weights(self) -> MatchWeights:
        """The parameters as :class:`hiercorr.matching.MatchWeights`."""
        return MatchWeights(alpha=self.alpha, beta=self.beta, gamma=self.gamma,
                            leaf_alpha=self.leaf_alpha, leaf_beta=self.leaf_beta,
                            n_candidates=self.n_candidates,
                            normalize_descriptors=self.normalize_descriptors,
                            max_distortion=self.max_distortion, anchor_weight=self.anchor_weight,
                            leaf_scope=self.leaf_scope, leaf_margin=self.leaf_margin,
                            orientation_weight=self.orientation_weight,
                            n_references=self.n_references,
                            consistency=consistency_params(self))

    def match(self, source: "PreparedShape", target: "PreparedShape",
              solver: "IQPSolver") -> KeypointMatches:
        """Match the keypoints of ``source`` (transformed) to those of ``target`` (null).

        Returns
        -------
        KeypointMatches
            Pairs as indices into ``source.keypoints`` and ``target.keypoints``.
        """
        with _one_thread():  # small BLAS calls: threads only cost, worst on a loaded machine
            return match_trees(source.tree, target.tree, source.geodesics, target.geodesics,
                               source.point_descriptors.values, target.point_descriptors.values,
                               source.region_descriptors.values, target.region_descriptors.values,
                               solver.solve, self.weights(), frames_s=_frames(source),
                               frames_t=_frames(target),
                               triples=_triples(source, target) if self.reads_triples else None)


@dataclass(frozen=True, kw_only=True)
class FlatMatcher:
    """Flat baseline: one IQP of Eq. 13 over all keypoints of both shapes (no tree).

    Parameters
    ----------
    leaf_alpha : float
        Quadratic weight on ``|d_g(t_i, t_i') - d_g(s_j, s_j')|`` (unit-area units).
    leaf_beta : float
        Weight of the point descriptor (WKS) distance.
    n_candidates : int
        Each row may only take its ``n_candidates`` cheapest columns by linear cost (plus its
        column in the optimal linear assignment).
    normalize_descriptors : bool
        Divide descriptor distances by the median source-to-target distance.
    max_distortion : float
        Outlier rule as for ``hierarchical``; 0 turns it off.
    consistency : bool
        The consistency step of ``hierarchical`` (drop pairs against the consensus, re-match
        the rest against the trusted pairs); False is the plain flat IQP.
    trust_geodesic : float
        Geodesic tolerance of the consistency step (unit-area units), as for ``hierarchical``.
    trust_orientation : float
        Orientation tolerance of the consistency step, as for ``hierarchical``.
    seed_search : bool
        Spectral seed search of the consistency step, as for ``hierarchical``.
    assignment_seeds : bool or "auto"
        The second seed search of the consistency step, as for ``hierarchical``.
    hypothesis_choice : {"size", "margin"}
        How the consistency step picks its answer, as for ``hierarchical``.
    """

    name: ClassVar[str] = "flat"
    leaf_alpha: float = 1.0
    leaf_beta: float = 1.0
    n_candidates: int = 4
    normalize_descriptors: bool = True
    max_distortion: float = 0.0
    consistency: bool = True
    trust_geodesic: float = 0.05
    trust_orientation: float = 0.3
    seed_search: bool = True
    assignment_seeds: bool | str = "auto"
    hypothesis_choice: str = "margin"

    def __post_init__(self) -> None:
        _check_common(self.name, self.leaf_alpha, self.leaf_beta, self.n_candidates,
                      self.normalize_descriptors, self.max_distortion, self.consistency,
                      self.trust_geodesic, self.trust_orientation)
        check_bool(self.name, "seed_search", self.seed_search)
        check_bool_or_auto(self.name, "assignment_seeds", self.assignment_seeds)
        check_choice(self.name, "hypothesis_choice", self.hypothesis_choice, CHOICES)

    @property
    def reads_triples(self) -> bool:
        """Whether matching reads the shapes' triple tables (the consistency step)."""
        return self.consistency

    def match(self, source: "PreparedShape", target: "PreparedShape",
              solver: "IQPSolver") -> KeypointMatches:
        """Match all keypoints of ``source`` against all keypoints of ``target`` at once."""
        w = MatchWeights(alpha=0.0, beta=0.0, gamma=0.0, leaf_alpha=self.leaf_alpha,
                         leaf_beta=self.leaf_beta, n_candidates=self.n_candidates,
                         normalize_descriptors=self.normalize_descriptors,
                         max_distortion=self.max_distortion,
                         consistency=consistency_params(self))
        with _one_thread():
            return match_flat(source.geodesics, target.geodesics, source.point_descriptors.values,
                              target.point_descriptors.values, solver.solve, w, frames_s=_frames(source),
                              frames_t=_frames(target),
                              triples=_triples(source, target) if self.reads_triples else None)


@hookimpl
def hiercorr_register_matchers(register) -> None:
    """Register the built-in matchers."""
    register(HierarchicalMatcher)
    register(FlatMatcher)
