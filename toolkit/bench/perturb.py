"""SHREC'10-style perturbations of a null shape, each with its ground-truth vertex map.

The SHREC'10 robust correspondence benchmark (Bronstein et al. 2010) transforms a null shape
in nine ways at five strengths. :func:`perturb` makes eight of them from a mesh (``isometry``
needs a real second pose, which only a manifest can give). Every level is defined relative to
the shape (the square root of its area ``L`` or its mean edge length ``h``), so a level means
the same on a shape of any size; docs/perturbations.md lists what each level does.

Seed rule: a transformation draws its random numbers from ``Generator(PCG64(seed))``, the
same stream at every strength, and the strengths use nested parts of it (noise at level k is k
times the displacement of level 1; the holes of level k are among those of level k + 1), so
the levels are monotone by construction.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hiercorr._arrays import readonly, set_frozen
from hiercorr.bench.perturb_ops import (
    apply_local_scale,
    area_quantile,
    bridge_faces,
    degenerate_faces,
    displace_along_normals,
    find_glue_pairs,
    graph_distances,
    local_scale_weights,
    remove_vertices,
    scale_about,
    visible_vertices,
)
from hiercorr.errors import ConfigError, InvalidMeshError
from hiercorr.mesh import Mesh
from hiercorr.params import check_choice, check_int

__all__ = [
    "TRANSFORMATIONS",
    "GENERATED_TRANSFORMATIONS",
    "PARTIAL_TRANSFORMATIONS",
    "ALL_GENERATED",
    "STRENGTHS",
    "LEVELS",
    "Perturbed",
    "perturb",
]

log = logging.getLogger(__name__)

TRANSFORMATIONS: tuple[str, ...] = (
    "isometry", "topology", "holes", "micro_holes", "scale", "local_scale", "sampling", "noise",
    "shot_noise",
)
"""The SHREC'10 transformations, snake_case. ``isometry`` pairs come only from a manifest."""

GENERATED_TRANSFORMATIONS: tuple[str, ...] = TRANSFORMATIONS[1:]
"""The SHREC'10 transformations :func:`perturb` can make (make-benchmark's default set)."""

PARTIAL_TRANSFORMATIONS: tuple[str, ...] = ("partial", "partial_ball", "partial_view")
"""Partial shapes (issue 15): a part cut off by a plane, a geodesic ball cut out, or what one
camera sees; the strength is the share of the area removed."""

ALL_GENERATED: tuple[str, ...] = GENERATED_TRANSFORMATIONS + PARTIAL_TRANSFORMATIONS
"""Every transformation :func:`perturb` can make."""

STRENGTHS: tuple[int, ...] = (1, 2, 3, 4, 5)

_PARTIAL_SHARES = (0.1, 0.175, 0.25, 0.325, 0.4)

# Level tables: index 0 is strength 1. L = sqrt(area), h = mean edge length.
LEVELS: dict[str, dict[str, tuple[float, ...]]] = {
    # Gaussian displacement along the vertex normal, sigma in units of h.
    "noise": {"sigma_h": (0.1, 0.2, 0.3, 0.4, 0.5)},
    # share of vertices moved by +-amplitude (units of L) along the normal.
    "shot_noise": {"share": (0.005, 0.01, 0.02, 0.03, 0.05), "amplitude_L": (0.05,) * 5},
    # uniform scaling about the area-weighted centroid; |log factor| grows with strength.
    "scale": {"factor": (0.85, 1.25, 0.65, 1.6, 0.5)},
    # smooth scaling of a surface ball of radius (units of L) by a factor.
    "local_scale": {"radius_L": (0.25,) * 5, "factor": (1.25, 1.5, 1.75, 2.0, 2.25)},
    # k discs of radius (units of L, along the surface) removed.
    "holes": {"count": (1, 2, 3, 4, 6), "radius_L": (0.04, 0.05, 0.06, 0.07, 0.08)},
    # share of vertices deleted with their 1-ring of faces.
    "micro_holes": {"share": (0.005, 0.01, 0.02, 0.03, 0.04)},
    # share of the vertex count kept by quadric decimation.
    "sampling": {"keep": (0.7, 0.5, 0.35, 0.25, 0.15)},
    # number of handles glued between parts close in space and far along the surface.
    "topology": {"welds": (1, 2, 4, 6, 9)},
    # share of the area removed: beyond a random plane; inside a geodesic ball; hidden from a
    # random orthographic camera (the hidden surface farthest from the camera first).
    "partial": {"share": _PARTIAL_SHARES},
    "partial_ball": {"share": _PARTIAL_SHARES},
    "partial_view": {"share": _PARTIAL_SHARES},
}
"""What each strength level means, per transformation (documented in docs/perturbations.md)."""

