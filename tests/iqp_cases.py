"""IQP test problems shared by the presolve tests (test_hahn_grant, test_qap_speed): near-isometric
leaf-sized problems and a real TOSCA leaf (``data/tosca_leaf_horse7.npz``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hiercorr.iqp import IQPProblem
from hiercorr.qap import linear_assignment

LEAF = Path(__file__).parent / "data" / "tosca_leaf_horse7.npz"


def near_isometric(n: int, m: int, seed: int, candidates: int, channels: int = 2) -> IQPProblem:
    rng = np.random.default_rng(seed)
    pts = rng.random((m, 3))
    truth = rng.permutation(m)[:n]
    row_pts = pts[truth] + 0.03 * rng.normal(size=(n, 3))
    da = np.linalg.norm(row_pts[:, None] - row_pts[None], axis=-1)
    db = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    linear = np.linalg.norm(pts[truth][:, None] + 0.2 * rng.normal(size=(n, 1, 3)) - pts[None], axis=-1)
    allowed = np.zeros((n, m), dtype=bool)
    np.put_along_axis(allowed, np.argsort(linear, axis=1)[:, :candidates], True, axis=1)
    allowed[np.arange(n), linear_assignment(linear, np.ones((n, m), bool))] = True
    oa, ob = rng.normal(size=(channels, n, n)), rng.normal(size=(channels, m, m))
    return IQPProblem(linear=linear, dist_a=da, dist_b=db, alpha=1.0 / (n - 1), allowed=allowed,
                      orient_a=oa - oa.transpose(0, 2, 1), orient_b=ob - ob.transpose(0, 2, 1),
                      orient_weight=0.2 if channels else 0.0)


def tosca_leaf() -> IQPProblem:
    d = np.load(LEAF)
    return IQPProblem(linear=d["linear"], dist_a=d["dist_a"], dist_b=d["dist_b"], alpha=float(d["alpha"]),
                      allowed=d["allowed"], orient_a=d["orient_a"], orient_b=d["orient_b"],
                      orient_weight=float(d["orient_weight"]))
