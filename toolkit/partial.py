"""Partial matching: keep the mutually consistent matches, leave the rest unmatched.

The IQPs of Eq. 10 and 13 match every row (Eq. 12), so keypoints that have no counterpart (a
part cut away, a region glued onto another, a keypoint the other shape's detector missed) are
forced onto something. These pure functions run on any matcher's keypoint pairs:

1. :func:`border_distances`: how far each keypoint lies from a hole or boundary, so that
   keypoints on borders (scans have holes) are trusted less (:func:`border_trust`).
2. :func:`consistent_core`: the matches that agree with each other on distances. A game over
   the matches as strategies (replicator dynamics, Rodola et al. 2012) converges to the
   largest mutually consistent cluster; the relative scale ``dist_b / dist_a`` is then
   estimated from that cluster and the game played again at that scale, so a shape missing
   a third of its area (and so, at unit area, inflated by 1/sqrt(0.7)) is not penalised.
3. :func:`grow_from_core`: every other source keypoint is tried against every free target
   keypoint by its distances to the core matches (anchors); it is matched where those agree
   within ``tolerance``, and otherwise left unmatched with its reason.

:func:`filter_matches` runs the three and returns a :class:`PartialMatch`. The pipeline
applies it after the matcher when ``[partial] enabled = true``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse.csgraph as csgraph
from numpy.typing import NDArray

from ._arrays import readonly, set_frozen
from .errors import HiercorrError
from .mesh import Mesh
from .partial_detect import AUTO_AREA_RATIO, AUTO_BOUNDARY, AUTO_CUT_RATIO, AUTO_RIM_SHARE
from .partial_scale import LOCAL_BAND, LOCAL_BAND_RATIO
from .qap import replicator_dynamics
from .weld_basis import GLUED_WHOLE_RATIO

__all__ = [
    "UNMATCHED_REASONS",
    "PartialMatch",
    "border_distances",
    "border_trust",
    "consistency_payoff",
    "consistent_core",
    "relative_scale",
    "grow_from_core",
    "filter_matches",
    "filter_prepared",
    "PARTIAL_DEFAULTS",
    "orientation_inliers",
    "ROBUST_PRESET",
]

log = logging.getLogger(__name__)

UNMATCHED_REASONS: tuple[str, ...] = ("inconsistent", "no_consistent_target", "near_border", "not_assigned")
"""Why a source keypoint is left unmatched: ``inconsistent``, the matcher paired it but the pair
disagreed with the consistent core and growing found no other target; ``no_consistent_target``,
the matcher gave it no pair and growing found none; ``near_border``, it lies on a hole or
boundary border (trust below ``min_trust``) and was not grown; ``not_assigned``, the matcher
gave it no target and no filter ran (more source than target keypoints)."""


@dataclass(frozen=True, eq=False)
class PartialMatch:
    """Consistent keypoint pairs and the source keypoints left unmatched.

    Attributes
    ----------
    pairs : (p, 2) int64
        (source keypoint, target keypoint), one-to-one.
    from_core : (p,) bool
        True where the pair was a matcher pair kept by the consistency game, False where it
        was found again from the core's anchors.
    unmatched : (u,) int64
        Source keypoint indices with no pair.
    reasons : tuple of str
        One of :data:`UNMATCHED_REASONS` per unmatched keypoint.
    scale : float
        Estimated ratio of target to source distances (1 for shapes of one extent).
    """

    pairs: NDArray[np.int64]
    from_core: NDArray[np.bool_]
    unmatched: NDArray[np.int64]
    reasons: tuple[str, ...]
    scale: float

    def __post_init__(self) -> None:
        set_frozen(self, "pairs", readonly(np.asarray(self.pairs, dtype=np.int64).reshape(-1, 2)))
        set_frozen(self, "from_core", readonly(self.from_core, np.bool_))
        set_frozen(self, "unmatched", readonly(self.unmatched, np.int64))
        set_frozen(self, "reasons", tuple(self.reasons))
        if self.from_core.shape != (self.pairs.shape[0],) or len(self.reasons) != self.unmatched.size:
            raise HiercorrError("PartialMatch: from_core must have one entry per pair and reasons one per unmatched")


def border_distances(mesh: Mesh, vertices: NDArray[np.int64]) -> NDArray[np.float64]:
    """Edge-path distance from each of ``vertices`` to the nearest boundary vertex.

    Parameters
    ----------
    mesh : Mesh
    vertices : (k,) int64

    Returns
    -------
    (k,) float64
        ``+inf`` on a closed mesh (no boundary).
    """
    border = np.unique(mesh.edges[mesh.edge_face_counts == 1])  # vertices of one-face edges
    if border.size == 0:
        return np.full(len(vertices), np.inf)
    d = csgraph.dijkstra(mesh.adjacency, directed=False, indices=border, min_only=True)
    return np.asarray(d, dtype=np.float64)[np.asarray(vertices, dtype=np.int64)]


def border_trust(distance: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """Trust in a keypoint given its distance to a border: ``1 - exp(-(d / radius)^2)``.

    Parameters
    ----------
    distance : (k,) float64
        From :func:`border_distances` (unit-area units).
    radius : float
        Distance at which the trust reaches 0.63; 0 trusts every keypoint fully.

    Returns
    -------
    (k,) float64 in [0, 1]
    """
    d = np.asarray(distance, dtype=np.float64)
    if radius <= 0:
        return np.ones_like(d)
    with np.errstate(over="ignore"):
        return 1.0 - np.exp(-np.square(np.minimum(d, 1e6) / radius))


def consistency_payoff(pairs: NDArray[np.int64], dist_a: NDArray[np.float64], dist_b: NDArray[np.float64],
                       *, scale: float, sharpness: float, trust: NDArray[np.float64] | None = None
                       ) -> NDArray[np.float64]:
    """Payoff between matches: ``exp(-sharpness |scale dist_a - dist_b| / median(dist_b))``.

    Parameters
    ----------
    pairs : (p, 2) int64
    dist_a : (ka, ka) float64
    dist_b : (kb, kb) float64
    scale : float
        Ratio of target to source distances.
    sharpness : float
    trust : (ka,) float64, optional
        Per source keypoint; the payoff of two matches is multiplied by both trusts.

    Returns
    -------
    (p, p) float64
        Symmetric, nonnegative; zero on the diagonal and between matches sharing a keypoint.
    """
    i, j = pairs[:, 0], pairs[:, 1]
    da = scale * dist_a[np.ix_(i, i)]
    db = dist_b[np.ix_(j, j)]
    med = float(np.median(dist_b[np.triu_indices(dist_b.shape[0], 1)])) if dist_b.shape[0] > 1 else 1.0
    pay = np.exp(-sharpness * np.abs(da - db) / max(med, 1e-12))
    clash = (i[:, None] == i[None, :]) | (j[:, None] == j[None, :])
    pay[clash] = 0.0
    if trust is not None:
        t = trust[i]
        pay *= np.sqrt(t[:, None] * t[None, :])
    return pay


def relative_scale(pairs: NDArray[np.int64], dist_a: NDArray[np.float64], dist_b: NDArray[np.float64]) -> float:
    """Median ratio ``dist_b / dist_a`` over pairs of matches (1 if fewer than 2 matches)."""
    if len(pairs) < 2:
        return 1.0
    i, j = pairs[:, 0], pairs[:, 1]
    iu = np.triu_indices(len(pairs), 1)
    da = dist_a[np.ix_(i, i)][iu]
    db = dist_b[np.ix_(j, j)][iu]
    ok = da > 1e-9
    return float(np.median(db[ok] / da[ok])) if ok.any() else 1.0


def consistent_core(pairs: NDArray[np.int64], dist_a: NDArray[np.float64], dist_b: NDArray[np.float64], *,
                    sharpness: float, trust: NDArray[np.float64] | None = None, rounds: int = 2,
                    support: float = 1e-3) -> tuple[NDArray[np.bool_], float]:
    """The matches that agree with each other, and the relative scale they show.

    Parameters
    ----------
    pairs : (p, 2) int64
        Candidate matches (source keypoint, target keypoint).
    dist_a, dist_b : (ka, ka), (kb, kb) float64
        Keypoint distances of each shape.
    sharpness : float
        See :func:`consistency_payoff`.
    trust : (ka,) float64, optional
    rounds : int
        Games played; each after the first uses the scale estimated from the last core.
    support : float
        A match is in the core when its share exceeds ``support`` times the largest share.

    Returns
    -------
    keep : (p,) bool
    scale : float
    """
    p = len(pairs)
    if p < 3:
        return np.ones(p, dtype=bool), 1.0
    scale = 1.0
    keep = np.ones(p, dtype=bool)
    for _ in range(max(1, rounds)):
        x = replicator_dynamics(consistency_payoff(pairs, dist_a, dist_b, scale=scale, sharpness=sharpness, trust=trust),
                                max_iter=3000, tol=1e-12)
        keep = x > support * float(x.max())
        if keep.sum() >= 3:
            scale = relative_scale(pairs[keep], dist_a, dist_b)
    return keep, scale


def grow_from_core(core: NDArray[np.int64], dist_a: NDArray[np.float64], dist_b: NDArray[np.float64], *,
                   scale: float, tolerance: float, candidates: NDArray[np.bool_] | None = None
                   ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Match further source keypoints by their distances to the core's anchors.

    For source keypoint ``i`` and target keypoint ``j`` (both outside the core), the
    disagreement is the median over anchors ``(a, b)`` of
    ``|scale dist_a[i, a] - dist_b[j, b]| / median(dist_b)``; pairs are taken greedily, the
    smallest disagreement first, one-to-one, while it is below ``tolerance``.

    Parameters
    ----------
    core : (c, 2) int64
        Anchor matches.
    dist_a, dist_b : (ka, ka), (kb, kb) float64
    scale : float
    tolerance : float
        Largest accepted disagreement (a fraction of the median target distance).
    candidates : (ka, kb) bool, optional
        Pairs allowed (e.g. the descriptor's nearest targets); all when None.

    Returns
    -------
    pairs : (q, 2) int64
        New matches (none reuses a core keypoint).
    disagreement : (ka,) float64
        The best disagreement each source keypoint had (+inf for core keypoints).
    """
    ka, kb = dist_a.shape[0], dist_b.shape[0]
    best = np.full(ka, np.inf)
    if len(core) < 3:
        return np.zeros((0, 2), dtype=np.int64), best
    med = float(np.median(dist_b[np.triu_indices(kb, 1)]))
    free_a = np.setdiff1d(np.arange(ka), core[:, 0])
    free_b = np.setdiff1d(np.arange(kb), core[:, 1])
    if free_a.size == 0 or free_b.size == 0:
        return np.zeros((0, 2), dtype=np.int64), best
    ra = scale * dist_a[np.ix_(free_a, core[:, 0])]      # (fa, c)
    rb = dist_b[np.ix_(free_b, core[:, 1])]              # (fb, c)
    dis = np.median(np.abs(ra[:, None, :] - rb[None, :, :]), axis=2) / max(med, 1e-12)  # (fa, fb)
    if candidates is not None:
        dis = np.where(candidates[np.ix_(free_a, free_b)], dis, np.inf)
    best[free_a] = dis.min(axis=1)
    out: list[tuple[int, int]] = []
    order = np.argsort(dis, axis=None, kind="stable")
    used_a = np.zeros(free_a.size, dtype=bool)
    used_b = np.zeros(free_b.size, dtype=bool)
    for flat in order:
        r, c = divmod(int(flat), free_b.size)
        if dis[r, c] > tolerance:
            break
        if used_a[r] or used_b[c]:
            continue
        used_a[r] = used_b[c] = True
        out.append((int(free_a[r]), int(free_b[c])))
    return np.array(out, dtype=np.int64).reshape(-1, 2), best


