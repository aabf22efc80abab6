"""End to end on real TOSCA shapes: Pipeline.match, then the Eq. 14 error (docs/calibration.md)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

DATA = Path(os.environ.get("HIERCORR_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))

# Per-pair bound on the mean normalised geodesic error (D / sqrt(area)). Measured with the
# default pipeline (docs/benchmarks.md): tosca wolf1->wolf0 0.023 (M 40), wolf2->wolf0 0.086
# (M 58), centaur1->centaur0 0.151 (M 61), centaur2->centaur0 0.157 (M 62); tosca5k
# wolf1->wolf0 0.006 (M 52), centaur1->centaur0 0.044 (M 63). The bound is 1.6x the worst of
# these, room for a solve stopped by its time limit on a slower machine; a matcher that swaps
# the large regions of the tree (front against back) scores 0.5-0.7 and fails it.
MAX_NORMALISED_ERROR = 0.25
MIN_PAIRS = 30

PAIRS = [("tosca", "wolf1->wolf0"), ("tosca", "wolf2->wolf0"), ("tosca", "centaur1->centaur0"),
         ("tosca", "centaur2->centaur0"), ("tosca5k", "wolf1->wolf0"), ("tosca5k", "centaur1->centaur0")]


@pytest.fixture(scope="module")
def pipeline():
    if not (DATA / "benchmarks").exists():
        pytest.skip(f"shared data not found at {DATA} (set HIERCORR_DATA to the data folder)")
    from hiercorr.pipeline import Pipeline

    return Pipeline()


@pytest.mark.slow
@pytest.mark.parametrize("setname,label", PAIRS)
def test_pose_pairs_match_within_the_measured_bound(pipeline, setname, label):
    from hiercorr.bench.manifest import load_manifest, pair_ground_truth
    from hiercorr.evaluation import evaluate
    from hiercorr.meshfiles import read_mesh

    manifest = load_manifest(DATA / "benchmarks" / f"{setname}.json")
    pair = next(p for p in manifest.pairs if p.label == label)
    result = pipeline.match(pair.source.mesh, pair.target.mesh)
    target = read_mesh(pair.target.mesh)
    source_n = read_mesh(pair.source.mesh).n_vertices
    truth, sym = pair_ground_truth(pair, source_n, target.n_vertices)
    rep = evaluate(target, result.correspondences.source, result.correspondences.target, truth,
                   symmetric_ground_truth=sym)
    assert rep.n_pairs >= MIN_PAIRS, rep
    assert rep.n_evaluated >= 0.5 * rep.n_pairs, rep
    assert rep.mean_error_normalized < MAX_NORMALISED_ERROR, rep
    assert np.all(np.diff(rep.curve([0.05, 0.1, 0.2, 0.5])) >= 0)
