"""hiercorr bench on a tiny manifest: every output, methods side by side, resuming."""

from __future__ import annotations

import csv
import json

import pytest

from hiercorr.bench.batch import RESULTS
from hiercorr.bench.runner import METHOD_PRESETS, merge_config, resolve_methods, run_bench
from hiercorr.cli import commands as cli
from hiercorr.errors import ConfigError

FAST = {"preprocess": {"target_vertices": 2500}, "spectrum": {"n_eigenpairs": 40},
        "keypoints": {"n_points": 60}}


@pytest.fixture(scope="module")
def manifest(tmp_path_factory):
    from hiercorr.bench.demo import demo_pair_files
    from hiercorr.bench.perturb import perturb
    from hiercorr.meshfiles import read_mesh, write_mesh

    root = tmp_path_factory.mktemp("tiny")
    files = demo_pair_files(root)
    noisy = perturb(read_mesh(files["source"]), "noise", 2, seed=1)
    write_mesh(noisy.mesh, root / "noisy.off")
    doc = {
        "name": "tiny", "description": "the demo pair", "source": "hiercorr",
        "shapes": {"null": {"mesh": "target.off", "symmetry": "symmetry.txt"},
                   "posed": {"mesh": "source.off"}, "noisy": {"mesh": "noisy.off"}},
        "pairs": [
            {"source": "posed", "target": "null", "ground_truth": "ground_truth.txt",
             "transformation": "isometry", "strength": 1},
            {"source": "noisy", "target": "null", "ground_truth": "ground_truth.txt",
             "transformation": "noise", "strength": 2},
        ],
    }
    path = root / "tiny.json"
    path.write_text(json.dumps(doc))
    return path


def test_presets_and_files_resolve(tmp_path):
    assert set(resolve_methods(["hierarchical", "lap"], FAST)) == {"hierarchical", "lap"}
    toml = tmp_path / "mine.toml"
    toml.write_text('[solver]\nuse = "exact"\n')
    assert resolve_methods([str(toml)], None)["mine"]["solver"] == {"use": "exact"}
    with pytest.raises(ConfigError, match="unknown method"):
        resolve_methods(["fastest"], None)
    assert set(METHOD_PRESETS) == {"hierarchical", "flat", "game", "lap", "robust", "sparse", "tree_lap", "paper"}


def test_merge_drops_parameters_of_a_replaced_plugin():
    merged = merge_config({"solver": {"use": "pulp", "time_limit": 2.0}}, {"solver": "lap"})
    assert merged["solver"] == {"use": "lap"}
    merged = merge_config({"solver": {"use": "pulp", "time_limit": 2.0}}, {"solver": {"mip_gap": 0.1}})
    assert merged["solver"] == {"use": "pulp", "time_limit": 2.0, "mip_gap": 0.1}


@pytest.mark.slow
def test_bench_writes_everything_and_resumes(manifest, tmp_path):
    out = tmp_path / "bench"
    run_bench([str(manifest)], out, methods=["hierarchical", "lap"], config=FAST)
    for name in ["results.csv", "summary.md", "table1-normalised.csv", "table1-mesh-units.csv",
                 "table2-hierarchical.csv", "table2-lap.csv", "curves.png", RESULTS]:
        assert (out / name).exists(), name
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    assert {r["method"] for r in rows} == {"hierarchical", "lap"}
    assert all(float(r["error_normalised"]) < 0.5 and int(r["M"]) > 0 for r in rows)
    summary = (out / "summary.md").read_text()
    assert "| hierarchical |" in summary and "| lap |" in summary and "<=2" in summary
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # interrupted: the last pair is lost; a rerun finishes only that one
    lines = (out / RESULTS).read_text().splitlines()
    (out / RESULTS).write_text("\n".join(lines[:-1]) + "\n")
    messages = []
    run_bench([str(manifest)], out, methods=["hierarchical", "lap"], config=FAST, echo=messages.append)
    assert any("3 recorded already, 1 to run" in m for m in messages)
    assert len((out / RESULTS).read_text().splitlines()) == 4


@pytest.mark.slow
def test_bench_command(manifest, tmp_path, capsys):
    cfg = tmp_path / "fast.toml"
    cfg.write_text('[preprocess]\ntarget_vertices = 2500\n[spectrum]\nn_eigenpairs = 40\n[keypoints]\nn_points = 60\n')
    code = cli.main(["bench", str(manifest), "--methods", "lap", "--config", str(cfg), "--out", str(tmp_path / "o")])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "Table 1" in out and "| lap |" in out


def test_table1_reports_the_mean_and_the_median_matching_time():
    from hiercorr.bench.report import table_by_method

    rows = [{"method": "m", "status": "ok", "error_normalised": 0.1, "M": 10, "matching": t, "strength": None}
            for t in (0.01, 0.02, 0.9)]
    rows.append({"method": "m", "status": "failed", "matching": 5.0, "strength": None})
    header, body = table_by_method(rows)
    row = dict(zip(header, body[0]))
    assert row["matching s"] == pytest.approx(0.31) and row["median matching s"] == pytest.approx(0.02)
    assert row["failed"] == 1


def test_a_mirror_dense_map_scores_as_right_with_the_flip_and_as_wrong_without(manifest):
    """Eq. 14 forgives a map onto the symmetric image of the truth; ``dense_direct_normalised``
    is the same map's error without the flip."""
    import numpy as np

    from hiercorr.bench.batch import PairTask, score_dense

    root = manifest.parent
    truth = np.loadtxt(root / "ground_truth.txt", dtype=np.int64, comments="#")
    sym = np.loadtxt(root / "symmetry.txt", dtype=np.int64, comments="#")
    task = PairTask("k", "m", str(root / "source.off"), str(root / "target.off"), truth=(str(manifest), 0))
    right, mirror = score_dense(task, truth), score_dense(task, sym[truth])
    assert right["dense_error_normalised"] == right["dense_direct_normalised"] == 0.0
    assert not right["dense_symmetric"] and mirror["dense_symmetric"]
    assert mirror["dense_error_normalised"] < 0.01 < 0.1 < mirror["dense_direct_normalised"]
