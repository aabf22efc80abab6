"""An interactive view of a match: a self-contained HTML page drawn by plotly.

The page holds both shapes (plotly ``Mesh3d``) side by side, the matched points (``Scatter3d``
markers) and the lines joining them, in the same screen frame and scale as the PNG of
:func:`hiercorr.viz.plotting.render_match` (each shape scaled by 1/sqrt(area), seen along the
source's axis of least extent). plotly.js is written into the page (``include_plotlyjs=True``),
so it opens offline in any browser, which can rotate, zoom and hover it (hover names each pair's
vertex ids and error). plotly draws 3-D scenes with WebGL.

plotly is imported only when a page is made; it is installed with Open3D (through ``dash``).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hiercorr.errors import InvalidInputError
from hiercorr.fileio import atomic_write_text, check_writable
from hiercorr.mesh import Mesh
from hiercorr.viz.plotting import check_match_inputs, match_colors, place_pair

__all__ = ["match_html", "match_figure", "dense_html"]

log = logging.getLogger(__name__)

_GREY = "rgb(228,228,228)"


def _import_plotly() -> Any:
    try:
        import plotly.graph_objects as go
    except ImportError:  # pragma: no cover - plotly ships with open3d
        raise InvalidInputError(
            "the HTML view needs plotly; install it with `pip install plotly`"
        ) from None
    return go


def _rgb_strings(rgba: NDArray[np.float64]) -> list[str]:
    """CSS colours of (p, 4) RGBA rows in [0, 1]."""
    c = np.round(np.asarray(rgba)[:, :3] * 255).astype(int)
    return [f"rgb({r},{g},{b})" for r, g, b in c]


def match_figure(source: Mesh, target: Mesh, source_vertices: ArrayLike, target_vertices: ArrayLike,
                 *, errors: ArrayLike | None = None, title: str | None = None) -> Any:
    """Build the plotly figure of a match (what :func:`match_html` writes).

    Parameters
    ----------
    source, target : Mesh
        The shapes; the source is placed on the left.
    source_vertices, target_vertices : (M,) array_like of int
        Matched vertex indices.
    errors : (M,) array_like of float, optional
        An error per pair; when given, points and lines are coloured by it (Viridis) with a
        colour bar, else by the source point's position.
    title : str, optional
        The figure title.

    Returns
    -------
    plotly.graph_objects.Figure
    """
    go = _import_plotly()
    sv, tv, err = check_match_inputs("match_html", source, target, source_vertices, target_vertices, errors)
    s, t = place_pair(source, target)
    ps, pt = s.vertices[sv], t.vertices[tv]
    traces = []
    for name, shape in (("source", s), ("target", t)):
        v, f = shape.drawn_vertices, shape.drawn_faces
        traces.append(go.Mesh3d(
            x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2], name=name,
            color=_GREY, flatshading=False, hoverinfo="skip", showscale=False,
            lighting=dict(ambient=0.55, diffuse=0.7, specular=0.05, roughness=0.9),
        ))
    m = sv.size
    if m:
        hover = [
            f"pair {i}: source {a} \u2192 target {b}" + ("" if err is None else f"<br>error {err[i]:.4g}")
            for i, (a, b) in enumerate(zip(sv.tolist(), tv.tolist()))
        ]
        # lines: one trace, pairs separated by NaN gaps
        seg = np.full((m, 3, 3), np.nan)
        seg[:, 0], seg[:, 1] = ps, pt
        seg = seg.reshape(-1, 3)  # type: ignore[assignment]  # numpy/matplotlib stubs are stricter than the code needs
        if err is not None:
            hi = float(err.max()) if err.max() > 0 else 1.0
            marker = dict(size=5, color=err, colorscale="Viridis", cmin=0.0, cmax=hi,
                          colorbar=dict(title=dict(text="error")), line=dict(width=0.5, color="black"))
            line = dict(width=3, color=np.repeat(err, 3), colorscale="Viridis", cmin=0.0, cmax=hi)
        else:
            rgb = _rgb_strings(match_colors(ps))
            marker = dict(size=5, color=rgb, line=dict(width=0.5, color="black"))
            line = dict(width=3, color=[c for c in rgb for _ in range(3)])
        traces.append(go.Scatter3d(x=seg[:, 0], y=seg[:, 1], z=seg[:, 2], mode="lines", line=line,
                                   opacity=0.6, hoverinfo="skip", name="matches", showlegend=False))
        for name, p in (("source points", ps), ("target points", pt)):
            traces.append(go.Scatter3d(x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="markers", marker=marker,
                                       text=hover, hoverinfo="text", name=name, showlegend=False))
            marker = dict(marker, showscale=False) if err is not None else marker
    fig = _figure(go, traces, title)
    return fig


def _figure(go: Any, traces: list[Any], title: str | None) -> Any:
    """The plotly figure of ``traces``: hidden axes, an orthographic camera looking down z."""
    fig = go.Figure(data=traces)
    hidden = dict(visible=False, showbackground=False)
    fig.update_layout(
        title=dict(text=title) if title else None,
        scene=dict(xaxis=hidden, yaxis=hidden, zaxis=hidden, aspectmode="data",
                   camera=dict(eye=dict(x=0.0, y=0.0, z=1.6), up=dict(x=0.0, y=1.0, z=0.0),
                               projection=dict(type="orthographic"))),
        margin=dict(l=0, r=0, t=40 if title else 0, b=0), paper_bgcolor="white", showlegend=False,
    )
    return fig


def match_html(source: Mesh, target: Mesh, source_vertices: ArrayLike, target_vertices: ArrayLike,
               path: str | os.PathLike[str], *, errors: ArrayLike | None = None,
               force: bool = False, title: str | None = None) -> Path:
    """Write a self-contained, rotatable HTML view of a match.

    Parameters
    ----------
    source, target : Mesh
        The shapes; the source is placed on the left.
    source_vertices, target_vertices : (M,) array_like of int
        Matched vertex indices: ``source_vertices[i]`` corresponds to ``target_vertices[i]``.
    path : path-like
        The HTML file to write.
    errors : (M,) array_like of float, optional
        An error per pair; when given, points and lines are coloured by it with a colour bar.
    force : bool
        Overwrite ``path`` if it exists.
    title : str, optional
        The page's figure title.

    Returns
    -------
    Path
        The file written (a few MB: plotly.js is inlined so the page works offline).

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is False (checked before any work).
    HiercorrError
        If the arrays are malformed, or plotly is missing.
    """
    path = Path(path)
    check_writable(path, force)
    fig = match_figure(source, target, source_vertices, target_vertices, errors=errors, title=title)
    import plotly.io as pio

    html = pio.to_html(fig, include_plotlyjs=True, full_html=True, default_width="100%",
                       default_height="96vh", config={"displaylogo": False})
    out = atomic_write_text(path, html, force=force)
    log.info("wrote HTML view %s (%d pairs, %.1f MB)", out, np.asarray(source_vertices).size, len(html) / 1e6)
    return out


def dense_html(source: Mesh, target: Mesh, dense: ArrayLike, path: str | os.PathLike[str], *,
               force: bool = False, title: str | None = None) -> Path:
    """Write a rotatable HTML view of a dense map: colour transferred from target to source.

    Parameters
    ----------
    source, target : Mesh
    dense : (n_source,) array_like of int
        Target vertex of every source vertex.
    path : path-like
    force : bool
        Overwrite ``path`` if it exists.
    title : str, optional

    Returns
    -------
    Path

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is False.
    HiercorrError
        If ``dense`` does not fit the meshes, or plotly is missing.
    """
    from hiercorr.viz.plotting import dense_colors

    path = Path(path)
    check_writable(path, force)
    go = _import_plotly()
    sc, tc = dense_colors(source, target, dense)
    s, t = place_pair(source, target, max_faces=10**9)  # per-vertex colours need the exact meshes
    traces = []
    for name, shape, rgba in (("source", s, sc), ("target", t, tc)):
        v, f = shape.vertices, shape.drawn_faces
        traces.append(go.Mesh3d(x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2], name=name,
                                vertexcolor=_rgb_strings(rgba), flatshading=False, hoverinfo="skip",
                                lighting=dict(ambient=0.55, diffuse=0.7, specular=0.05, roughness=0.9)))
    fig = _figure(go, traces, title)
    import plotly.io as pio

    html = pio.to_html(fig, include_plotlyjs=True, full_html=True, default_width="100%",
                       default_height="96vh", config={"displaylogo": False})
    out = atomic_write_text(path, html, force=force)
    log.info("wrote dense HTML view %s (%.1f MB)", out, len(html) / 1e6)
    return out
