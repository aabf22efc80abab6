"""Benchmark summaries: the results table, the paper's Tables 1 and 2, cumulative curves."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hiercorr.fileio import atomic_write_bytes, atomic_write_text

__all__ = ["write_reports", "strength_columns", "table_by_method", "table_by_transformation", "table_by_manifest",
           "mirrored"]

COLUMNS = ["method", "manifest", "source", "target", "transformation", "strength", "status", "M",
           "n_evaluated", "coverage", "error", "error_normalised", "symmetric", "seed_error_normalised",
           "dense_error", "dense_error_normalised", "dense_n_evaluated", "dense_symmetric",
           "dense_direct_normalised", "prepare_source_s",
           "prepare_target_s", "matching_s", "solver_s", "refine_s", "refine_basis_s", "partial", "swapped", "message"]

THRESHOLDS = np.linspace(0.0, 0.25, 51)
"""Normalised geodesic error thresholds of the cumulative curves (fractions of sqrt(area))."""


def _flat(row: dict[str, Any]) -> dict[str, Any]:
    out = {c: row.get(c) for c in COLUMNS}
    for side in ("prepare_source", "prepare_target"):
        t = row.get(side)
        out[f"{side}_s"] = sum(t.values()) if isinstance(t, dict) else None
    out["matching_s"] = row.get("matching")
    out["solver_s"] = row.get("solver")
    out["refine_s"] = row.get("refine")
    out["refine_basis_s"] = row.get("refine_basis")  # the refiners' basis when this pair computed it
    return out


def strength_columns(rows: Sequence[dict[str, Any]]) -> list[tuple[str, float]]:
    """Column label and upper strength bound: "1", "<=2", ... as in the paper, then "all"."""
    levels = sorted({int(r["strength"]) for r in rows if r.get("strength") is not None})
    cols = [("1" if s == levels[0] else f"<={s}", float(s)) for s in levels]
    return cols + [("all", math.inf)]


def _known(values: Iterable[float | None]) -> list[float]:
    """The values that were measured (neither None nor NaN)."""
    return [v for v in values if v is not None and v == v]


def _mean(values: Iterable[float | None]) -> float:
    vals = _known(values)
    return float(np.mean(vals)) if vals else float("nan")


def _median(values: Iterable[float | None]) -> float:
    vals = _known(values)
    return float(np.median(vals)) if vals else float("nan")


def _total(values: Iterable[float | None]) -> float:
    """Sum of the known values (0 when none): the refiners' basis is paid once per shape, by
    whichever pair needs it first, so its cost is a total, not a per-pair mean."""
    return float(sum(_known(values)))


def _cell(rows, bound, key):
    sel = [r for r in rows if r.get("status") == "ok" and
           (bound == math.inf or (r.get("strength") is not None and r["strength"] <= bound))]
    return _mean(r.get(key) for r in sel)


def table_by_method(rows: Sequence[dict[str, Any]], key: str = "error_normalised") -> tuple[list[str], list[list[Any]]]:
    """Table 1: mean error per method by cumulative strength, with M and the matching time (mean
    and median over the pairs: a pair that loads a compiled kernel's cache first, or a rare large
    IQP, moves the mean)."""
    cols = strength_columns(rows)
    dense_key = "dense_error_normalised" if key == "error_normalised" else "dense_error"
    header = ["method", *[c for c, _ in cols], "dense (all)", "M", "matching s", "median matching s", "refine s",
              "failed"]
    body = []
    for method in sorted({r["method"] for r in rows}):
        mine = [r for r in rows if r["method"] == method]
        ok = [r for r in mine if r.get("status") == "ok"]
        body.append([method, *[_cell(mine, b, key) for _, b in cols], _cell(mine, math.inf, dense_key),
                     _mean(r.get("M") for r in ok), _mean(r.get("matching") for r in ok),
                     _median(r.get("matching") for r in ok), _mean(r.get("refine") for r in ok),
                     len(mine) - len(ok)])
    return header, body


def mirrored(row: dict[str, Any]) -> bool:
    """Whether a pair's answer scored best against the symmetric image of the truth (Eq. 14 takes
    the lower of the two errors): a map that sends the left side to the right. The dense map's
    when there is one, else the sparse pairs'."""
    key = "dense_symmetric" if row.get("dense_error_normalised") is not None else "symmetric"
    return bool(row.get(key))


