"""Tests of benchmark manifest parsing and ground-truth resolution."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from hiercorr import HiercorrError
from hiercorr.bench.manifest import Manifest, ManifestError, PairEntry, load_manifest, pair_ground_truth

DATA = Path(os.environ.get("HIERCORR_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def _shared(name: str) -> Path:
    p = DATA / "benchmarks" / f"{name}.json"
    if not p.exists():
        pytest.skip(f"shared data not found at {p} (set HIERCORR_DATA to the data folder)")
    return p


def _n_vertices(path: Path) -> int:
    with open(path, encoding="utf-8") as fh:
        assert fh.readline().strip() == "OFF"
        line = fh.readline()
        while line.startswith("#") or not line.strip():
            line = fh.readline()
        return int(line.split()[0])


@pytest.mark.parametrize("name,n_shapes,n_pairs", [("tosca", 23, 17), ("tosca5k", 16, 11), ("topkids", 16, 15)])
def test_shared_manifests_parse(name, n_shapes, n_pairs):
    m = load_manifest(_shared(name))
    assert isinstance(m, Manifest) and m.name == name and m.source and m.description
    assert len(m.shapes) == n_shapes and len(m) == n_pairs
    for pair in m.pairs:
        assert pair.source.mesh.is_file() and pair.target.mesh.is_file()
        assert pair.source.name != pair.target.name
        assert pair.ground_truth == "identity" or Path(pair.ground_truth).is_file()
        assert pair.transformation


def test_tosca_identity_with_target_symmetry():
    m = load_manifest(_shared("tosca"))
    pair = next(p for p in m.pairs if p.source.name == "wolf1" and p.target.name == "wolf0")
    assert pair.ground_truth == "identity" and pair.ground_truth_symmetric is None
    assert pair.target.symmetry is not None and pair.target.symmetry.name == "wolf.sym.txt"
    n = _n_vertices(pair.source.mesh)
    truth, sym = pair_ground_truth(pair, n, _n_vertices(pair.target.mesh))
    np.testing.assert_array_equal(truth, np.arange(n))
    raw = np.loadtxt(pair.target.symmetry, comments="#", dtype=np.int64)
    np.testing.assert_array_equal(sym, raw)        # sym[identity] = sym


def test_tosca5k_sparse_map_and_given_symmetric_map():
    m = load_manifest(_shared("tosca5k"))
    pair = m.pairs[0]
    assert pair.ground_truth_symmetric is not None
    n = _n_vertices(pair.source.mesh)
    truth, sym = pair_ground_truth(pair, n, _n_vertices(pair.target.mesh))
    assert truth.shape == (n,) and sym is not None and sym.shape == (n,)
    known = truth >= 0
    assert 0 < known.sum() < n                        # sparse: some vertices unknown
    np.testing.assert_array_equal(sym >= 0, known)   # the flip is known where the map is


def test_topkids_map_without_symmetric_map_uses_target_symmetry():
    m = load_manifest(_shared("topkids"))
    pair = m.pairs[0]
    assert pair.ground_truth_symmetric is None and pair.target.symmetry is not None
    n = _n_vertices(pair.source.mesh)
    truth, sym = pair_ground_truth(pair, n, _n_vertices(pair.target.mesh))
    raw = np.loadtxt(pair.target.symmetry, comments="#", dtype=np.int64)
    ok = truth >= 0
    np.testing.assert_array_equal(sym[ok], raw[truth[ok]])
    assert np.all(sym[~ok] == -1)


# -- hand-made manifests -----------------------------------------------------------------------
def _write_case(tmp_path: Path, manifest: dict, maps: dict[str, str] | None = None) -> Path:
    (tmp_path / "m").mkdir()
    for name in ("a.off", "b.off"):
        (tmp_path / "m" / name).write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    for name, text in (maps or {}).items():
        (tmp_path / "m" / name).write_text(text)
    p = tmp_path / "bench" / "x.json"
    p.parent.mkdir()
    p.write_text(json.dumps(manifest))
    return p


def _good() -> dict:
    return {"name": "x", "description": "d", "source": "s",
            "shapes": {"a": {"mesh": "../m/a.off"}, "b": {"mesh": "../m/b.off", "symmetry": "../m/b.sym.txt"}},
            "pairs": [{"source": "a", "target": "b", "ground_truth": "../m/a-b.txt",
                       "transformation": "isometry", "strength": 2, "exact_fraction": 0.5}]}


MAPS = {"a-b.txt": "# header\n2\n-1\n0\n", "b.sym.txt": "# sym\n1\n0\n2\n"}


def test_custom_manifest_extra_keys_and_paths(tmp_path):
    m = load_manifest(_write_case(tmp_path, _good(), MAPS))
    pair = m.pairs[0]
    assert isinstance(pair, PairEntry) and pair.label == "a->b"
    assert pair.strength == 2 and pair.extra == {"exact_fraction": 0.5}
    assert pair.source.mesh == (tmp_path / "m" / "a.off").resolve()
    truth, sym = pair_ground_truth(pair, 3, 3)
    np.testing.assert_array_equal(truth, [2, -1, 0])
    np.testing.assert_array_equal(sym, [2, -1, 1])     # sym[truth], -1 stays unknown


@pytest.mark.parametrize("mutate,message", [
    (lambda d: d.pop("name"), "'name'"),
    (lambda d: d.update(shapes={}), "'shapes'"),
    (lambda d: d.update(pairs={}), "'pairs' must be a list"),
    (lambda d: d["shapes"]["a"].pop("mesh"), "shape 'a' has no 'mesh'"),
    (lambda d: d["shapes"]["a"].update(mesh="../m/missing.off"), "missing.off"),
    (lambda d: d["shapes"]["b"].update(symmetry=3), "'symmetry' must be a path"),
    (lambda d: d["pairs"][0].update(target="zz"), "'zz'"),
    (lambda d: d["pairs"][0].pop("source"), "no 'source'"),
    (lambda d: d["pairs"][0].pop("ground_truth"), "no 'ground_truth'"),
    (lambda d: d["pairs"][0].update(ground_truth="../m/none.txt"), "none.txt"),
    (lambda d: d["pairs"][0].update(strength="high"), "'strength'"),
    (lambda d: d["pairs"][0].update(transformation=5), "'transformation'"),
])
def test_bad_manifests_name_the_bad_key(tmp_path, mutate, message):
    d = _good()
    mutate(d)
    with pytest.raises(ManifestError, match=message) as info:
        load_manifest(_write_case(tmp_path, d, MAPS))
    assert isinstance(info.value, HiercorrError) and isinstance(info.value, ValueError)


def test_missing_and_broken_manifest_files(tmp_path):
    with pytest.raises(ManifestError, match="no manifest"):
        load_manifest(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ManifestError, match="not valid JSON"):
        load_manifest(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(ManifestError, match="JSON object"):
        load_manifest(bad)


def test_bad_maps_are_errors(tmp_path):
    m = load_manifest(_write_case(tmp_path, _good(), {"a-b.txt": "0\n1\n", "b.sym.txt": "0\n1\n2\n"}))
    with pytest.raises(ManifestError, match="expected one per source vertex"):
        pair_ground_truth(m.pairs[0], 3)
    (tmp_path / "m" / "a-b.txt").write_text("0\n1\n7\n")
    with pytest.raises(ManifestError, match="points at vertex 7"):
        pair_ground_truth(m.pairs[0], 3, 3)
    (tmp_path / "m" / "a-b.txt").write_text("0\nx\n1\n")
    with pytest.raises(HiercorrError):
        pair_ground_truth(m.pairs[0], 3)


def test_check_files_off_allows_absent_files(tmp_path):
    d = _good()
    d["shapes"]["a"]["mesh"] = "../m/later.off"
    m = load_manifest(_write_case(tmp_path, d, MAPS), check_files=False)
    assert m.shapes["a"].mesh.name == "later.off"
