"""``hiercorr bench``: every pair of one or more benchmark manifests, by several methods.

Runs on the batch engine (:mod:`hiercorr.bench.batch`): shapes prepared once into a shared cache,
rows appended as pairs finish (resumable), any executor plugin. Summary tables and curves come
from :mod:`hiercorr.bench.report`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from hiercorr.config import CORE_DEFAULTS, load_config
from hiercorr.errors import ConfigError

__all__ = ["METHOD_PRESETS", "resolve_methods", "plan_tasks", "run_bench", "run_peers"]

log = logging.getLogger(__name__)

METHOD_PRESETS: dict[str, dict[str, Any]] = {
    "hierarchical": {},
    "flat": {"matching": {"use": "flat"}},
    "game": {"matching": {"use": "flat"}, "solver": {"use": "game"}},
    "lap": {"matching": {"use": "flat"}, "solver": {"use": "lap"}},
    "robust": {"partial": {"enabled": True}},  # issue 15: hiercorr.partial.ROBUST_PRESET
    "sparse": {"refine": {"use": "none"}},
    "tree_lap": {"refine": {"use": "none"}, "solver": {"use": "lap"}},
    "paper": {"refine": {"use": "none"}, "preprocess": {"spike_ratio": 0.0}, "partial": {"enabled": False},
              "matching": {"anchor_weight": 0.0, "leaf_scope": 0, "orientation_weight": 0.0, "consistency": False},
              "clustering": {"min_cluster_size": 10}},
}
"""Methods compared side by side: the paper's method; one flat IQP over all keypoints; the
game-theoretic comparator (Rodola et al. 2012) over all keypoints; linear assignment on the
descriptor costs alone (an ablation); ``robust``: the paper's method followed by the consistency
filter of :mod:`hiercorr.partial` (partial shapes, glued contacts; ``--partial`` in the CLI);
``sparse``: the default without the dense refinement (the matcher's own pairs); ``tree_lap``: the
same trees with every IQP solved by linear assignment (the quadratic terms ignored: the ablation
that shows what the IQP buys); ``paper``: the paper's method as printed (no guidance from the
levels above, no orientation, no consistency step, clusters of at least 10, no refinement, no
spike removal, no partial mode)."""


def merge_config(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` applied on ``base``: a stage naming another plugin drops the base's parameters."""
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in base.items()}
    for k, v in over.items():
        if isinstance(v, str) and k not in CORE_DEFAULTS:
            v = {"use": v}
        cur = out.get(k)
        if isinstance(v, Mapping) and isinstance(cur, Mapping):
            if "use" in v and v["use"] != cur.get("use", v["use"]):
                cur = {}
            out[k] = {**cur, **v}
        else:
            out[k] = dict(v) if isinstance(v, Mapping) else v
    return out


def resolve_methods(methods: Iterable[str], base: Mapping[str, Any] | str | os.PathLike[str] | None
                    ) -> dict[str, dict[str, Any]]:
    """Method name -> config: presets by name, or TOML files (named by their stem), over ``base``.

    Raises
    ------
    ConfigError
        For a name that is neither a preset nor an existing file.
    """
    base_cfg = load_config(base)
    out: dict[str, dict[str, Any]] = {}
    for m in methods:
        if m in METHOD_PRESETS:
            out[m] = merge_config(base_cfg, METHOD_PRESETS[m])
        elif Path(m).is_file():
            out[Path(m).stem] = merge_config(base_cfg, load_config(m))
        else:
            raise ConfigError(f"unknown method {m!r}: expected a preset {sorted(METHOD_PRESETS)} or a TOML file")
    return out


def plan_tasks(manifest_paths: Iterable[str | os.PathLike[str]], methods: Iterable[str]) -> list:
    """Every (method, pair) of the manifests as batch tasks, scored against the ground truth."""
    from hiercorr.bench.batch import PairTask
    from hiercorr.bench.manifest import load_manifest

    tasks = []
    for mpath in manifest_paths:
        man = load_manifest(mpath)
        for i, pair in enumerate(man.pairs):
            meta = {"manifest": man.name, "transformation": str(pair.transformation),
                    "strength": pair.strength, "source_name": pair.source.name,
                    "target_name": pair.target.name}
            for method in methods:
                tasks.append(PairTask(
                    key=f"{method}|{man.name}|{i}|{pair.source.name}|{pair.target.name}", method=method,
                    source=str(pair.source.mesh), target=str(pair.target.mesh),
                    meta=meta, truth=(str(Path(mpath).resolve()), i),
                ))
    return tasks


