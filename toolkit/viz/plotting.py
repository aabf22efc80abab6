"""Static pictures (PNG) of matches and decomposition trees, drawn with matplotlib.

Why matplotlib and not Open3D: Open3D's offscreen renderer (``OffscreenRenderer`` /
``visualization.rendering``) hung on the software Vulkan/EGL stack of our headless machines, and
a picture function that may hang is worse than a plain one. matplotlib's Agg back-end needs no
display and no GPU. Every function here builds its own :class:`matplotlib.figure.Figure` with a
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`; nothing touches ``pyplot`` or the global
back-end (no ``matplotlib.use``), so the functions are safe to call from any program or thread.

How a shape is drawn: the meshes are projected orthographically by this module (not by
``mplot3d``) and drawn as a 2-D :class:`~matplotlib.collections.PolyCollection`, faces sorted far
to near (painter's algorithm) and Lambert-shaded from their normals. ``mplot3d`` sorts whole
collections, not their members, so points and lines could not be interleaved with the surface
there either, and it gives no control of aspect and margins; our own projection keeps both
shapes in one 2-D axes at equal scale, so lines can join matched points across the two shapes.

The view: each shape is scaled by 1/sqrt(area) (the project's normalised units, so that shapes
of different scales are drawn at the same size), and both are seen along the source's axis of
least extent (its third principal axis). Screen "up" is the data's z axis where it is not
(nearly) the viewing direction, else y, else x: the data sets hiercorr uses (TOSCA, SHREC'10,
SHREC'16 kids) are z-up. Matched points hidden behind the surface (by a coarse depth buffer of
the drawn mesh) are drawn fainter.

Large meshes are drawn from a copy decimated by quadric error (Open3D) to at most ``max_faces``
faces (20,000 by default); matched points keep their exact positions on the given mesh.
"""

from __future__ import annotations

import io
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hiercorr.errors import InvalidInputError
from hiercorr.fileio import atomic_write_bytes, check_writable
from hiercorr.mesh import Mesh
from hiercorr.params import check_int
from hiercorr.validation import check_vertex_indices

if TYPE_CHECKING:  # only for the annotations: DecompositionTree.plot imports this module
    from hiercorr.tree import DecompositionTree

__all__ = [
    "render_match",
    "render_dense",
    "dense_colors",
    "render_tree",
    "decimate_for_display",
    "view_frame",
    "match_colors",
    "place_pair",
    "check_match_inputs",
    "MAX_DISPLAY_FACES",
]

log = logging.getLogger(__name__)

MAX_DISPLAY_FACES = 20_000
"""Meshes with more faces are drawn from a decimated copy."""

_SURFACE_GREY = np.array([0.84, 0.84, 0.84])
_LIGHT = np.array([-0.35, 0.45, 1.0]) / np.linalg.norm([-0.35, 0.45, 1.0])
_AMBIENT = 0.3
_DPI = 100


# -- geometry helpers (pure functions) -----------------------------------------------------------
def decimate_for_display(mesh: Mesh, max_faces: int | None = None) -> tuple[Mesh, bool]:
    """Return ``mesh`` or, when it has more than ``max_faces`` faces, a decimated copy.

    Parameters
    ----------
    mesh : Mesh
        The mesh to draw.
    max_faces : int, optional
        Face budget of the drawn copy; default :data:`MAX_DISPLAY_FACES` (read at call time).

    Returns
    -------
    drawn : Mesh
        The same object when small enough, else an Open3D quadric-decimated copy with at most
        ``max_faces`` faces (unreferenced vertices removed).
    decimated : bool
        Whether a copy was made.
    """
    if max_faces is None:
        max_faces = MAX_DISPLAY_FACES
    max_faces = check_int("decimate_for_display", "max_faces", max_faces, low=4)
    if mesh.n_faces <= max_faces:
        return mesh, False
    import open3d as o3d

    o3 = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.array(mesh.vertices, dtype=np.float64)),  # open3d needs writable
        o3d.utility.Vector3iVector(np.array(mesh.faces, dtype=np.int32)),
    )
    small = o3.simplify_quadric_decimation(target_number_of_triangles=int(max_faces))
    small.remove_unreferenced_vertices()
    small.remove_degenerate_triangles()
    faces = np.asarray(small.triangles, dtype=np.int64)
    if faces.shape[0] == 0:  # decimation collapsed everything: draw the original
        log.warning("display decimation of %r produced no faces; drawing it in full", mesh)
        return mesh, False
    log.debug("drawing %r decimated to %d faces", mesh, faces.shape[0])
    return Mesh(np.asarray(small.vertices), faces), True


