"""Mesh I/O round trips and errors, cleaning maps, simplification with vertex maps."""

from __future__ import annotations

import gzip
import os
from pathlib import Path

import numpy as np
import pytest

from hiercorr import ConfigError, InvalidMeshError, Mesh, MeshIOError, OutputExistsError
from hiercorr.mapfiles import read_vertex_map, write_vertex_map
from hiercorr.meshfiles import SUPPORTED_EXTENSIONS, read_mesh, write_mesh
from hiercorr.preprocess import SIMPLIFY_TOLERANCE, VertexMap, clean_mesh, largest_component, simplify_mesh

DATA = Path(os.environ.get("HIERCORR_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def data_file(*parts: str) -> Path:
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared data not found at {path} (set HIERCORR_DATA to the data folder)")
    return path


def octahedron(scale: float = 1.0) -> Mesh:
    """A closed octahedron with irrational coordinates (tests full float64 precision)."""
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    v = v * scale * np.pi + np.array([0.1, 1 / 3, -2 ** 0.5])
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5],
                  [0, 3, 5]])
    return Mesh(v, f)


def shuffled_octahedron() -> Mesh:
    """Vertex order that no reader could guess from the faces' order."""
    m = octahedron()
    perm = np.array([4, 0, 5, 2, 1, 3])
    inv = np.argsort(perm)
    return Mesh(m.vertices[perm], inv[m.faces][::-1])


# -- round trips -------------------------------------------------------------------------------
@pytest.mark.parametrize("ext", [".off", ".ply", ".obj", ".off.gz", ".ply.gz", ".obj.gz"])
def test_exact_round_trip_keeps_vertex_order_and_values(tmp_path, ext):
    m = shuffled_octahedron()
    path = write_mesh(m, tmp_path / f"m{ext}")
    assert path == tmp_path / f"m{ext}"
    r = read_mesh(path)
    np.testing.assert_array_equal(r.vertices, m.vertices)  # bit-exact float64
    np.testing.assert_array_equal(r.faces, m.faces)


@pytest.mark.parametrize("ext", [".stl", ".stl.gz"])
def test_stl_round_trip_merges_corners_into_an_indexed_mesh(tmp_path, ext):
    m = shuffled_octahedron()
    r = read_mesh(write_mesh(m, tmp_path / f"m{ext}"))
    assert r.n_vertices == 6 and r.n_faces == 8  # 24 corners merged back to 6 vertices
    assert np.all(r.edge_face_counts == 2)
    # same geometry (float32 precision); vertex ids may differ: compare faces as point triples
    np.testing.assert_allclose(np.sort(r.vertices, axis=0), np.sort(m.vertices, axis=0), atol=1e-6)
    np.testing.assert_allclose(r.vertices[r.faces], m.vertices[m.faces], atol=1e-6)
    assert r.area == pytest.approx(m.area, rel=1e-6)


def test_gz_file_is_gzip(tmp_path):
    p = write_mesh(octahedron(), tmp_path / "m.off.gz")
    assert gzip.decompress(p.read_bytes()).startswith(b"OFF")


def test_read_off_with_comments_quads_and_header_on_one_line(tmp_path):
    p = tmp_path / "q.off"
    p.write_text("OFF 4 1 0\n# a comment\n0 0 0\n1 0 0\n1 1 0\n0 1 0  # trailing\n4 0 1 2 3\n")
    m = read_mesh(p)
    assert m.n_faces == 2 and m.area == pytest.approx(1.0)


def test_read_obj_with_slashes_and_negative_indices(tmp_path):
    p = tmp_path / "t.obj"
    p.write_text("o x\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf -3/1 -1/1 -2/1\n")
    m = read_mesh(p)
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 2, 1]])


def test_real_off_reads_tosca_wolf():
    m = read_mesh(data_file("meshes", "tosca", "wolf0.off"))
    assert m.n_vertices == 4344
    assert m.n_components == 1


# -- errors ------------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    with pytest.raises(MeshIOError, match="no such file"):
        read_mesh(tmp_path / "nothing.off")


