"""When the pipeline runs the partial mode by itself ([partial] enabled = "auto"): a part, glued
contacts, and the whole shapes (with holes, in other units) it must leave alone."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import icosphere

from hiercorr import ConfigError, Mesh, Pipeline
from hiercorr.bench.perturb import perturb
from hiercorr.cli.commands import _pipeline, build_parser
from hiercorr.errors import PartialMatchingError
from hiercorr.partial_detect import (
    AUTO_AREA_RATIO,
    AUTO_BOUNDARY,
    AUTO_CUT_RATIO,
    AUTO_RIM_SHARE,
    PartialDecision,
    decide_partial,
    partial_evidence,
)
from hiercorr.results import Correspondences
from hiercorr.welds import boundary_lengths

CFG = {"keypoints": {"n_points": 40}, "solver": {"use": "lap"}}


@pytest.fixture(scope="module")
def shapes() -> dict[str, Mesh]:
    """The demo figure whole, cut (25% of its area beyond a plane), with small holes, and
    with a handle glued on; one unit for all."""
    from hiercorr.bench.demo import demo_pair

    whole = demo_pair(resolution=3000).target
    return {"whole": whole, "cut": perturb(whole, "partial", 3, seed=1).mesh,
            "small_cut": perturb(whole, "partial", 1, seed=1).mesh,      # 10% removed
            "holes": perturb(whole, "micro_holes", 2, seed=1).mesh,
            "dropouts": perturb(whole, "micro_holes", 5, seed=1).mesh,   # ~11% removed in many small holes
            "glued": perturb(whole, "topology", 1, seed=1).mesh}


@pytest.fixture(scope="module")
def prepared(shapes: dict[str, Mesh]) -> dict[str, object]:
    pipe = Pipeline({**CFG, "partial": {"enabled": False}})
    return {k: pipe.prepare(m) for k, m in shapes.items()}


def test_boundary_lengths_of_closed_and_cut_surfaces(shapes: dict[str, Mesh]) -> None:
    assert boundary_lengths(icosphere(2)).size == 0
    cut = boundary_lengths(shapes["cut"])
    assert cut.size >= 1 and np.all(np.diff(cut) <= 0)         # longest first
    # the loops' total is the length of the edges used by one face only
    m = shapes["cut"]
    e = np.sort(np.concatenate([m.faces[:, [0, 1]], m.faces[:, [1, 2]], m.faces[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    rim = uniq[count == 1]
    assert cut.sum() == pytest.approx(np.linalg.norm(m.vertices[rim[:, 0]] - m.vertices[rim[:, 1]], axis=1).sum())


def test_a_part_is_found_and_whole_shapes_are_not(prepared: dict[str, object]) -> None:
    ev = partial_evidence(prepared["cut"], prepared["whole"])
    assert ev.partial and "a part" in ev.reason
    assert 0.6 < ev.area_ratio <= AUTO_AREA_RATIO and ev.longest_boundary >= AUTO_BOUNDARY
    for name in ("whole", "holes"):                             # holes keep most of the area
        ev = partial_evidence(prepared[name], prepared["whole"])
        assert not ev.partial and ev.reason == "" and not ev.target_is_part
    rev = partial_evidence(prepared["whole"], prepared["cut"])   # the part as the target
    assert not rev.partial and rev.target_is_part
    # a stricter area threshold or a longer rim required: the cut is a whole shape again
    assert not partial_evidence(prepared["cut"], prepared["whole"], max_area_ratio=0.5, cut_ratio=0.5).partial
    assert not partial_evidence(prepared["cut"], prepared["whole"], min_boundary=100.0).partial


def test_a_small_cut_is_a_part_and_dropouts_are_not(prepared: dict[str, object]) -> None:
    cut = partial_evidence(prepared["small_cut"], prepared["whole"])
    assert AUTO_AREA_RATIO < cut.area_ratio <= AUTO_CUT_RATIO and cut.rim_share >= AUTO_RIM_SHARE
    assert cut.partial and "(a cut)" in cut.reason
    drop = partial_evidence(prepared["dropouts"], prepared["whole"])
    assert drop.area_ratio <= AUTO_CUT_RATIO and drop.rim_share < AUTO_RIM_SHARE and not drop.partial
    assert partial_evidence(prepared["dropouts"], prepared["whole"], min_rim_share=0.0).partial
    assert not partial_evidence(prepared["small_cut"], prepared["whole"], cut_ratio=0.85).partial


def test_glued_contacts_are_found(prepared: dict[str, object]) -> None:
    ev = partial_evidence(prepared["glued"], prepared["whole"])
    assert ev.partial and "genus" in ev.reason and ev.genus[0] > ev.genus[1] == 0
    assert partial_evidence(prepared["whole"], prepared["glued"]).partial   # either way round


def test_a_closed_shape_in_other_units_is_whole(shapes: dict[str, Mesh]) -> None:
    pipe = Pipeline({**CFG, "partial": {"enabled": False}})
    small, whole = pipe.prepare(Mesh(shapes["whole"].vertices * 0.5, shapes["whole"].faces)), pipe.prepare(shapes["whole"])
    ev = partial_evidence(small, whole)
    assert ev.area_ratio == pytest.approx(0.25) and not ev.partial   # no rim: not a part


def test_thresholds_are_validated(prepared: dict[str, object]) -> None:
    a, b = prepared["cut"], prepared["whole"]
    for kw in ({"max_area_ratio": 0.0}, {"max_area_ratio": 1.5}, {"max_area_ratio": float("nan")},
               {"cut_ratio": 0.0}, {"min_rim_share": 1.5}, {"min_rim_share": float("nan")},
               {"min_boundary": -1.0}, {"min_boundary": float("inf")}):
        with pytest.raises(PartialMatchingError):
            partial_evidence(a, b, **kw)
    for bad in ({"enabled": "maybe"}, {"enabled": 1}, {"auto_area_ratio": 0.0}, {"auto_area_ratio": 1.2},
                {"auto_cut_ratio": 2.0}, {"auto_rim_share": -0.5},
                {"auto_boundary": -0.1}, {"auto_boundary": "long"}):
        with pytest.raises(ConfigError):
            Pipeline({"partial": bad})
    assert Pipeline().config["partial"]["enabled"] == "auto"


def test_auto_mode_runs_on_the_part_only(shapes: dict[str, Mesh], prepared: dict[str, object]) -> None:
    auto, off = Pipeline(CFG), Pipeline({**CFG, "partial": {"enabled": False}})
    res = auto.match(prepared["cut"], prepared["whole"])
    assert res.partial and any(w.startswith("partial mode on") for w in res.warnings)
    on = Pipeline({**CFG, "partial": {"enabled": True}}).match(prepared["cut"], prepared["whole"])
    np.testing.assert_array_equal(res.correspondences.source, on.correspondences.source)
    np.testing.assert_array_equal(res.dense, on.dense)           # the same as the mode asked for
    assert not off.match(prepared["cut"], prepared["whole"]).partial
    for name in ("whole", "holes", "dropouts"):                   # whole shapes: as with the mode off
        a, b = auto.match(prepared[name], prepared["whole"]), off.match(prepared[name], prepared["whole"])
        assert not a.partial and not any("partial mode" in w for w in a.warnings)
        np.testing.assert_array_equal(a.correspondences.target, b.correspondences.target)
        np.testing.assert_array_equal(a.dense, b.dense)
    asis = Pipeline({**CFG, "partial": {"swap": False}}).match(prepared["whole"], prepared["cut"])
    assert not asis.partial and not asis.swapped and asis.dense_outside is None
    assert any("looks like a part of the source" in w and "swap the two shapes" in w for w in asis.warnings)


def test_a_part_given_as_the_target_is_matched_the_other_way(shapes: dict[str, Mesh], tmp_path) -> None:
    from hiercorr.evaluation import evaluate, evaluate_dense

    whole, cut = shapes["whole"], perturb(shapes["whole"], "partial", 3, seed=1)
    cfg = {"keypoints": {"n_points": 60}}  # the default solver: a good forward answer to turn back
    auto = Pipeline(cfg)
    a, b = auto.prepare(cut.mesh), auto.prepare(whole)
    fwd = auto.match(a, b)
    rev = auto.match(b, a)
    assert rev.swapped and rev.partial and not fwd.swapped
    assert rev.warnings[0].startswith("the target keeps") and "matched the other way" in rev.warnings[0]
    # the pairs are the part-to-whole ones, flipped
    np.testing.assert_array_equal(rev.correspondences.source, fwd.correspondences.target)
    np.testing.assert_array_equal(rev.correspondences.target, fwd.correspondences.source)
    np.testing.assert_array_equal(rev.keypoint_pairs, fwd.keypoint_pairs[:, ::-1])
    assert rev.dense.shape == (whole.n_vertices,) and rev.dense.max() < cut.mesh.n_vertices
    # the vertices outside the part: about the area removed (25%), and nearly all really outside
    inside = np.zeros(whole.n_vertices, dtype=bool)
    inside[cut.ground_truth[cut.ground_truth >= 0]] = True
    assert 0.15 < rev.dense_outside.mean() < 0.35
    assert np.mean(~inside[rev.dense_outside]) > 0.9 and np.mean(rev.dense_outside[inside]) < 0.05
    # scored against the reversed ground truth (whole vertex -> part vertex, -1 outside the part)
    truth = np.full(whole.n_vertices, -1)
    truth[cut.ground_truth[cut.ground_truth >= 0]] = np.flatnonzero(cut.ground_truth >= 0)
    err = evaluate_dense(cut.mesh, rev.dense, truth, sample=0).mean_error_normalized
    fwd_err = evaluate_dense(whole, fwd.dense, cut.ground_truth, sample=0).mean_error_normalized
    off = Pipeline({**cfg, "partial": {"swap": False}}).match(b, a)
    err_off = evaluate_dense(cut.mesh, off.dense, truth, sample=0).mean_error_normalized
    assert err < 2 * fwd_err + 0.005 and err < err_off
    sparse = evaluate(cut.mesh, rev.correspondences.source, rev.correspondences.target, truth)
    assert sparse.n_evaluated > 0.8 * len(rev)
    doc = json.loads(rev.save(tmp_path / "rev.json").read_text())
    assert doc["swapped"] is True and doc["dense_outside"] == np.flatnonzero(rev.dense_outside).tolist()
    assert "swapped" not in json.loads(fwd.save(tmp_path / "fwd.json").read_text())
    forced = Pipeline({**cfg, "partial": {"enabled": True}})  # --partial: the same turn
    assert forced.match(b, a).swapped and not forced.match(a, b).swapped
    np.testing.assert_array_equal(forced.match(b, a).dense, rev.dense)
    sparse_only = Pipeline({**cfg, "refine": {"use": "none"}}).match(b, a)
    assert sparse_only.swapped and sparse_only.dense is None and sparse_only.dense_outside is None


def test_a_part_is_matched_by_the_part_matcher(prepared: dict[str, object]) -> None:
    flat = Pipeline(CFG)
    assert "matching:flat" in flat.plugin_versions and flat.config["partial"]["part_matcher"] == "flat"
    res = flat.match(prepared["cut"], prepared["whole"])
    assert any("the part matched by 'flat'" in w for w in res.warnings)
    direct = Pipeline({**CFG, "matching": {"use": "flat"}, "partial": {"part_matcher": ""}})
    np.testing.assert_array_equal(res.keypoint_pairs, direct.match(prepared["cut"], prepared["whole"]).keypoint_pairs)
    tree = Pipeline({**CFG, "partial": {"part_matcher": ""}})  # the eleventh session's: [matching] for parts too
    assert "matching:flat" not in tree.plugin_versions
    assert not any("matched by" in w for w in tree.match(prepared["cut"], prepared["whole"]).warnings)
    whole = flat.match(prepared["whole"], prepared["whole"])  # a whole pair: [matching] as configured
    np.testing.assert_array_equal(whole.keypoint_pairs, tree.match(prepared["whole"], prepared["whole"]).keypoint_pairs)
    with pytest.raises(ConfigError, match="part_matcher"):
        Pipeline({"partial": {"part_matcher": 1}})
    with pytest.raises(ConfigError):
        Pipeline({"partial": {"part_matcher": "no_such_matcher"}})


def test_a_part_is_matched_twice_and_the_more_consistent_answer_kept(prepared: dict[str, object],
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    a, b = prepared["cut"], prepared["whole"]
    width = b.point_descriptors.values.shape[1]
    calls: list[int] = []
    real = Pipeline._partial

    def counted(self, sa, sb, pairs, keep_from=None, **kw):  # type: ignore[no-untyped-def]  # the filter, seen
        calls.append(sa.point_descriptors.values.shape[1])
        assert sb.point_descriptors.values.shape[1] == calls[-1]   # both shapes on one band
        out = real(self, sa, sb, pairs, **kw)
        if keep_from is not None and calls[-1] == keep_from:      # make this hypothesis the poorer one
            c = out[0]
            return Correspondences(c.source[:1], c.target[:1], c.level[:1], c.cost[:1]), out[1], out[2]
        return out

    once = Pipeline({**CFG, "partial": {"local_band": 0}})
    monkeypatch.setattr(Pipeline, "_partial", counted)
    base = once.match(a, b)
    assert calls == [width]                                         # 0: one matching, the whole descriptor
    calls.clear()
    Pipeline(CFG).match(a, b)           # the default: a 25% cut keeps more than local_band_ratio of the area
    assert calls == [width] and Pipeline().config["partial"]["local_band_ratio"] < 0.75
    twice = Pipeline({**CFG, "partial": {"local_band_ratio": 1.0}})
    band = math.ceil(twice.config["partial"]["local_band"] * width)
    assert 0 < band < width
    calls.clear()
    monkeypatch.setattr(Pipeline, "_partial", lambda self, sa, sb, p, **kw: counted(self, sa, sb, p, keep_from=width, **kw))
    local = twice.match(a, b)
    assert calls == [width, band]                             # the whole descriptor first, then the band
    assert any("most local 0.35 of its point descriptor" in w for w in local.warnings)
    assert len(local.keypoint_pairs) > 1                            # the band's own answer, not the cut one
    monkeypatch.setattr(Pipeline, "_partial", lambda self, sa, sb, p, **kw: counted(self, sa, sb, p, keep_from=band, **kw))
    kept = twice.match(a, b)                                        # the band poorer: the whole descriptor's answer
    np.testing.assert_array_equal(kept.keypoint_pairs, base.keypoint_pairs)
    np.testing.assert_array_equal(kept.dense, base.dense)
    assert not any("local_band" in w for w in kept.warnings)
    calls.clear()
    twice.match(b, b)                                               # a whole pair: matched once
    assert calls == []
    for bad in ({"local_band": 1.5}, {"local_band": -0.1}, {"local_band_ratio": 2.0}):
        with pytest.raises(ConfigError, match="local_band"):
            Pipeline({"partial": bad})


def test_the_decision_is_logged(prepared: dict[str, object], caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level("WARNING", logger="hiercorr"):
        Pipeline(CFG).match(prepared["cut"], prepared["whole"])
    assert any(r.getMessage().startswith("partial mode on") for r in caplog.records)


def test_cli_partial_flags() -> None:
    p = build_parser()
    assert _pipeline(p.parse_args(["match", "a.off", "b.off"])).config["partial"]["enabled"] == "auto"
    assert _pipeline(p.parse_args(["match", "a.off", "b.off", "--partial"])).config["partial"]["enabled"] is True
    assert _pipeline(p.parse_args(["match", "a.off", "b.off", "--no-partial"])).config["partial"]["enabled"] is False
    with pytest.raises(SystemExit):
        p.parse_args(["match", "a.off", "b.off", "--partial", "--no-partial"])


def test_bench_report_counts_the_pairs_in_partial_mode(tmp_path) -> None:
    from hiercorr.bench.report import COLUMNS, table_by_manifest, write_reports

    rows = [{"method": "hierarchical", "manifest": "m", "source": s, "target": "t", "transformation": "partial",
             "strength": 1, "status": "ok", "M": 3, "error_normalised": 0.02, "partial": on}
            for s, on in (("a", True), ("b", False), ("c", True))]
    # mirror images: the dense map's flag where there is a dense map (a: mirrored sparse pairs, direct
    # dense map), else the sparse pairs' (c)
    rows[0].update(symmetric=True, dense_error_normalised=0.01, dense_symmetric=False)
    rows[1].update(symmetric=False, dense_error_normalised=0.01, dense_symmetric=True)
    rows[2].update(symmetric=True)
    header, body = table_by_manifest(rows)
    assert body[0][header.index("partial mode")] == 2 and body[0][header.index("ok")] == 3
    assert body[0][header.index("mirrored")] == 2
    assert "partial" in COLUMNS and "swapped" in COLUMNS
    write_reports(rows, tmp_path)
    assert "partial mode" in (tmp_path / "summary.md").read_text()
    assert "partial" in (tmp_path / "results.csv").read_text().splitlines()[0].split(",")


def test_cli_says_when_the_target_was_a_part(shapes: dict[str, Mesh], tmp_path, capsys) -> None:
    from hiercorr.cli import commands as cli
    from hiercorr.meshfiles import write_mesh

    whole, cut = write_mesh(shapes["whole"], tmp_path / "whole.off"), write_mesh(shapes["cut"], tmp_path / "cut.off")
    cfg = tmp_path / "fast.toml"
    cfg.write_text('[keypoints]\nn_points = 40\n[solver]\nuse = "lap"\n')
    assert cli.main(["match", str(whole), str(cut), "--config", str(cfg), "-o", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert "the target is a part of the source: matched the other way" in out
    assert json.loads((tmp_path / "r.json").read_text())["swapped"] is True


def test_the_decision_of_each_setting(prepared: dict[str, object]) -> None:
    from hiercorr.partial import PARTIAL_DEFAULTS

    cut, whole = prepared["cut"], prepared["whole"]
    auto = dict(PARTIAL_DEFAULTS)
    assert decide_partial(cut, whole, {**auto, "enabled": False}) == PartialDecision(False)
    assert decide_partial(cut, whole, {**auto, "enabled": True}) == PartialDecision(True, source_is_part=True)
    on = decide_partial(cut, whole, auto)
    assert on.partial and on.source_is_part and not on.swap and "the part matched by 'flat'" in on.notes[0]
    assert decide_partial(whole, whole, auto) == PartialDecision(False)
    for enabled in ("auto", True):                                 # a part given as the target: swapped
        rev = decide_partial(whole, cut, {**auto, "enabled": enabled})
        assert rev.swap and not rev.partial and "matched the other way" in rev.notes[0]
    kept = decide_partial(whole, cut, {**auto, "swap": False})
    assert not kept.swap and not kept.partial and "swap the two shapes" in kept.notes[0]
    assert decide_partial(whole, cut, {**auto, "enabled": True, "swap": False}) == PartialDecision(True)
