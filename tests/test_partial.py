"""Partial matching (issue 15): consistent core, growth from anchors, border trust, pipeline."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import icosphere
from scipy.spatial.distance import cdist

from hiercorr import ConfigError, HiercorrError, Mesh, Pipeline
from hiercorr.partial import (
    UNMATCHED_REASONS,
    PartialMatch,
    border_distances,
    border_trust,
    consistent_core,
    filter_matches,
    grow_from_core,
    relative_scale,
)


def _points(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 3))


def _problem(n: int = 30, scale: float = 1.0, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dist_a on n points; dist_b on the same points permuted and scaled; the true map."""
    p = _points(n, seed)
    perm = np.random.default_rng(seed + 1).permutation(n)
    q = np.empty_like(p)
    q[perm] = p * scale            # source point i is target point perm[i]
    return cdist(p, p), cdist(q, q), perm


def test_core_rejects_inconsistent_matches_and_finds_the_scale() -> None:
    da, db, perm = _problem(scale=1.3)
    rng = np.random.default_rng(5)
    good = np.column_stack([np.arange(20), perm[:20]])
    bad = np.column_stack([np.arange(20, 30), rng.permutation(perm[20:])])
    bad = bad[bad[:, 1] != perm[bad[:, 0]]]
    pairs = np.concatenate([good, bad])
    keep, scale = consistent_core(pairs, da, db, sharpness=2.0)
    assert keep[:20].sum() >= 15 and not keep[20:].any()
    assert scale == pytest.approx(1.3, rel=1e-6)


def test_growth_recovers_the_rest_from_anchors() -> None:
    da, db, perm = _problem(scale=0.8)
    core = np.column_stack([np.arange(6), perm[:6]])
    added, best = grow_from_core(core, da, db, scale=0.8, tolerance=0.03)
    assert len(added) == 24
    np.testing.assert_array_equal(perm[added[:, 0]], added[:, 1])
    assert np.isinf(best[:6]).all() and (best[6:] < 1e-9).all()


def test_growth_leaves_keypoints_without_a_counterpart_unmatched() -> None:
    da, db, perm = _problem()
    keep_t = np.setdiff1d(np.arange(30), perm[25:])         # 5 source points have no target
    db_part = db[np.ix_(keep_t, keep_t)]
    new_id = {int(t): k for k, t in enumerate(keep_t)}
    core = np.array([(i, new_id[int(perm[i])]) for i in range(8)])
    added, _ = grow_from_core(core, da, db_part, scale=1.0, tolerance=0.03)
    assert set(added[:, 0].tolist()) == set(range(8, 25))
    assert all(new_id[int(perm[i])] == j for i, j in added)


def test_filter_reports_reasons() -> None:
    da, db, perm = _problem()
    pairs = np.column_stack([np.arange(30), perm])
    pairs[25:, 1] = np.roll(perm[25:], 1)                    # five wrong matches
    trust = np.ones(30)
    trust[24] = 0.1                                          # a keypoint on a border
    pm = filter_matches(pairs[[*range(24), 25, 26, 27, 28, 29]], da, db, sharpness=2.0, tolerance=0.03,
                        trust=trust, grow=True)
    assert set(pm.reasons) <= set(UNMATCHED_REASONS)
    got = dict(zip(pm.unmatched.tolist(), pm.reasons))
    assert got.get(24) == "near_border"
    # the five wrong matches were dropped and growth found their true targets
    m = dict(map(tuple, pm.pairs.tolist()))
    assert all(m.get(i) == perm[i] for i in range(25, 30))
    assert len(set(pm.pairs[:, 1].tolist())) == len(pm.pairs)


def test_partial_match_validates() -> None:
    with pytest.raises(HiercorrError, match="reasons"):
        PartialMatch(pairs=np.zeros((1, 2), np.int64), from_core=np.ones(1, bool),
                     unmatched=np.array([3]), reasons=(), scale=1.0)


