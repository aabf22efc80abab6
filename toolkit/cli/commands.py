"""The ``hiercorr`` command line.

Exit codes: 0 success; 2 bad usage or bad input (a one-line message, no traceback); 1 an
internal error (a bug: the message asks for a report; ``--verbose`` shows the traceback).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from hiercorr import __version__
from hiercorr.errors import HiercorrError, UsageError
from hiercorr.resultio import describe_report, read_result

__all__ = ["main", "build_parser"]

log = logging.getLogger("hiercorr")



def _setup_logging(verbosity: int) -> None:
    level = {-1: logging.ERROR, 0: logging.WARNING, 1: logging.INFO}.get(verbosity, logging.DEBUG)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("hiercorr: %(levelname)s: %(message)s"))
    root = logging.getLogger("hiercorr")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def _pipeline(args: argparse.Namespace):
    from hiercorr.pipeline import Pipeline

    config = args.config
    mode = getattr(args, "robust", None)  # issue 15: --partial / --topology-robust, --no-partial
    if mode is not None:
        from hiercorr.bench.runner import merge_config
        from hiercorr.config import load_config
        from hiercorr.partial import ROBUST_PRESET

        config = merge_config(load_config(config), ROBUST_PRESET if mode else {"partial": {"enabled": False}})
    return Pipeline(config, cache_dir=getattr(args, "cache", None))


_QUIET = False  # -q: status lines are not printed (set by main for the command being run)


def _out(text: str) -> None:
    """A line of the output the user asked for (a listing, a tree): printed even with -q."""
    sys.stdout.write(text if text.endswith("\n") else text + "\n")


def _say(text: str) -> None:
    """A status line (what was done, what was written, a summary): left out with -q."""
    if not _QUIET:
        _out(text)


# -- commands --------------------------------------------------------------------------------
def cmd_plugins(args: argparse.Namespace) -> int:
    from hiercorr.registry import make_registry

    reg = make_registry()
    for info in reg.all():
        _out(f"{info.kind:18s} {info.name:18s} {info.distribution} {info.version}  {info.summary}")
        if args.verbose:
            for p in info.parameters():
                _out(f"{'':20s}{p.name} = {p.default!r}  {p.doc}")
    for name, msg in reg.load_failures:
        _out(f"failed to load plugin {name!r}: {msg}")
    return 0


def cmd_prepare(args: argparse.Namespace) -> int:
    from hiercorr.fileio import check_writable

    out = Path(args.output)
    if out.suffix != ".npz":
        raise UsageError(f"the prepared shape is written as .npz, got {out.name!r}")
    check_writable(out, args.force)
    shape = _pipeline(args).prepare(args.mesh, for_matching=False)
    shape.save(out)
    _say(f"prepared {args.mesh}: {shape.mesh.n_vertices} working vertices, "
         f"{len(shape.keypoints)} of {shape.n_detected} keypoints kept, "
         f"{len(shape.tree)} tree nodes, depth {shape.tree.depth} -> {out}")
    return 0


def _evaluate_dense(args, result, target):
    """Eq. 14 of the dense map on the seeded sample of :func:`hiercorr.evaluation.dense_sample`."""
    from hiercorr.evaluation import evaluate_dense
    from hiercorr.mapfiles import read_vertex_map

    truth = read_vertex_map(args.ground_truth)
    sym = read_vertex_map(args.symmetry) if args.symmetry else None
    return evaluate_dense(target.original, result.dense, truth, target_symmetry=sym)


def _evaluate(args, result, target):
    """Eq. 14 of ``result`` against ``--ground-truth`` on the target's original mesh."""
    from hiercorr.evaluation import evaluate
    from hiercorr.mapfiles import read_vertex_map

    truth = read_vertex_map(args.ground_truth)
    sym = read_vertex_map(args.symmetry) if args.symmetry else None
    c = result.correspondences
    return evaluate(target.original, c.source, c.target, truth, target_symmetry=sym)