def test_folder(tmp_path):
    (tmp_path / "dir.off").mkdir()
    with pytest.raises(MeshIOError, match="folder"):
        read_mesh(tmp_path / "dir.off")


@pytest.mark.parametrize("name", ["m.xyz", "m", "m.gz", "m.off.zip"])
def test_unknown_extension_lists_supported(tmp_path, name):
    (tmp_path / name).write_text("OFF\n")
    with pytest.raises(MeshIOError, match=r"unsupported.*\.off, \.ply"):
        read_mesh(tmp_path / name)
    with pytest.raises(MeshIOError, match="unsupported"):
        write_mesh(octahedron(), tmp_path / ("w" + name))


@pytest.mark.parametrize("ext", SUPPORTED_EXTENSIONS)
def test_binary_garbage(tmp_path, ext):
    junk = np.random.default_rng(1).bytes(3000)
    p = tmp_path / f"junk{ext}"
    p.write_bytes(junk)
    with pytest.raises(MeshIOError):
        read_mesh(p)


def test_truncated_off_is_an_error_not_a_partial_mesh(tmp_path):
    p = tmp_path / "t.off"
    p.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1")
    with pytest.raises(MeshIOError, match="truncated OFF face line 1"):
        read_mesh(p)
    p.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n")
    with pytest.raises(MeshIOError, match="announces 4 vertices and 2 faces"):
        read_mesh(p)
    p.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1")
    with pytest.raises(MeshIOError, match="truncated"):
        read_mesh(p)


@pytest.mark.parametrize("ext", [".ply", ".stl", ".off.gz"])
def test_truncated_binary_files(tmp_path, ext):
    p = write_mesh(octahedron(), tmp_path / f"m{ext}")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) - 20])
    with pytest.raises(MeshIOError):
        read_mesh(p)


def test_bad_off_content(tmp_path):
    p = tmp_path / "b.off"
    p.write_text("OFF\n3 1 0\n0 0 zero\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(MeshIOError, match="vertex lines"):
        read_mesh(p)
    p.write_text("PLY\n3 1 0\n")
    with pytest.raises(MeshIOError, match="expected the header 'OFF'"):
        read_mesh(p)


@pytest.mark.parametrize("ext", [".off", ".ply", ".obj", ".stl"])
def test_empty_file_is_invalid_mesh(tmp_path, ext):
    p = tmp_path / f"e{ext}"
    p.write_bytes(b"")
    with pytest.raises(InvalidMeshError, match="empty"):
        read_mesh(p)


def test_points_without_faces(tmp_path):
    p = tmp_path / "p.off"
    p.write_text("OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(InvalidMeshError, match="no faces"):
        read_mesh(p)
    q = tmp_path / "p.obj"
    q.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(InvalidMeshError, match="no faces"):
        read_mesh(q)


def test_nan_and_out_of_range_reported_with_path(tmp_path):
    p = tmp_path / "n.off"
    p.write_text("OFF\n3 1 0\nnan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(InvalidMeshError, match=r"n\.off.*finite"):
        read_mesh(p)
    p.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    with pytest.raises(InvalidMeshError, match=r"\[0, 2\]"):
        read_mesh(p)


def test_no_overwrite_without_force(tmp_path):
    p = tmp_path / "m.ply"
    write_mesh(octahedron(), p)
    before = p.read_bytes()
    with pytest.raises(OutputExistsError, match="force"):
        write_mesh(octahedron(2.0), p)
    assert p.read_bytes() == before
    write_mesh(octahedron(2.0), p, force=True)
    assert read_mesh(p).area == pytest.approx(octahedron(2.0).area)
    assert [q.name for q in tmp_path.iterdir()] == ["m.ply"]  # no temporary file left over


# -- vertex maps -------------------------------------------------------------------------------
def test_vertex_map_validation_and_compose():
    m = octahedron()
    with pytest.raises(InvalidMeshError, match="to_input"):
        VertexMap(mesh=m, to_input=np.arange(5), from_input=np.arange(6))
    with pytest.raises(InvalidMeshError, match=r"from_input must hold indices in \[0, 5\]"):
        VertexMap(mesh=m, to_input=np.arange(6), from_input=np.array([0, 1, 2, 3, 4, 9]))
    ident = VertexMap.identity(m)
    both = ident.compose(ident)
    np.testing.assert_array_equal(both.to_input, np.arange(6))
    assert not both.to_input.flags.writeable
    with pytest.raises(InvalidMeshError, match="cannot compose"):
        ident.compose(VertexMap.identity(Mesh(np.eye(3), [[0, 1, 2]])))


def test_clean_merges_duplicate_vertex_and_drops_junk():
    base = octahedron()
    # vertex 6 duplicates vertex 2; vertex 7 is unreferenced; a degenerate and a duplicate face
    v = np.vstack([base.vertices, base.vertices[2], [[9.0, 9.0, 9.0]]])
    f = base.faces.copy()
    f[1] = [6, 1, 4]  # uses the duplicate instead of vertex 2
    f = np.vstack([f, [[0, 0, 1]], [[4, 2, 0]]])  # repeated index; same vertex set as face 0
    vm = clean_mesh(Mesh(v, f))
    assert vm.report == {"duplicate_vertices": 1, "degenerate_faces": 1, "duplicate_faces": 1,
                         "unreferenced_vertices": 1}
    np.testing.assert_array_equal(vm.mesh.vertices, base.vertices)
    np.testing.assert_array_equal(vm.mesh.faces, base.faces)
    assert vm.from_input[6] == 2  # the merged duplicate points to the kept vertex
    assert vm.from_input[7] == int(np.argmin(np.linalg.norm(base.vertices - 9.0, axis=1)))
    np.testing.assert_array_equal(vm.to_input, np.arange(6))
    assert np.all(vm.mesh.edge_face_counts == 2)


def test_clean_drops_zero_area_face_with_distinct_indices():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0]])
    f = np.array([[0, 1, 2], [0, 1, 3]])  # the second is collinear
    vm = clean_mesh(Mesh(v, f))
    assert vm.report["degenerate_faces"] == 1 and vm.report["unreferenced_vertices"] == 1
    assert vm.mesh.n_faces == 1 and vm.from_input[3] == 1


