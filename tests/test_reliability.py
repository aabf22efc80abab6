"""The catalogue of bad inputs (docs/reliability.md): each fed through the public API and the CLI.

Every row ends either in a clear HiercorrError subclass (CLI: exit 2, one line) or in a result
with the problem recorded in MatchResult.warnings (CLI: exit 0, a warning on stderr).
"""

from __future__ import annotations

import numpy as np
import pytest

from hiercorr import Mesh, cli
from hiercorr.errors import HiercorrError, InvalidMeshError, MeshIOError, TooFewKeypointsError
from hiercorr.meshfiles import write_mesh
from hiercorr.pipeline import Pipeline

# a generous time limit: IQPs finish, so results do not depend on the machine's speed
FAST = {"preprocess": {"target_vertices": 2500}, "spectrum": {"n_eigenpairs": 40},
        "keypoints": {"n_points": 60}, "solver": {"use": "pulp", "time_limit": 60.0}}
FAST_TOML = ('[preprocess]\ntarget_vertices = 2500\n[spectrum]\nn_eigenpairs = 40\n'
             '[keypoints]\nn_points = 60\n[solver]\nuse = "pulp"\ntime_limit = 60.0\n')


@pytest.fixture(scope="module")
def demo():
    from hiercorr.bench.demo import demo_pair

    return demo_pair()


@pytest.fixture(scope="module")
def env(tmp_path_factory, demo):
    root = tmp_path_factory.mktemp("reliability")
    cfg = root / "fast.toml"
    cfg.write_text(FAST_TOML)
    target = write_mesh(demo.target, root / "target.off")
    pipe = Pipeline(FAST, cache_dir=root / "cache")
    return {"root": root, "config": cfg, "target": target, "pipe": pipe, "cache": root / "cache"}


def run_cli(env, capsys, source, *extra):
    code = cli.main(["match", str(source), str(env["target"]), "--config", str(env["config"]),
                     "--cache", str(env["cache"]), *extra])
    out, err = capsys.readouterr()
    return code, out, err


# -- files that cannot be read: errors ----------------------------------------------------
BAD_FILES = {
    "missing file": (None, MeshIOError, "no such file"),
    "truncated file": ("OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n", MeshIOError, "truncated"),
    "garbage content": (bytes(range(256)) * 8, MeshIOError, "not a PLY file"),
    "wrong extension": ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", MeshIOError, "unsupported mesh file extension"),
    "point cloud without faces": ("OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n", InvalidMeshError, "point cloud"),
    "empty mesh": ("OFF\n0 0 0\n", InvalidMeshError, "empty"),
    "face index out of range": ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n", InvalidMeshError, "face indices must lie"),
    "NaN coordinates": ("OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n", InvalidMeshError, "must be finite"),
    "infinite coordinates": ("OFF\n3 1 0\n0 0 0\ninf 0 0\n0 1 0\n3 0 1 2\n", InvalidMeshError, "must be finite"),
}
SUFFIX = {"garbage content": ".ply", "wrong extension": ".xyz"}


@pytest.fixture(params=sorted(BAD_FILES))
def bad_file(request, tmp_path):
    content, error, message = BAD_FILES[request.param]
    path = tmp_path / f"bad{SUFFIX.get(request.param, '.off')}"
    if content is not None:
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path, error, message


def test_bad_file_through_the_api(bad_file, env):
    path, error, message = bad_file
    with pytest.raises(error, match=message):
        env["pipe"].match(path, env["target"])


def test_bad_file_through_the_cli(bad_file, env, capsys):
    path, _, message = bad_file
    code, _, err = run_cli(env, capsys, path)
    assert code == 2 and err.startswith("hiercorr: error:") and message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_bad_input_file_is_left_untouched(env, tmp_path, capsys):
    path = tmp_path / "bad.off"
    path.write_text("OFF\n4 2 0\n0 0 0\n")
    before = path.read_bytes()
    run_cli(env, capsys, path)
    assert path.read_bytes() == before


def test_mesh_arrays_with_nan_are_refused():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]])
    with pytest.raises(InvalidMeshError, match="finite"):
        Mesh(v, [[0, 1, 2]])


# -- meshes that are broken but usable: repaired, with a warning --------------------------
def _with_degenerate_faces(m: Mesh) -> Mesh:
    f = m.faces
    extra = np.array([[f[0, 0], f[0, 0], f[0, 1]], [f[5, 1], f[5, 2], f[5, 2]]])
    return Mesh(m.vertices, np.vstack([f, extra]))


def _with_duplicated_vertices(m: Mesh) -> Mesh:
    v = np.vstack([m.vertices, m.vertices[:10]])
    f = m.faces.copy()
    for k in range(10):
        rows = np.flatnonzero((f == k).any(axis=1))[:1]
        f[rows] = np.where(f[rows] == k, m.n_vertices + k, f[rows])
    return Mesh(v, f)


def _with_fin(m: Mesh) -> Mesh:
    a, b = m.faces[0, 0], m.faces[0, 1]
    tip = m.vertices[[a, b]].mean(axis=0) + 0.05 * m.bbox_diagonal * m.face_normals[0]
    return Mesh(np.vstack([m.vertices, tip]), np.vstack([m.faces, [[a, b, m.n_vertices]]]))


def _with_bow_tie(m: Mesh) -> Mesh:
    apex = m.faces[0, 0]
    n = m.n_vertices
    s = 0.02 * m.bbox_diagonal
    off = m.vertices[apex] + s * np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    tet = np.array([[apex, n, n + 1], [apex, n + 1, n + 2], [apex, n + 2, n], [n, n + 2, n + 1]])
    return Mesh(np.vstack([m.vertices, off]), np.vstack([m.faces, tet]))


