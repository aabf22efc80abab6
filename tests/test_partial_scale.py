"""Issue 15, fourth session: a part in the whole's units, slanted functional maps, the
partial_fmap refiner and its wiring in partial mode."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from hiercorr import ConfigError, Mesh, Pipeline
from hiercorr.errors import FunctionalMapError, PartialMatchingError, RefinementError
from hiercorr.fmap import pointwise_map
from hiercorr.partial_fmap import (
    GROW_SPACING,
    landmark_distance_map,
    round_trip_landmarks,
    slanted_landmark_map,
    slanted_size,
    slanted_zoomout,
)
from hiercorr.partial_scale import area_ratio, has_boundary, in_target_units, local_band, rescaled_descriptors
from hiercorr.plugins.partial_refiner import LandmarkDistanceRefiner, PartialFunctionalMapRefiner
from hiercorr.results import Correspondences, Descriptors, KeypointMatches
from hiercorr.signatures import wave_kernel_signature
from hiercorr.spectral import eigenpairs

CFG = {"keypoints": {"n_points": 40}, "solver": {"use": "lap"}}


@pytest.fixture(scope="module")
def cut_pair() -> tuple[Mesh, Mesh, np.ndarray, np.ndarray]:
    """The demo figure and the same figure with 25% of its area cut away by a plane
    (source vertex i is target vertex truth[i]; the figure's mirror map); one unit on both."""
    from hiercorr.bench.demo import demo_pair
    from hiercorr.bench.perturb import perturb

    demo = demo_pair(resolution=3000)
    part = perturb(demo.target, "partial", 3, seed=1)
    return part.mesh, demo.target, np.asarray(part.ground_truth, dtype=np.int64), demo.symmetry


@pytest.fixture(scope="module")
def prepared(cut_pair: tuple[Mesh, Mesh, np.ndarray]) -> tuple[object, object]:
    pipe = Pipeline(CFG)
    return pipe.prepare(cut_pair[0]), pipe.prepare(cut_pair[1])


def test_area_ratio_from_units(prepared: tuple, cut_pair: tuple) -> None:
    a, b = prepared
    f = area_ratio(a, b, "units")
    assert f == pytest.approx(cut_pair[0].area / cut_pair[1].area, rel=0.02)
    assert 0.6 < f < 0.85
    assert area_ratio(a, b, "none") == 1.0
    assert area_ratio(b, a, "units_always") == 1.0   # a larger source is not shrunk
    assert f == a.area_share(b) == pytest.approx(1.0 / b.area_share(a))  # the one formula, unclipped
    assert b.area_share(a) > 1.0 and a.area_share(a) == 1.0
    assert has_boundary(a.mesh) and not has_boundary(b.mesh)
    small = Pipeline(CFG).prepare(Mesh(cut_pair[1].vertices * 0.5, cut_pair[1].faces))
    assert area_ratio(small, b, "units") == 1.0      # closed: a whole shape in other units
    assert area_ratio(small, b, "units_always") == pytest.approx(0.25)
    with pytest.raises(PartialMatchingError):
        area_ratio(a, b, "guess")


def test_in_target_units_scales_distances_areas_and_keeps_the_rest(prepared: tuple) -> None:
    a, b = prepared
    f = area_ratio(a, b, "units")
    r = in_target_units(a, b, f, point_variance=6.0)
    np.testing.assert_allclose(r.geodesics, a.geodesics * np.sqrt(f))
    for old, new in zip(a.tree, r.tree):
        assert new.area == pytest.approx(old.area * f)
        np.testing.assert_allclose(new.child_distances, old.child_distances * np.sqrt(f))
        np.testing.assert_array_equal(new.keypoints, old.keypoints)
        np.testing.assert_allclose(new.descriptor, r.region_descriptors.values[old.keypoints].mean(axis=0))
    assert r.mesh is a.mesh and r.spectrum is a.spectrum and r.keypoints is a.keypoints
    np.testing.assert_array_equal(r.point_descriptors.scales, b.point_descriptors.scales)
    assert in_target_units(a, b, 1.0) is a
    for bad in (0.0, 1.5):
        with pytest.raises(PartialMatchingError):
            in_target_units(a, b, bad)


def test_rescaled_wks_is_the_wks_of_the_spectrum_in_target_units(prepared: tuple) -> None:
    a, b = prepared
    lam, phi, pts = a.spectrum.eigenvalues, a.spectrum.eigenvectors, a.keypoints.indices
    ref = b.point_descriptors
    out = rescaled_descriptors(a.point_descriptors, ref, lam, phi, pts, 0.7, variance=6.0)
    keep = lam > 1e-9 * lam.max()
    sigma = 6.0 * (ref.scales[1] - ref.scales[0])
    direct = wave_kernel_signature(lam[keep] / 0.7, phi[pts][:, keep], ref.scales, sigma)
    np.testing.assert_allclose(out.values, direct, rtol=1e-10, atol=1e-12)
    with pytest.raises(PartialMatchingError):
        rescaled_descriptors(a.point_descriptors, ref, lam, phi, pts, 0.7)   # WKS needs its width


def test_rescaled_descriptors_are_closer_to_the_whole(prepared: tuple, cut_pair: tuple) -> None:
    """At the part's keypoints, the descriptors in target units resemble the whole's at the
    same points better than the part's own unit-area descriptors do."""
    a, b = prepared
    truth = cut_pair[2]
    f = area_ratio(a, b, "units")
    r = in_target_units(a, b, f, point_variance=6.0)
    true_b = truth[a.to_original[a.keypoints.indices]]                 # original whole vertex
    work_b = b.from_original[true_b]
    from hiercorr.plugins.spectral_descriptors import WaveKernelSignature

    wks_b = WaveKernelSignature().compute(b.descriptor_spectrum, work_b).values
    before = np.linalg.norm(a.point_descriptors.values - wks_b, axis=1)
    after = np.linalg.norm(r.point_descriptors.values - wks_b, axis=1)
    assert np.median(after) < 0.8 * np.median(before)


def test_slanted_sizes_and_zoomout_shape() -> None:
    assert slanted_size(40, 0.5, 100) == 20 and slanted_size(3, 0.1, 100) == 2 and slanted_size(40, 1.0, 30) == 30
    with pytest.raises(FunctionalMapError):
        slanted_size(10, 0.0, 10)
    rng = np.random.default_rng(0)
    pa, pb = rng.normal(size=(50, 30)), rng.normal(size=(60, 30))
    c = slanted_zoomout(np.eye(5, 10), pa, pb, ratio=0.5, kb_final=30, step=5)
    assert c.shape == (15, 30)
    with pytest.raises(FunctionalMapError):
        slanted_zoomout(np.eye(5, 10), pa, pb, ratio=0.5, kb_final=31, step=5)


def _dense_error(cut_pair: tuple, slant: bool) -> tuple[float, float]:
    """Median 3-D error (per sqrt(area)) of the slanted or square map from 40 true landmarks,
    and the share of source vertices sent more than 0.1 sqrt(area) from every true image."""
    part, whole, truth, _ = cut_pair
    scale = np.sqrt(whole.area)
    va, vb = part.vertices / scale, whole.vertices / scale
    sa = eigenpairs(va, part.faces, 60)
    sb = eigenpairs(vb, whole.faces, 60)
    f = part.area / whole.area if slant else 1.0
    land = np.random.default_rng(0).choice(part.n_vertices, 40, replace=False)
    kb0, ka0 = 15, slanted_size(15, f, 60)
    times = np.geomspace(1, 16, 3) / sb.eigenvalues[kb0 - 1]
    # the part at unit area, as the pipeline sees it: eigenvalues times area_a (= f here)
    lam_a = sa.eigenvalues * (part.area / scale ** 2)
    phi_a = sa.eigenvectors / np.sqrt(part.area / scale ** 2)
    c = slanted_landmark_map(lam_a[:ka0], phi_a[land, :ka0], sb.eigenvalues[:kb0], sb.eigenvectors[truth[land], :kb0],
                             ratio=f, times=times, w_lap=1.0)
    c = slanted_zoomout(c, phi_a, sb.eigenvectors, ratio=f, kb_final=50, step=5)
    img = pointwise_map(c, phi_a, sb.eigenvectors)
    err = np.linalg.norm(vb[img] - vb[truth], axis=1)
    far = cKDTree(vb[truth]).query(vb[img])[0] > 0.1
    return float(np.median(err)), float(np.mean(far))


def test_slanted_and_square_maps_stay_on_the_part(cut_pair: tuple) -> None:
    for slant in (True, False):
        median, off = _dense_error(cut_pair, slant=slant)
        assert median < 0.035 and off < 0.03


def test_landmark_distance_map_recovers_a_cut(cut_pair: tuple) -> None:
    from hiercorr.plugins.geodesics import HeatGeodesics

    part, whole, truth, _ = cut_pair
    land = np.random.default_rng(1).choice(part.n_vertices, 30, replace=False)
    da, db = HeatGeodesics().distances(part, land), HeatGeodesics().distances(whole, truth[land])
    img = landmark_distance_map(da, db)
    err = np.linalg.norm(whole.vertices[img] - whole.vertices[truth], axis=1) / np.sqrt(whole.area)
    assert np.median(err) < 0.01 and np.mean(err > 0.1) < 0.01
    with pytest.raises(FunctionalMapError):
        landmark_distance_map(da, db[:-1])
    with pytest.raises(FunctionalMapError):
        landmark_distance_map(np.full_like(da, np.inf), db)


def test_round_trip_landmarks_spread_where_the_map_comes_home(cut_pair: tuple) -> None:
    from hiercorr.plugins.geodesics import HeatGeodesics

    part, whole, truth, _ = cut_pair
    land = np.random.default_rng(2).choice(part.n_vertices, 8, replace=False)
    da, db = HeatGeodesics().distances(part, land), HeatGeodesics().distances(whole, truth[land])
    src, tgt = round_trip_landmarks(da, db, part.vertices, 25, 0.02 * np.sqrt(part.area))
    assert 0 < src.size <= 25 and src.dtype == np.int64 and tgt.shape == src.shape
    np.testing.assert_array_equal(tgt, landmark_distance_map(da, db)[src])      # each pick's own image
    pts = part.vertices[src]
    gaps = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(src.size) * 1e9
    assert gaps.min() > GROW_SPACING                                             # spread apart
    assert not np.isin(src, land).any()
    err = np.linalg.norm(whole.vertices[tgt] - whole.vertices[truth[src]], axis=1) / np.sqrt(whole.area)
    assert np.median(err) < 0.02                                                 # trusted images are right
    none = round_trip_landmarks(da, db, part.vertices, 25, 1e-12)                # nothing comes home exactly
    assert none[0].size <= src.size
    assert round_trip_landmarks(da, db, part.vertices, 0, 1.0)[0].size == 0


def test_grown_landmarks_do_not_hurt_the_cut(prepared: tuple, cut_pair: tuple) -> None:
    part, whole, truth, sym = cut_pair
    a, b = prepared
    # the filter's pairs, blind to orientation: on this symmetric figure a mirror image, which
    # the error below forgives (the orientation-aware filter's direct answer has one gross pair)
    kp = Pipeline({**CFG, "partial": {"enabled": True, "orientation": False}}).match(a, b).keypoint_pairs
    pairs = KeypointMatches(pairs=Correspondences(kp[:, 0], kp[:, 1], np.zeros(len(kp), np.int64), np.zeros(len(kp))))
    errs = []
    for rounds in (0, 1):
        out = b.to_original[LandmarkDistanceRefiner(grow_rounds=rounds).refine(a, b, pairs)[a.from_original]]
        errs.append(min(np.mean(np.linalg.norm(whole.vertices[out] - whole.vertices[m], axis=1))
                        for m in (truth, sym[truth])) / np.sqrt(whole.area))
    assert errs[1] <= errs[0] + 0.005 and errs[1] < 0.05
    for bad in ({"grow_rounds": -1}, {"grow_landmarks": 0}, {"grow_tolerance": 0.0}, {"grow_rounds": 1.5}):
        with pytest.raises(ConfigError):
            LandmarkDistanceRefiner(**bad)


def test_refiner_pins_seeds_and_validates(prepared: tuple) -> None:
    a, b = prepared
    k = min(len(a.keypoints), len(b.keypoints), 12)
    found = KeypointMatches(pairs=Correspondences(np.arange(k), np.arange(k), np.zeros(k, np.int64), np.zeros(k)))
    ref = PartialFunctionalMapRefiner(k_final=30, sample=500)
    out = ref.refine(a, b, found)
    assert out.shape == (a.mesh.n_vertices,) and out.dtype == np.int64
    np.testing.assert_array_equal(out[a.keypoints.indices[:k]], b.keypoints.indices[:k])
    assert ref.ratio(a, b) == pytest.approx(area_ratio(a, b, "units"))
    assert PartialFunctionalMapRefiner(area_ratio=0.5).ratio(a, b) == 0.5
    for bad in ({"area_ratio": 1.5}, {"k_init": 30, "k_final": 20}, {"slant": "yes"}):
        with pytest.raises(ConfigError):
            PartialFunctionalMapRefiner(**bad)
    geo = LandmarkDistanceRefiner(geodesics="dijkstra")
    out = geo.refine(a, b, found)
    assert out.shape == (a.mesh.n_vertices,) and out.dtype.kind == "i"
    np.testing.assert_array_equal(out[a.keypoints.indices[:k]], b.keypoints.indices[:k])
    spec = LandmarkDistanceRefiner(geodesics="spectral").refine(a, b, found)  # any registered solver
    np.testing.assert_array_equal(spec[a.keypoints.indices[:k]], b.keypoints.indices[:k])
    assert spec.shape == out.shape and not np.array_equal(spec, out)
    for bad in ({"geodesics": "euclid"}, {"geodesics": 3}, {"area_ratio": -1.0}):
        with pytest.raises(ConfigError):
            LandmarkDistanceRefiner(**bad)
    with pytest.raises(RefinementError):
        geo.refine(a, b, KeypointMatches(pairs=Correspondences(np.zeros(0, np.int64), np.zeros(0, np.int64),
                                                               np.zeros(0, np.int64), np.zeros(0))))


def test_partial_mode_uses_the_partial_refiner_only_in_place_of_fmap() -> None:
    on = Pipeline({"partial": {"enabled": True}})
    assert "refine:partial_geodesic" in on.plugin_versions and on._partial_refiner is not None
    assert Pipeline({"partial": {"enabled": True, "refiner": ""}})._partial_refiner is None
    assert Pipeline({"partial": {"enabled": True}, "refine": {"use": "none"}})._partial_refiner is None
    off = Pipeline({"partial": {"enabled": False}})
    assert off._partial_refiner is None and "refine:partial_geodesic" not in off.plugin_versions
    assert Pipeline()._partial_refiner is not None     # "auto": ready for the pairs that need it
    for bad in ({"area_ratio": "guess"}, {"rescale_descriptors": 1}, {"refiner": 3}, {"refiner": "nonesuch"}):
        with pytest.raises(ConfigError):
            Pipeline({"partial": {"enabled": True, **bad}})


def test_partial_pipeline_on_a_cut_shape(cut_pair: tuple) -> None:
    part, whole, truth, sym = cut_pair
    res = Pipeline({**CFG, "partial": {"enabled": True}}).match(part, whole)
    assert res.dense is not None and len(res) >= 4
    # the sparse pairs are the filter's pairs: pinned in the dense map
    np.testing.assert_array_equal(res.dense[res.correspondences.source], res.correspondences.target)
    tgt = whole.vertices[res.correspondences.target]
    err = min(np.median(np.linalg.norm(tgt - whole.vertices[m[res.correspondences.source]], axis=1))
              for m in (truth, sym[truth]))            # the figure is mirror-symmetric
    assert err / np.sqrt(whole.area) < 0.05


def test_partial_refiner_runs_only_when_the_source_is_a_part(cut_pair: tuple) -> None:
    part, whole, _, _ = cut_pair
    pipe = Pipeline({**CFG, "partial": {"enabled": True}})
    calls: list[int] = []
    inner = pipe._partial_refiner

    class Spy:
        name = "partial_geodesic"

        def refine(self, a, b, matches):  # type: ignore[no-untyped-def]
            calls.append(1)
            return inner.refine(a, b, matches)

    pipe._partial_refiner = Spy()
    pipe.match(whole, whole)                 # closed source: a whole shape, the default fmap
    assert calls == []
    pipe.match(part, whole)
    assert calls == [1]


def test_local_band_keeps_the_most_local_scales() -> None:
    values = np.arange(12.0).reshape(2, 6)
    wks = local_band(Descriptors(values, "wks", np.array([-3.0, -1.0, 0.0, 2.0, 5.0, 7.0])), 0.5)
    np.testing.assert_array_equal(wks.scales, [2.0, 5.0, 7.0])            # the highest energies
    np.testing.assert_array_equal(wks.values, values[:, 3:])
    hks = local_band(Descriptors(values, "hks", np.array([0.5, 0.1, 0.2, 0.9, 0.3, 0.4])), 0.34)  # ceil: 3
    np.testing.assert_array_equal(hks.scales, [0.1, 0.2, 0.3])            # the shortest times, in column order
    np.testing.assert_array_equal(hks.values, values[:, [1, 2, 4]])
    whole = local_band(Descriptors(values, "wks", np.arange(6.0)), 1.0)
    np.testing.assert_array_equal(whole.values, values)
    assert local_band(Descriptors(values, "si_hks", np.arange(6.0)), 0.5) is None  # no locality known
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(PartialMatchingError):
            local_band(Descriptors(values, "wks", np.arange(6.0)), bad)


def test_smoothed_area_is_not_inflated_by_noise(cut_pair: tuple) -> None:
    """Noise along the normals adds area; a few Taubin steps take it away again, while a
    noise-free mesh keeps its area (within the filter's small shrinkage)."""
    from hiercorr.bench.perturb import perturb
    from hiercorr.preprocess import smoothed_area

    part = cut_pair[0]
    noisy = perturb(part, "noise", 3, seed=2).mesh   # 0.3 mean edge lengths along the normals
    assert noisy.area > 1.04 * part.area
    assert smoothed_area(noisy) == pytest.approx(part.area, rel=0.02)
    assert smoothed_area(part) == pytest.approx(part.area, rel=0.02)
    assert smoothed_area(noisy, 0) == noisy.area
    before = noisy.vertices.copy()
    smoothed_area(noisy, 3)
    np.testing.assert_array_equal(noisy.vertices, before)    # the input is not modified
    with pytest.raises(ConfigError):
        smoothed_area(part, -1)


def test_a_noisy_part_keeps_the_area_ratio_of_the_clean_part(prepared: tuple, cut_pair: tuple) -> None:
    """The partial mode compares noise-robust areas ([preprocess] area_smoothing): a scan's
    noise does not make a part look larger than it is; ``area_smoothing = 0`` compares the raw
    areas, as before the fourteenth session."""
    from hiercorr.bench.perturb import perturb

    a, b = prepared
    noisy = perturb(cut_pair[0], "noise", 2, seed=2).mesh   # SHREC'10 strength 2: +16% of area here
    clean_ratio = area_ratio(a, b, "units")
    robust = area_ratio(Pipeline(CFG).prepare(noisy), b, "units")
    assert robust == pytest.approx(clean_ratio, rel=0.02)
    raw = Pipeline({**CFG, "preprocess": {"area_smoothing": 0}})
    raw_ratio = area_ratio(raw.prepare(noisy), raw.prepare(cut_pair[1]), "units")
    assert raw_ratio > 1.04 * clean_ratio
    assert raw.prepare(noisy).comparable_scale == raw.prepare(noisy).scale
