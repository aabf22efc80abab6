"""Result files: a :class:`~hiercorr.results.MatchResult` as CSV (one row a pair) or JSON (pairs,
timings, config, plugin versions, unmatched keypoints, the dense map and the Eq. 14 figures), and
back. Used by :meth:`MatchResult.save`, the command line and the demo."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import __version__
from .errors import MeshIOError, UsageError
from .fileio import atomic_write_text

if TYPE_CHECKING:
    from .evaluation import ErrorReport
    from .results import MatchResult

__all__ = ["correspondence_rows", "save_result", "report_dict", "describe_report", "read_result"]

CSV_COLUMNS = ("source_vertex", "target_vertex", "level", "cost")


def correspondence_rows(result: "MatchResult") -> list[dict[str, Any]]:
    """One dict a correspondence: ``source_vertex``, ``target_vertex``, ``level``, ``cost``."""
    c = result.correspondences
    return [
        {"source_vertex": int(s), "target_vertex": int(t), "level": int(lv), "cost": float(co)}
        for s, t, lv, co in zip(c.source, c.target, c.level, c.cost)
    ]


def save_result(result: "MatchResult", path: str | os.PathLike[str], *, force: bool = False,
                report: "ErrorReport | None" = None, dense_report: "ErrorReport | None" = None) -> Path:
    """Write ``result`` as CSV or JSON, chosen by the file's suffix, atomically.

    Parameters
    ----------
    result : MatchResult
    path : path-like
        Ending in ``.csv`` (the correspondences) or ``.json`` (everything).
    force : bool
        Overwrite an existing file.
    report, dense_report : ErrorReport, optional
        Eq. 14 figures of the sparse pairs and of the dense map, stored in the JSON.

    Returns
    -------
    Path

    Raises
    ------
    UsageError
        If the suffix is neither ``.csv`` nor ``.json``.
    OutputExistsError
        If the file exists and ``force`` is False.
    """
    path = Path(path)
    rows = correspondence_rows(result)
    if path.suffix.lower() == ".csv":
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(CSV_COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
        return atomic_write_text(path, buf.getvalue(), force=force)
    if path.suffix.lower() == ".json":
        doc: dict[str, Any] = {
            "hiercorr_version": __version__, "correspondences": rows,
            "timings": result.timings, "warnings": list(result.warnings), "partial": result.partial,
            "config": result.config, "plugin_versions": result.plugin_versions,
            "unmatched": [{"source_vertex": int(v), "reason": r}
                          for v, r in zip(result.unmatched, result.unmatched_reasons)],
        }
        if report is not None:
            doc["error"] = report_dict(report)
        if result.dense is not None:
            doc["dense"] = result.dense.tolist()
        if result.swapped:  # the target was a part of the source: matched the other way
            doc["swapped"] = True
            if result.dense_outside is not None:
                doc["dense_outside"] = np.flatnonzero(result.dense_outside).tolist()
        if dense_report is not None:
            doc["dense_error"] = {k: v for k, v in report_dict(dense_report).items() if k != "errors"}
        return atomic_write_text(path, json.dumps(doc, indent=1, default=float), force=force)
    raise UsageError(f"the output must end in .csv or .json, got {path.name!r}")


def report_dict(report: "ErrorReport") -> dict[str, Any]:
    """The figures of an :class:`~hiercorr.evaluation.ErrorReport` as plain data."""
    return {
        "mean_error": report.mean_error, "mean_error_normalized": report.mean_error_normalized,
        "M": report.n_pairs, "n_evaluated": report.n_evaluated, "symmetric_flip": report.flipped,
        "errors": [None if e != e else float(e) for e in report.errors],
    }


def describe_report(report: "ErrorReport") -> str:
    """One line: the Eq. 14 error in mesh units and normalised, with M."""
    flip = " (symmetric flip taken)" if report.flipped else ""
    return (f"geodesic error (Eq. 14): {report.mean_error:.4g} mesh units, "
            f"{report.mean_error_normalized:.4f} x sqrt(area); M = {report.n_pairs}, "
            f"{report.n_evaluated} with known ground truth{flip}")


def read_result(path: str | os.PathLike[str]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Read (source vertices, target vertices) from a CSV or JSON written by :func:`save_result`.

    Raises
    ------
    MeshIOError
        If the file cannot be read.
    UsageError
        If it is not a result file.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise MeshIOError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        if path.suffix.lower() == ".json":
            rows = json.loads(text)["correspondences"]
        else:
            rows = list(csv.DictReader(io.StringIO(text)))
        src = np.array([int(r["source_vertex"]) for r in rows], dtype=np.int64)
        tgt = np.array([int(r["target_vertex"]) for r in rows], dtype=np.int64)
    except (KeyError, ValueError, TypeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{path} is not a result written by 'hiercorr match': {exc}") from None
    return src, tgt