def cmd_match(args: argparse.Namespace) -> int:
    from hiercorr.fileio import check_writable

    outputs = [Path(p) for p in (args.output, args.plot, args.html, args.dense) if p]
    for p in outputs:
        check_writable(p, args.force)
    if args.output and Path(args.output).suffix.lower() not in (".csv", ".json"):
        raise UsageError(f"the output must end in .csv or .json, got {Path(args.output).name!r}")
    pipe = _pipeline(args)
    t0 = time.perf_counter()
    a = pipe.prepare(args.source)
    t1 = time.perf_counter()
    b = pipe.prepare(args.target)
    prepare = {"prepare_source": t1 - t0, "prepare_target": time.perf_counter() - t1}
    result = pipe.match(a, b)  # it meets the shapes prepared: the preparation timed here is theirs
    result = dataclasses.replace(result, timings={**result.timings, **prepare})
    if args.dense and result.dense is None:
        raise UsageError(f"--dense needs a dense map, but the refiner {result.config['refine']['use']!r} "
                          "gives none; use [refine] use = \"fmap\"")
    report = _evaluate(args, result, b) if args.ground_truth else None
    dense_report = _evaluate_dense(args, result, b) if args.ground_truth and result.dense is not None else None
    t = result.timings
    _say(f"{len(result)} correspondences; matching {t.get('matching', 0):.3f} s "
         f"(prepare {t['prepare_source']:.2f} s + {t['prepare_target']:.2f} s)"
         + (f"; dense map of {result.dense.size} vertices, refine {t.get('refine', 0):.2f} s"
            if result.dense is not None else "")
         + (f" (+ the refiners' basis {t['refine_basis']:.2f} s, once per shape)" if t.get("refine_basis") else ""))
    if result.unmatched.size and result.partial:
        from collections import Counter

        why = ", ".join(f"{n} {r}" for r, n in sorted(Counter(result.unmatched_reasons).items()))
        _say(f"{result.unmatched.size} source keypoints left unmatched ({why})")
    if result.swapped and result.dense_outside is not None:
        _say(f"the target is a part of the source: matched the other way; {int(result.dense_outside.sum())} of "
             f"{result.dense.size} source vertices lie outside the part (JSON output: dense_outside)")
    if report is not None:
        _say(describe_report(report))
    if dense_report is not None:
        _say(f"dense map, on {dense_report.n_pairs} sampled source vertices (seed 0): "
             + describe_report(dense_report).split(": ", 1)[1].split("; M =")[0])
    if args.output:
        result.save(args.output, force=args.force, report=report, dense_report=dense_report)
        _say(f"wrote {args.output}")
    if args.dense:
        from hiercorr.mapfiles import write_vertex_map

        write_vertex_map(result.dense, args.dense, force=args.force,
                         header=f"hiercorr {__version__} dense map: line i = target vertex of source vertex i\n"
                                f"source {args.source}\ntarget {args.target}")
        _say(f"wrote {args.dense}")
    if args.plot or args.html:
        _draw(args, a, b, result, report)
    return 0


def _draw(args, a, b, result, report) -> None:
    c = result.correspondences
    errors = report.errors if report is not None else None
    if result.dense is not None and errors is None:  # the dense map as a colour transfer
        if args.plot:
            from hiercorr.viz.plotting import render_dense

            render_dense(a.original, b.original, result.dense, args.plot, force=args.force)
            _say(f"wrote {args.plot}")
        if args.html:
            from hiercorr.viz.htmlview import dense_html

            dense_html(a.original, b.original, result.dense, args.html, force=args.force)
            _say(f"wrote {args.html}")
        return
    if args.plot:
        from hiercorr.viz.plotting import render_match

        render_match(a.original, b.original, c.source, c.target, args.plot, errors=errors, force=args.force)
        _say(f"wrote {args.plot}")
    if args.html:
        from hiercorr.viz.htmlview import match_html

        match_html(a.original, b.original, c.source, c.target, args.html, errors=errors, force=args.force)
        _say(f"wrote {args.html}")


def cmd_tree(args: argparse.Namespace) -> int:
    shape = _pipeline(args).prepare(args.mesh, for_matching=False)
    _out(f"{args.mesh}: {len(shape.keypoints)} keypoints, {len(shape.tree)} nodes")
    _out(shape.tree.summary())
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from hiercorr.mapfiles import read_vertex_map
    from hiercorr.meshfiles import read_mesh
    from hiercorr.viz.plotting import render_match

    src, tgt = read_result(Path(args.result))
    a, b = read_mesh(args.source), read_mesh(args.target)
    for arr, mesh, what in ((src, a, "source"), (tgt, b, "target")):
        if arr.size and (arr.min() < 0 or arr.max() >= mesh.n_vertices):
            raise UsageError(f"{args.result} names {what} vertices beyond the {mesh.n_vertices} of {what} mesh")
    errors = None
    if args.ground_truth:
        from hiercorr.evaluation import evaluate

        sym = read_vertex_map(args.symmetry) if args.symmetry else None
        errors = evaluate(b, src, tgt, read_vertex_map(args.ground_truth), target_symmetry=sym).errors
    path = render_match(a, b, src, tgt, args.output, errors=errors, force=args.force)
    _say(f"wrote {path}")
    if args.html:
        from hiercorr.viz.htmlview import match_html

        match_html(a, b, src, tgt, args.html, errors=errors, force=args.force)
        _say(f"wrote {args.html}")
    return 0