# topology search, in units of L (see docs/perturbations.md)
_GLUE_MAX_DISTANCE_L = 0.06
_GLUE_RATIO = 4.0
_GLUE_MIN_SURFACE_L = 0.15
_GLUE_SPACING_L = 0.05


@dataclass(frozen=True, eq=False)
class Perturbed:
    """A transformed shape and its ground truth on the null shape.

    Attributes
    ----------
    mesh : Mesh
        The transformed shape (``n_new`` vertices).
    ground_truth : (n_new,) int64, read-only
        Null-shape vertex of each new vertex; -1 where unknown.
    exact : bool
        True if every known entry is exact (the vertex is the null shape's vertex, moved only
        by the transformation), False if some are nearest-vertex approximations.
    note : str
        How the ground truth was made and where it is approximate.
    transformation : str
    strength : int
    seed : int
    """

    mesh: Mesh
    ground_truth: NDArray[np.int64]
    exact: bool
    note: str
    transformation: str = ""
    strength: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        gt = np.asarray(self.ground_truth)
        if gt.shape != (self.mesh.n_vertices,) or gt.dtype.kind not in "iu":
            raise InvalidMeshError(
                f"ground_truth must be an int array of shape ({self.mesh.n_vertices},), got "
                f"{gt.dtype} {gt.shape}"
            )
        if gt.size and gt.min() < -1:
            raise InvalidMeshError(f"ground_truth entries must be >= -1, got {int(gt.min())}")
        set_frozen(self, "ground_truth", readonly(gt, np.int64))


def _rng(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(seed))


def _checked(mesh: Mesh, what: str) -> Mesh:
    bad = degenerate_faces(mesh.vertices, mesh.faces)
    if bad.any():
        raise InvalidMeshError(f"{what} produced {int(bad.sum())} degenerate faces; try another seed")
    return mesh


def _centroid(mesh: Mesh) -> NDArray[np.float64]:
    w = mesh.vertex_areas
    return (w[:, None] * mesh.vertices).sum(axis=0) / w.sum()


def _identity(n: int) -> NDArray[np.int64]:
    return np.arange(n, dtype=np.int64)


def _sqrt_area(mesh: Mesh) -> float:
    return float(np.sqrt(mesh.area))


# -- the transformations: (mesh, level index, rng) -> Perturbed fields -------------------------
_Result = tuple[Mesh, NDArray[np.int64], bool, str]