def view_frame(vertices: ArrayLike) -> NDArray[np.float64]:
    """The rotation into screen coordinates used for a shape.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
        Points of the shape that sets the view.

    Returns
    -------
    (3, 3) float64
        Rows are the screen axes ``right``, ``up`` and ``towards the viewer`` (a proper
        rotation): ``vertices @ R.T`` are screen coordinates. The viewer looks along the axis of
        least extent; ``up`` is the projection of the z axis (else y, else x) on the screen plane.
    """
    v = np.asarray(vertices, dtype=np.float64)
    c = v - v.mean(axis=0)
    # eigh: ascending eigenvalues, so column 0 is the axis of least extent
    _, vecs = np.linalg.eigh(c.T @ c)
    toward = vecs[:, 0]
    toward = toward * (1.0 if toward[np.argmax(np.abs(toward))] > 0 else -1.0)
    for axis in (2, 1, 0):
        e = np.zeros(3)
        e[axis] = 1.0
        up = e - np.dot(e, toward) * toward
        if np.linalg.norm(up) > 0.3:
            break
    up /= np.linalg.norm(up)
    right = np.cross(up, toward)
    return np.vstack([right, up, toward])


def _project(mesh_vertices: NDArray[np.float64], rot: NDArray[np.float64], center: NDArray[np.float64],
             scale: float, offset: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, 3) screen coordinates: rotate, centre, scale, then shift by ``offset``."""
    return ((mesh_vertices - center) @ rot.T) / scale + offset


def _shaded_face_colors(screen_vertices: NDArray[np.float64], faces: NDArray[np.int64],
                        base: NDArray[np.float64]) -> NDArray[np.float64]:
    """(m, 4) RGBA: two-sided Lambert shading of each face; ``base`` is (3,) or (m, 3)."""
    p = screen_vertices[faces]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    shade = _AMBIENT + (1.0 - _AMBIENT) * np.abs(n @ _LIGHT)
    rgb = np.clip(np.broadcast_to(base, (faces.shape[0], 3)) * shade[:, None], 0.0, 1.0)
    return np.column_stack([rgb, np.ones(faces.shape[0])])


def _front_faces(screen_vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.bool_]:
    """(m,) bool: the faces worth drawing; back faces are culled only when that is safe.

    Culling is safe on a closed, consistently oriented mesh (each directed edge once, and its
    reverse once): there the back faces are hidden by front faces. Orientation (outward or
    inward) comes from the sign of the enclosed volume. Any other mesh keeps all its faces.
    """
    m = faces.shape[0]
    keep = np.ones(m, dtype=bool)
    n_v = int(screen_vertices.shape[0])
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    code = directed[:, 0] * n_v + directed[:, 1]
    rev = directed[:, 1] * n_v + directed[:, 0]
    uniq = np.unique(code)
    if uniq.size != code.size or not np.all(np.isin(rev, uniq, assume_unique=False)):
        return keep
    p = screen_vertices[faces]
    cross = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    volume = float(np.einsum("ij,ij->", p[:, 0], cross)) / 6.0
    if volume == 0.0:
        return keep
    return np.sign(volume) * cross[:, 2] > 0.0


def _visible(points: NDArray[np.float64], screen_vertices: NDArray[np.float64],
             faces: NDArray[np.int64]) -> NDArray[np.bool_]:
    """(p,) bool: whether each screen-space point is in front of the drawn surface.

    A coarse depth buffer (cell = mean edge length) keeps the nearest depth of the mesh's
    vertices and face centroids per cell; a point is visible unless the surface in its cell lies
    more than two edge lengths nearer to the viewer.
    """
    if points.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    p = screen_vertices[faces]
    edge = float(np.mean(np.linalg.norm(p[:, 1] - p[:, 0], axis=1)))
    if not edge > 0:
        return np.ones(points.shape[0], dtype=bool)
    samples = np.vstack([screen_vertices[np.unique(faces)], p.mean(axis=1)])
    lo = samples[:, :2].min(axis=0)
    cells = np.floor((samples[:, :2] - lo) / edge).astype(np.int64)
    shape = cells.max(axis=0) + 1
    zbuf = np.full(int(shape[0] * shape[1]), -np.inf)
    np.maximum.at(zbuf, cells[:, 0] * shape[1] + cells[:, 1], samples[:, 2])
    q = np.floor((points[:, :2] - lo) / edge).astype(np.int64)
    inside = np.all((q >= 0) & (q < shape), axis=1)
    out = np.ones(points.shape[0], dtype=bool)
    zq = zbuf[q[inside, 0] * shape[1] + q[inside, 1]]
    out[inside] = points[inside, 2] >= zq - 2.0 * edge
    return out


def match_colors(points: ArrayLike) -> NDArray[np.float64]:
    """(p, 4) RGBA: a colour per point from its position (normalised xyz as RGB).

    Parameters
    ----------
    points : (p, 3) array_like of float
        Positions (e.g. the source points in screen coordinates).

    Returns
    -------
    (p, 4) float64
        Nearby points get similar colours, so a correct match shows the same colour pattern on
        both shapes. Channels are kept in [0.1, 0.9] so no point is black or white.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] == 0:
        return np.zeros((0, 4))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    rgb = 0.1 + 0.8 * (pts - lo) / span
    return np.column_stack([rgb, np.ones(pts.shape[0])])