MIRROR_RETRIES = 3
"""Cores :func:`filter_matches` plays again after finding a mirror image, before it settles for
the largest mirrored one."""

MIN_ORIENTATION_PAIRS = 10
"""The fewest pairs in a core for :func:`filter_matches` to judge its orientation: a thinner core
(parts with 60% removed by a single view keep 4-9 pairs, mostly wrong either way) is kept as
the blind filter keeps it (docs/calibration.md, "Fourteenth session")."""


def _mirrored(triples: tuple[NDArray[np.float64], NDArray[np.float64]], pairs: NDArray[np.int64]) -> bool:
    """True when ``pairs`` flip the orientation of their triples on the whole (a mirror image)."""
    from .consistency import orientation_agreement

    return orientation_agreement(triples, pairs[:, 0], pairs[:, 1]) < 0


def orientation_inliers(triples: tuple[NDArray[np.float64], NDArray[np.float64]],
                        pairs: NDArray[np.int64]) -> NDArray[np.bool_]:
    """The pairs that keep the surface's orientation with the others: a mixed answer (a limb or
    a side matched to its mirror image, the rest directly) loses its swapped pairs.

    A pair's support is the mean of ``T_s T_t`` over the triples it forms with two other pairs
    (:func:`hiercorr.consistency.orientation_agreement` restricted to its triples); while the
    lowest support is negative, that pair goes and the others' supports are updated. At least 3
    pairs stay.

    Parameters
    ----------
    triples : (T_a, T_b)
        The two shapes' triple orientation tables (``PreparedShape.triples``), antisymmetric.
    pairs : (m, 2) int64
        One-to-one pairs (source keypoint, target keypoint).

    Returns
    -------
    (m,) bool
        The pairs kept.
    """
    s, t = pairs[:, 0], pairs[:, 1]
    m = len(s)
    keep = np.ones(m, dtype=bool)
    if m < 4:
        return keep
    prod = triples[0][np.ix_(s, s, s)] * triples[1][np.ix_(t, t, t)]  # (m, m, m), symmetric in its last two
    total = prod.sum(axis=(1, 2))
    alive = m
    while alive > 3:
        support = np.where(keep, total, np.inf) / ((alive - 1) * (alive - 2))
        worst = int(np.argmin(support))
        if support[worst] >= 0:
            break
        keep[worst] = False
        alive -= 1
        total -= 2.0 * (prod[:, worst, :] * keep).sum(axis=1)  # its triples leave every sum
    return keep