def test_clean_of_an_entirely_degenerate_mesh():
    with pytest.raises(InvalidMeshError, match="no face is left"):
        clean_mesh(Mesh(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]), [[0, 1, 2]]))


def test_clean_leaves_a_clean_mesh_alone_and_does_not_mutate():
    m = octahedron()
    vm = clean_mesh(m)
    assert set(vm.report.values()) == {0}
    np.testing.assert_array_equal(vm.from_input, np.arange(6))
    assert m.n_vertices == 6


def test_largest_component_keeps_the_biggest_by_area():
    small, big = octahedron(0.5), octahedron(2.0)
    v = np.vstack([small.vertices, big.vertices + 20.0])
    f = np.vstack([small.faces, big.faces + 6])
    vm = largest_component(Mesh(v, f))
    np.testing.assert_array_equal(vm.mesh.vertices, big.vertices + 20.0)
    np.testing.assert_array_equal(vm.mesh.faces, big.faces)
    np.testing.assert_array_equal(vm.to_input, np.arange(6, 12))
    np.testing.assert_array_equal(vm.from_input[6:], np.arange(6))
    assert vm.report == {"dropped_components": 1, "dropped_vertices": 6, "dropped_faces": 8}
    one = largest_component(big)
    assert one.mesh is big


def test_simplify_small_mesh_is_unchanged_and_bad_target_raises():
    m = octahedron()
    vm = simplify_mesh(m, 100)
    assert vm.mesh is m
    np.testing.assert_array_equal(vm.from_input, np.arange(6))
    for bad in (0, 3, 2.5, True):
        with pytest.raises(ConfigError, match="target_vertices"):
            simplify_mesh(m, bad)


