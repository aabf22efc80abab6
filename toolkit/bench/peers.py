"""Comparator methods from other packages, run on the same meshes in the same benchmark run.

``pyfm``: pyFM (PyPI ``pyfmaps``, Magnet et al.), its documented recipe: WKS descriptors, a
functional map fitted with descriptor, Laplacian, descriptor-commutativity and orientation
terms, then ZoomOut. Optional: ``pip install hiercorr[peers]``; without it the bench skips the
method with a message. BLAS is held at one thread (threadpoolctl) as for hiercorr's own work.
"""

from __future__ import annotations

import logging
import time
import traceback
from typing import Any

import numpy as np
from numpy.typing import NDArray
from threadpoolctl import threadpool_limits

from hiercorr.errors import HiercorrError, PeerUnavailableError

__all__ = ["PEER_METHODS", "PeerUnavailableError", "pyfm_available", "pyfm_dense_map", "peer_task"]

log = logging.getLogger(__name__)

PEER_METHODS: tuple[str, ...] = ("pyfm",)
"""Bench method names run by this module rather than by a pipeline configuration."""

PYFM_RECIPE: dict[str, Any] = {
    "load": {"area_normalize": True, "center": True},
    "preprocess": {"descr_type": "WKS", "subsample_step": 2},
    "fit": {"K": 30, "w_descr": 1.0, "w_lap": 0.1, "w_dcomm": 1.0, "w_orient": 1.0},
    "zoomout": {"nit": 16, "step": 5},
}
"""pyFM's documented example, as issue 12 states it."""



def pyfm_available() -> bool:
    """True when pyFM (``pyfmaps``) can be imported."""
    try:
        import pyFM.functional  # noqa: F401
    except ImportError:
        return False
    return True


def pyfm_dense_map(source_path: str, target_path: str) -> tuple[NDArray[np.int64], dict[str, float]]:
    """Run pyFM's recipe from ``source`` to ``target``; return the dense map and timings.

    Parameters
    ----------
    source_path, target_path : str
        Mesh files (pyFM reads them itself).

    Returns
    -------
    dense : (n_source,) int64
        Target vertex of every source vertex.
    timings : dict
        Seconds: ``load``, ``preprocess``, ``fit``, ``zoomout``, ``p2p``.

    Raises
    ------
    PeerUnavailableError
        If pyFM is not installed.
    """
    try:
        from pyFM.functional import FunctionalMapping
        from pyFM.mesh import TriMesh
    except ImportError as exc:
        raise PeerUnavailableError(
            f"pyFM is not installed ({exc}); install it with: pip install 'hiercorr[peers]'"
        ) from None
    r = PYFM_RECIPE
    t: dict[str, float] = {}
    with threadpool_limits(1):
        t0 = time.perf_counter()
        # pyFM maps mesh2 -> mesh1: mesh1 is our target, mesh2 our source
        mesh1 = TriMesh.load(target_path, **r["load"])
        mesh2 = TriMesh.load(source_path, **r["load"])
        t["load"] = time.perf_counter() - t0
        model = FunctionalMapping(mesh1, mesh2)
        t0 = time.perf_counter()
        model.preprocess(**r["preprocess"])
        t["preprocess"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        fit = dict(r["fit"])
        k = fit.pop("K")
        model.fit(K=(k, k), **fit)
        t["fit"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        fm = model.zoomout_refine(**r["zoomout"])
        t["zoomout"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        p2p = np.asarray(model.get_p2p(FM=fm), dtype=np.int64)
        t["p2p"] = time.perf_counter() - t0
    return p2p, t


def peer_task(args: tuple[Any, str]) -> dict[str, Any]:
    """One bench row for a peer method (module level so that executors can pickle it)."""
    from hiercorr.bench.batch import score_dense

    task, method = args
    row: dict[str, Any] = {"key": task.key, "method": method, "source": task.source,
                           "target": task.target, **dict(task.meta)}
    try:
        if method != "pyfm":
            raise HiercorrError(f"unknown peer method {method!r}; peers: {list(PEER_METHODS)}")
        dense, t = pyfm_dense_map(task.source, task.target)
        row.update(status="ok", M=0, matching=sum(t.values()), refine=t["zoomout"] + t["p2p"],
                   peer_timings=t)
        if task.truth is not None:
            row.update(score_dense(task, dense))
    except PeerUnavailableError as exc:
        row.update(status="skipped", message=str(exc))
    except HiercorrError as exc:
        row.update(status="failed", message=f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # a peer's failure on one pair is a result, not a crash
        row.update(status="failed", message=f"{method} failed: {type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc())
    return row
