"""Tests of hiercorr.viz.plotting: PNG pictures of matches and decomposition trees."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import open3d as o3d
import pytest
from conftest import icosphere as icosphere_mesh

from hiercorr.errors import ConfigError, HiercorrError, OutputExistsError
from hiercorr.mesh import Mesh
from hiercorr.tree import DecompositionTree, TreeNode
from hiercorr.viz.plotting import (
    _front_faces,
    _visible,
    decimate_for_display,
    match_colors,
    render_match,
    render_tree,
    view_frame,
)


def data_dir() -> Path:
    env = os.environ.get("HIERCORR_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"


def icosphere(subdiv: int = 3, scale: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> Mesh:
    """The unit icosphere of conftest.py, scaled per axis into an ellipsoid."""
    m = icosphere_mesh(subdiv)
    return Mesh(np.asarray(m.vertices) * np.asarray(scale), m.faces)


@pytest.fixture(scope="module")
def pair() -> tuple[Mesh, Mesh]:
    # ellipsoids with distinct axes, so the view is well defined; the target is bigger
    return icosphere(3, (2.0, 1.0, 0.6)), icosphere(3, (3.0, 1.5, 0.9))


def matches(source: Mesh, n: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    idx = rng.choice(source.n_vertices, n, replace=False).astype(np.int64)
    return idx, idx.copy()  # the two ellipsoids share vertex ids: identity is the true map


def read_png(path: Path) -> np.ndarray:
    img = mpimg.imread(path)
    assert img.dtype == np.float32  # a PNG: matplotlib reads it as floats in [0, 1]
    return img[..., :3]


def assert_not_blank(img: np.ndarray, min_share: float = 0.1) -> None:
    # background is white; a uniform image has zero variance
    assert img.std() > 0.05, f"picture looks uniform (std {img.std():.4f})"
    share = float(np.mean(img.min(axis=2) < 0.95))
    assert share > min_share, f"only {share:.3f} of the pixels are not background"


# -- render_match --------------------------------------------------------------------------------
def test_render_match_writes_png_of_exact_size(pair, tmp_path):
    s, t = pair
    sv, tv = matches(s)
    out = render_match(s, t, sv, tv, tmp_path / "m.png", size=(640, 320), title="two ellipsoids")
    assert out == tmp_path / "m.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = read_png(out)
    assert img.shape == (320, 640, 3)
    assert_not_blank(img)


def test_render_match_odd_size(pair, tmp_path):
    s, t = pair
    sv, tv = matches(s, 5)
    img = read_png(render_match(s, t, sv, tv, tmp_path / "odd.png", size=(333, 211)))
    assert img.shape == (211, 333, 3)


def test_both_shapes_are_drawn_side_by_side(pair, tmp_path):
    s, t = pair
    img = read_png(render_match(s, t, [], [], tmp_path / "empty.png", size=(800, 400)))
    ink = img.min(axis=2) < 0.95
    cols = ink.any(axis=0)
    # two blobs: ink on the left half and on the right half, and a gap between them
    assert cols[:350].any() and cols[450:].any()
    runs = np.flatnonzero(np.diff(cols.astype(int)) != 0)
    assert runs.size >= 3, "expected two separate shapes with a gap between them"


def test_error_view_differs_from_plain_and_has_colorbar(pair, tmp_path):
    s, t = pair
    sv, tv = matches(s)
    errors = np.linspace(0.0, 1.0, sv.size)
    plain = read_png(render_match(s, t, sv, tv, tmp_path / "plain.png", size=(640, 320)))
    err = read_png(render_match(s, t, sv, tv, tmp_path / "err.png", errors=errors, size=(640, 320)))
    assert np.mean(np.abs(plain - err)) > 0.005
    # the colour bar sits in the right tenth of the error view: viridis yellow (high R, G; low B)
    right = err[:, int(0.9 * 640):]
    yellow = (right[..., 0] > 0.8) & (right[..., 1] > 0.8) & (right[..., 2] < 0.3)
    assert yellow.sum() > 20
    right_plain = plain[:, int(0.9 * 640):]
    assert ((right_plain[..., 0] > 0.8) & (right_plain[..., 1] > 0.8) & (right_plain[..., 2] < 0.3)).sum() == 0


def test_existing_file_is_not_overwritten_without_force(pair, tmp_path):
    s, t = pair
    sv, tv = matches(s, 5)
    p = tmp_path / "exists.png"
    p.write_bytes(b"keep me")
    with pytest.raises(OutputExistsError):
        render_match(s, t, sv, tv, p, size=(200, 100))
    assert p.read_bytes() == b"keep me"
    render_match(s, t, sv, tv, p, size=(200, 100), force=True)
    assert read_png(p).shape == (100, 200, 3)
    assert not [q for q in tmp_path.iterdir() if q.name.endswith(".tmp")]


def test_inputs_are_not_mutated(pair, tmp_path):
    s, t = pair
    sv, tv = matches(s)
    errors = np.arange(sv.size, dtype=float)[::-1].copy()
    copies = sv.copy(), tv.copy(), errors.copy()
    v_before = s.vertices.copy()
    render_match(s, t, sv, tv, tmp_path / "x.png", errors=errors, size=(200, 100))
    for a, b in zip((sv, tv, errors), copies):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(s.vertices, v_before)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(source_vertices=[0, 1, 2], target_vertices=[0, 1]), "one length"),
        (dict(source_vertices=[0, 10**6], target_vertices=[0, 1]), "must be vertex indices in"),
        (dict(source_vertices=[0, -1], target_vertices=[0, 1]), "must be vertex indices in"),
        (dict(source_vertices=[0.5, 1.0], target_vertices=[0, 1]), "1-d array of integer vertex indices"),
        (dict(source_vertices=[[0, 1]], target_vertices=[[0, 1]]), "1-d array of integer vertex indices"),
        (dict(errors=[1.0]), "errors of render_match must have shape"),
        (dict(errors=[1.0, np.nan]), "must be finite"),
    ],
)
def test_bad_match_inputs_raise(pair, tmp_path, kwargs, match):
    s, t = pair
    args = dict(source_vertices=[0, 1], target_vertices=[0, 1])
    args.update(kwargs)
    with pytest.raises(HiercorrError, match=match):
        render_match(s, t, path=tmp_path / "bad.png", size=(100, 100), **args)
    assert not (tmp_path / "bad.png").exists()


@pytest.mark.parametrize("size", [(10, 100), (100, 0), (100.0, 100)])
def test_bad_size_raises(pair, tmp_path, size):
    s, t = pair
    with pytest.raises(ConfigError, match="size"):
        render_match(s, t, [0], [0], tmp_path / "bad.png", size=size)


def test_bad_size_shape_raises(pair, tmp_path):
    s, t = pair
    with pytest.raises(HiercorrError, match="pair of ints"):
        render_match(s, t, [0], [0], tmp_path / "bad.png", size=(100, 100, 3))


def test_not_a_mesh_raises(pair, tmp_path):
    s, _ = pair
    with pytest.raises(HiercorrError, match="must be a hiercorr Mesh"):
        render_match(s, "wolf.off", [0], [0], tmp_path / "bad.png")


# -- helpers -------------------------------------------------------------------------------------
def test_view_frame_looks_along_least_extent_with_z_up():
    m = icosphere(2, (0.3, 2.0, 1.0))  # thinnest along x, z is a screen axis
    r = view_frame(m.vertices)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(np.abs(r[2]), [1.0, 0.0, 0.0], atol=1e-9)  # toward the viewer: x
    np.testing.assert_allclose(r[1], [0.0, 0.0, 1.0], atol=1e-9)  # up: z


def test_view_frame_up_falls_back_when_z_is_the_view_axis():
    m = icosphere(2, (2.0, 1.0, 0.2))  # thinnest along z: we look along z, so up is y
    r = view_frame(m.vertices)
    np.testing.assert_allclose(np.abs(r[2]), [0.0, 0.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(r[1], [0.0, 1.0, 0.0], atol=1e-9)


def test_match_colors_follow_position():
    pts = np.array([[0.0, 0, 0], [1, 1, 1], [0, 0, 0], [0.5, 0, 1]])
    c = match_colors(pts)
    assert c.shape == (4, 4)
    np.testing.assert_array_equal(c[0], c[2])
    assert c[:, :3].min() == pytest.approx(0.1) and c[:, :3].max() == pytest.approx(0.9)
    assert match_colors(np.zeros((0, 3))).shape == (0, 4)


def test_decimate_for_display():
    big = icosphere(4)  # 5120 faces
    small, done = decimate_for_display(big, max_faces=1000)
    assert done and 0 < small.n_faces <= 1000
    # still a sphere of about the same size
    assert np.abs(np.linalg.norm(small.vertices, axis=1) - 1.0).max() < 0.1
    same, done = decimate_for_display(big, max_faces=10_000)
    assert same is big and not done


def test_back_faces_are_culled_only_on_closed_oriented_meshes():
    m = icosphere(3)
    front = _front_faces(np.asarray(m.vertices), np.asarray(m.faces))
    normals_z = m.face_normals[:, 2]
    # outward normals: kept faces face +z (the viewer)
    assert np.all(normals_z[front] > 0) and 0.4 < front.mean() < 0.6
    flipped = np.asarray(m.faces)[:, ::-1]  # inward orientation: the same faces are kept
    np.testing.assert_array_equal(_front_faces(np.asarray(m.vertices), flipped), front)
    open_faces = np.asarray(m.faces)[10:]  # a hole: no culling
    assert _front_faces(np.asarray(m.vertices), open_faces).all()


def test_visibility_front_and_back_pole():
    m = icosphere(3)
    v = np.asarray(m.vertices)
    vis = _visible(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [5.0, 5.0, 0.0]]), v, np.asarray(m.faces))
    np.testing.assert_array_equal(vis, [True, False, True])


# -- render_tree ---------------------------------------------------------------------------------
def _node(i, parent, level, faces, keypoints, children=()):
    return TreeNode(
        id=i, parent=parent, level=level, keypoints=np.asarray(keypoints, dtype=np.int64), medoid=0,
        area=1.0, descriptor=np.zeros(4), center=np.zeros(3), radius=1.0, children=tuple(children),
        child_distances=np.zeros((len(children), len(children))), patch_faces=np.asarray(faces, dtype=np.int64),
    )


@pytest.fixture(scope="module")
def tree_case():
    mesh = icosphere(3, (2.0, 1.0, 0.6))
    cx = mesh.vertices[mesh.faces].mean(axis=1)[:, 0]
    kv = np.arange(0, mesh.n_vertices, 11, dtype=np.int64)
    kx = mesh.vertices[kv, 0]
    all_faces, all_kp = np.arange(mesh.n_faces), np.arange(kv.size)
    nodes = (
        _node(0, -1, 0, all_faces, all_kp, (1, 2)),
        _node(1, 0, 1, np.flatnonzero(cx < 0), np.flatnonzero(kx < 0), (3, 4)),
        _node(2, 0, 1, np.flatnonzero(cx >= 0), np.flatnonzero(kx >= 0)),
        _node(3, 1, 2, np.flatnonzero(cx < -1.0), np.flatnonzero(kx < -1.0)),
        _node(4, 1, 2, np.flatnonzero((cx >= -1.0) & (cx < 0)), np.flatnonzero((kx >= -1.0) & (kx < 0))),
    )
    return mesh, DecompositionTree(nodes), kv


def _orange(img: np.ndarray) -> np.ndarray:
    # tab10 orange (1.0, 0.5, 0.05), shaded darker: red well above blue, green in between
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r - b > 0.35) & (g > b + 0.1) & (r > g + 0.15)


def test_render_tree_panels(tree_case, tmp_path):
    mesh, tree, kv = tree_case
    out = render_tree(mesh, tree, kv, tmp_path / "tree.png", size=(900, 300))
    img = read_png(out)
    assert img.shape == (300, 900, 3)
    assert_not_blank(img, min_share=0.08)
    thirds = [img[:, i * 300:(i + 1) * 300] for i in range(3)]
    # level 0 has one region (tab10 blue), level 1 two (blue and orange), level 2 has grey
    assert _orange(thirds[0]).sum() < 10
    assert _orange(thirds[1]).sum() > 200
    grey = lambda a: (np.ptp(a, axis=2) < 0.02) & (a.min(axis=2) > 0.3) & (a.min(axis=2) < 0.9)  # noqa: E731
    assert grey(thirds[2]).sum() > 5 * max(1, grey(thirds[1]).sum())


def test_render_tree_not_overwritten(tree_case, tmp_path):
    mesh, tree, kv = tree_case
    p = tmp_path / "t.png"
    p.write_bytes(b"old")
    with pytest.raises(OutputExistsError):
        render_tree(mesh, tree, kv, p, size=(300, 100))
    assert p.read_bytes() == b"old"
    render_tree(mesh, tree, kv, p, size=(300, 100), force=True)
    assert read_png(p).shape == (100, 300, 3)


def test_render_tree_bad_indices(tree_case, tmp_path):
    mesh, tree, kv = tree_case
    with pytest.raises(HiercorrError, match="keypoint_vertices"):
        render_tree(mesh, tree, kv[:3], tmp_path / "a.png")
    bad = DecompositionTree((_node(0, -1, 0, [0, mesh.n_faces], [0]),))
    with pytest.raises(HiercorrError, match="patch faces"):
        render_tree(mesh, bad, kv, tmp_path / "b.png")
    with pytest.raises(HiercorrError, match="DecompositionTree"):
        render_tree(mesh, {"nodes": []}, kv, tmp_path / "c.png")
    assert not list(tmp_path.iterdir())


def test_render_tree_decimated_mesh_keeps_region_colours(tmp_path, monkeypatch):
    # more faces than the display budget: labels travel to the decimated copy
    import hiercorr.viz.plotting as plotting

    monkeypatch.setattr(plotting, "MAX_DISPLAY_FACES", 1500)
    mesh = icosphere(4, (2.0, 1.0, 0.6))  # 5,120 faces
    assert plotting.decimate_for_display(mesh)[1]
    cx = mesh.vertices[mesh.faces].mean(axis=1)[:, 0]
    kv = np.array([int(np.argmin(mesh.vertices[:, 0])), int(np.argmax(mesh.vertices[:, 0]))])
    tree = DecompositionTree((
        _node(0, -1, 0, np.arange(mesh.n_faces), [0, 1], (1, 2)),
        _node(1, 0, 1, np.flatnonzero(cx < 0), [0]),
        _node(2, 0, 1, np.flatnonzero(cx >= 0), [1]),
    ))
    img = read_png(render_tree(mesh, tree, kv, tmp_path / "big.png", size=(600, 300)))
    right = img[:, 300:]
    orange = _orange(right)
    assert orange.sum() > 200
    # orange (node 2, x >= 0) covers one end of the ellipse and none of the other
    ink_cols = np.flatnonzero((right.min(axis=2) < 0.95).sum(axis=0) > 20)
    lo, hi = ink_cols.min(), ink_cols.max()
    quarter = (hi - lo) // 4
    ends = sorted([orange[:, lo:lo + quarter].sum(), orange[:, hi - quarter:hi].sum()])
    assert ends[0] == 0 and ends[1] > 100


# -- real data -----------------------------------------------------------------------------------
def _load_off(path: Path) -> Mesh:
    m = o3d.io.read_triangle_mesh(str(path))
    return Mesh(np.asarray(m.vertices), np.asarray(m.triangles))


@pytest.mark.slow
def test_render_match_on_tosca_wolves(tmp_path):
    folder = data_dir() / "meshes" / "tosca"
    if not (folder / "wolf0.off").exists() or not (folder / "wolf1.off").exists():
        pytest.skip(f"TOSCA wolves not found in {folder} (set HIERCORR_DATA to the shared data folder)")
    s, t = _load_off(folder / "wolf0.off"), _load_off(folder / "wolf1.off")
    rng = np.random.default_rng(3)
    sv = rng.choice(s.n_vertices, 50, replace=False)
    tv = sv.copy()
    tv[:5] = rng.integers(0, t.n_vertices, 5)  # five wrong pairs
    errors = np.linalg.norm(t.vertices[tv] - t.vertices[sv], axis=1)
    plain = read_png(render_match(s, t, sv, sv, tmp_path / "wolf.png"))
    err = read_png(render_match(s, t, sv, tv, tmp_path / "wolf_err.png", errors=errors, title="wolf0 -> wolf1"))
    assert plain.shape == err.shape == (800, 1600, 3)
    assert_not_blank(plain)
    assert_not_blank(err)
    assert np.mean(np.abs(plain - err)) > 0.005
