"""Summarise ``hiercorr bench`` results: per manifest and method, the mean Eq. 14 error, the
share of correspondences within 0.05 and beyond 0.25 x sqrt(area), M, the dense-map error, the
median matching and refinement times, and how many pairs had an IQP left unproven. Rows of peer
methods (``pyfm``: dense maps only) are left to ``benchmarks/dense_report.py``.

    python benchmarks/summarize_results.py OUT/results.jsonl [...]
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

import numpy as np


def main(paths: list[str]) -> None:
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for path in paths:
        for line in open(path):
            row = json.loads(line)
            if row.get("status") == "ok" and "method" in row and "errors_normalised" in row:
                groups[(row["manifest"], row["method"])].append(row)
    print("| set | method | pairs | mean | share < 0.05 | share > 0.25 | M | dense mean | "
          "median matching s | median refine s | pairs with an unproven IQP |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for (manifest, method), rows in sorted(groups.items()):
        errs = np.concatenate([np.asarray(r["errors_normalised"], dtype=float) for r in rows])
        errs = errs[np.isfinite(errs)]
        dense = [r["dense_error_normalised"] for r in rows if r.get("dense_error_normalised") is not None]
        unproven = sum(any("not solved to optimality" in w for w in r.get("warnings", [])) for r in rows)
        print(f"| {manifest} | {method} | {len(rows)} | {np.mean([r['error_normalised'] for r in rows]):.4f} | "
              f"{np.mean(errs < 0.05):.2f} | {np.mean(errs > 0.25):.3f} | {np.mean([r['M'] for r in rows]):.1f} | "
              f"{np.mean(dense):.4f} | " if dense else
              f"| {manifest} | {method} | {len(rows)} | {np.mean([r['error_normalised'] for r in rows]):.4f} | "
              f"{np.mean(errs < 0.05):.2f} | {np.mean(errs > 0.25):.3f} | {np.mean([r['M'] for r in rows]):.1f} | - | ",
              end="")
        print(f"{np.median([r['matching'] for r in rows]):.3f} | "
              f"{np.median([r.get('refine') or 0.0 for r in rows]):.2f} | {unproven} |")


if __name__ == "__main__":
    main(sys.argv[1:])
