"""The demo job behind ``hiercorr demo``: match the bundled procedural pair, score it against
its exact ground truth, and write the correspondences and pictures."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any, Callable, Mapping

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
        ``match.png`` and ``match.html``.

    Raises
    ------
    OutputExistsError
        If an output exists and ``force`` is False (nothing is written then).
    """
    from hiercorr.cli.commands import describe_report, write_result
    from hiercorr.bench.demo import demo_pair, demo_pair_files
    from hiercorr.evaluation import evaluate
    from hiercorr.fileio import check_writable
    from hiercorr.viz.htmlview import match_html
    from hiercorr.pipeline import Pipeline
    from hiercorr.viz.plotting import render_match

    out = Path(out)
    names = ["correspondences.csv", "result.json", "match.png", "match.html"]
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
    files["correspondences"] = write_result(result, out / names[0], force=force)
    files["result"] = write_result(result, out / names[1], force=force, report=report)
    files["picture"] = render_match(pair.source, pair.target, c.source, c.target, out / names[2], force=force,
                                    title=f"hiercorr demo: {len(result)} correspondences")
    files["html"] = match_html(pair.source, pair.target, c.source, c.target, out / names[3],
                               errors=report.errors, force=force)
    for key in ("correspondences", "result", "picture", "html"):
        echo(f"wrote {files[key]}")
    return files
