"""The batch engine behind ``hiercorr match-many`` and ``hiercorr bench``.

Two phases over an executor plugin: every distinct shape is prepared once into a
content-addressed cache (a folder every worker reads); then every pair is matched, and each
finished pair is appended to ``results.jsonl`` at once, so an interrupted run resumes where it
stopped. A fault in one pair is recorded in its row and the batch goes on.
"""

from __future__ import annotations

import json
import logging
import os
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hiercorr.errors import HiercorrError

__all__ = ["PairTask", "RESULTS", "read_done", "run_pairs", "pairs_of_folder", "pairs_from_file"]

log = logging.getLogger(__name__)

RESULTS = "results.jsonl"


@dataclass(frozen=True)
class PairTask:
    """One pair to match by one method.

    Attributes
    ----------
    key : str
        Stable identity of the run (resuming skips keys already recorded).
    method : str
        Name of the method (a configuration).
    source, target : str
        Mesh paths (source = transformed shape, target = null shape).
    meta : dict
        Carried into the result row (manifest, transformation, strength, ...).
    truth : tuple of (manifest path, pair index), optional
        Where to find the ground truth, to score the pair.
    """

    key: str
    method: str
    source: str
    target: str
    meta: Mapping[str, Any] = field(default_factory=dict)
    truth: tuple[str, int] | None = None


def read_done(out_dir: Path) -> dict[str, dict[str, Any]]:
    """Rows already in ``results.jsonl`` by key (a half-written last line is ignored)."""
    path = Path(out_dir) / RESULTS
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(row, dict) and "key" in row:
            done[row["key"]] = row
    return done