def test_relative_scale_and_small_inputs() -> None:
    da, db, perm = _problem(scale=2.0)
    assert relative_scale(np.column_stack([np.arange(10), perm[:10]]), da, db) == pytest.approx(2.0)
    assert relative_scale(np.zeros((1, 2), np.int64), da, db) == 1.0
    keep, s = consistent_core(np.zeros((2, 2), np.int64), da, db, sharpness=2.0)
    assert keep.all() and s == 1.0


def test_border_distances_and_trust() -> None:
    closed = icosphere(2)
    assert np.isinf(border_distances(closed, np.array([0, 1]))).all()
    # a strip of 10 x 3 vertices: the middle row is one edge from the border
    x, y = np.meshgrid(np.arange(10.0), np.arange(3.0))
    v = np.column_stack([x.ravel(), y.ravel(), np.zeros(30)])
    f = []
    for r in range(2):
        for c in range(9):
            a, b, d, e = r * 10 + c, r * 10 + c + 1, (r + 1) * 10 + c, (r + 1) * 10 + c + 1
            f += [(a, b, e), (a, e, d)]
    strip = Mesh(v, np.array(f))
    d = border_distances(strip, np.array([0, 15]))
    assert d[0] == 0.0 and d[1] == pytest.approx(1.0)
    t = border_trust(np.array([0.0, 0.05, 1.0, np.inf]), 0.05)
    assert t[0] == 0.0 and t[1] == pytest.approx(1 - np.exp(-1)) and t[2] == pytest.approx(1.0) and t[3] == 1.0
    assert (border_trust(np.array([0.0]), 0.0) == 1.0).all()


@pytest.mark.parametrize("bad", [{"sharpness": 0}, {"tolerance": -1}, {"descriptor_candidates": -2},
                                 {"min_trust": 2.0}, {"enabled": "yes"}, {"nonsense": 1}])
def test_partial_config_is_validated(bad: dict) -> None:
    with pytest.raises(ConfigError):
        Pipeline({"partial": bad})


def test_pipeline_reports_unmatched_keypoints() -> None:
    from hiercorr.bench.demo import demo_pair

    pair = demo_pair(resolution=3000)
    cfg = {"keypoints": {"n_points": 40}, "solver": {"use": "lap"}}
    plain = Pipeline(cfg).match(pair.source, pair.target)
    part = Pipeline({**cfg, "partial": {"enabled": True}}).match(pair.source, pair.target)
    for res in (plain, part):
        assert res.unmatched.dtype == np.int64 and len(res.unmatched_reasons) == res.unmatched.size
        assert set(res.unmatched_reasons) <= set(UNMATCHED_REASONS)
        assert not set(res.unmatched.tolist()) & set(res.correspondences.source.tolist())
    assert "partial" in part.timings and len(part) >= 4
    assert len(set(part.correspondences.target.tolist())) == len(part)


def test_cli_partial_flag_enables_the_filter() -> None:
    from hiercorr.bench.runner import METHOD_PRESETS
    from hiercorr.cli.commands import _pipeline, build_parser

    for flag in ("--partial", "--topology-robust"):
        args = build_parser().parse_args(["match", "a.off", "b.off", flag])
        assert _pipeline(args).config["partial"]["enabled"] is True
    args = build_parser().parse_args(["match", "a.off", "b.off"])
    assert _pipeline(args).config["partial"]["enabled"] == "auto"   # per pair (hiercorr.partial_detect)
    assert METHOD_PRESETS["robust"] == {"partial": {"enabled": True}}


def test_cli_json_lists_unmatched_keypoints(tmp_path) -> None:
    import json

    from hiercorr.bench.demo import demo_pair_files
    from hiercorr.cli import main

    files = demo_pair_files(tmp_path / "demo", resolution=3000)
    cfg = tmp_path / "c.toml"
    cfg.write_text('[keypoints]\nn_points = 40\n[solver]\nuse = "lap"\n')
    out = tmp_path / "r.json"
    assert main(["match", str(files["source"]), str(files["target"]), "--partial", "--config", str(cfg), "-o", str(out), "-q"]) == 0
    doc = json.loads(out.read_text())
    assert doc["config"]["partial"]["enabled"] is True and doc["partial"] is True
    assert all(set(u) == {"source_vertex", "reason"} for u in doc["unmatched"])
    out2 = tmp_path / "r2.json"   # the default ("auto") on two whole shapes: the mode does not run
    assert main(["match", str(files["source"]), str(files["target"]), "--config", str(cfg), "-o", str(out2), "-q"]) == 0
    assert json.loads(out2.read_text())["partial"] is False


