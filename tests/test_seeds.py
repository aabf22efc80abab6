"""Seed localisation (issue 12, sixth session): :func:`hiercorr.seeds.snap_targets` and its use by
the ``fmap`` refiner."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hiercorr.conformance import refiner_fixture
from hiercorr.errors import ConfigError, RefinementError
from hiercorr.registry import make_registry
from hiercorr.seeds import snap_targets


def _line(n: int = 101) -> np.ndarray:
    """n points on the x axis, 0.01 apart."""
    return np.column_stack([np.linspace(0.0, 1.0, n), np.zeros(n), np.zeros(n)])


def test_snapping_finds_the_best_signature_within_the_radius_only():
    pts = _line()
    sig = np.arange(101, dtype=np.float64)[:, None]  # vertex i has the signature i
    # source signatures 52 and 90, targets at 50 and 50: the first is reachable (radius 0.025),
    # the second is not and stops at the ball's edge nearest it
    out = snap_targets(np.array([[52.0], [90.0]]), lambda rows: sig[rows], pts, np.array([50, 50]), 0.025)
    assert out.tolist() == [52, 52]


def test_snapping_keeps_a_target_that_is_already_best_and_radius_zero_keeps_all():
    pts = _line()
    sig = (np.arange(101.0) - 40.0) ** 2
    calls = []

    def signatures(rows):
        calls.append(rows)
        return sig[rows][:, None]

    assert snap_targets(np.array([[0.0]]), signatures, pts, np.array([40]), 0.05).tolist() == [40]
    assert snap_targets(np.array([[0.0]]), signatures, pts, np.array([45]), 0.0).tolist() == [45]
    assert len(calls) == 1  # radius 0 computes no signature


def test_snapping_breaks_ties_by_the_lowest_vertex_id():
    pts = _line()
    sig = np.zeros((101, 1))
    assert snap_targets(np.zeros((1, 1)), lambda rows: sig[rows], pts, np.array([30]), 0.035).tolist() == [27]


@pytest.mark.parametrize(("args", "match"), [
    ((np.zeros((2, 3)), np.array([1])), "targets"),
    ((np.zeros((1, 3)), np.array([1]), -0.1), "radius"),
    ((np.zeros((1, 3)), np.array([1]), float("nan")), "radius"),
])
def test_snapping_rejects_bad_input(args, match):
    pts = _line()
    sig_a, targets, *rest = args
    radius = rest[0] if rest else 0.1
    with pytest.raises(RefinementError, match=match):
        snap_targets(sig_a, lambda rows: np.zeros((rows.size, 3)), pts, targets, radius)


def test_snapping_rejects_signatures_of_the_wrong_shape():
    with pytest.raises(RefinementError, match="signatures have shape"):
        snap_targets(np.zeros((1, 3)), lambda rows: np.zeros((rows.size, 2)), _line(), np.array([5]), 0.05)


def test_the_refiner_snaps_within_its_radius_to_a_closer_wks():
    """The fmap refiner's snapped targets (on its conformance fixture, seeds moved off their true
    images) stay within ``snap_radius`` and never have a farther WKS than the target given."""
    from scipy.spatial import cKDTree

    from hiercorr.plugins.spectral_descriptors import WaveKernelSignature

    source, target, truth = refiner_fixture()
    pa = source.keypoints.indices.astype(np.int64)
    xb = target.mesh.vertices
    moved = cKDTree(xb).query(xb[truth[pa]], k=2)[1][:, 1].astype(np.int64)  # the nearest other vertex
    ref = make_registry().create("refiner", "fmap", {"snap_radius": 0.06})
    back = ref._snapped(source, target, pa, moved)
    assert np.all(np.linalg.norm(xb[back] - xb[moved], axis=1) <= 0.06 + 1e-12)
    assert np.any(back != moved)
    wks = WaveKernelSignature()
    sig_a = wks.compute(source.descriptor_spectrum, pa).values
    d_moved = np.linalg.norm(wks.compute(target.descriptor_spectrum, moved).values - sig_a, axis=1)
    d_back = np.linalg.norm(wks.compute(target.descriptor_spectrum, back).values - sig_a, axis=1)
    assert np.all(d_back <= d_moved + 1e-12)
    off = dataclasses.replace(ref, snap_radius=0.0)
    assert np.array_equal(off._snapped(source, target, pa, moved), moved)


def test_snap_radius_is_validated():
    with pytest.raises(ConfigError, match="snap_radius"):
        make_registry().create("refiner", "fmap", {"snap_radius": -0.01})


def test_the_refiner_keeps_the_start_with_the_smaller_defect(monkeypatch):
    """Two starts: a snapped start made useless (every target on one vertex) loses to the
    matcher's targets, and the result is the one-start refiner's to the bit; when the matcher's
    targets are the useless ones and the snapped ones exact, the snapped start wins."""
    from hiercorr.conformance import _seed
    from hiercorr.plugins.refiners import FunctionalMapRefiner, landmark_vertices

    source, target, truth = refiner_fixture()
    good = _seed(source, target, truth, len(source.keypoints), wrong=False, seed=0)
    one_start = FunctionalMapRefiner(snap_radius=0.0).refine(source, target, good)
    pa, pb = landmark_vertices(source, target, good)
    monkeypatch.setattr(FunctionalMapRefiner, "_snapped", lambda self, s, t, a, b: np.full_like(b, b[0]))
    assert np.array_equal(FunctionalMapRefiner().refine(source, target, good), one_start)

    import hiercorr.plugins.refiners as refiners

    monkeypatch.setattr(refiners, "landmark_vertices", lambda s, t, m: (pa, np.full_like(pb, pb[0])))
    monkeypatch.setattr(FunctionalMapRefiner, "_snapped", lambda self, s, t, a, b: pb)
    both = FunctionalMapRefiner().refine(source, target, good)
    xb = target.mesh.vertices
    err = float(np.linalg.norm(xb[both] - xb[truth], axis=1).mean())
    assert err < 0.05