def _one_to_one(pairs: NDArray[np.int64]) -> NDArray[np.int64]:
    """The pairs with no source or target keypoint repeated (first occurrence kept)."""
    _, first_a = np.unique(pairs[:, 0], return_index=True)
    p = pairs[np.sort(first_a)]
    _, first_b = np.unique(p[:, 1], return_index=True)
    return p[np.sort(first_b)]


def filter_matches(pairs: NDArray[np.int64], dist_a: NDArray[np.float64], dist_b: NDArray[np.float64], *,
                   sharpness: float, tolerance: float, grow: bool = True,
                   trust: NDArray[np.float64] | None = None, min_trust: float = 0.5,
                   candidates: NDArray[np.bool_] | None = None,
                   extra: NDArray[np.int64] | None = None, n_cores: int = 1,
                   triples: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None) -> PartialMatch:
    """Keep the consistent matches, find more from them, report the rest as unmatched.

    Parameters
    ----------
    pairs : (p, 2) int64
        The matcher's pairs (source keypoint, target keypoint).
    dist_a, dist_b : (ka, ka), (kb, kb) float64
        Keypoint distances (the prepared shapes' ``geodesics``).
    sharpness : float
        Consistency sharpness of the core game.
    tolerance : float
        Largest disagreement accepted when growing (see :func:`grow_from_core`).
    grow : bool
        Try the keypoints outside the core against the anchors.
    trust : (ka,) float64, optional
        Per source keypoint (:func:`border_trust`); keypoints below ``min_trust`` are not
        grown, and reported as ``"near_border"`` when left unmatched.
    min_trust : float
    candidates : (ka, kb) bool, optional
        Pairs growing may use.
    extra : (e, 2) int64, optional
        Further candidate matches the core game may choose from besides ``pairs`` (e.g. each
        source keypoint's nearest targets by descriptor), so that a core exists even when
        the matcher's answer is mostly wrong.
    n_cores : int
        Rival cores tried, each a game on the candidates earlier cores left; the one that
        (grown) matches the most keypoints is kept (a wrong but self-consistent core, e.g.
        on a shape with self-similar limbs, explains fewer keypoints than the right one).
    triples : (T_a, T_b), optional
        The two shapes' triple orientation tables (``PreparedShape.triples``). When given, a
        core of at least :data:`MIN_ORIENTATION_PAIRS` pairs that is a mirror image
        (:func:`hiercorr.consistency.orientation_agreement` below 0: distances and descriptors
        cannot tell a left/right swap, orientation can) is passed over and another core played
        on the candidates it left, up to :data:`MIRROR_RETRIES` times besides the ``n_cores``; a
        mirrored core is kept only when no other was found. From a core that is not, and again
        after growing, the pairs that swap the orientation against the rest are dropped
        (:func:`orientation_inliers`).

    Returns
    -------
    PartialMatch
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    ka = dist_a.shape[0]
    pool = pairs if extra is None else np.unique(np.concatenate([pairs, np.asarray(extra, np.int64).reshape(-1, 2)]), axis=0)
    allowed = candidates
    if trust is not None:
        allowed = np.ones((ka, dist_b.shape[0]), dtype=bool) if allowed is None else allowed.copy()
        allowed[trust < min_trust] = False
    best: tuple[int, NDArray[np.int64], NDArray[np.int64], float] | None = None
    mirrored: tuple[int, NDArray[np.int64], NDArray[np.int64], float] | None = None
    free = np.ones(len(pool), dtype=bool)
    direct = retries = 0
    while direct < max(1, n_cores):  # rival cores: the one that explains most keypoints wins
        if free.sum() < 3:
            break
        keep_f, sc = consistent_core(pool[free], dist_a, dist_b, sharpness=sharpness, trust=trust)
        idx = np.flatnonzero(free)[keep_f]
        free[idx] = False
        c = _one_to_one(pool[idx])
        judge = triples if len(c) >= MIN_ORIENTATION_PAIRS else None  # the tables, where they are read
        flipped = judge is not None and _mirrored(judge, c)
        if judge is not None and not flipped:  # a mixed core: its swapped pairs out before growing
            c = c[orientation_inliers(judge, c)]
        add = np.zeros((0, 2), dtype=np.int64)
        if grow and len(c) >= 3:
            add, _ = grow_from_core(c, dist_a, dist_b, scale=sc, tolerance=tolerance, candidates=allowed)
        if judge is not None and not flipped and len(add):
            keep = orientation_inliers(judge, np.concatenate([c, add]))
            c, add = c[keep[:len(c)]], add[keep[len(c):]]
        found = (len(c) + len(add), c, add, sc)
        if flipped:
            log.info("partial matching: a core of %d pairs is a mirror image; passed over", found[0])
            if mirrored is None or found[0] > mirrored[0]:
                mirrored = found
            retries += 1
            if retries > MIRROR_RETRIES:
                break
            continue
        direct += 1
        if best is None or found[0] > best[0]:
            best = found
    if best is None:
        best = mirrored
    if best is None:  # fewer than 3 candidates: nothing to test them against
        best = (len(pool), _one_to_one(pool), np.zeros((0, 2), dtype=np.int64), 1.0)
    _, core, added, scale = best
    out = np.concatenate([core, added])
    matched = np.zeros(ka, dtype=bool)
    matched[out[:, 0]] = True
    had = np.zeros(ka, dtype=bool)
    had[pairs[:, 0]] = True
    unmatched = np.flatnonzero(~matched)
    reasons = []
    for i in unmatched:
        if trust is not None and trust[i] < min_trust:
            reasons.append("near_border")
        elif had[i]:
            reasons.append("inconsistent")
        elif grow:
            reasons.append("no_consistent_target")
        else:
            reasons.append("not_assigned")
    log.info("partial matching: %d of %d matches consistent (scale %.3f), %d found from them, %d unmatched",
             len(core), len(pairs), scale, len(added), unmatched.size)
    return PartialMatch(pairs=out, from_core=np.r_[np.ones(len(core), bool), np.zeros(len(added), bool)],
                        unmatched=unmatched, reasons=tuple(reasons), scale=scale)


PARTIAL_DEFAULTS: dict[str, object] = {
    "enabled": "auto", "auto_area_ratio": AUTO_AREA_RATIO, "auto_cut_ratio": AUTO_CUT_RATIO,
    "auto_rim_share": AUTO_RIM_SHARE, "auto_boundary": AUTO_BOUNDARY, "sharpness": 3.0, "tolerance": 0.03, "grow": True,
    "descriptor_candidates": 5, "grow_candidates": 10, "n_cores": 1, "orientation": True, "border_radius": 0.05, "min_trust": 0.5,
    "area_ratio": "units", "rescale_descriptors": True, "refiner": "partial_geodesic", "weld_cut": True,
    "glued_refiner": "fmap", "glued_whole_ratio": GLUED_WHOLE_RATIO, "glued_snap_radius": 0.0,
    "glued_whole_filter": False, "swap": True, "swap_glued": True, "part_matcher": "flat", "local_band": LOCAL_BAND,
    "local_band_ratio": LOCAL_BAND_RATIO,
}
"""The ``[partial]`` config section (docs/paper-reading.md, "Issue 15", has the experiments):
``enabled``, ``true`` (``hiercorr match --partial``), ``false`` (the paper's behaviour) or
``"auto"``: per pair, when :func:`hiercorr.partial_detect.partial_evidence` finds a part (the
source has a boundary loop at least ``auto_boundary`` long and keeps at most ``auto_area_ratio``
of the target's area, or at most ``auto_cut_ratio`` with that loop holding ``auto_rim_share``
of its boundary) or glued contacts (the genera differ);
``sharpness`` of the consistency game per median keypoint distance (3: a left/right-mixed
core of a cut centaur, which 2 let through, splits, while TOPKIDS keeps its figure; 2 was the
third and fourth sessions' value: docs/paper-reading.md, "Issue 15, fifth session"); ``tolerance``, the largest
median disagreement with the anchors (a fraction of the median keypoint distance) when growing;
``descriptor_candidates``, each source keypoint's nearest targets by point descriptor that the
core game may choose from besides the matcher's pairs (0: the matcher's pairs only);
``grow_candidates``, the nearest targets by point descriptor that growing may pick from (0: any
target); ``n_cores``, rival cores tried (:func:`filter_matches`); ``orientation``, a core
that is a mirror image of the truth (its triples' orientations flipped) is passed over for
another, and the pairs of a core that flip their own triples are dropped; not on a pair whose
glued contacts were cut (the tangent frames follow the glued meshes' geodesics) (false: the
thirteenth session's filter, blind to reflections; docs/benchmarks.md, "Fourteenth session");
``border_radius``, the distance to a hole or boundary (unit-area units) at which a keypoint's
trust reaches 0.63; ``min_trust``, below which a keypoint is not matched by growing;
``area_ratio``, how the share of the target's area kept by the source is found before matching
(:data:`hiercorr.partial_scale.AREA_RATIO_SOURCES`: ``"units"``, from the areas in the user's
units, the source then expressed in the target's units; ``"none"``, the third session's mode);
``rescale_descriptors``, recompute the source's HKS / WKS at the target's times / energies
carried to the source (:func:`hiercorr.partial_scale.in_target_units`); ``refiner``, the
refiner plugin that replaces the default ``fmap`` in partial mode when the source is found to
be a part (an area ratio below 1; ``""`` keeps ``[refine]``); ``weld_cut``, cut the handles that
one shape has and the other lacks (glued contacts, :mod:`hiercorr.welds`) before its keypoint
distances and tree are used (false: the fifth session's mode; docs/paper-reading.md, "Issue 15,
sixth session"); ``glued_refiner``, the refiner plugin run on a glued pair that is still a whole
shape (it keeps at least ``glued_whole_ratio`` of the target's area, a closed or a larger source
counting as keeping all of it, as ``area_ratio = "units"`` reads it) on the meshes with those
handles cut, each with its own eigenpairs (:mod:`hiercorr.weld_basis`; ``""``: the eleventh
session's choice, ``refiner`` when the area ratio is below 1, else ``[refine]`` on the glued mesh);
``glued_snap_radius``, that refiner's ``snap_radius`` (seed snapping by WKS, which a cut band's
new rim changes near the weld; 0: none); ``glued_whole_filter``, whether a glued pair that is
still a whole shape (the smaller of the two keeps at least ``glued_whole_ratio`` of the larger's
area, whichever of the two is glued) goes through the consistency filter
(:func:`filter_matches`), which is made for parts, where a keypoint may have no counterpart: false
keeps the matcher's own pairs, whose consistency step already judged them (true: the fourteenth
session's; docs/calibration.md, "Fifteenth session"); ``swap``, with ``enabled = "auto"`` or ``true``, a target
that looks like a part of the source (:func:`hiercorr.partial_detect.partial_evidence`) is
matched the other way and the answer turned back (:mod:`hiercorr.swap`; false: matched as
given, with a warning under ``"auto"``); ``swap_glued``, under ``enabled = "auto"`` or ``true``, a
target with more handles than the source (glued contacts on the target; a source that is no
part) is matched the other way, the glued shape as the source as the glued pipeline expects, and
the answer turned back the same way (false: matched as given, the eighteenth session's; TOPKIDS
matched kid00 -> kidNN: dense 0.200 -> 0.105, docs/benchmarks.md, "Nineteenth session");
``part_matcher``, the matcher plugin of a source
that is a part of the target in partial mode (``"flat"``: one IQP over all keypoints, since
the part's decomposition tree does not follow the whole's; ``""``: ``[matching]``, the eleventh
session's; docs/calibration.md, "Twelfth session"); ``local_band``, a part in partial mode is
matched a second time on that share of its point descriptor's most local scales (on both shapes,
:func:`hiercorr.partial_scale.local_band`) and the answer with more consistent pairs kept (0: once,
on the whole descriptor, the twelfth session's; docs/calibration.md, "Thirteenth session"), where the
part keeps at most ``local_band_ratio`` of the target's area;
docs/paper-reading.md, "Issue 15, partial shapes (fourth session)", has the measurements."""


ROBUST_PRESET: dict[str, dict[str, object]] = {"partial": {"enabled": True}}
"""What ``hiercorr match --partial`` (alias ``--topology-robust``) and the ``robust`` bench
method apply over the user's configuration."""


def _tables(a: object, b: object) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Both prepared shapes' triple tables, or None when either lacks orientation frames."""
    ta, tb = getattr(a, "triples", None), getattr(b, "triples", None)
    return None if ta is None or tb is None else (ta, tb)


def filter_prepared(source: object, target: object, pairs: NDArray[np.int64],
                    settings: dict[str, object]) -> PartialMatch:
    """:func:`filter_matches` on two prepared shapes with the ``[partial]`` settings.

    Parameters
    ----------
    source, target : PreparedShape
    pairs : (p, 2) int64
        The matcher's pairs as keypoint indices.
    settings : dict
        A resolved ``[partial]`` section (:data:`PARTIAL_DEFAULTS`).

    Returns
    -------
    PartialMatch
    """
    from scipy.spatial.distance import cdist

    a, b = source, target
    ka, kb = len(a.keypoints), len(b.keypoints)  # type: ignore[attr-defined]
    n_cand = min(int(settings["descriptor_candidates"]), kb)  # type: ignore[call-overload]
    n_grow = min(int(settings["grow_candidates"]), kb)  # type: ignore[call-overload]
    extra = candidates = None
    if n_cand > 0 or 0 < n_grow < kb:  # each source keypoint's targets by point-descriptor distance
        order = np.argsort(cdist(a.point_descriptors.values, b.point_descriptors.values),  # type: ignore[attr-defined]
                           axis=1, kind="stable")
        if n_cand > 0:
            extra = np.column_stack([np.repeat(np.arange(ka), n_cand), order[:, :n_cand].ravel()])
        if 0 < n_grow < kb:
            candidates = np.zeros((ka, kb), dtype=bool)
            np.put_along_axis(candidates, order[:, :n_grow], True, axis=1)
    trust = None
    radius = float(settings["border_radius"])  # type: ignore[arg-type]
    if radius > 0:
        d = border_distances(a.mesh, a.keypoints.indices)  # type: ignore[attr-defined]
        if np.isfinite(d).any():
            trust = border_trust(d, radius)
    return filter_matches(pairs, a.geodesics, b.geodesics,  # type: ignore[attr-defined]
                          sharpness=float(settings["sharpness"]),  # type: ignore[arg-type]
                          tolerance=float(settings["tolerance"]),  # type: ignore[arg-type]
                          grow=bool(settings["grow"]), trust=trust,
                          min_trust=float(settings["min_trust"]),  # type: ignore[arg-type]
                          extra=extra, candidates=candidates,
                          n_cores=int(settings["n_cores"]),  # type: ignore[call-overload]
                          triples=_tables(a, b) if settings["orientation"] else None)