def _with_far_component(m: Mesh) -> Mesh:
    from conftest import icosphere

    ball = icosphere(1)
    v = ball.vertices * 0.05 * m.bbox_diagonal + m.vertices.max(axis=0) + m.bbox_diagonal
    return Mesh(np.vstack([m.vertices, v]), np.vstack([m.faces, ball.faces + m.n_vertices]))


def _with_hole(m: Mesh) -> Mesh:
    centre = m.vertices[m.faces[100, 0]]
    d = np.linalg.norm(m.vertices[m.faces].mean(axis=1) - centre, axis=1)
    return Mesh(m.vertices, m.faces[d > 0.05 * m.bbox_diagonal])


BROKEN = {
    "zero-area faces": (_with_degenerate_faces, "cleaning changed the mesh"),
    "duplicated vertices": (_with_duplicated_vertices, "cleaning changed the mesh"),
    "non-manifold edge": (_with_fin, "not a consistently oriented manifold"),
    "non-manifold vertex": (_with_bow_tie, "cut the mesh into 2 pieces; kept the largest"),
    "several components": (_with_far_component, "connected components; kept the largest"),
    "open boundary": (_with_hole, None),
}


SLOW_BROKEN = {"open boundary"}  # ~20 s each: the open mesh's one flat IQP (measured, --durations)


@pytest.fixture(params=[pytest.param(k, marks=pytest.mark.slow) if k in SLOW_BROKEN else k for k in sorted(BROKEN)])
def broken(request, demo):
    make, warning = BROKEN[request.param]
    return make(demo.source), warning


def test_broken_mesh_through_the_api(broken, env):
    mesh, warning = broken
    result = env["pipe"].match(mesh, env["target"])
    assert len(result) >= 10
    c = result.correspondences
    assert c.source.max() < mesh.n_vertices  # reported on the mesh as given
    if warning:
        assert any(warning in w for w in result.warnings), result.warnings


def test_broken_mesh_through_the_cli(broken, env, capsys, tmp_path):
    mesh, warning = broken
    path = write_mesh(mesh, tmp_path / "broken.off")
    code, out, err = run_cli(env, capsys, path, "-o", str(tmp_path / "out.csv"))
    assert code == 0, err
    assert "correspondences" in out
    if warning:
        assert warning in err


# -- configurations and shapes the method cannot serve ----------------------------------
def test_too_few_vertices_for_the_keypoints(env, capsys, tmp_path):
    tet = Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    with pytest.raises(HiercorrError):
        env["pipe"].match(tet, env["target"])
    code, _, err = run_cli(env, capsys, write_mesh(tet, tmp_path / "tet.off"))
    assert code == 2 and "hiercorr: error:" in err


def test_too_few_keypoints_after_the_density_filter(demo, env, capsys, tmp_path):
    cfg = {**FAST, "density": {"cutoff": 1e9}}
    with pytest.raises(TooFewKeypointsError, match="density filter"):
        Pipeline(cfg).prepare(demo.source)
    toml = tmp_path / "dense.toml"
    toml.write_text(FAST_TOML + "[density]\ncutoff = 1e9\n")
    code = cli.main(["match", str(env["target"]), str(env["target"]), "--config", str(toml)])
    _, err = capsys.readouterr()
    assert code == 2 and "density filter" in err


@pytest.mark.slow  # ~60 s: one flat IQP over every keypoint
def test_a_root_that_cannot_be_split_is_matched_as_one_leaf(demo, env):
    pipe = Pipeline({**FAST, "clustering": {"min_cluster_size": 1000}})
    result = pipe.match(demo.source, demo.target)
    assert len(result) >= 10
    assert any("single node" in w for w in result.warnings)


def test_a_timed_out_iqp_gives_its_incumbent_and_says_so(demo, env):
    # no presolve: the compiled branch and bound proves the demo's IQPs before any deadline check
    pipe = Pipeline({**FAST, "solver": {"use": "pulp", "time_limit": 1e-3, "enumerate_below": 0,
                                        "presolve_nodes": 0}},
                    cache_dir=env["cache"])
    result = pipe.match(demo.source, demo.target)
    assert len(result) >= 10
    assert any("time limit" in w for w in result.warnings), result.warnings


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_extreme_scales_give_the_same_correspondences(demo, env, scale):
    base = env["pipe"].match(demo.source, demo.target)
    pipe = Pipeline(FAST)
    scaled = pipe.match(Mesh(demo.source.vertices * scale, demo.source.faces),
                        Mesh(demo.target.vertices * scale, demo.target.faces))
    a = {(int(s), int(t)) for s, t in zip(base.correspondences.source, base.correspondences.target)}
    b = {(int(s), int(t)) for s, t in zip(scaled.correspondences.source, scaled.correspondences.target)}
    assert a == b


@pytest.mark.slow
def test_a_huge_mesh_is_decimated_first_within_memory(demo):
    import resource

    import open3d as o3d

    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.array(demo.target.vertices)),
                                  o3d.utility.Vector3iVector(demo.target.faces.astype(np.int32)))
    m = m.subdivide_midpoint(2)
    huge = Mesh(np.asarray(m.vertices), np.asarray(m.triangles))
    assert huge.n_vertices > 90_000
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    shape = Pipeline({"spectrum": {"n_eigenpairs": 40}, "keypoints": {"n_points": 60}}).prepare(huge)
    grown_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert shape.mesh.n_vertices <= 10_500
    assert shape.keypoint_vertices_original.max() < huge.n_vertices
    assert grown_mib < 4096
