"""make_benchmark: files, manifest, determinism, refusal to overwrite."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, icosphere

from hiercorr import ConfigError, OutputExistsError
from hiercorr.bench.makebench import make_benchmark
from hiercorr.mapfiles import read_vertex_map, write_vertex_map
from hiercorr.meshfiles import read_mesh, write_mesh

FAST = ("noise", "holes", "sampling", "scale")


@pytest.fixture()
def ball(tmp_path: Path) -> Path:
    return write_mesh(icosphere(2), tmp_path / "in" / "ball.off")


def _manifest_paths(manifest: Path) -> list[Path]:
    data = json.loads(manifest.read_text())
    out = []
    for s in data["shapes"].values():
        out += [manifest.parent / s["mesh"]] + ([manifest.parent / s["symmetry"]] if "symmetry" in s else [])
    out += [manifest.parent / p["ground_truth"] for p in data["pairs"] if p["ground_truth"] != "identity"]
    return out


def _tree(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_writes_meshes_maps_and_a_manifest(ball: Path, tmp_path: Path) -> None:
    null = read_mesh(ball)
    sym = write_vertex_map(np.arange(null.n_vertices)[::-1].copy(), tmp_path / "in" / "ball.sym.txt")
    out = tmp_path / "bench"
    manifest = make_benchmark(ball, out, symmetry_path=sym, transformations=FAST, strengths=(1, 3),
                              poses=[(ball, "identity")], name="null")
    assert manifest == out / "null.json"
    data = json.loads(manifest.read_text())
    assert data["name"] == "null"
    assert data["shapes"]["null"] == {"mesh": "meshes/null.off", "symmetry": "maps/null.sym.txt"}
    assert (out / "meshes" / "null.off").read_bytes() == ball.read_bytes()
    for p in _manifest_paths(manifest):
        assert p.is_file(), p
    for s in data["shapes"].values():
        assert not Path(s["mesh"]).is_absolute() and ".." not in s["mesh"]
    assert str(tmp_path) not in manifest.read_text()  # nothing absolute, so the folder can move
    pairs = data["pairs"]
    assert len(pairs) == 1 + len(FAST) * 2
    assert pairs[0] == {"source": "ball", "target": "null", "ground_truth": "identity",
                        "transformation": "isometry", "strength": None, "exact": True}
    for p in pairs[1:]:
        assert p["target"] == "null" and p["strength"] in (1, 3)
        assert p["source"] == f"null-{p['transformation']}-{p['strength']}"
        assert p["ground_truth"] == f"maps/{p['source']}.txt"
        assert p["exact"] is (p["transformation"] != "sampling")
        mesh = read_mesh(out / data["shapes"][p["source"]]["mesh"])
        gt = read_vertex_map(out / p["ground_truth"], n_vertices=mesh.n_vertices)
        assert gt.min() >= 0 and gt.max() < null.n_vertices
        header = [ln for ln in (out / p["ground_truth"]).read_text().splitlines() if ln.startswith("#")]
        assert any(("exact: yes" if p["exact"] else "exact: NO, approximate") in ln for ln in header)
    np.testing.assert_array_equal(read_vertex_map(out / "maps" / "null.sym.txt"), read_vertex_map(sym))


def test_manifest_loads(ball: Path, tmp_path: Path) -> None:
    manifest_mod = pytest.importorskip("hiercorr.bench.manifest", reason="hiercorr.bench.manifest not written yet")
    manifest = make_benchmark(ball, tmp_path / "b", transformations=("holes", "noise"), strengths=(2,))
    m = manifest_mod.load_manifest(manifest)
    assert len(m) == 2 and set(m.shapes) == {"ball", "ball-holes-2", "ball-noise-2"}
    for pair in m.pairs:
        n = read_mesh(pair.source.mesh).n_vertices
        truth, sym = manifest_mod.pair_ground_truth(pair, n, read_mesh(pair.target.mesh).n_vertices)
        assert truth.shape == (n,) and sym is None
        assert pair.extra["exact"] is True


def test_same_seed_same_bytes_other_seed_differs(ball: Path, tmp_path: Path) -> None:
    kw = dict(transformations=("noise", "micro_holes", "sampling"), strengths=(2, 5))
    make_benchmark(ball, tmp_path / "a", seed=3, **kw)
    make_benchmark(ball, tmp_path / "b", seed=3, **kw)
    make_benchmark(ball, tmp_path / "c", seed=4, **kw)
    a, b, c = _tree(tmp_path / "a"), _tree(tmp_path / "b"), _tree(tmp_path / "c")
    assert a == b
    assert a.keys() == c.keys()
    assert a["meshes/ball-noise-2.off"] != c["meshes/ball-noise-2.off"]
    body = [[ln for ln in t["maps/ball-sampling-5.txt"].splitlines() if not ln.startswith(b"#")]
            for t in (a, c)]
    assert body[0] == body[1]  # sampling draws no random numbers; only the header names the seed


def test_refuses_to_overwrite(ball: Path, tmp_path: Path) -> None:
    out = tmp_path / "b"
    make_benchmark(ball, out, transformations=("scale",), strengths=(1,))
    before = _tree(out)
    (out / "maps" / "ball-scale-1.txt").write_text("garbage\n")
    with pytest.raises(OutputExistsError, match="force=True"):
        make_benchmark(ball, out, transformations=("scale",), strengths=(1,))
    assert (out / "maps" / "ball-scale-1.txt").read_text() == "garbage\n"  # nothing written
    make_benchmark(ball, out, transformations=("scale",), strengths=(1,), force=True)
    assert _tree(out) == before


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"transformations": ("isometry",)}, "poses="),
        ({"transformations": ("twirl",)}, "twirl"),
        ({"strengths": (0,)}, "strengths"),
        ({"strengths": (6,)}, "strengths"),
        ({"seed": -2}, "seed"),
        ({"poses": ["wolf1.off"]}, "poses"),
        ({"name": "a/b"}, "name"),
    ],
)
def test_bad_arguments(ball: Path, tmp_path: Path, kw: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        make_benchmark(ball, tmp_path / "b", **kw)
    assert not (tmp_path / "b").exists()


def test_pose_clash_is_an_error(ball: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="both be written"):
        make_benchmark(ball, tmp_path / "b", transformations=(), poses=[(ball, "identity")])


def test_wolf_with_symmetry_and_poses(tmp_path: Path) -> None:
    wolf0 = DATA / "meshes" / "tosca" / "wolf0.off"
    wolf1 = DATA / "meshes" / "tosca" / "wolf1.off"
    sym = DATA / "maps" / "tosca" / "wolf.sym.txt"
    if not (wolf0.exists() and wolf1.exists() and sym.exists()):
        pytest.skip(f"shared data not found under {DATA} (set HIERCORR_DATA to the data folder)")
    # a pose given with an explicit map: the identity written out, recorded as approximate
    gt = write_vertex_map(np.arange(read_mesh(wolf1).n_vertices), tmp_path / "wolf1-wolf0.txt")
    manifest = make_benchmark(wolf0, tmp_path / "b", symmetry_path=sym, poses=[(wolf1, gt, False)],
                              transformations=("topology", "holes"), strengths=(1, 5))
    data = json.loads(manifest.read_text())
    assert data["pairs"][0]["exact"] is False
    assert data["pairs"][0]["ground_truth"] == "maps/wolf1-wolf0.txt"
    for p in _manifest_paths(manifest):
        assert p.is_file(), p
    manifest_mod = pytest.importorskip("hiercorr.bench.manifest", reason="hiercorr.bench.manifest not written yet")
    m = manifest_mod.load_manifest(manifest)
    s = read_vertex_map(sym)
    for pair in m.pairs:
        n = read_mesh(pair.source.mesh).n_vertices
        truth, flip = manifest_mod.pair_ground_truth(pair, n, 4344)
        np.testing.assert_array_equal(flip, s[truth])  # derived from the copied symmetry map


def test_partial_shapes_only_when_named(ball: Path, tmp_path: Path) -> None:
    from hiercorr.bench.manifest import load_manifest, pair_ground_truth
    from hiercorr.bench.perturb import GENERATED_TRANSFORMATIONS  # make_benchmark's default set

    assert not any(t.startswith("partial") for t in GENERATED_TRANSFORMATIONS)
    manifest = make_benchmark(ball, tmp_path / "p", transformations=("partial", "partial_ball", "partial_view"),
                              strengths=(1, 5))
    m = load_manifest(manifest)
    null = read_mesh(manifest.parent / "meshes" / "ball.off")
    assert len(m) == 6
    for pair in m.pairs:
        src = read_mesh(pair.source.mesh)
        truth, _ = pair_ground_truth(pair, src.n_vertices, null.n_vertices)
        np.testing.assert_array_equal(src.vertices, null.vertices[truth])   # exact
        share = {1: 0.1, 5: 0.4}[pair.strength]
        assert 1 - src.area / null.area >= share - 0.03
        assert pair.extra["exact"] is True and "removed" in pair.extra["note"]


def test_part_as_target_writes_the_reversed_pairs(ball: Path, tmp_path: Path, capsys) -> None:
    from hiercorr.bench.manifest import load_manifest, pair_ground_truth
    from hiercorr.cli import commands as cli

    null = read_mesh(ball)
    mirror = np.arange(null.n_vertices)[::-1].copy()
    sym = write_vertex_map(mirror, tmp_path / "in" / "ball.sym.txt")
    manifest = make_benchmark(ball, tmp_path / "r", symmetry_path=sym, transformations=("partial", "noise"),
                              strengths=(3,), part_as_target=True)
    fwd, rev = load_manifest(manifest), load_manifest(manifest.with_name("ball_reversed.json"))
    assert len(rev) == len(fwd) == 2
    for f, r in zip(fwd.pairs, rev.pairs):
        assert (r.source.name, r.target.name) == (f.target.name, f.source.name) and r.transformation == f.transformation
        part = read_mesh(f.source.mesh)
        truth, _ = pair_ground_truth(f, part.n_vertices, null.n_vertices)
        inverse, flip = pair_ground_truth(r, null.n_vertices, part.n_vertices)
        kept = inverse >= 0
        np.testing.assert_array_equal(truth[inverse[kept]], np.flatnonzero(kept))  # the inverse, where defined
        assert kept.sum() == (truth >= 0).sum()
        np.testing.assert_array_equal(flip, inverse[mirror])
        if f.transformation == "partial":
            assert 0.5 < kept.mean() < 0.95  # the null vertices the part lacks have no image
    without = make_benchmark(ball, tmp_path / "n", transformations=("noise",), strengths=(1,))
    assert not without.with_name("ball_reversed.json").exists()
    assert cli.main(["make-benchmark", str(ball), "--out", str(tmp_path / "c"), "--transformations", "holes",
                     "--strengths", "2", "--part-as-target"]) == 0
    assert "reversed manifest" in capsys.readouterr().out and (tmp_path / "c" / "ball_reversed.json").is_file()


def test_then_composes_a_second_transformation(ball: Path, tmp_path: Path) -> None:
    from hiercorr.bench.manifest import load_manifest, pair_ground_truth
    from hiercorr.bench.perturb import perturb
    from hiercorr.cli import commands as cli

    null = read_mesh(ball)
    manifest = make_benchmark(ball, tmp_path / "t", transformations=("partial", "sampling"), strengths=(3,),
                              then=("noise", 2), seed=4)
    m = load_manifest(manifest)
    assert [p.transformation for p in m.pairs] == ["partial+noise", "sampling+noise"]
    doc = json.loads(manifest.read_text())
    assert doc["generator"]["then"]["transformation"] == "noise" and "followed by noise" in doc["description"]
    for pair, t in zip(m.pairs, ("partial", "sampling")):
        first = perturb(null, t, 3, seed=4)
        second = perturb(first.mesh, "noise", 2, seed=4)       # what was written: the noisy part
        src = read_mesh(pair.source.mesh)
        np.testing.assert_allclose(src.vertices, second.mesh.vertices, atol=1e-6)
        truth, _ = pair_ground_truth(pair, src.n_vertices, null.n_vertices)
        np.testing.assert_array_equal(truth, first.ground_truth[second.ground_truth])
        assert pair.extra["exact"] == (first.exact and second.exact) and "then noise 2" in pair.extra["note"]
    for bad in (("noise",), ("nothing", 2), ("noise", 9)):
        with pytest.raises(ConfigError, match="then"):
            make_benchmark(ball, tmp_path / "bad", transformations=("partial",), strengths=(1,), then=bad)
    assert cli.main(["make-benchmark", str(ball), "--out", str(tmp_path / "c"), "--transformations", "partial",
                     "--strengths", "2", "--then", "noise", "1"]) == 0
    assert load_manifest(tmp_path / "c" / "ball.json").pairs[0].transformation == "partial+noise"
