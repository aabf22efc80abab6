"""Tests of hiercorr.viz.htmlview: the self-contained interactive HTML view of a match."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import open3d as o3d
import pytest

from hiercorr.errors import HiercorrError, OutputExistsError
from hiercorr.mesh import Mesh
from hiercorr.viz.htmlview import match_figure, match_html

CHROMIUM = Path("/usr/bin/chromium")
# Flags that make headless Chromium draw plotly's WebGL canvas on a machine without a GPU:
# --enable-unsafe-swiftshader opts in to the software (SwiftShader) WebGL that Chromium otherwise
# only falls back to with a deprecation warning; --use-gl=swiftshader gives an EMPTY canvas.
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
    "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


def ellipsoid(scale: tuple[float, float, float], subdiv: int = 3) -> Mesh:
    m = o3d.geometry.TriangleMesh.create_icosahedron(radius=1.0).subdivide_midpoint(subdiv)
    v = np.asarray(m.vertices)
    return Mesh(v / np.linalg.norm(v, axis=1, keepdims=True) * np.asarray(scale), np.asarray(m.triangles))


@pytest.fixture(scope="module")
def pair() -> tuple[Mesh, Mesh]:
    return ellipsoid((2.0, 1.0, 0.6)), ellipsoid((3.0, 1.5, 0.9))


IDX = np.arange(0, 600, 15, dtype=np.int64)


def test_figure_holds_both_meshes_points_and_lines(pair):
    s, t = pair
    fig = match_figure(s, t, IDX, IDX)
    kinds = [tr.type for tr in fig.data]
    assert kinds.count("mesh3d") == 2 and kinds.count("scatter3d") == 3
    src, tgt = fig.data[0], fig.data[1]
    assert len(src.i) == s.n_faces and len(tgt.x) == t.n_vertices
    # side by side: the target lies entirely to the right of the source
    assert np.min(tgt.x) > np.max(src.x)
    lines = fig.data[2]
    assert len(lines.x) == 3 * IDX.size and np.isnan(np.asarray(lines.x, dtype=float)[2::3]).all()
    # each line joins the two points of its pair
    ps, pt = fig.data[3], fig.data[4]
    np.testing.assert_allclose(np.asarray(lines.x, dtype=float)[0::3], ps.x)
    np.testing.assert_allclose(np.asarray(lines.x, dtype=float)[1::3], pt.x)
    # matched points share a colour
    assert list(ps.marker.color) == list(pt.marker.color)


def test_error_view_colours_by_error(pair):
    s, t = pair
    errors = np.linspace(0, 2, IDX.size)
    fig = match_figure(s, t, IDX, IDX, errors=errors)
    ps = fig.data[3]
    np.testing.assert_allclose(ps.marker.color, errors)
    assert ps.marker.cmax == pytest.approx(2.0) and ps.marker.showscale is not False
    assert fig.data[4].marker.showscale is False  # one colour bar, not two
    assert "error 2" in fig.data[3].text[-1]


def test_match_html_is_self_contained(pair, tmp_path):
    s, t = pair
    out = match_html(s, t, IDX, IDX, tmp_path / "view.html", title="ellipsoids")
    html = out.read_text(encoding="utf-8")
    assert html.lstrip().lower().startswith("<html") or html.lstrip().lower().startswith("<!doctype")
    assert len(html) > 1_000_000  # plotly.js is inlined
    assert not re.search(r"<script[^>]+src=", html), "the page must not load scripts from elsewhere"
    assert "Plotly.newPlot" in html and '"mesh3d"' in html and '"scatter3d"' in html


def test_match_html_not_overwritten_without_force(pair, tmp_path):
    s, t = pair
    p = tmp_path / "v.html"
    p.write_text("old")
    with pytest.raises(OutputExistsError):
        match_html(s, t, IDX, IDX, p)
    assert p.read_text() == "old"
    match_html(s, t, IDX, IDX, p, force=True)
    assert "Plotly.newPlot" in p.read_text()


def test_match_html_bad_inputs(pair, tmp_path):
    s, t = pair
    with pytest.raises(HiercorrError, match="one length"):
        match_html(s, t, IDX, IDX[:-1], tmp_path / "a.html")
    with pytest.raises(HiercorrError, match="must have shape"):
        match_html(s, t, IDX, IDX, tmp_path / "b.html", errors=[1.0])
    with pytest.raises(HiercorrError, match="vertex indices in"):
        match_html(s, t, [s.n_vertices], [0], tmp_path / "c.html")
    assert not list(tmp_path.iterdir())


def test_empty_match_draws_shapes_only(pair, tmp_path):
    s, t = pair
    fig = match_figure(s, t, [], [])
    assert [tr.type for tr in fig.data] == ["mesh3d", "mesh3d"]
    json.loads(fig.to_json())  # serialisable


@pytest.mark.slow
def test_chromium_draws_the_page(pair, tmp_path):
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is absent (install the Debian package 'chromium') so the page cannot be rendered")
    s, t = pair
    page = match_html(s, t, IDX, IDX, tmp_path / "view.html")
    shot = tmp_path / "shot.png"
    cmd = [str(CHROMIUM), *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
           f"--screenshot={shot}", "--window-size=1200,800", page.resolve().as_uri()]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    except subprocess.TimeoutExpired:
        pytest.fail("headless chromium did not finish within 180 s")
    assert shot.exists(), f"chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr[-2000:]}"
    img = mpimg.imread(shot)[..., :3]
    assert img.shape == (800, 1200, 3)
    # with the WebGL canvas empty only the mode bar shows (about 1% of the pixels): the shapes
    # cover far more
    share = float(np.mean(img.min(axis=2) < 0.9))
    assert share > 0.05, f"only {share:.3f} of the screenshot is drawn: WebGL did not render"
    assert img.std() > 0.1
    # the grey meshes are there, not only the coloured points and lines
    grey = (np.ptp(img, axis=2) < 0.03) & (img.min(axis=2) > 0.2) & (img.min(axis=2) < 0.85)
    assert grey.mean() > 0.03
