"""A shape's reflection symmetry, found from its own spectrum: how a mirror answer is turned direct.

HKS/WKS, geodesics and functional maps are blind to a reflection, so on a bilaterally symmetric
pair a refiner can settle on the clean mirror image of the truth (every left limb onto the right
one): SHREC'10's protocol scores it as right, a user transferring a texture or a label does not.
:func:`hiercorr.orientation.map_orientation` tells such a map (nearly every sample reversed); this
module finds the target's own reflection ``R``, a self-map that reverses the orientation
everywhere, so that ``R`` after the mirror answer is the direct one.

The reflection commutes with the Laplace-Beltrami operator, so in the target's eigenbasis its
functional map is close to ``diag(1, +-1, +-1, ...)`` (each non-repeated eigenfunction is even or
odd under it; Ovsjanikov, Sun & Guibas 2008). :func:`reflection_map` tries every sign pattern
of the first ``n_signs`` non-constant eigenfunctions (but the all-plus one, the identity), grows
each by ZoomOut from the shape to itself, scores each self-map by how much of the surface it
reverses minus how much of it no image reaches, grows the best ``n_keep`` further and keeps the
best of those. That score does not see distortion: a blob without any mirror symmetry has an
orientation-reversing self-map that covers it (score 0.93 on the test's asymmetric blob), so
the result also carries the *signature error*, how much the self-map changes the heat kernel
signature of the samples against random pairs, which an intrinsic symmetry keeps (0.0002-0.0018
on TOSCA's and TOPKIDS' null shapes, 0.14-0.22 on parts with a ball or a view removed; 0.16 on
that blob).
Everything is a pure function on arrays.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import OrientationError
from .fmap import pointwise_map, sample_spacing, uncovered_share, zoomout
from .orientation import map_orientation, sample_triangles

__all__ = ["Reflection", "reflection_map", "signature_error"]


@dataclass(frozen=True)
class Reflection:
    """A shape's orientation-reversing self-map, on its samples.

    Attributes
    ----------
    images : (s,) int64
        For each sample, the position (in the samples) of its mirror twin.
    reversed_share : float
        Share of the samples whose orientation the self-map reverses (1 for a perfect reflection).
    uncovered : float
        Share of the samples that no image comes near (:func:`hiercorr.fmap.uncovered_share`).
    signs : tuple of float
        The sign pattern the winning ZoomOut started from (one per enumerated eigenfunction).
    signature_error : float
        :func:`signature_error` of the self-map: about 0 for an intrinsic symmetry, about 1 for
        a map that keeps nothing of the heat kernel signature.
    """

    images: NDArray[np.int64]
    reversed_share: float
    uncovered: float
    signs: tuple[float, ...]
    signature_error: float

    @property
    def score(self) -> float:
        """``reversed_share - uncovered``: 1 for a clean reflection, about 0 or below otherwise."""
        return self.reversed_share - self.uncovered


def signature_error(rows: NDArray[np.float64], eigenvalues: NDArray[np.float64], images: NDArray[np.int64],
                    n_times: int = 8) -> float:
    """How much a self-map changes the heat kernel signature (HKS) of the samples it maps.

    The HKS of every sample at ``n_times`` times, log-spaced from ``4 ln 10 / lambda_{k-1}`` to
    ``4 ln 10 / lambda_1`` (Sun, Ovsjanikov & Guibas 2009), each time divided by its mean over
    the samples, in logarithms; the error is the mean squared change of it under the map divided
    by its mean squared change under a fixed shuffle of the samples (seeded: the same number on
    every run).

    Parameters
    ----------
    rows : (s, k) float64
        The eigenbasis (the constant first) at the samples, ``k >= 3``.
    eigenvalues : (>= k,) float64
        Its eigenvalues, ascending (the first is 0).
    images : (s,) int64
        Each sample's image, as a position in the samples.
    n_times : int
        Diffusion times.

    Returns
    -------
    float
        >= 0: 0 for a map that keeps every sample's signature, about 1 for a random one.
    """
    k = rows.shape[1]
    lam = np.asarray(eigenvalues, dtype=np.float64)[:k]
    if k < 3 or lam[1] <= 0:
        raise OrientationError(f"a signature needs >= 3 eigenpairs with lambda_1 > 0, got {k} and {lam[:2]}")
    times = np.geomspace(4 * np.log(10) / lam[k - 1], 4 * np.log(10) / lam[1], n_times)
    hks = (rows[:, 1:] ** 2) @ np.exp(-np.outer(lam[1:], times))
    hks = np.log(np.maximum(hks, 1e-300) / hks.mean(axis=0))
    shuffled = np.random.default_rng(0).permutation(rows.shape[0])
    base = float(np.mean(np.sum((hks - hks[shuffled]) ** 2, axis=1)))
    return float(np.mean(np.sum((hks - hks[images]) ** 2, axis=1))) / max(base, 1e-300)


def reflection_map(points: NDArray[np.float64], normals: NDArray[np.float64], samples: NDArray[np.int64],
                   rows: NDArray[np.float64], eigenvalues: NDArray[np.float64], n_signs: int = 5,
                   k_probe: int = 10, k_final: int = 40, n_keep: int = 2) -> Reflection:
    """The best orientation-reversing self-map of a shape among the sign patterns of its basis.

    Parameters
    ----------
    points : (n, 3) float64
        The shape's vertices.
    normals : (n, 3) float64
        Outward unit normals.
    samples : (s,) int64
        Evenly spread vertices (:func:`hiercorr.fmap.grid_sample`), at least 3.
    rows : (s, k) float64
        The eigenbasis (the constant first) at the samples, ``k >= k_final``.
    eigenvalues : (>= k_final,) float64
        Its eigenvalues, for the signature error (:func:`signature_error`, on the first
        ``k_final``).
    n_signs : int
        Eigenfunctions after the constant whose signs are enumerated (``2**n_signs - 1``
        patterns).
    k_probe : int
        Basis size every pattern is grown to by ZoomOut (step 1) before it is scored.
    k_final : int
        Basis size the best ``n_keep`` are grown to (step 2) and scored again.
    n_keep : int
        Patterns grown to ``k_final``.

    Returns
    -------
    Reflection
        The best-scored self-map; its ``score`` says how clean it is (callers set the bar).

    Raises
    ------
    OrientationError
        With fewer than 3 samples, or a basis smaller than ``k_final`` or ``n_signs + 1``.
    """
    smp = np.asarray(samples, dtype=np.int64).reshape(-1)
    if smp.size < 3:
        raise OrientationError(f"a reflection needs at least 3 samples, got {smp.size}")
    if not 1 <= n_signs < k_probe <= k_final <= rows.shape[1]:
        raise OrientationError(f"a reflection needs 1 <= n_signs < k_probe <= k_final <= basis size, got "
                               f"{n_signs}, {k_probe}, {k_final} and {rows.shape[1]}")
    side = sample_triangles(points, normals, smp)
    spacing = sample_spacing(points, smp)

    def judged(c: NDArray[np.float64]) -> tuple[float, NDArray[np.int64], float, float]:
        """(score, images, reversed share, uncovered share) of the self-map of ``c``."""
        images = pointwise_map(c, rows, rows)
        score = map_orientation(points, normals, points, normals, smp, smp[images], source_side=side)
        reversed_share = float(np.mean(score < 0))
        uncovered = uncovered_share(points, smp, smp[images], spacing)
        return reversed_share - uncovered, images, reversed_share, uncovered

    probes = []
    for signs in itertools.product((1.0, -1.0), repeat=n_signs):
        if min(signs) > 0:  # the identity
            continue
        c = zoomout(np.diag([1.0, *signs]), rows, rows, k_probe, 1)
        probes.append((judged(c)[0], signs, c))
    probes.sort(key=lambda p: -p[0])  # stable: the first pattern wins a tie
    grown = [(judged(zoomout(c, rows, rows, k_final, 2)), signs) for _, signs, c in probes[:n_keep]]
    (_, images, reversed_share, uncovered), signs = max(grown, key=lambda g: g[0][0])  # the first of equal scores
    return Reflection(images, reversed_share, uncovered, signs, signature_error(rows[:, :k_final], eigenvalues, images))