# -- input checks --------------------------------------------------------------------------------
def _check_size(owner: str, size: Sequence[int]) -> tuple[int, int]:
    if not isinstance(size, (tuple, list)) or len(size) != 2:
        raise InvalidInputError(f"size of {owner} must be a (width, height) pair of ints, got {size!r}")
    w = check_int(owner, "size[0]", size[0], low=16, high=20000)
    h = check_int(owner, "size[1]", size[1], low=16, high=20000)
    return w, h


def _check_indices(owner: str, name: str, values: ArrayLike, n_vertices: int) -> NDArray[np.int64]:
    return check_vertex_indices(values, n_vertices, f"{name} of {owner}")


def check_match_inputs(owner: str, source: Mesh, target: Mesh, source_vertices: ArrayLike,
                       target_vertices: ArrayLike, errors: ArrayLike | None
                       ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64] | None]:
    """Validate the arrays of a match picture; return them as int64/float64 copies.

    Raises
    ------
    HiercorrError
        If the index arrays are not 1-d integer arrays of one length within their mesh, or
        ``errors`` is not a finite (M,) array.
    """
    for name, m in (("source", source), ("target", target)):
        if not isinstance(m, Mesh):
            raise InvalidInputError(f"{name} of {owner} must be a hiercorr Mesh, got {type(m).__name__}")
    sv = _check_indices(owner, "source_vertices", source_vertices, source.n_vertices)
    tv = _check_indices(owner, "target_vertices", target_vertices, target.n_vertices)
    if sv.shape != tv.shape:
        raise InvalidInputError(
            f"source_vertices and target_vertices of {owner} must have one length, got {sv.size} and {tv.size}"
        )
    err = None
    if errors is not None:
        try:
            err = np.asarray(errors, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidInputError(f"errors of {owner} must be numbers, got {errors!r:.80}") from None
        if err.shape != sv.shape:
            raise InvalidInputError(f"errors of {owner} must have shape {sv.shape}, got {err.shape}")
        if not np.all(np.isfinite(err)):
            raise InvalidInputError(f"errors of {owner} must be finite, got {int(np.sum(~np.isfinite(err)))} NaN/inf")
    return sv, tv, err


# -- layout --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Placed:
    """A shape placed on the screen: drawn mesh and the exact mesh, both in screen coordinates."""

    drawn_vertices: NDArray[np.float64]
    drawn_faces: NDArray[np.int64]
    vertices: NDArray[np.float64]


def place_pair(source: Mesh, target: Mesh, max_faces: int | None = None,
               gap: float = 0.15) -> tuple[_Placed, _Placed]:
    """Put the two shapes side by side in screen coordinates (source left, target right).

    Both are seen in :func:`view_frame` of the source, scaled by 1/sqrt(area) and centred on
    their bounding boxes; the target is shifted right by the source's half width, ``gap`` times
    the larger width and its own half width.
    """
    rot = view_frame(source.vertices)
    placed = []
    for m in (source, target):
        drawn, _ = decimate_for_display(m, max_faces)
        scale = float(np.sqrt(m.area)) if m.area > 0 else 1.0
        r = np.asarray(m.vertices) @ rot.T
        center = ((r.min(axis=0) + r.max(axis=0)) / 2.0) @ rot  # bbox centre, in data coordinates
        placed.append((drawn, scale, center))
    shapes = []
    for (drawn, scale, center), m in zip(placed, (source, target)):
        shapes.append(_Placed(_project(np.asarray(drawn.vertices), rot, center, scale, np.zeros(3)),
                              np.asarray(drawn.faces),
                              _project(np.asarray(m.vertices), rot, center, scale, np.zeros(3))))
    ws = [float(np.ptp(s.vertices[:, 0])) for s in shapes]
    shift = ws[0] / 2.0 + gap * max(ws) + ws[1] / 2.0
    off = np.array([shift, 0.0, 0.0])
    t = shapes[1]
    shapes[1] = _Placed(t.drawn_vertices + off, t.drawn_faces, t.vertices + off)
    return shapes[0], shapes[1]


def _draw_surface(ax, vertices: NDArray[np.float64], faces: NDArray[np.int64],
                  base: NDArray[np.float64] | None = None) -> None:
    """Add a depth-sorted, shaded PolyCollection of the faces to a 2-D axes."""
    from matplotlib.collections import PolyCollection

    base_rgb = _SURFACE_GREY if base is None else np.asarray(base)
    front = _front_faces(vertices, faces)
    faces = faces[front]
    if base_rgb.ndim == 2:
        base_rgb = base_rgb[front]
    colors = _shaded_face_colors(vertices, faces, base_rgb)
    depth = vertices[faces, 2].mean(axis=1)
    order = np.argsort(depth, kind="stable")
    polys = vertices[faces[order]][:, :, :2]
    # no edges and no antialiasing: shared edges then tile exactly (antialiased fills show
    # hairline seams) and Agg draws 20k faces in ~0.6 s instead of ~1.2 s
    ax.add_collection(PolyCollection(polys, facecolors=colors[order], edgecolors="none",  # type: ignore[arg-type]  # numpy/matplotlib stubs are stricter than the code needs
                                     linewidths=0.0, antialiaseds=False, zorder=1),
                      autolim=False)  # limits are set by _frame_axes; autolim costs ~0.3 s


def _new_figure(size: tuple[int, int]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = size
    fig = Figure(figsize=(w / _DPI, h / _DPI), dpi=_DPI, facecolor="white")
    FigureCanvasAgg(fig)
    return fig


def _frame_axes(ax, xy: NDArray[np.float64], margin: float = 0.04) -> None:
    """Equal aspect, no axes, limits around ``xy`` (p, 2) with a relative margin."""
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    pad = margin * float(np.max(hi - lo))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_axis_off()


def _save_png(fig, path: Path, size: tuple[int, int], force: bool) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, facecolor=fig.get_facecolor())
    return atomic_write_bytes(path, buf.getvalue(), force=force)


# -- public pictures -----------------------------------------------------------------------------
def render_match(source: Mesh, target: Mesh, source_vertices: ArrayLike, target_vertices: ArrayLike,
                 path: str | os.PathLike[str], *, errors: ArrayLike | None = None,
                 size: tuple[int, int] = (1600, 800), title: str | None = None,
                 force: bool = False) -> Path:
    """Draw two shapes side by side with their correspondences, as a PNG.

    Parameters
    ----------
    source, target : Mesh
        The shapes; the source is drawn on the left.
    source_vertices, target_vertices : (M,) array_like of int
        Matched vertex indices: ``source_vertices[i]`` corresponds to ``target_vertices[i]``.
    path : path-like
        The PNG to write.
    errors : (M,) array_like of float, optional
        An error per pair (e.g. geodesic error). When given, points and lines are coloured by
        it (``viridis``) with a colour bar; otherwise the pair's colour comes from the source
        point's position (:func:`match_colors`), the same on both shapes.
    size : (int, int)
        Width and height of the PNG in pixels, exactly.
    title : str, optional
        Text above the picture.
    force : bool
        Overwrite ``path`` if it exists.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is False (checked before drawing).
    HiercorrError
        If the arrays are malformed (see :func:`check_match_inputs`).
    ConfigError
        If ``size`` is out of range.
    """
    owner = "render_match"
    path = Path(path)
    check_writable(path, force)
    w, h = _check_size(owner, size)
    sv, tv, err = check_match_inputs(owner, source, target, source_vertices, target_vertices, errors)
    if err is not None:  # draw the worst pairs last, on top
        order = np.argsort(err, kind="stable")
        sv, tv, err = sv[order], tv[order], err[order]
    s, t = place_pair(source, target)
    ps, pt = s.vertices[sv], t.vertices[tv]

    fig = _new_figure((w, h))
    top = 0.93 if title else 1.0
    right = 0.9 if err is not None else 1.0
    ax = fig.add_axes((0.0, 0.0, right, top))
    _draw_surface(ax, s.drawn_vertices, s.drawn_faces)
    _draw_surface(ax, t.drawn_vertices, t.drawn_faces)

    if err is not None:
        from matplotlib import colormaps
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        hi = float(err.max()) if err.size and err.max() > 0 else 1.0
        norm = Normalize(vmin=0.0, vmax=hi)
        cmap = colormaps["viridis"]
        colors = cmap(norm(err))
        cax = fig.add_axes((0.915, 0.1, 0.018, 0.8 * top))
        fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=cax, label="error")
    else:
        colors = match_colors(ps)

    if sv.size:
        from matplotlib.collections import LineCollection

        vis_s = _visible(ps, s.drawn_vertices, s.drawn_faces)
        vis_t = _visible(pt, t.drawn_vertices, t.drawn_faces)
        lw = float(np.clip(60.0 / np.sqrt(sv.size), 0.4, 1.2))
        line_colors = colors.copy()
        line_colors[:, 3] = 0.55
        ax.add_collection(LineCollection(np.stack([ps[:, :2], pt[:, :2]], axis=1), colors=line_colors,  # type: ignore[arg-type]  # numpy/matplotlib stubs are stricter than the code needs
                                         linewidths=lw, zorder=2), autolim=False)
        marker = float(np.clip(1500.0 / sv.size, 6.0, 40.0))
        for p, vis in ((ps, vis_s), (pt, vis_t)):
            for mask, alpha, scale in ((~vis, 0.35, 0.6), (vis, 1.0, 1.0)):
                if mask.any():
                    c = colors[mask].copy()
                    c[:, 3] = alpha
                    ax.scatter(p[mask, 0], p[mask, 1], s=marker * scale, c=c, edgecolors=(0, 0, 0, alpha),
                               linewidths=0.4, zorder=3)
    _frame_axes(ax, np.vstack([s.drawn_vertices[:, :2], t.drawn_vertices[:, :2]]))
    if title:
        fig.suptitle(title, y=0.985, fontsize=max(8.0, h / 50.0))
    out = _save_png(fig, path, (w, h), force)
    log.info("wrote match picture %s (%d pairs)", out, sv.size)
    return out