def cmd_show_tree(args: argparse.Namespace) -> int:
    from hiercorr.viz.plotting import render_tree

    shape = _pipeline(args).prepare(args.mesh, for_matching=False)
    path = render_tree(shape.mesh, shape.tree, shape.keypoints.indices, args.output, force=args.force)
    _say(f"wrote {path}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from hiercorr.cli.demojob import run_demo

    run_demo(Path(args.out), force=args.force, config=args.config, echo=_out)
    return 0


def _executor(args: argparse.Namespace):
    from hiercorr.registry import make_registry

    reg = make_registry()
    if args.executor == "dask" or args.scheduler:
        return reg.create("executor", "dask", {"scheduler": args.scheduler or "", "n_workers": args.workers})
    if args.executor == "local":
        return reg.create("executor", "local", {"workers": args.workers})
    return reg.create("executor", args.executor, {})


def cmd_bench(args: argparse.Namespace) -> int:
    from hiercorr.bench.runner import run_bench

    run_bench(args.manifests, args.out, methods=args.methods, config=args.config,
              executor=_executor(args), retry_failed=args.retry_failed, echo=_out)
    _say((Path(args.out) / "summary.md").read_text())
    return 0


def cmd_match_many(args: argparse.Namespace) -> int:
    from hiercorr.bench.batch import PairTask, pairs_from_file, pairs_of_folder, run_pairs, task_key
    from hiercorr.bench.runner import plan_tasks
    from hiercorr.config import load_config

    if sum(bool(x) for x in (args.pairs, args.folder, args.manifest)) != 1:
        raise UsageError("give exactly one of --pairs LIST, --folder DIR or --manifest FILE")
    method = "default"
    if args.manifest:
        tasks = plan_tasks([args.manifest], [method])
    else:
        pairs = pairs_from_file(args.pairs) if args.pairs else pairs_of_folder(args.folder, args.template)
        tasks = [PairTask(task_key(method, s, t), method, s, t) for s, t in pairs]
    if not tasks:
        raise UsageError("no pairs to match")
    rows = run_pairs(tasks, {method: load_config(args.config)}, args.out, _executor(args),
                     retry_failed=args.retry_failed, keep_correspondences=True, echo=_out)
    failed = [r for r in rows if r.get("status") != "ok"]
    _say(f"{len(rows) - len(failed)} of {len(tasks)} pairs matched; results in {Path(args.out) / 'results.jsonl'}")
    for r in failed:
        _out(f"failed: {r['source']} -> {r['target']}: {r.get('message')}")
    return 0


def cmd_perturb(args: argparse.Namespace) -> int:
    from hiercorr.bench.perturb import perturb
    from hiercorr.fileio import check_writable
    from hiercorr.mapfiles import write_vertex_map
    from hiercorr.meshfiles import read_mesh, write_mesh

    out = Path(args.output)
    gt = Path(args.ground_truth_out) if args.ground_truth_out else out.with_suffix(".gt.txt")
    for p in (out, gt):
        check_writable(p, args.force)
    result = perturb(read_mesh(args.mesh), args.transformation, args.strength, seed=args.seed)
    write_mesh(result.mesh, out, force=args.force)
    exact = "exact" if result.exact else f"approximate ({result.note})"
    write_vertex_map(result.ground_truth, gt, force=args.force,
                     header=f"{args.transformation} strength {args.strength} seed {args.seed} of {args.mesh}: "
                            f"null-shape vertex of each vertex, {exact}")
    _say(f"{args.transformation} {args.strength}: {result.mesh.n_vertices} vertices -> {out}; ground truth ({exact}) -> {gt}")
    return 0


def cmd_make_benchmark(args: argparse.Namespace) -> int:
    from hiercorr.bench.makebench import make_benchmark

    poses = []
    for spec in args.pose or []:
        mesh, _, truth = spec.partition(":")
        poses.append((mesh, truth or "identity"))
    path = make_benchmark(args.null, args.out, symmetry_path=args.symmetry, transformations=args.transformations,
                          strengths=tuple(args.strengths), seed=args.seed, poses=poses or None, name=args.name,
                          force=args.force, part_as_target=args.part_as_target,
                          then=None if args.then is None else (args.then[0], int(args.then[1])))
    _say(f"wrote the benchmark manifest {path}")
    if args.part_as_target:
        _say(f"wrote the reversed manifest {path.with_name(path.stem + '_reversed.json')}")
    return 0


# -- parser ----------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``hiercorr``."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="only errors")
    common.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    p = argparse.ArgumentParser(
        prog="hiercorr",
        description="Hierarchical point correspondences between non-rigid 3D shapes.",
    )
    p.add_argument("--version", action="version", version=f"hiercorr {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    def add(name: str, func: Callable[[argparse.Namespace], int], help_: str) -> argparse.ArgumentParser:
        sp = sub.add_parser(name, parents=[common], help=help_, description=help_)
        sp.set_defaults(func=func)
        return sp

    def config_opt(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--config", metavar="FILE", help="pipeline configuration (TOML)")
        sp.add_argument("--cache", metavar="DIR", help="folder of cached prepared shapes")
        mode = sp.add_mutually_exclusive_group()
        mode.add_argument("--partial", "--topology-robust", dest="robust", action="store_true", default=None,
                          help="the partial mode on every pair: keep only mutually consistent matches, leave "
                               "the rest unmatched (partial shapes, glued contacts; [partial] enabled = true). "
                               "By default (\"auto\") it runs where a pair shows a part or glued contacts")
        mode.add_argument("--no-partial", dest="robust", action="store_false",
                          help="never the partial mode ([partial] enabled = false, the paper's behaviour)")

    def executor_opts(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--executor", default="local", metavar="NAME", help="executor plugin (local, dask)")
        sp.add_argument("--jobs", "--workers", dest="workers", type=int, default=1, metavar="N",
                        help="worker processes (local) or local-cluster workers (dask)")
        sp.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler (implies --executor dask)")
        sp.add_argument("--retry-failed", action="store_true", help="rerun pairs that failed before")

    add("plugins", cmd_plugins,
        "list the registered plugins with their distribution and version (--verbose: parameters too)")

    sp = add("prepare", cmd_prepare, "prepare a shape once (keypoints, descriptors, tree) and save it")
    sp.add_argument("mesh", help="mesh file (.off .ply .obj .stl, optionally .gz)")
    sp.add_argument("-o", "--output", required=True, metavar="FILE.npz")
    sp.add_argument("--force", action="store_true", help="overwrite an existing output")
    config_opt(sp)

    sp = add("match", cmd_match, "match SOURCE (transformed shape) to TARGET (null shape)")
    sp.add_argument("source", help="mesh file or prepared .npz")
    sp.add_argument("target", help="mesh file or prepared .npz")
    sp.add_argument("-o", "--output", metavar="OUT.csv|OUT.json", help="write the correspondences")
    sp.add_argument("--ground-truth", metavar="MAP", help="map file: target vertex of each source vertex")
    sp.add_argument("--symmetry", metavar="MAP", help="left/right symmetry map of the target")
    sp.add_argument("--plot", metavar="PIC.png", help="also draw the correspondences")
    sp.add_argument("--html", metavar="VIEW.html", help="also write an interactive view")
    sp.add_argument("--dense", metavar="MAP.txt",
                    help="write the dense map: line i = target vertex of source vertex i (0-based)")
    sp.add_argument("--force", action="store_true", help="overwrite existing outputs")
    config_opt(sp)

    sp = add("tree", cmd_tree, "print the decomposition tree of a shape level by level")
    sp.add_argument("mesh")
    config_opt(sp)

    sp = add("show", cmd_show, "draw the correspondences of a result file")
    sp.add_argument("source")
    sp.add_argument("target")
    sp.add_argument("result", help="CSV or JSON written by 'hiercorr match'")
    sp.add_argument("-o", "--output", required=True, metavar="PIC.png")
    sp.add_argument("--html", metavar="VIEW.html", help="also write an interactive view")
    sp.add_argument("--ground-truth", metavar="MAP", help="colour each pair by its geodesic error")
    sp.add_argument("--symmetry", metavar="MAP")
    sp.add_argument("--force", action="store_true")

    sp = add("show-tree", cmd_show_tree, "draw the regions of each level of the decomposition tree")
    sp.add_argument("mesh")
    sp.add_argument("-o", "--output", required=True, metavar="PIC.png")
    sp.add_argument("--force", action="store_true")
    config_opt(sp)

    sp = add("bench", cmd_bench, "run (or resume) benchmarks: every pair of the manifests, by each method")
    sp.add_argument("manifests", nargs="+", metavar="MANIFEST.json")
    sp.add_argument("--out", default="bench-output", metavar="DIR", help="results folder (resumed if it exists)")
    sp.add_argument("--methods", nargs="+", default=["hierarchical"], metavar="METHOD",
                    help="presets (hierarchical, flat, game, lap) or TOML files")
    sp.add_argument("--config", metavar="FILE", help="base configuration for every method")
    executor_opts(sp)

    sp = add("match-many", cmd_match_many, "match many pairs, each shape prepared once (resumable)")
    sp.add_argument("--pairs", metavar="LIST", help="text file: 'SOURCE TARGET' a line")
    sp.add_argument("--folder", metavar="DIR", help="all ordered pairs of the meshes in DIR")
    sp.add_argument("--template", metavar="MESH", help="with --folder: every mesh against this one")
    sp.add_argument("--manifest", metavar="FILE", help="the pairs of a benchmark manifest (scored)")
    sp.add_argument("--out", required=True, metavar="DIR", help="results.jsonl and the shape cache")
    sp.add_argument("--config", metavar="FILE")
    executor_opts(sp)

    from hiercorr.bench.perturb import ALL_GENERATED

    sp = add("perturb", cmd_perturb, "apply one SHREC'10-style transformation at strength 1-5")
    sp.add_argument("mesh")
    sp.add_argument("transformation", choices=ALL_GENERATED)
    sp.add_argument("strength", type=int, choices=range(1, 6), metavar="STRENGTH")
    sp.add_argument("-o", "--output", required=True, metavar="OUT.off")
    sp.add_argument("--ground-truth-out", metavar="MAP.txt", help="default: OUT.gt.txt")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--force", action="store_true")

    sp = add("make-benchmark", cmd_make_benchmark,
             "write a SHREC'10-style benchmark (meshes, ground truth, manifest) from a null shape")
    sp.add_argument("null", metavar="NULL.off")
    sp.add_argument("--out", required=True, metavar="DIR")
    sp.add_argument("--symmetry", metavar="MAP", help="left/right symmetry map of the null shape")
    sp.add_argument("--transformations", nargs="+", choices=ALL_GENERATED, metavar="T")
    sp.add_argument("--strengths", nargs="+", type=int, default=[1, 2, 3, 4, 5], metavar="S")
    sp.add_argument("--pose", action="append", metavar="MESH[:MAP]",
                    help="an isometry pair: another pose and its ground truth (default identity)")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--name", help="benchmark name (default: the null mesh's stem)")
    sp.add_argument("--part-as-target", action="store_true",
                    help="also write NAME_reversed.json: every generated pair the other way round (the null "
                         "shape as the source), the ground truth inverted")
    sp.add_argument("--then", nargs=2, metavar=("T", "S"),
                    help="a second transformation at strength S applied after each (a part with noise: "
                         "--then noise 2); the ground truth composed")
    sp.add_argument("--force", action="store_true")

    sp = add("demo", cmd_demo, "match the bundled demo pair and write results and pictures")
    sp.add_argument("--out", default="demo-output", metavar="DIR")
    sp.add_argument("--config", metavar="FILE")
    sp.add_argument("--force", action="store_true", help="overwrite earlier demo outputs")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: 0 for --help/--version, 2 for usage errors
        return int(exc.code or 0)
    global _QUIET
    _QUIET = bool(args.quiet)
    _setup_logging(-1 if args.quiet else args.verbose)
    try:
        return args.func(args)
    except HiercorrError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        sys.stderr.write(f"hiercorr: error: {msg}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("hiercorr: interrupted\n")
        return 130
    except Exception as exc:  # a bug: say so, keep the traceback for --verbose
        if args.verbose:
            raise
        sys.stderr.write(
            f"hiercorr: internal error: {type(exc).__name__}: {exc} "
            "(run again with --verbose for the traceback, and please report it)\n"
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