def _append(out_dir: Path, row: Mapping[str, Any]) -> None:
    path = out_dir / RESULTS
    torn = False
    if path.exists() and path.stat().st_size:
        with path.open("rb") as fh:  # a run killed mid-line leaves a torn last line: end it first
            fh.seek(-1, os.SEEK_END)
            torn = fh.read(1) != b"\n"
    with path.open("a") as fh:
        fh.write(("\n" if torn else "") + json.dumps(row, default=float) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


# -- tasks run by workers (module level, so that they pickle) -------------------------------
def prepare_task(args: tuple[dict[str, Any], str, str]) -> dict[str, Any]:
    """Prepare one mesh into the cache; returns a row saying how it went."""
    from hiercorr.pipeline import Pipeline

    config, cache, mesh_path = args
    t0 = time.perf_counter()
    try:
        Pipeline(config, cache_dir=cache).prepare(mesh_path, for_matching=False)  # into the cache only
        return {"mesh": mesh_path, "status": "ok", "seconds": time.perf_counter() - t0}
    except HiercorrError as exc:
        return {"mesh": mesh_path, "status": "failed", "message": f"{type(exc).__name__}: {exc}"}
    except Exception as exc:  # recorded, the batch goes on
        return {"mesh": mesh_path, "status": "failed", "message": f"internal error {type(exc).__name__}: {exc}"}


def match_task(args: tuple[PairTask, dict[str, Any], str, bool]) -> dict[str, Any]:
    """Match one pair (shapes come from the cache); score it when its ground truth is known."""
    from hiercorr.pipeline import Pipeline

    task, config, cache, keep = args
    row: dict[str, Any] = {"key": task.key, "method": task.method, "source": task.source,
                           "target": task.target, **dict(task.meta)}
    try:
        pipe = Pipeline(config, cache_dir=cache)
        a, b = pipe.prepare(task.source), pipe.prepare(task.target)
        result = pipe.match(a, b)
        c = result.correspondences
        row.update(status="ok", M=len(result), prepare_source=dict(a.timings), prepare_target=dict(b.timings),
                   matching=result.timings.get("matching"), solver=result.timings.get("solver"),
                   refine=result.timings.get("refine"), refine_basis=result.timings.get("refine_basis"),
                   warnings=list(result.warnings), partial=result.partial, swapped=result.swapped)
        if keep:
            row["correspondences"] = [c.source.tolist(), c.target.tolist()]
        if task.truth is not None:
            row.update(_score(task, a, b, c))
            if result.dense is not None:
                row.update(score_dense(task, result.dense))
                if result.seed is not None:
                    row["seed_error_normalised"] = _score(task, a, b, result.seed)["error_normalised"]
    except HiercorrError as exc:
        row.update(status="failed", message=f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # a bug in one pair must not stop the batch
        row.update(status="failed", message=f"internal error {type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc())
    return row


def _score(task: PairTask, a, b, c) -> dict[str, Any]:
    from hiercorr.bench.manifest import load_manifest, pair_ground_truth
    from hiercorr.evaluation import evaluate

    mpath, index = task.truth  # type: ignore[misc]
    man = load_manifest(mpath)
    truth, sym_truth = pair_ground_truth(man.pairs[index], a.original.n_vertices, b.original.n_vertices)
    rep = evaluate(b.original, c.source, c.target, truth, symmetric_ground_truth=sym_truth)
    m = len(c)
    return {
        "n_evaluated": rep.n_evaluated, "coverage": rep.n_evaluated / m if m else 0.0,
        "error": rep.mean_error, "error_normalised": rep.mean_error_normalized, "symmetric": rep.flipped,
        "errors_normalised": [None if e != e else float(e) for e in rep.errors_normalized],
    }


def score_dense(task: PairTask, dense: Any) -> dict[str, Any]:
    """Eq. 14 of a dense map on the seeded sample of :func:`hiercorr.evaluation.dense_sample`, and
    the same error without the symmetric flip (``dense_direct_normalised``)."""
    from hiercorr.bench.manifest import load_manifest, pair_ground_truth
    from hiercorr.evaluation import evaluate_dense
    from hiercorr.meshfiles import read_mesh

    mpath, index = task.truth  # type: ignore[misc]
    pair = load_manifest(mpath).pairs[index]
    target = read_mesh(task.target)
    truth, sym_truth = pair_ground_truth(pair, int(np.asarray(dense).size), target.n_vertices)
    rep = evaluate_dense(target, dense, truth, symmetric_ground_truth=sym_truth)
    # the error without the symmetric flip, as a user transferring a label meets it
    direct = evaluate_dense(target, dense, truth) if rep.flipped else rep
    return {"dense_error": rep.mean_error, "dense_error_normalised": rep.mean_error_normalized,
            "dense_n_evaluated": rep.n_evaluated, "dense_symmetric": rep.flipped,
            "dense_direct_normalised": direct.mean_error_normalized}


# -- the engine ------------------------------------------------------------------------------
def run_pairs(tasks: Sequence[PairTask], configs: Mapping[str, dict[str, Any]], out_dir: str | os.PathLike[str],
              executor: Any, *, retry_failed: bool = False, keep_correspondences: bool = False,
              echo: Callable[[str], None] = log.info) -> list[dict[str, Any]]:
    """Prepare every shape once, then match every pair not yet recorded in ``out_dir``.

    Parameters
    ----------
    tasks : sequence of PairTask
    configs : mapping of method name to configuration
    out_dir : path
        Holds ``results.jsonl`` (appended, never rewritten) and ``cache/`` (prepared shapes).
    executor : Executor plugin instance
    retry_failed : bool
        Also rerun pairs whose earlier run failed.
    keep_correspondences : bool
        Store each pair's correspondences in its row.

    Returns
    -------
    list of dict
        The rows of every task (finished earlier or now), in task order.
    """
    from hiercorr.bench.progress import Progress
    from hiercorr.pipeline import Pipeline

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cache = str(out / "cache")
    pipes = {m: Pipeline(cfg) for m, cfg in configs.items()}  # validates every config first
    done = read_done(out)
    todo = [t for t in tasks if t.key not in done or (retry_failed and done[t.key].get("status") != "ok")]
    echo(f"{len(tasks)} pair runs: {len(tasks) - len(todo)} recorded already, {len(todo)} to run")
    shapes = sorted({(pipes[t.method].prepare_digest, p) for t in todo for p in (t.source, t.target)})
    by_digest = {pipes[m].prepare_digest: cfg for m, cfg in configs.items()}
    prep_items = [(by_digest[d], cache, p) for d, p in shapes]
    t0 = time.perf_counter()
    with Progress(len(prep_items), "preparing") as bar:
        for _, row in executor.map_unordered(prepare_task, prep_items):
            if row["status"] != "ok":
                log.warning("preparing %s failed: %s", row["mesh"], row["message"])
            bar.advance(Path(row["mesh"]).name)
    t1 = time.perf_counter()
    items = [(t, configs[t.method], cache, keep_correspondences) for t in todo]
    with Progress(len(items), "matching") as bar:
        for i, row in executor.map_unordered(match_task, items):
            _append(out, row)
            done[row["key"]] = row
            bar.advance(f"{todo[i].method}: {Path(todo[i].source).stem} -> {Path(todo[i].target).stem} {row['status']}")
    t2 = time.perf_counter()
    echo(f"prepared {len(prep_items)} shapes in {t1 - t0:.1f} s, matched {len(items)} pairs in {t2 - t1:.1f} s")
    return [done[t.key] for t in tasks if t.key in done]


def pairs_of_folder(folder: str | os.PathLike[str], template: str | None = None) -> list[tuple[str, str]]:
    """All ordered pairs (a, b), a != b, of the mesh files in ``folder``; or every mesh against
    ``template`` when given."""
    from hiercorr.meshfiles import SUPPORTED_EXTENSIONS

    files = sorted(str(p) for p in Path(folder).iterdir()
                   if p.is_file() and any(p.name.lower().endswith(s) for s in SUPPORTED_EXTENSIONS))
    if template is not None:
        return [(f, str(template)) for f in files if Path(f).resolve() != Path(template).resolve()]
    return [(a, b) for a in files for b in files if a != b]


def pairs_from_file(path: str | os.PathLike[str]) -> list[tuple[str, str]]:
    """Pairs listed one a line as ``SOURCE TARGET`` (paths relative to the list file; ``#`` comments)."""
    from hiercorr.errors import ConfigError

    base = Path(path).resolve().parent
    pairs = []
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as exc:
        raise ConfigError(f"cannot read the pair list {path}: {exc.strerror or exc}") from None
    for n, line in enumerate(lines, 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise ConfigError(f"{path}:{n}: expected 'SOURCE TARGET', got {line!r}")
        pairs.append(tuple(str((base / p) if not Path(p).is_absolute() else Path(p)) for p in parts))
    return pairs  # type: ignore[return-value]


def task_key(method: str, source: str, target: str, extra: str = "") -> str:
    """The resume key of a pair run."""
    return f"{method}|{source}|{target}|{extra}"
