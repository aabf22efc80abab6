"""The command line: commands, outputs, exit codes and one-line messages."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hiercorr.cli import commands as cli

HIERCORR = Path(sys.executable).with_name("hiercorr")
FAST = '[preprocess]\ntarget_vertices = 3000\n[spectrum]\nn_eigenpairs = 40\n[keypoints]\nn_points = 60\n'


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    from hiercorr.bench.demo import demo_pair_files

    folder = tmp_path_factory.mktemp("pair")
    files = demo_pair_files(folder)
    cfg = folder / "fast.toml"
    cfg.write_text(FAST)
    files["config"] = cfg
    return files


def test_help_of_every_command(capsys):
    for command in ["plugins", "prepare", "match", "tree", "show", "show-tree", "demo"]:
        code, out, _ = run(capsys, command, "--help")
        assert code == 0 and "usage: hiercorr" in out


def test_console_script_runs():
    out = subprocess.run([str(HIERCORR), "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and "hiercorr" in out.stdout


def test_no_command_is_usage_error(capsys):
    code, _, err = run(capsys)
    assert code == 2 and "required" in err


def test_unknown_command_is_usage_error(capsys):
    code, _, err = run(capsys, "matchh", "a", "b")
    assert code == 2 and "invalid choice" in err


def test_plugins_lists_builtins(capsys):
    code, out, _ = run(capsys, "plugins")
    assert code == 0
    for name in ["harris3d", "hks", "wks", "fast_marching", "adaptive_medoid", "pulp", "hierarchical", "flat"]:
        assert f" {name} " in out
    code, out_v, _ = run(capsys, "plugins", "--verbose")
    assert "n_points = 100" in out_v


def test_missing_mesh_is_one_line_exit_2(capsys, tmp_path):
    code, out, err = run(capsys, "match", str(tmp_path / "nope.off"), str(tmp_path / "nope2.off"))
    assert code == 2
    assert err.startswith("hiercorr: error:") and err.count("\n") == 1 and "nope.off" in err
    assert "Traceback" not in err


def test_bad_config_is_exit_2(capsys, pair, tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[keypoints]\nuse = "harris9d"\n')
    code, _, err = run(capsys, "match", str(pair["source"]), str(pair["target"]), "--config", str(cfg))
    assert code == 2 and "harris9d" in err and "harris3d" in err


def test_bad_output_suffix_is_exit_2(capsys, pair, tmp_path):
    code, _, err = run(capsys, "match", str(pair["source"]), str(pair["target"]), "-o", str(tmp_path / "x.txt"))
    assert code == 2 and ".csv or .json" in err


def test_internal_error_is_exit_1(capsys, monkeypatch):
    def boom(args):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(cli, "cmd_plugins", boom)
    code, _, err = run(capsys, "plugins")
    assert code == 1 and "internal error" in err and "kaboom" in err and "Traceback" not in err


@pytest.mark.slow
def test_prepare_match_tree_show(capsys, pair, tmp_path):
    cfg = str(pair["config"])
    prep = tmp_path / "target.npz"
    code, out, err = run(capsys, "prepare", str(pair["target"]), "-o", str(prep), "--config", cfg)
    assert code == 0, err
    assert prep.exists() and "keypoints kept" in out
    # no overwrite without --force
    code, _, err = run(capsys, "prepare", str(pair["target"]), "-o", str(prep), "--config", cfg)
    assert code == 2 and "exists" in err
    out_csv = tmp_path / "out.csv"
    code, out, err = run(capsys, "match", str(pair["source"]), str(prep), "-o", str(out_csv), "--config", cfg,
                         "--ground-truth", str(pair["ground_truth"]), "--symmetry", str(pair["symmetry"]))
    assert code == 0, err
    assert "correspondences" in out and "error" in out
    # the preparation the command did itself is reported (it was printed as 0.00 s before)
    found = re.search(r"\(prepare (\d+\.\d+) s \+ (\d+\.\d+) s\)", out)
    assert found and float(found.group(1)) > 0.0, out
    rows = list(csv.DictReader(out_csv.open()))
    assert rows and set(rows[0]) == {"source_vertex", "target_vertex", "level", "cost"}
    out_json = tmp_path / "out.json"
    code, _, err = run(capsys, "match", str(pair["source"]), str(prep), "-o", str(out_json), "--config", cfg)
    assert code == 0, err
    doc = json.loads(out_json.read_text())
    assert len(doc["correspondences"]) == len(rows)
    assert doc["config"]["keypoints"]["n_points"] == 60 and "matching" in doc["timings"]
    assert doc["timings"]["prepare_source"] > 0.0  # the command's own preparation, as printed
    # a prepared shape made with another config is refused
    code, _, err = run(capsys, "match", str(pair["source"]), str(prep))
    assert code == 2 and "another configuration" in err
    code, out, err = run(capsys, "tree", str(pair["target"]), "--config", cfg)
    assert code == 0 and "level 0" in out
    pic = tmp_path / "pic.png"
    code, out, err = run(capsys, "show", str(pair["source"]), str(pair["target"]), str(out_csv), "-o", str(pic))
    assert code == 0, err
    assert pic.stat().st_size > 10_000


ALL_COMMANDS = ["plugins", "prepare", "match", "tree", "show", "show-tree", "bench", "match-many", "perturb",
                "make-benchmark", "demo"]


def test_every_command_is_tested_here(capsys):
    code, out, _ = run(capsys, "--help")
    listed = {line.split()[0] for line in out.split("COMMAND", 2)[-1].splitlines()
              if line.startswith("    ") and not line.startswith("      ")}
    assert listed == set(ALL_COMMANDS)
    for command in ALL_COMMANDS:
        code, out, _ = run(capsys, command, "--help")
        assert code == 0 and "usage: hiercorr" in out


def test_perturb_writes_mesh_and_ground_truth(capsys, pair, tmp_path):
    out = tmp_path / "noisy.off"
    code, text, err = run(capsys, "perturb", str(pair["target"]), "noise", "2", "-o", str(out), "--seed", "3")
    assert code == 0, err
    gt = tmp_path / "noisy.gt.txt"
    assert out.exists() and gt.exists()
    from hiercorr.mapfiles import read_vertex_map
    from hiercorr.meshfiles import read_mesh

    mesh = read_mesh(out)
    assert read_vertex_map(gt).shape == (mesh.n_vertices,)
    code, _, err = run(capsys, "perturb", str(pair["target"]), "noise", "2", "-o", str(out))
    assert code == 2 and "exists" in err  # never overwritten without --force
    code, _, err = run(capsys, "perturb", str(pair["target"]), "noise", "9", "-o", str(tmp_path / "x.off"))
    assert code == 2


def test_make_benchmark_writes_a_manifest(capsys, pair, tmp_path):
    out = tmp_path / "set"
    code, _, err = run(capsys, "make-benchmark", str(pair["target"]), "--out", str(out), "--symmetry",
                       str(pair["symmetry"]), "--transformations", "noise", "scale", "--strengths", "1", "2")
    assert code == 0, err
    doc = json.loads(next(out.glob("*.json")).read_text())
    assert len(doc["pairs"]) == 4
    assert {p["transformation"] for p in doc["pairs"]} == {"noise", "scale"}


@pytest.mark.slow
def test_show_tree_match_many_and_demo(capsys, pair, tmp_path):
    cfg = str(pair["config"])
    pic = tmp_path / "tree.png"
    code, _, err = run(capsys, "show-tree", str(pair["target"]), "-o", str(pic), "--config", cfg)
    assert code == 0, err
    assert pic.stat().st_size > 10_000
    pairs = tmp_path / "pairs.txt"
    pairs.write_text(f"{pair['source']} {pair['target']}\n")
    code, _, err = run(capsys, "match-many", "--pairs", str(pairs), "--out", str(tmp_path / "many"), "--config", cfg)
    assert code == 0, err
    rows = [json.loads(line) for line in (tmp_path / "many" / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and rows[0].get("status", "ok") == "ok"
    code, _, err = run(capsys, "demo", "--out", str(tmp_path / "demo"), "--config", cfg)
    assert code == 0, err
    for name in ("correspondences.csv", "result.json", "match.png", "match.html"):
        assert (tmp_path / "demo" / name).stat().st_size > 0, name


@pytest.mark.slow
def test_quiet_prints_nothing_but_errors(capfd, pair, tmp_path):
    # capfd, not capsys: a solver library printing from C (HiGHS' banner) must not get through
    out_csv = tmp_path / "q.csv"
    code, out, err = run(capfd, "match", str(pair["source"]), str(pair["target"]), "-o", str(out_csv),
                         "--config", str(pair["config"]), "-q")
    assert code == 0 and out_csv.exists()
    assert out == "" and err == ""
    code, out, err = run(capfd, "match", str(pair["source"]), str(pair["target"]), "-o", str(out_csv),
                         "--config", str(pair["config"]), "-q")
    assert code == 2 and out == "" and "exists" in err  # errors still reach stderr