def _noise(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    h = float(mesh.edge_lengths.mean())
    sigma = LEVELS["noise"]["sigma_h"][k] * h
    z = rng.standard_normal(mesh.n_vertices)
    v = displace_along_normals(mesh.vertices, mesh.vertex_normals, sigma * z)
    note = (f"Gaussian displacement along vertex normals, sigma = {sigma:.6g} "
            f"({LEVELS['noise']['sigma_h'][k]} mean edge lengths); vertex ids kept, exact identity")
    return _checked(Mesh(v, mesh.faces), "noise"), _identity(mesh.n_vertices), True, note


def _shot_noise(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    lv = LEVELS["shot_noise"]
    amp = lv["amplitude_L"][k] * _sqrt_area(mesh)
    order = rng.permutation(mesh.n_vertices)
    signs = rng.choice(np.array([-1.0, 1.0]), size=mesh.n_vertices)
    count = max(1, int(round(lv["share"][k] * mesh.n_vertices)))
    amounts = np.zeros(mesh.n_vertices)
    amounts[order[:count]] = amp * signs[:count]
    v = displace_along_normals(mesh.vertices, mesh.vertex_normals, amounts)
    note = (f"{count} vertices ({lv['share'][k]:.1%}) moved by +-{amp:.6g} "
            f"({lv['amplitude_L'][k]} sqrt(area)) along their normals; vertex ids kept, exact identity")
    return _checked(Mesh(v, mesh.faces), "shot_noise"), _identity(mesh.n_vertices), True, note


def _scale(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    factor = LEVELS["scale"]["factor"][k]
    v = scale_about(mesh.vertices, _centroid(mesh), factor)
    note = f"uniform scaling by {factor} about the area-weighted centroid; exact identity"
    return Mesh(v, mesh.faces), _identity(mesh.n_vertices), True, note


def _local_scale(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    lv = LEVELS["local_scale"]
    radius = lv["radius_L"][k] * _sqrt_area(mesh)
    factor = lv["factor"][k]
    seed_vertex = int(rng.integers(mesh.n_vertices))
    d = graph_distances(mesh, np.array([seed_vertex]), limit=radius)
    w = local_scale_weights(d, radius)
    centre = (w[:, None] * mesh.vertex_areas[:, None] * mesh.vertices).sum(axis=0) / \
        (w * mesh.vertex_areas).sum()
    v = apply_local_scale(mesh.vertices, w, centre, factor)
    note = (f"surface ball of radius {radius:.6g} ({lv['radius_L'][k]} sqrt(area)) around vertex "
            f"{seed_vertex} scaled by {factor} about its weighted centroid, blended by "
            f"(1 - (d/r)^2)^3; {int((w > 0).sum())} vertices moved; exact identity")
    return _checked(Mesh(v, mesh.faces), "local_scale"), _identity(mesh.n_vertices), True, note


def _holes(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    lv = LEVELS["holes"]
    count = int(lv["count"][k])
    radius = lv["radius_L"][k] * _sqrt_area(mesh)
    centres = rng.permutation(mesh.n_vertices)[:count]
    d = graph_distances(mesh, centres, limit=radius)
    out, kept = remove_vertices(mesh, d < radius)
    note = (f"{count} surface discs of radius {radius:.6g} ({lv['radius_L'][k]} sqrt(area)) "
            f"removed around vertices {centres.tolist()}, largest component kept; "
            f"{mesh.n_vertices - out.n_vertices} vertices removed; surviving vertices keep "
            "their positions, exact")
    return out, kept, True, note


def _micro_holes(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    share = LEVELS["micro_holes"]["share"][k]
    count = max(1, int(round(share * mesh.n_vertices)))
    removed = np.zeros(mesh.n_vertices, dtype=bool)
    removed[rng.permutation(mesh.n_vertices)[:count]] = True
    out, kept = remove_vertices(mesh, removed)
    note = (f"{count} vertices ({share:.1%}) deleted with their 1-ring of faces, largest "
            f"component kept; {mesh.n_vertices - out.n_vertices} vertices removed in all; "
            "surviving vertices keep their positions, exact")
    return out, kept, True, note


def _sampling(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    from hiercorr.preprocess import simplify_mesh

    keep = LEVELS["sampling"]["keep"][k]
    target = max(4, int(round(keep * mesh.n_vertices)))
    vm = simplify_mesh(mesh, target)
    out = vm.mesh
    if out.n_components > 1:
        from hiercorr.preprocess import largest_component

        lc = largest_component(out)
        out, to_input = lc.mesh, vm.to_input[lc.to_input]
    else:
        to_input = vm.to_input
    h = float(mesh.edge_lengths.mean())
    err = np.linalg.norm(out.vertices - mesh.vertices[to_input], axis=1) / h
    note = (f"quadric decimation to {keep:.0%} of the vertices ({out.n_vertices} of "
            f"{mesh.n_vertices}); APPROXIMATE ground truth: each new vertex maps to the nearest "
            f"original vertex, at a distance of {err.mean():.3f} mean edge lengths on average "
            f"(max {err.max():.3f})")
    return _checked(out, "sampling"), np.asarray(to_input, dtype=np.int64), False, note


def _topology(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    welds = int(LEVELS["topology"]["welds"][k])
    L = _sqrt_area(mesh)
    h = float(mesh.edge_lengths.mean())
    pairs, eu, surf = find_glue_pairs(
        mesh, max_distance=_GLUE_MAX_DISTANCE_L * L, ratio=_GLUE_RATIO,
        min_surface=_GLUE_MIN_SURFACE_L * L, spacing=_GLUE_SPACING_L * L, max_pairs=welds, rng=rng,
    )
    if pairs.shape[0] == 0:
        raise InvalidMeshError(
            f"topology: expected parts close in space but far along the surface (facing faces "
            f"within {_GLUE_MAX_DISTANCE_L} sqrt(area) whose surface distance is at least "
            f"{_GLUE_RATIO}x that and {_GLUE_MIN_SURFACE_L} sqrt(area)), found none on this shape"
        )
    faces = bridge_faces(mesh.vertices, mesh.faces, pairs)
    out = _checked(Mesh(mesh.vertices, faces), "topology")
    short = "" if pairs.shape[0] == welds else f" (asked for {welds}, the shape offers only {pairs.shape[0]})"
    note = (f"{pairs.shape[0]} handles{short} glue facing face pairs at {eu.min() / h:.2f}-"
            f"{eu.max() / h:.2f} mean edge lengths apart in space and at least "
            f"{np.min(surf) / h:.1f} along the surface; no vertex is added, moved or merged, so "
            "the ground truth is the exact identity")
    return out, _identity(mesh.n_vertices), True, note


def _random_direction(rng: np.random.Generator) -> NDArray[np.float64]:
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


def _cut(mesh: Mesh, removed: NDArray[np.bool_], what: str) -> tuple[Mesh, NDArray[np.int64], str]:
    out, kept = remove_vertices(mesh, removed)
    share = 1.0 - out.area / mesh.area
    return out, kept, (f"{what}; largest component kept: {share:.1%} of the area removed "
                       f"({mesh.n_vertices - out.n_vertices} vertices); surviving vertices keep their "
                       "positions, exact")


def _partial_plane(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    share = LEVELS["partial"]["share"][k]
    d = _random_direction(rng)
    h = mesh.vertices @ d
    cut = area_quantile(-h, mesh.vertex_areas, share)
    out, kept, note = _cut(mesh, -h <= cut, f"cut by the plane normal to {np.round(d, 4).tolist()} "
                           f"so that {share:.1%} of the area lies beyond it")
    return out, kept, True, note


def _partial_ball(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    share = LEVELS["partial_ball"]["share"][k]
    centre = int(rng.integers(mesh.n_vertices))
    d = graph_distances(mesh, np.array([centre]))
    r = area_quantile(d, mesh.vertex_areas, share)
    out, kept, note = _cut(mesh, d <= r, f"surface ball around vertex {centre} of radius {r:.6g} "
                           f"holding {share:.1%} of the area cut out")
    return out, kept, True, note


def _partial_view(mesh: Mesh, k: int, rng: np.random.Generator) -> _Result:
    share = LEVELS["partial_view"]["share"][k]
    d = _random_direction(rng)
    h = float(mesh.edge_lengths.mean())
    visible = visible_vertices(mesh, d, tolerance=0.5 * h)
    depth = -(mesh.vertices @ d)                        # larger = farther from the camera
    hidden = ~visible
    w = np.where(hidden, mesh.vertex_areas, 0.0)
    if w.sum() <= share * mesh.area:  # the camera sees more than 1 - share: remove all it cannot
        removed = hidden
    else:  # the hidden surface farthest from the camera, up to the share
        cut = area_quantile(-depth, w, share * mesh.area / w.sum())
        removed = hidden & (-depth <= cut)
    out, kept, note = _cut(mesh, removed, f"single view from direction {np.round(d, 4).tolist()}: "
                           f"{float(hidden @ mesh.vertex_areas) / mesh.area:.1%} of the area hidden, of which the "
                           f"part farthest from the camera up to {share:.1%} of the area removed")
    return out, kept, True, note


_MAKERS: dict[str, Callable[[Mesh, int, np.random.Generator], _Result]] = {
    "noise": _noise,
    "shot_noise": _shot_noise,
    "scale": _scale,
    "local_scale": _local_scale,
    "holes": _holes,
    "micro_holes": _micro_holes,
    "sampling": _sampling,
    "topology": _topology,
    "partial": _partial_plane,
    "partial_ball": _partial_ball,
    "partial_view": _partial_view,
}


def perturb(mesh: Mesh, transformation: str, strength: int, *, seed: int = 0) -> Perturbed:
    """Transform a null shape as in SHREC'10 and return the result with its ground truth.

    Parameters
    ----------
    mesh : Mesh
        The null shape (not modified).
    transformation : str
        One of :data:`ALL_GENERATED`: "topology", "holes", "micro_holes", "scale",
        "local_scale", "sampling", "noise", "shot_noise", and the partial shapes "partial"
        (plane cut), "partial_ball", "partial_view".
    strength : int
        1 (mild) to 5 (severe); :data:`LEVELS` and docs/perturbations.md say what each means.
    seed : int
        Seed of ``numpy.random.Generator(PCG64(seed))``; the same seed gives the same result.

    Returns
    -------
    Perturbed
        ``ground_truth[i]`` is the null-shape vertex of the new vertex ``i``.

    Raises
    ------
    ConfigError
        If the transformation is unknown or "isometry" (which needs a real second pose: pass
        ``poses`` to :func:`hiercorr.bench.makebench.make_benchmark`), or the strength or seed is
        out of range.
    InvalidMeshError
        If the shape does not allow the transformation (e.g. "topology" on a convex shape) or
        it would leave an invalid mesh.
    """
    if not isinstance(mesh, Mesh):
        raise InvalidMeshError(f"perturb expects a hiercorr Mesh, got {type(mesh).__name__}")
    if transformation == "isometry":
        raise ConfigError(
            "The 'transformation' parameter of perturb cannot be 'isometry': a change of pose "
            "cannot be generated, give real poses to make_benchmark(poses=...) instead."
        )
    check_choice("perturb", "transformation", transformation, ALL_GENERATED)
    strength = check_int("perturb", "strength", strength, low=1, high=5)
    seed = check_int("perturb", "seed", seed, low=0)
    mesh_out, gt, exact, note = _MAKERS[transformation](mesh, strength - 1, _rng(seed))
    log.info("perturb %s-%d (seed %d): %d -> %d vertices; %s", transformation, strength, seed,
             mesh.n_vertices, mesh_out.n_vertices, note)
    return Perturbed(mesh=mesh_out, ground_truth=gt, exact=exact, note=note,
                     transformation=transformation, strength=strength, seed=seed)