@pytest.mark.slow
def test_simplify_tosca_cat_with_maps():
    m = read_mesh(data_file("meshes", "tosca", "cat0.off"))
    assert m.n_vertices == 27894
    vm = simplify_mesh(m, 10000)
    s = vm.mesh
    assert abs(s.n_vertices - 10000) <= SIMPLIFY_TOLERANCE * 10000
    assert s.n_components == 1
    assert s.area == pytest.approx(m.area, rel=0.02)
    scale = np.sqrt(m.area)
    d_to = np.linalg.norm(s.vertices - m.vertices[vm.to_input], axis=1)
    d_from = np.linalg.norm(m.vertices - s.vertices[vm.from_input], axis=1)
    assert d_to.max() < 0.02 * scale
    assert d_from.max() < 0.05 * scale and d_from.mean() < 0.005 * scale
    # the maps are consistent: going out and back lands near where one started
    back = m.vertices[vm.to_input[vm.from_input]]
    assert np.median(np.linalg.norm(back - m.vertices, axis=1)) < 0.005 * scale


def _grid_with_holes(n: int = 60) -> Mesh:
    """A wavy open square of (n+1)^2 vertices with square holes: boundary and genus-free
    topology unlike a closed shape's, so the Euler face budget must account for the boundary."""
    xs, ys = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    z = 0.1 * np.sin(6 * xs) * np.cos(5 * ys)
    v = np.column_stack([xs.ravel(), ys.ravel(), z.ravel()])
    faces = []
    for i in range(n):
        for j in range(n):
            if 10 <= i < 20 and 10 <= j < 20 or 35 <= i < 50 and 30 <= j < 38:
                continue  # holes
            a, b, c, d = i * (n + 1) + j, i * (n + 1) + j + 1, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1
            faces += [(a, b, d), (a, d, c)]
    f = np.array(faces, dtype=np.int64)
    used = np.unique(f)
    remap = np.full(v.shape[0], -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    return Mesh(v[used], remap[f])


@pytest.mark.parametrize("target", [400, 1500])
def test_simplify_open_mesh_lands_within_tolerance_and_is_deterministic(target):
    m = _grid_with_holes()
    vm = simplify_mesh(m, target)
    assert abs(vm.mesh.n_vertices - target) <= SIMPLIFY_TOLERANCE * target
    again = simplify_mesh(Mesh(m.vertices.copy(), m.faces.copy()), target)
    np.testing.assert_array_equal(again.mesh.vertices, vm.mesh.vertices)
    np.testing.assert_array_equal(again.mesh.faces, vm.mesh.faces)
    np.testing.assert_array_equal(again.to_input, vm.to_input)
    np.testing.assert_array_equal(again.from_input, vm.from_input)
    assert vm.to_input.shape == (vm.mesh.n_vertices,) and vm.from_input.shape == (m.n_vertices,)


# -- vertex map files --------------------------------------------------------------------------
def test_vertex_map_file_round_trip(tmp_path):
    values = np.array([3, -1, 0, 2])
    p = write_vertex_map(values, tmp_path / "m.txt", header="test map\nsecond line")
    assert p.read_text().startswith("# test map\n# second line\n3\n")
    got = read_vertex_map(p, n_vertices=4)
    np.testing.assert_array_equal(got, values)
    assert got.dtype == np.int64 and not got.flags.writeable
    with pytest.raises(OutputExistsError):
        write_vertex_map(values, p)


@pytest.mark.parametrize(
    ("text", "message"),
    [("# only a header\n", "no entries"), ("1\n2.5\n", "2.5"), ("1\nfoo\n", "foo"),
     ("1\n-2\n", "-1 \\(unknown\\)")],
)
def test_malformed_vertex_map_files(tmp_path, text, message):
    p = tmp_path / "bad.txt"
    p.write_text(text)
    with pytest.raises(MeshIOError, match=message):
        read_vertex_map(p)


def test_vertex_map_length_and_missing(tmp_path):
    p = write_vertex_map(np.arange(3), tmp_path / "m.txt")
    with pytest.raises(MeshIOError, match="expected 5"):
        read_vertex_map(p, n_vertices=5)
    with pytest.raises(MeshIOError, match="no such"):
        read_vertex_map(tmp_path / "none.txt")


def test_real_symmetry_map_reads():
    sym = read_vertex_map(data_file("maps", "tosca", "wolf.sym.txt"))
    assert sym.shape == (4344,) and sym.min() >= -1 and sym.max() < 4344