def dense_colors(source: Mesh, target: Mesh, dense: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-vertex colours of a dense map: the target coloured by position, the source by its
    images' colours (a correct map shows the same pattern on both shapes).

    Parameters
    ----------
    source, target : Mesh
    dense : (n_source,) array_like of int
        Target vertex of every source vertex.

    Returns
    -------
    source_rgba : (n_source, 4) float64
    target_rgba : (n_target, 4) float64

    Raises
    ------
    HiercorrError
        If ``dense`` does not have one target vertex per source vertex.
    """
    d = _check_indices("render_dense", "dense", dense, target.n_vertices)
    if d.size != source.n_vertices:
        raise InvalidInputError(f"render_dense: dense must have one entry per source vertex "
                            f"({source.n_vertices}), got {d.size}")
    tc = match_colors(np.asarray(target.vertices) @ view_frame(target.vertices).T)
    return tc[d], tc


def _face_colors(mesh: Mesh, drawn_faces: NDArray[np.int64], drawn_vertices_mesh: Mesh,
                 vertex_rgba: NDArray[np.float64]) -> NDArray[np.float64]:
    """(m_drawn, 3) RGB per drawn face: the mean colour of its nearest original face."""
    face_rgb = vertex_rgba[np.asarray(mesh.faces)][:, :, :3].mean(axis=1)
    if drawn_faces.shape[0] == mesh.n_faces and drawn_vertices_mesh.n_vertices == mesh.n_vertices:
        return face_rgb
    return face_rgb[_nearest_faces(mesh, drawn_vertices_mesh)]


def render_dense(source: Mesh, target: Mesh, dense: ArrayLike, path: str | os.PathLike[str], *,
                 size: tuple[int, int] = (1600, 800), title: str | None = None,
                 force: bool = False) -> Path:
    """Draw a dense map as a colour transferred from target (right) to source (left), as a PNG.

    Parameters
    ----------
    source, target : Mesh
    dense : (n_source,) array_like of int
        Target vertex of every source vertex (``MatchResult.dense``).
    path : path-like
    size : (int, int)
        PNG size in pixels.
    title : str, optional
    force : bool
        Overwrite ``path`` if it exists.

    Returns
    -------
    Path

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is False.
    HiercorrError
        If ``dense`` does not fit the meshes.
    """
    path = Path(path)
    check_writable(path, force)
    w, h = _check_size("render_dense", size)
    sc, tc = dense_colors(source, target, dense)
    s, t = place_pair(source, target)
    fig = _new_figure((w, h))
    top = 0.93 if title else 1.0
    ax = fig.add_axes((0.0, 0.0, 1.0, top))
    for mesh, placed, rgba in ((source, s, sc), (target, t, tc)):
        drawn = Mesh(placed.drawn_vertices, placed.drawn_faces)
        screen = Mesh(placed.vertices, np.asarray(mesh.faces))
        _draw_surface(ax, placed.drawn_vertices, placed.drawn_faces,
                      base=_face_colors(screen, placed.drawn_faces, drawn, rgba))
    _frame_axes(ax, np.vstack([s.drawn_vertices[:, :2], t.drawn_vertices[:, :2]]))
    if title:
        fig.suptitle(title, y=0.985, fontsize=max(8.0, h / 50.0))
    out = _save_png(fig, path, (w, h), force)
    log.info("wrote dense-map picture %s", out)
    return out


def _nearest_faces(mesh: Mesh, drawn: Mesh) -> NDArray[np.int64]:
    """(m_drawn,) int64: for each face of the drawn copy, the original face nearest to it
    (by centroid); face labels travel to the decimated copy through it."""
    from scipy.spatial import cKDTree

    c_orig = np.asarray(mesh.vertices)[np.asarray(mesh.faces)].mean(axis=1)
    c_drawn = np.asarray(drawn.vertices)[np.asarray(drawn.faces)].mean(axis=1)
    _, nearest = cKDTree(c_orig).query(c_drawn)
    return np.asarray(nearest, dtype=np.int64)


def render_tree(mesh: Mesh, tree: "DecompositionTree", keypoint_vertices: ArrayLike,
                path: str | os.PathLike[str], *, size: tuple[int, int] = (1600, 800),
                force: bool = False) -> Path:
    """Draw a decomposition tree, one panel per level (as the paper's Figure 1), as a PNG.

    Parameters
    ----------
    mesh : Mesh
        The working mesh the tree was built on (``TreeNode.patch_faces`` index its faces).
    tree : DecompositionTree
        The tree.
    keypoint_vertices : (k,) array_like of int
        Vertex index of each keypoint on ``mesh`` (``TreeNode.keypoints`` index this array).
    path : path-like
        The PNG to write.
    size : (int, int)
        Width and height of the PNG in pixels, exactly.
    force : bool
        Overwrite ``path`` if it exists.

    Returns
    -------
    Path
        The file written.

    Notes
    -----
    In the panel of level ``l`` each node of that level colours its patch faces (``tab10``
    colours, then ``tab20``; a face in two patches takes the later node's colour); other faces
    are grey. Keypoints of a level's nodes are dots in their node's colour, all others small
    black dots. Panels are laid out in rows of at most four.

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is False.
    HiercorrError
        If a keypoint or patch face index is out of range.
    """
    owner = "render_tree"
    path = Path(path)
    check_writable(path, force)
    w, h = _check_size(owner, size)
    if not isinstance(mesh, Mesh):
        raise InvalidInputError(f"mesh of {owner} must be a hiercorr Mesh, got {type(mesh).__name__}")
    if not callable(getattr(tree, "levels", None)) or not hasattr(tree, "nodes"):
        raise InvalidInputError(f"tree of {owner} must be a DecompositionTree, got {type(tree).__name__}")
    kv = _check_indices(owner, "keypoint_vertices", keypoint_vertices, mesh.n_vertices)
    for node in tree:
        if node.keypoints.size and (node.keypoints.min() < 0 or node.keypoints.max() >= kv.size):
            raise InvalidInputError(
                f"tree node {node.id} has keypoint indices in [{int(node.keypoints.min())}, "
                f"{int(node.keypoints.max())}], but {owner} got {kv.size} keypoint_vertices"
            )
        pf = node.patch_faces
        if pf.size and (pf.min() < 0 or pf.max() >= mesh.n_faces):
            raise InvalidInputError(
                f"tree node {node.id} has patch faces in [{int(pf.min())}, {int(pf.max())}], "
                f"but the mesh has {mesh.n_faces} faces"
            )

    from matplotlib import colormaps

    levels = tree.levels()
    n_panels = len(levels)
    ncols = min(n_panels, 4)
    nrows = int(np.ceil(n_panels / ncols))
    palette = np.vstack([colormaps["tab10"](np.arange(10))[:, :3], colormaps["tab20"](np.arange(20))[:, :3]])

    rot = view_frame(mesh.vertices)
    drawn, decimated = decimate_for_display(mesh)
    scale = float(np.sqrt(mesh.area)) if mesh.area > 0 else 1.0
    r = np.asarray(mesh.vertices) @ rot.T
    center = ((r.min(axis=0) + r.max(axis=0)) / 2.0) @ rot
    dv = _project(np.asarray(drawn.vertices), rot, center, scale, np.zeros(3))
    df = np.asarray(drawn.faces)
    kp = _project(np.asarray(mesh.vertices)[kv], rot, center, scale, np.zeros(3))
    kp_visible = _visible(kp, dv, df)
    nearest = _nearest_faces(mesh, drawn) if decimated else None

    fig = _new_figure((w, h))
    for li, nodes in enumerate(levels):
        labels = np.full(mesh.n_faces, -1, dtype=np.int64)
        kp_label = np.full(kv.size, -1, dtype=np.int64)
        for j, node in enumerate(nodes):
            labels[node.patch_faces] = j
            kp_label[node.keypoints] = j
        face_labels = labels if nearest is None else labels[nearest]
        base = np.where(face_labels[:, None] >= 0, palette[face_labels % len(palette)], _SURFACE_GREY)
        ax = fig.add_subplot(nrows, ncols, li + 1)
        _draw_surface(ax, dv, df, base)
        has = kp_label >= 0
        for mask, alpha in ((~kp_visible, 0.35), (kp_visible, 1.0)):
            sel = mask & has
            if sel.any():
                c = np.column_stack([palette[kp_label[sel] % len(palette)] * 0.45, np.full(sel.sum(), alpha)])
                ax.scatter(kp[sel, 0], kp[sel, 1], s=16, c=c, edgecolors=(1, 1, 1, alpha), linewidths=0.6, zorder=3)
            sel = mask & ~has
            if sel.any():
                ax.scatter(kp[sel, 0], kp[sel, 1], s=4, c=[(0, 0, 0, alpha)], zorder=3)
        _frame_axes(ax, dv[:, :2])
        ax.set_title(f"level {li}: {len(nodes)} region(s)", fontsize=max(8.0, h / (45.0 * nrows)))
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.93, wspace=0.02, hspace=0.1)
    out = _save_png(fig, path, (w, h), force)
    log.info("wrote tree picture %s (%d levels, %d nodes)", out, n_panels, len(tree))
    return out
