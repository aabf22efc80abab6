"""Issue 11: where noise hurts, stage by stage, on prepared shapes (a bench's cache).

For each noise / shot-noise pair of the manifests (ids kept, exact ground truth), compares the
prepared source with the prepared null shape:

* keypoint repeatability: share of the null shape's keypoints with a source keypoint whose true
  image lies within 0.02 sqrt(area) of it (Euclidean, on the null mesh);
* descriptor distance ratio: WKS (point) and HKS (region) distance of the repeated keypoint
  pairs over the median distance of all source-target keypoint pairs (0 is perfect, 1 is
  chance);
* orientation: share of triples of repeated pairs (|T| > 0.1 on the null) keeping their sign;
* tree: leaves, depth, and the share of keypoints that lie in some leaf region, source / null.

Run: ``.venv/bin/python benchmarks/noise_stages.py --cache /tmp/acc/bench_shrec_noise/cache [--config C.toml] M.json ...``
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np
from scipy.spatial import cKDTree

from hiercorr import Pipeline
from hiercorr.bench.manifest import load_manifest, pair_ground_truth
from hiercorr.matching import descriptor_distances
from hiercorr.orientation import triple_orientation


def _leaf_share(shape) -> float:
    covered = set()
    for leaf in shape.tree.leaves():
        covered.update(leaf.keypoints.tolist())
    return len(covered) / max(len(shape.keypoints), 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("manifests", nargs="+")
    ap.add_argument("--cache", required=True)
    ap.add_argument("--config", help="TOML of the preparation (default: the defaults), e.g. spike_ratio = 0")
    args = ap.parse_args()
    pipe = Pipeline(args.config, cache_dir=args.cache)
    rows = defaultdict(list)
    rng = np.random.default_rng(0)
    for mpath in args.manifests:
        man = load_manifest(mpath)
        for pair in man.pairs:
            if pair.transformation not in ("noise", "shot_noise"):
                continue
            a, b = pipe.prepare(pair.source.mesh), pipe.prepare(pair.target.mesh)
            truth, _ = pair_ground_truth(pair, a.original.n_vertices, b.original.n_vertices)
            x = b.original.vertices
            thr = 0.02 * np.sqrt(b.original.area)
            img = x[truth[a.keypoint_vertices_original]]
            d, j = cKDTree(img).query(x[b.keypoint_vertices_original])
            rep = d <= thr
            ti, si = np.flatnonzero(rep), j[rep]
            ratios = []
            for vals in ((a.point_descriptors.values, b.point_descriptors.values),
                         (a.region_descriptors.values, b.region_descriptors.values)):
                dd = descriptor_distances(vals[0], vals[1])
                ratios.append(float(np.median(dd[si, ti]) / np.median(dd)) if ti.size else np.nan)
            tri = rng.integers(0, max(ti.size, 1), (3, 3000))
            tri = tri[:, (tri[0] != tri[1]) & (tri[1] != tri[2]) & (tri[0] != tri[2])]
            t0 = triple_orientation(b.directions, b.normals, *ti[tri])
            t1 = triple_orientation(a.directions, a.normals, *si[tri])
            sel = np.abs(t0) > 0.1
            rows[(pair.transformation, pair.strength)].append(
                (rep.mean(), ratios[0], ratios[1], float(np.mean(np.sign(t0[sel]) == np.sign(t1[sel]))),
                 len(a.tree.leaves()), len(b.tree.leaves()), a.tree.depth, b.tree.depth,
                 _leaf_share(a), _leaf_share(b)))
    print("| transformation | strength | pairs | keypoint repeatability | WKS ratio | HKS ratio | "
          "orientation kept | leaves src/null | depth src/null | keypoints in leaves src/null |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for (t, s), r in sorted(rows.items()):
        m = np.nanmean(np.array(r, float), axis=0)
        print(f"| {t} | {s} | {len(r)} | {m[0]:.2f} | {m[1]:.3f} | {m[2]:.3f} | {m[3]:.2f} | "
              f"{m[4]:.1f}/{m[5]:.1f} | {m[6]:.1f}/{m[7]:.1f} | {m[8]:.2f}/{m[9]:.2f} |")


if __name__ == "__main__":
    main()