def _mirror_scene(m: int = 12, seed: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """2m generic points in the plane, symmetric about x = 0: their distances, the triple
    orientation table (the sign of each triangle's signed area) and the mirror map."""
    rng = np.random.default_rng(seed)
    left = np.column_stack([-rng.uniform(0.2, 1.0, m), rng.uniform(-1.0, 1.0, m)])
    pts = np.concatenate([left, left * [-1.0, 1.0]])
    mirror = np.r_[np.arange(m, 2 * m), np.arange(m)]
    e1 = pts[None, :, None, :] - pts[:, None, None, :]
    e2 = pts[None, None, :, :] - pts[:, None, None, :]
    table = np.sign(e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0])
    return cdist(pts, pts), table, mirror


def test_the_filter_passes_over_a_mirrored_core() -> None:
    """Distances cannot tell a left/right swap from the truth; orientation can. A pool where the
    mirror image is the larger consistent set: blind, the filter keeps the mirror; with the
    triple tables it passes it over and keeps (and grows) the direct core."""
    d, table, mirror = _mirror_scene()
    n = d.shape[0]
    pool = np.concatenate([np.column_stack([np.arange(n), mirror]),                 # the mirror image, all of it
                           np.column_stack([np.arange(n - 4), np.arange(n - 4)])])   # the truth, most of it
    args = dict(sharpness=3.0, tolerance=0.03)
    blind = filter_matches(pool, d, d, **args)
    assert sorted(map(tuple, blind.pairs)) == sorted(zip(range(n), mirror))
    seen = filter_matches(pool, d, d, triples=(table, table), **args)
    assert sorted(map(tuple, seen.pairs)) == [(i, i) for i in range(n)]
    only_mirror = filter_matches(pool[:n], d, d, triples=(table, table), **args)  # nothing else to find
    assert sorted(map(tuple, only_mirror.pairs)) == sorted(zip(range(n), mirror))


def test_orientation_setting_reaches_the_filter(monkeypatch: pytest.MonkeyPatch) -> None:
    import hiercorr.partial as partial

    seen: list[object] = []
    real = partial.filter_matches
    monkeypatch.setattr(partial, "filter_matches", lambda *a, **k: seen.append(k["triples"]) or real(*a, **k))
    sphere = icosphere(3)
    for on in (True, False):
        pipe = Pipeline({"keypoints": {"n_points": 30}, "solver": {"use": "lap"}, "refine": {"use": "none"},
                         "partial": {"enabled": True, "orientation": on}})
        pipe.match(sphere, sphere)
    assert seen[0] is not None and len(seen[0]) == 2 and seen[1] is None
    with pytest.raises(ConfigError):
        Pipeline({"partial": {"orientation": "yes"}})


def test_orientation_inliers_drop_the_pairs_that_flip_their_triples() -> None:
    """A direct answer but for three pairs whose triples all come out with the opposite
    orientation (as a keypoint sent to its mirror image sees the others): those three go, and
    nothing goes from an answer without them."""
    from hiercorr.partial import orientation_inliers

    _, table, _ = _mirror_scene(m=12, seed=4)
    n = table.shape[0]
    bad = np.zeros(n, dtype=bool)
    bad[[0, 5, 13]] = True
    flips = np.where(bad[:, None, None] ^ bad[None, :, None] ^ bad[None, None, :], -1.0, 1.0)
    flipped = table * flips   # an odd number of the three is bad: the triple's orientation flips
    pairs = np.column_stack([np.arange(n), np.arange(n)])
    np.testing.assert_array_equal(orientation_inliers((table, flipped), pairs), ~bad)
    assert orientation_inliers((table, table), pairs).all()            # nothing to drop
    assert orientation_inliers((table, flipped), pairs[:3]).all()      # fewer than 4: kept
