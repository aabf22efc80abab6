"""The demo job behind ``hiercorr demo``: match the bundled procedural pair, score it against
its exact ground truth, and write the correspondences and pictures."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

__all__ = ["run_demo"]

log = logging.getLogger(__name__)


def run_demo(out: Path, *, force: bool = False,
             config: Mapping[str, Any] | str | os.PathLike[str] | None = None,
             echo: Callable[[str], None] = log.info) -> dict[str, Path]:
    """Match the demo pair and write its results into ``out``.

    Parameters
    ----------
    out : Path
        Output folder (created). Existing files in it are kept unless ``force``.
    force : bool
        Overwrite earlier outputs.
    config : dict or path, optional
        Pipeline configuration.
    echo : callable
        Where the summary lines go (the CLI prints them).

    Returns
    -------
    dict of str to Path
        The files written: meshes, ground truth, ``correspondences.csv``, ``result.json``,
        ``match.png``, ``match.html``, and with a refiner the dense map ``dense-map.txt`` (one
        target vertex per source vertex) and its colour-transfer picture ``dense.png``.

    Raises
    ------
    OutputExistsError
        If an output exists and ``force`` is False (nothing is written then).
    """
    from hiercorr.bench.demo import demo_pair, demo_pair_files
    from hiercorr.evaluation import evaluate
    from hiercorr.fileio import check_writable
    from hiercorr.pipeline import Pipeline
    from hiercorr.resultio import describe_report
    from hiercorr.viz.htmlview import match_html
    from hiercorr.viz.plotting import render_match

    out = Path(out)
    names = ["correspondences.csv", "result.json", "match.png", "match.html", "dense-map.txt", "dense.png"]
    for name in names:
        check_writable(out / name, force)
    pair = demo_pair()
    files = demo_pair_files(out, force=force)
    pipe = Pipeline(config)
    echo(f"demo pair: source {pair.source.n_vertices} vertices (posed), target {pair.target.n_vertices} (null pose)")
    result = pipe.match(pair.source, pair.target)
    c = result.correspondences
    report = evaluate(pair.target, c.source, c.target, pair.ground_truth, target_symmetry=pair.symmetry)
    t = result.timings
    echo(f"{len(result)} correspondences in {t['matching']:.3f} s of matching "
         f"(preparation {t['prepare_source']:.2f} s + {t['prepare_target']:.2f} s)")
    echo(describe_report(report))
    dense_report = None
    if result.dense is not None:
        from hiercorr.evaluation import evaluate_dense

        dense_report = evaluate_dense(pair.target, result.dense, pair.ground_truth, target_symmetry=pair.symmetry)
        echo(f"dense map: a target vertex for each of the {result.dense.size} source vertices "
             f"(refine {t.get('refine', 0.0):.2f} s); error on {dense_report.n_pairs} sampled vertices: "
             f"{dense_report.mean_error_normalized:.4f} x sqrt(area)")
    files["correspondences"] = result.save(out / names[0], force=force)
    files["result"] = result.save(out / names[1], force=force, report=report, dense_report=dense_report)
    files["picture"] = render_match(pair.source, pair.target, c.source, c.target, out / names[2], force=force,
                                    title=f"hiercorr demo: {len(result)} correspondences")
    files["html"] = match_html(pair.source, pair.target, c.source, c.target, out / names[3],
                               errors=report.errors, force=force)
    keys = ["correspondences", "result", "picture", "html"]
    if result.dense is not None:
        from hiercorr.mapfiles import write_vertex_map
        from hiercorr.viz.plotting import render_dense

        files["dense"] = write_vertex_map(result.dense, out / names[4], force=force,
                                          header="hiercorr demo dense map: line i = target vertex of source vertex i")
        files["dense_picture"] = render_dense(pair.source, pair.target, result.dense, out / names[5], force=force,
                                              title="hiercorr demo: dense map, colours carried from target to source")
        keys += ["dense", "dense_picture"]
    for key in keys:
        echo(f"wrote {files[key]}")
    return files
