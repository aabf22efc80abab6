"""Seed localisation: each matched target keypoint moved to the nearby vertex that looks most like
its source keypoint.

The matcher pairs keypoints detected on each shape on their own, so a right pair's target
keypoint lies where the detector fired, not at the exact image of the source keypoint: under
noise, holes or a new sampling the two are often 0.05-0.08 x sqrt(area) apart (about half the
keypoint spacing). A functional map fitted to such seeds inherits the offsets, and ZoomOut can
turn them into whole regions on the wrong side (issue 12, sixth session: on the SHREC'10-style
set, the same source seeds with exact targets give dense errors 2-5x lower). :func:`snap_targets`
moves each target to the vertex within a small 3-D radius whose point signature (the WKS, from
the prepared spectrum) is nearest the source keypoint's; its radius and the experiment that chose
it: docs/paper-reading.md, "Issue 12, sixth session".

Pure functions on arrays; the ``fmap`` refiner calls :func:`snap_targets`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .errors import RefinementError

__all__ = ["snap_targets"]


def snap_targets(source_signatures: NDArray[np.float64],
                 target_signatures: Callable[[NDArray[np.int64]], NDArray[np.float64]],
                 target_points: NDArray[np.float64], targets: NDArray[np.int64],
                 radius: float) -> NDArray[np.int64]:
    """Move each target vertex to the vertex within ``radius`` whose signature is nearest.

    Parameters
    ----------
    source_signatures : (M, E) float64
        Point signature of each seed's source vertex.
    target_signatures : callable
        ``f(vertices (p,) int64) -> (p, E) float64``: the target's signatures at those vertices,
        comparable with ``source_signatures``.
    target_points : (n, 3) float64
        Target vertex positions.
    targets : (M,) int64
        Each seed's target vertex.
    radius : float
        Search radius in the units of ``target_points`` (3-D, inclusive); 0 returns ``targets``.

    Returns
    -------
    (M,) int64
        The vertex within ``radius`` of each target (itself included) with the smallest
        Euclidean signature distance to its source; ties keep the lowest vertex id.

    Raises
    ------
    RefinementError
        If the shapes of the arrays disagree, or ``radius`` is negative or not finite.
    """
    sig_a = np.asarray(source_signatures, dtype=np.float64)
    tgt = np.asarray(targets, dtype=np.int64)
    pts = np.asarray(target_points, dtype=np.float64)
    if sig_a.ndim != 2 or tgt.ndim != 1 or sig_a.shape[0] != tgt.size:
        raise RefinementError(f"seed snapping expects (M, E) source signatures and (M,) targets, got "
                              f"{sig_a.shape} and {tgt.shape}")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise RefinementError(f"seed snapping expects (n, 3) target points, got {pts.shape}")
    if not (np.isfinite(radius) and radius >= 0):
        raise RefinementError(f"seed snapping expects a finite radius >= 0, got {radius!r}")
    if radius == 0 or tgt.size == 0:
        return tgt.copy()
    balls = cKDTree(pts).query_ball_point(pts[tgt], radius)
    pool = np.unique(np.concatenate([np.asarray(b, dtype=np.int64) for b in balls] + [tgt]))
    sig_b = np.asarray(target_signatures(pool), dtype=np.float64)
    if sig_b.shape != (pool.size, sig_a.shape[1]):
        raise RefinementError(f"seed snapping: the target signatures have shape {sig_b.shape}, expected "
                              f"({pool.size}, {sig_a.shape[1]})")
    row = {int(v): i for i, v in enumerate(pool)}
    out = tgt.copy()
    for i, ball in enumerate(balls):
        cand = np.unique(np.append(np.asarray(ball, dtype=np.int64), tgt[i]))  # sorted: ties keep the lowest id
        d = np.linalg.norm(sig_b[[row[int(v)] for v in cand]] - sig_a[i], axis=1)
        out[i] = cand[int(np.argmin(d))]
    return out