def run_bench(manifests: list[str], out_dir: str | os.PathLike[str], *,
              methods: Iterable[str] = ("hierarchical",),
              config: Mapping[str, Any] | str | os.PathLike[str] | None = None, jobs: int = 1,
              executor: Any = None, retry_failed: bool = False,
              echo: Callable[[str], None] = log.info) -> Path:
    """Run (or resume) a benchmark; write ``results.csv``, the tables and ``curves.png``.

    Parameters
    ----------
    manifests : list of path
        Manifests in the format of the shared data's README (new data sets need no code).
    out_dir : path
        Output folder; its ``results.jsonl`` is what a rerun resumes from.
    methods : iterable of str
        Presets (:data:`METHOD_PRESETS`) or TOML files.
    config : dict or path, optional
        Base configuration each method applies over.
    jobs : int
        Local worker processes (when ``executor`` is None).
    executor : Executor plugin instance, optional
        E.g. the ``dask`` executor.
    retry_failed : bool
        Also rerun pairs that failed before.

    Returns
    -------
    Path
        The output folder.
    """
    from hiercorr.bench.batch import run_pairs
    from hiercorr.bench.report import write_reports

    if executor is None:
        from hiercorr.registry import make_registry

        executor = make_registry().create("executor", "local", {"workers": max(1, int(jobs))})
    from hiercorr.bench.peers import PEER_METHODS

    methods = list(methods)
    peers = [m for m in methods if m in PEER_METHODS]
    configs = resolve_methods([m for m in methods if m not in PEER_METHODS], config)
    tasks = plan_tasks(manifests, list(configs))
    rows = run_pairs(tasks, configs, out_dir, executor, retry_failed=retry_failed, echo=echo) if tasks else []
    if peers:
        rows += run_peers(manifests, peers, out_dir, executor, retry_failed=retry_failed, echo=echo)
    out = Path(out_dir)
    for r in rows:  # the report names shapes as the manifest does
        r["source"], r["target"] = r.get("source_name", r["source"]), r.get("target_name", r["target"])
    write_reports(rows, out)
    failed = sum(r.get("status") != "ok" for r in rows)
    echo(f"wrote results.csv, summary.md, tables and curves.png into {out}"
         + (f"; {failed} pair run(s) failed (see results.csv)" if failed else ""))
    return out


def run_peers(manifests: list[str], peers: list[str], out_dir: str | os.PathLike[str], executor: Any, *,
              retry_failed: bool = False, echo: Callable[[str], None] = log.info) -> list[dict[str, Any]]:
    """Run comparator methods (:mod:`hiercorr.bench.peers`) on every pair; rows resumable as ours.

    A peer whose package is missing is reported once and its rows say ``skipped``.
    """
    from hiercorr.bench.batch import _append, read_done
    from hiercorr.bench.peers import peer_task, pyfm_available

    if "pyfm" in peers and not pyfm_available():
        echo("pyfm skipped: pyFM is not installed (pip install 'hiercorr[peers]')")
        peers = [p for p in peers if p != "pyfm"]
    if not peers:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tasks = plan_tasks(manifests, peers)
    done = read_done(out)
    todo = [t for t in tasks if t.key not in done or (retry_failed and done[t.key].get("status") != "ok")]
    echo(f"{len(tasks)} peer runs ({', '.join(peers)}): {len(todo)} to run")
    for _, row in executor.map_unordered(peer_task, [(t, t.method) for t in todo]):
        _append(out, row)
        done[row["key"]] = row
        echo(f"{row['method']}: {Path(row['source']).stem} -> {Path(row['target']).stem} {row['status']}")
    return [done[t.key] for t in tasks if t.key in done]
