"""The spike measure of :mod:`hiercorr.spikes` on real meshes: how far clean meshes stay below the
threshold, and how many spikes of a generated shot noise it finds (docs/calibration.md, "Tenth
session").

For each mesh: its vertex count, the largest ratio of an interior vertex, and how many vertices
:func:`hiercorr.spikes.remove_spikes` moves at each threshold. For a shot-noise mesh of a
generated set (``NAME-shot_noise-K.off`` beside its null shape ``NAME.off``, vertex ids kept) also
how many vertices were spiked and how many of them are still more than 0.01 sqrt(area) off the
null shape after the removal.

Run: ``.venv/bin/python benchmarks/spike_ratios.py "../shared/data/meshes/*/*.off"
"shrec4/*/meshes/*.off" [--thresholds 2.5 3 4]``
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

import numpy as np

from hiercorr.meshfiles import read_mesh
from hiercorr.spikes import interior_vertices, remove_spikes, spike_ratios


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("patterns", nargs="+", help="glob patterns of mesh files")
    ap.add_argument("--thresholds", type=float, nargs="+", default=[2.5, 3.0, 4.0])
    args = ap.parse_args()
    print("| mesh | vertices | largest interior ratio | " + " | ".join(f"moved at {t:g}" for t in args.thresholds)
          + " | spiked | spikes left at " + f"{args.thresholds[0]:g} |")
    print("|---" * (5 + len(args.thresholds)) + "|")
    for pattern in args.patterns:
        for path in sorted(glob.glob(pattern)):
            mesh = read_mesh(path)
            interior = interior_vertices(mesh)
            ratio = spike_ratios(mesh)
            outs = [remove_spikes(mesh, t) for t in args.thresholds]
            spiked = left = "-"
            name = Path(path).name
            if "-shot_noise-" in name:
                null = Path(path).with_name(name.split("-shot_noise-")[0] + ".off")
                clean = read_mesh(null)
                off = np.linalg.norm(mesh.vertices - clean.vertices, axis=1) > 0
                rest = np.linalg.norm(outs[0].mesh.vertices - clean.vertices, axis=1) > 0.01 * np.sqrt(clean.area)
                spiked, left = str(int(off.sum())), str(int(rest.sum()))
            print(f"| {name} | {mesh.n_vertices} | {ratio[interior].max():.2f} | "
                  + " | ".join(str(o.report["spike_vertices"]) for o in outs) + f" | {spiked} | {left} |", flush=True)


if __name__ == "__main__":
    main()