def table_by_manifest(rows: Sequence[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """Mean normalised errors per data set and method: sparse pairs, the matcher's seed pairs
    before refinement, the dense map; the refinement time; how many pairs ran in partial mode
    (``[partial] enabled = "auto"`` decides per pair); how many answers are mirror images
    (:func:`mirrored`: counted in the errors as right, as the SHREC'10 protocol does), and the
    dense error without that flip ("dense, no flip": a mirror answer counted as the error it is)."""
    header = ["manifest", "method", "sparse", "sparse before refine", "dense", "dense, no flip", "refine s",
              "refine_basis s", "partial mode", "mirrored", "ok", "failed"]
    body = []
    for man in sorted({r["manifest"] for r in rows}):
        for method in sorted({r["method"] for r in rows if r["manifest"] == man}):
            mine = [r for r in rows if r["manifest"] == man and r["method"] == method]
            ok = [r for r in mine if r.get("status") == "ok"]
            body.append([man, method, _mean(r.get("error_normalised") for r in ok),
                         _mean(r.get("seed_error_normalised") for r in ok),
                         _mean(r.get("dense_error_normalised") for r in ok),
                         _mean(r.get("dense_direct_normalised") for r in ok),
                         _mean(r.get("refine") for r in ok), _total(r.get("refine_basis") for r in ok),
                         sum(bool(r.get("partial")) for r in ok), sum(mirrored(r) for r in ok), len(ok),
                         len(mine) - len(ok)])
    return header, body


def table_by_transformation(rows: Sequence[dict[str, Any]], method: str,
                            key: str = "error_normalised") -> tuple[list[str], list[list[Any]]]:
    """Table 2: mean error of one method per transformation by cumulative strength."""
    mine = [r for r in rows if r["method"] == method]
    cols = strength_columns(mine)
    header = ["transformation", *[c for c, _ in cols], "M"]
    body = []
    for tr in sorted({r["transformation"] for r in mine}):
        sel = [r for r in mine if r["transformation"] == tr]
        body.append([tr, *[_cell(sel, b, key) for _, b in cols],
                     _mean(r.get("M") for r in sel if r.get("status") == "ok")])
    body.append(["average", *[_cell(mine, b, key) for _, b in cols],
                 _mean(r.get("M") for r in mine if r.get("status") == "ok")])
    return header, body


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "-" if v != v else f"{v:.4g}"
    return str(v)


def markdown(header: list[str], body: list[list[Any]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def _csv(header: list[str], body: list[list[Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(body)
    return buf.getvalue()


def curves(rows: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Method -> share of evaluated correspondences within each of :data:`THRESHOLDS`."""
    out = {}
    for method in sorted({r["method"] for r in rows}):
        errs = [e for r in rows if r["method"] == method and r.get("status") == "ok"
                for e in (r.get("errors_normalised") or []) if e is not None]
        arr = np.asarray(errs, dtype=float)
        out[method] = (arr[None, :] <= THRESHOLDS[:, None]).mean(axis=1) if arr.size else np.zeros_like(THRESHOLDS)
    return out


def _curve_png(rows: Sequence[dict[str, Any]]) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    for method, share in curves(rows).items():
        ax.plot(THRESHOLDS, share, label=method)
    ax.set_xlabel("geodesic error / sqrt(area)")
    ax.set_ylabel("share of correspondences")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def write_reports(rows: Sequence[dict[str, Any]], out: Path) -> list[Path]:
    """Write results.csv, table1.{md,csv}, table2-<method>.{md,csv}, curves.png into ``out``."""
    rows = sorted(rows, key=lambda r: (r["method"], r["manifest"], str(r["transformation"]),
                                       r.get("strength") or 0, r["source"]))
    written = [atomic_write_text(out / "results.csv", _csv(COLUMNS, [[_flat(r)[c] for c in COLUMNS] for r in rows]), force=True)]
    doc = ["# Benchmark summary\n", "Mean geodesic error divided by sqrt(area of the null shape), "
           "by cumulative strength (Table 1 of the paper), with the mean number of correspondences M "
           "and the matching time a pair (mean and median).\n"]
    for key, label in (("error_normalised", "normalised"), ("error", "mesh units")):
        h, b = table_by_method(rows, key)
        doc += [f"\n## Table 1 ({label})\n\n", markdown(h, b)]
        written.append(atomic_write_text(out / f"table1-{label.replace(' ', '-')}.csv", _csv(h, b), force=True))
    h, b = table_by_manifest(rows)
    doc += ["\n## Per data set (normalised; dense maps scored on a seeded sample of source vertices)\n\n",
            markdown(h, b)]
    written.append(atomic_write_text(out / "table-datasets.csv", _csv(h, b), force=True))
    for method in sorted({r["method"] for r in rows}):
        h, b = table_by_transformation(rows, method)
        doc += [f"\n## Table 2: {method} (normalised)\n\n", markdown(h, b)]
        written.append(atomic_write_text(out / f"table2-{method}.csv", _csv(h, b), force=True))
    written.append(atomic_write_text(out / "summary.md", "".join(doc), force=True))
    written.append(atomic_write_bytes(out / "curves.png", _curve_png(rows), force=True))
    return written
