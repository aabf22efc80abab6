"""Eleventh session: when ``[partial] enabled = "auto"`` turns the partial mode on, and what it buys.

For every pair of the manifests: the evidence :func:`hiercorr.partial_detect.partial_evidence`
reads (area ratio, the source's longest boundary loop, the two genera), and, from ``hiercorr
bench`` runs of the same pairs with the mode off and on, the error of the answer the rule keeps
(the partial mode's where it fires, the plain pipeline's elsewhere: what the default returns,
pair for pair). Then the mean sparse and dense error of "off", "auto" and "on" by group
(``--calibration`` classes against the rest, and by transformation), and a sweep of the area
threshold (the calibration of ``AUTO_AREA_RATIO``, docs/calibration.md, "Eleventh session").

Run: ``.venv/bin/python benchmarks/partial_auto.py MANIFEST.json [...] --cache DIR [...] --results
OFF.jsonl ON.jsonl [...] --off hierarchical --on robust [--calibration wolf dog centaur]``
(the caches of the bench runs, one or one per manifest; every results file is read, rows keyed
by source and method).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from typing import Any

from hiercorr import Pipeline
from hiercorr.bench.manifest import load_manifest
from hiercorr.partial_detect import (
    AUTO_AREA_RATIO,
    AUTO_CUT_RATIO,
    AUTO_RIM_SHARE,
    PartialEvidence,
    part_reason,
    partial_evidence,
)

Row = dict[str, Any]


def _evidence(manifests: Sequence[str], caches: Sequence[str]) -> list[tuple[str, str, PartialEvidence]]:
    """(source name, transformation, evidence) of every pair (the prepared shapes from the
    manifest's cache: one cache for all, or one per manifest)."""
    if len(caches) not in (1, len(manifests)):
        raise SystemExit(f"give one cache or one per manifest, got {len(caches)} for {len(manifests)}")
    out = []
    for k, man in enumerate(manifests):
        pipe = Pipeline({"refine": {"use": "none"}}, cache_dir=caches[k if len(caches) > 1 else 0])
        for p in load_manifest(man).pairs:
            a = pipe.prepare(str(p.source.mesh), for_matching=False)
            b = pipe.prepare(str(p.target.mesh), for_matching=False)
            out.append((p.source.mesh.stem, str(p.transformation), partial_evidence(a, b)))
    return out


def _results(paths: Sequence[str]) -> dict[tuple[str, str], Row]:
    rows: dict[tuple[str, str], Row] = {}
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            for line in fh:
                r = json.loads(line)
                if r.get("status") == "ok":
                    rows[(r["source_name"], r["method"])] = r
    return rows


def _fires(ev: PartialEvidence, area: float, cut: float = AUTO_CUT_RATIO, share: float = AUTO_RIM_SHARE) -> bool:
    """The rule of :func:`partial_evidence` at other area thresholds (the rim's as set)."""
    return ev.genus[0] != ev.genus[1] or bool(part_reason(ev.area_ratio, ev.longest_boundary, ev.rim_share,
                                                          max_area_ratio=area, cut_ratio=cut, min_rim_share=share))


def _mean(rows: list[Row], key: str) -> float:
    return sum(float(r[key]) for r in rows) / len(rows) if rows else float("nan")


def _line(label: str, picks: dict[str, list[Row]]) -> str:
    cells = [f"{_mean(v, 'error_normalised'):.4f} / {_mean(v, 'dense_error_normalised'):.4f} / "
             f"{sum(r['dense_error_normalised'] > 0.1 for r in v)}" for v in picks.values()]
    n = len(next(iter(picks.values())))
    return f"| {label} ({n}) | " + " | ".join(cells) + " |"


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("manifests", nargs="+")
    ap.add_argument("--cache", nargs="+", required=True, help="one cache, or one per manifest")
    ap.add_argument("--results", nargs="+", required=True)
    ap.add_argument("--off", default="hierarchical", help="bench method with the partial mode off")
    ap.add_argument("--on", default="robust", help="bench method with the partial mode on")
    ap.add_argument("--calibration", nargs="*", default=["wolf", "dog", "centaur"])
    args = ap.parse_args(argv)
    evidence = _evidence(args.manifests, args.cache)
    res = _results(args.results)
    have = [(s, tr, ev) for s, tr, ev in evidence if (s, args.off) in res and (s, args.on) in res]
    print("| source | transformation | area ratio | longest rim | genus | auto |")
    print("|---|---|---|---|---|---|")
    for s, tr, ev in have:
        print(f"| {s} | {tr} | {ev.area_ratio:.3f} | {ev.longest_boundary:.3f} | {ev.genus[0]} / {ev.genus[1]} | "
              f"{'on' if ev.partial else 'off'} |")

    def pick(select: Callable[[str, str], bool]) -> dict[str, list[Row]]:
        chosen = [(s, ev) for s, tr, ev in have if select(s, tr)]
        return {"off": [res[(s, args.off)] for s, _ in chosen],
                "auto": [res[(s, args.on if ev.partial else args.off)] for s, ev in chosen],
                "on": [res[(s, args.on)] for s, _ in chosen]}

    cal = set(args.calibration)
    groups: dict[str, Callable[[str, str], bool]] = {
        "all": lambda s, tr: True,
        "calibration classes": lambda s, tr: s.split("-")[0] in cal,
        "the other classes": lambda s, tr: s.split("-")[0] not in cal,
    }
    for tr in sorted({tr for _, tr, _ in have}):
        groups[tr] = lambda s, t, tr=tr: t == tr
    print("\nsparse / dense / pairs with dense > 0.1")
    print("| pairs | off | auto | on |")
    print("|---|---|---|---|")
    for label, select in groups.items():
        picks = pick(select)
        if picks["off"]:
            print(_line(label, picks))
    print("\nauto's dense error against the thresholds (auto_boundary and the genus rule as set)")
    print("| auto_area_ratio | auto_cut_ratio | auto_rim_share | calibration classes | the other classes | pairs on |")
    print("|---|---|---|---|---|---|")
    sweep = [(area, 0.0, 1.0) for area in (0.75, 0.85, 0.875, 0.90, 0.95, 1.0)]  # one area test alone
    sweep += [(AUTO_AREA_RATIO, cut, share) for cut in (0.90, 0.92, 0.95) for share in (0.1, 0.2, 0.3)]
    for area, cut, share in sweep:
        keep = {k: v for k, v in groups.items() if k in ("calibration classes", "the other classes")}
        means = []
        for select in keep.values():
            chosen = [(s, ev) for s, tr, ev in have if select(s, tr)]
            rows = [res[(s, args.on if _fires(ev, area, cut, share) else args.off)] for s, ev in chosen]
            means.append(_mean(rows, "dense_error_normalised"))
        n_on = sum(_fires(ev, area, cut, share) for _, _, ev in have)
        print(f"| {area:g} | {cut:g} | {share:g} | {means[0]:.4f} | {means[1]:.4f} | {n_on} |")


if __name__ == "__main__":
    main()
