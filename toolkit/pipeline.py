"""The Pipeline: per-shape preparation and matching, wired from a configuration.

>>> from hiercorr import Pipeline
>>> pipe = Pipeline()                       # the paper's defaults
>>> result = pipe.match("cat1.off", "cat0.off")
>>> result.correspondences.source[:5]       # vertex ids on cat1.off

``prepare`` does all per-shape work once (a :class:`PreparedShape` can be saved and reloaded);
``match`` accepts meshes, paths or prepared shapes.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .config import PLUGIN_STAGES, config_digest, load_config, resolve_config, stage_params
from .errors import ConfigError, InvalidInputError, InvalidMeshError, PreparedShapeError, TooFewKeypointsError
from .mesh import Mesh
from .prepared import PreparedShape
from .refine_basis import basis_path
from .registry import Registry, make_registry
from .results import Correspondences, MatchResult

__all__ = ["Pipeline", "MIN_KEYPOINTS"]

log = logging.getLogger(__name__)

MIN_KEYPOINTS = 4
"""Fewest keypoints a shape may keep after the density filter (an IQP needs pairs to be
geometrically consistent with, and the tree needs something to split)."""

MeshLike = Mesh | PreparedShape | str | os.PathLike[str]


@contextmanager
def _timed(timings: dict[str, float], key: str) -> Iterator[None]:
    t0 = time.perf_counter()
    try:
        yield
    finally:
        secs = time.perf_counter() - t0
        timings[key] = timings.get(key, 0.0) + secs
        log.info("%s: %.2f s", key, secs)  # stage-by-stage progress with --verbose


QUANTUM = 2.0 ** -32
"""Grid (in unit-area units, about 2e-10) that normalised coordinates are rounded to, so that
rounding noise from the user's units or position cannot reach decimation, whose edge-collapse
order turns differences of 1e-16 into different meshes."""


def _unit_area(mesh: Mesh) -> Mesh:
    """``mesh`` centred at its vertex centroid, scaled to unit surface area, and rounded to
    :data:`QUANTUM`."""
    scale = float(np.sqrt(mesh.area))
    if not np.isfinite(scale) or scale <= 0:
        raise InvalidMeshError(f"the mesh has zero surface area (area {mesh.area!r}); expected a surface")
    v = (mesh.vertices - mesh.vertices.mean(axis=0)) / scale
    return Mesh(np.round(v / QUANTUM) * QUANTUM, mesh.faces)


class Pipeline:
    """Hierarchical correspondence, stage by stage, with plugins chosen by a configuration.

    Parameters
    ----------
    config : dict, path to a TOML file, or None
        See :mod:`hiercorr.config`; None takes every default.
    registry : Registry, optional
        The plugins to choose from; by default built-ins plus installed third-party plugins,
        less those disabled in ``[plugins] disable`` or ``$HIERCORR_DISABLE_PLUGINS``.
    cache_dir : path, optional
        A folder of prepared shapes keyed by mesh content, preparation config and version;
        a stale or corrupt entry is rebuilt, never trusted.

    Raises
    ------
    ConfigError
        If the configuration is invalid.
    """

    def __init__(self, config: Mapping[str, Any] | str | os.PathLike[str] | None = None, *,
                 registry: Registry | None = None, cache_dir: str | os.PathLike[str] | None = None) -> None:
        raw = load_config(config)
        section = raw.get("plugins", {})
        disable = section.get("disable", []) if isinstance(section, Mapping) else []
        if not isinstance(disable, list) or not all(isinstance(d, str) for d in disable):
            raise ConfigError(f"[plugins] disable must be a list of plugin names, got {disable!r}")
        if registry is None:
            registry = make_registry(blocked=disable)
        elif disable:  # a registry given by the caller honours the config's disable list too
            registry = registry.without(disable)
        self.registry = registry
        self.config: dict[str, Any] = resolve_config(raw, registry)
        self.prepare_digest = config_digest(self.config)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self._plugins = {stage: self._make(stage) for stage in PLUGIN_STAGES}
        self._plugins["matching"] = self._for_refiner(self._plugins["matching"])
        self._partial_refiner = self._make_partial_refiner()
        self._glued_refiner = self._make_glued_refiner()
        self._part_matcher = self._make_part_matcher()

    @classmethod
    def from_config(cls, config: Mapping[str, Any] | str | os.PathLike[str], **kwargs: Any) -> "Pipeline":
        """Build a pipeline from a dict or a TOML file (see :class:`Pipeline`)."""
        return cls(config, **kwargs)

    def _make(self, stage: str) -> Any:
        name, params = stage_params(self.config, stage)
        return self.registry.create(PLUGIN_STAGES[stage], name, params)

    def _for_refiner(self, matcher: Any, *, part: bool = False) -> Any:
        """A matcher's ``assignment_seeds = "auto"`` made definite: true when its pairs are the
        answer (``[refine] use = "none"``) of a whole shape, false before a refiner and for a
        part in partial mode (``part``; docs/calibration.md, "Twenty-first session"); any other
        matcher as it is."""
        if getattr(matcher, "assignment_seeds", None) == "auto" and dataclasses.is_dataclass(matcher) \
                and not isinstance(matcher, type):
            on = self.config["refine"]["use"] == "none" and not part
            return dataclasses.replace(matcher, assignment_seeds=on)
        return matcher

    def _make_partial_refiner(self) -> Any:
        """Issue 15: the refiner that replaces the default ``fmap`` in partial mode (or None)."""
        part = self.config["partial"]
        if part["enabled"] is False or not (part["refiner"] and self.config["refine"]["use"] == "fmap"):
            return None
        refiner = self.registry.create(PLUGIN_STAGES["refine"], part["refiner"], {})
        if not part["weld_cut"] and getattr(refiner, "weld_cut", False):  # the refiner follows [partial] weld_cut
            refiner = dataclasses.replace(refiner, weld_cut=False)
        return refiner

    def _make_glued_refiner(self) -> Any:
        """The refiner of a glued whole pair on its weld-cut meshes (``[partial] glued_refiner``,
        :mod:`hiercorr.weld_basis`), or None: the configured ``[refine]`` plugin when it is the
        one named, as the partial refiner only in place of the default ``fmap``."""
        part = self.config["partial"]
        name = part["glued_refiner"]
        if part["enabled"] is False or not part["weld_cut"] or not name or self.config["refine"]["use"] != "fmap":
            return None
        refiner = self._plugins["refine"] if name == self.config["refine"]["use"] else \
            self.registry.create(PLUGIN_STAGES["refine"], name, {})
        if hasattr(refiner, "snap_radius"):  # a cut band's new rim changes the WKS near the weld
            refiner = dataclasses.replace(refiner, snap_radius=part["glued_snap_radius"])
        return refiner

    def _make_part_matcher(self) -> Any:
        """The matcher of a part in partial mode (``[partial] part_matcher``), or None (the
        ``[matching]`` plugin): the configured one, with its parameters, when it is the one
        named; its ``assignment_seeds = "auto"`` is off either way."""
        part = self.config["partial"]
        name = part["part_matcher"]
        if part["enabled"] is False or not name:
            return None
        if name == self.config["matching"]["use"]:
            return self._for_refiner(self._make("matching"), part=True)
        return self._for_refiner(self.registry.create(PLUGIN_STAGES["matching"], name, {}), part=True)

    def plugin(self, stage: str) -> Any:
        """The plugin instance that runs ``stage`` (e.g. ``"keypoints"``)."""
        return self._plugins[stage]

    @property
    def plugin_versions(self) -> dict[str, str]:
        """``"stage:plugin" -> "distribution version"`` of each plugin in use."""
        out = {}
        for stage, kind in PLUGIN_STAGES.items():
            info = self.registry.get(kind, self.config[stage]["use"])
            out[f"{stage}:{info.name}"] = f"{info.distribution} {info.version}"
        for stage, extra in (("refine", self._partial_refiner), ("refine", self._glued_refiner),
                             ("matching", self._part_matcher)):  # issue 15: partial mode's plugins
            if extra is not None:
                info = self.registry.get(PLUGIN_STAGES[stage], extra.name)
                out[f"{stage}:{info.name}"] = f"{info.distribution} {info.version}"
        return out

    # -- preparation ---------------------------------------------------------------------------
    def prepare(self, mesh: MeshLike, *, for_matching: bool = True) -> PreparedShape:
        """Do all per-shape work: clean, simplify, scale, keypoints, the spectrum and the
        keypoints' geodesics (side by side in two processes, ``[parallel] processes``), density
        filter, descriptors and the decomposition tree (saved in the cache when there is
        one), and, for a matcher that reads them (its ``reads_triples``), the keypoints' triple
        orientations (:attr:`PreparedShape.triples`, kept in memory only).

        Parameters
        ----------
        mesh : Mesh, PreparedShape, or path
            A mesh file (any format :func:`hiercorr.meshfiles.read_mesh` reads), a saved prepared
            shape (``.npz``), or a mesh in memory (never modified).
        for_matching : bool
            False: only the work that is saved (a job that prepares into the cache or a file, or
            looks at the tree): the triple table, which is not saved, is left to the first
            match that reads it.

        Returns
        -------
        PreparedShape

        Raises
        ------
        MeshIOError, InvalidMeshError
            If the mesh cannot be read or is not a usable triangle mesh.
        TooFewKeypointsError
            If fewer than :data:`MIN_KEYPOINTS` keypoints survive the density filter.
        PreparedShapeError
            If a prepared shape was made by another version or configuration.
        """
        shape = self._prepared(mesh)
        if for_matching and getattr(self.plugin("matching"), "reads_triples", False):
            shape.triples  # noqa: B018 - the keypoints' triple orientations: per-shape work, not a match's
        return shape

    def _prepared(self, mesh: MeshLike) -> PreparedShape:
        if isinstance(mesh, PreparedShape):
            self._check_prepared(mesh, "the given prepared shape")
            return mesh
        if isinstance(mesh, (str, os.PathLike)) and str(mesh).endswith(".npz"):
            return PreparedShape.load(mesh, expect_version=__version__,
                                      expect_config_digest=self.prepare_digest)
        from .meshfiles import read_mesh

        original = read_mesh(mesh) if isinstance(mesh, (str, os.PathLike)) else mesh
        if not isinstance(original, Mesh):
            raise InvalidInputError(f"expected a Mesh, a PreparedShape or a path, got {type(mesh).__name__}")
        cached = self._cache_lookup(original)
        if cached is not None:
            return cached
        prepared = self._prepare_mesh(original)
        self._cache_store(original, prepared)
        return prepared

    def _check_prepared(self, shape: PreparedShape, what: str) -> None:
        if shape.config_digest != self.prepare_digest:
            raise PreparedShapeError(
                f"{what} was prepared with another configuration (digest {shape.config_digest}, "
                f"this pipeline's is {self.prepare_digest}); prepare it with this pipeline"
            )

    def _prepare_mesh(self, original: Mesh) -> PreparedShape:
        from .beside import run_beside
        from .decomposition import build_tree
        from .density import density_cutoff, density_filter, keypoint_density
        from .preprocess import clean_mesh, largest_component, simplify_mesh, smoothed_area
        from .refine_basis import RefineBasis
        from .repair import make_manifold
        from .spectral import Spectrum, cotangent_laplacian, eigenpairs
        from .spikes import remove_spikes

        cfg = self.config
        timings: dict[str, float] = {}
        warnings: list[str] = []
        with _timed(timings, "clean"):
            work, to_original = original, np.arange(original.n_vertices)
            if cfg["preprocess"]["clean"]:
                cleaned = clean_mesh(work)
                removed = {k: v for k, v in cleaned.report.items() if v}
                if removed:
                    warnings.append(f"cleaning changed the mesh: {removed}")
                work, to_original = cleaned.mesh, to_original[cleaned.to_input]
            if cfg["preprocess"]["largest_component"] and work.n_components > 1:
                comp = largest_component(work)
                warnings.append(
                    f"the mesh has {work.n_components} connected components; kept the largest "
                    f"({comp.mesh.n_vertices} of {work.n_vertices} vertices)"
                )
                work, to_original = comp.mesh, to_original[comp.to_input]
            if cfg["preprocess"]["spike_ratio"] > 0:  # outlier vertices, before simplification keeps them
                despiked = remove_spikes(work, float(cfg["preprocess"]["spike_ratio"]))
                n_spikes = despiked.report["spike_vertices"]
                if n_spikes:
                    warnings.append(f"moved {n_spikes} spike {'vertex' if n_spikes == 1 else 'vertices'} (offset from "
                                    f"the neighbours' mean > {cfg['preprocess']['spike_ratio']:g} ring radii) to the "
                                    "neighbours' mean")
                work = despiked.mesh  # the same vertex ids
        # scale to unit area before decimation, so that simplification (whose tolerances are
        # absolute) sees the same input whatever the units of the file
        scale = float(np.sqrt(work.area))
        with _timed(timings, "area"):  # the area the partial mode compares, which noise does not inflate
            area_scale = float(np.sqrt(smoothed_area(work, cfg["preprocess"]["area_smoothing"])))  # 0 steps: raw
        work = _unit_area(work)
        with _timed(timings, "simplify"):
            target = cfg["preprocess"]["target_vertices"]
            if work.n_vertices > target:
                simp = simplify_mesh(work, target)
                work, to_original = simp.mesh, to_original[simp.to_input]
        with _timed(timings, "repair"):
            fixed = make_manifold(work)
            changed = {k: v for k, v in fixed.report.items() if v}
            if changed:
                warnings.append(f"the mesh was not a consistently oriented manifold; repaired: {changed}")
                work, to_original = fixed.mesh, to_original[fixed.to_input]
                if work.n_components > 1:  # pieces that hung on a split (pinch) vertex
                    comp = largest_component(work)
                    warnings.append(
                        f"splitting non-manifold vertices cut the mesh into {work.n_components} pieces; kept the "
                        f"largest ({comp.mesh.n_vertices} of {work.n_vertices} vertices)"
                    )
                    work, to_original = comp.mesh, to_original[comp.to_input]
        work = _unit_area(work)  # again: decimation and repair change the area a little
        with _timed(timings, "keypoints"):
            keypoints = self._plugins["keypoints"].detect(work)
        n_detected = len(keypoints)
        if n_detected < MIN_KEYPOINTS:
            raise TooFewKeypointsError(
                f"the keypoint detector {cfg['keypoints']['use']!r} found {n_detected} keypoints; "
                f"at least {MIN_KEYPOINTS} are needed (a finer mesh or more n_points may help)"
            )
        solver = self._plugins["geodesics"]

        def solve_spectrum() -> tuple[Spectrum, Any]:  # the Laplacian is built once, kept for the refiners' basis
            with _timed(timings, "spectrum"):
                lap = cotangent_laplacian(work.vertices, work.faces)
                return eigenpairs(work.vertices, work.faces, cfg["spectrum"]["n_eigenpairs"], laplacian=lap), lap

        if getattr(solver, "uses_spectrum", False):  # hand over the prepared spectrum (hookspecs)
            spectrum, laplacian = solve_spectrum()
            with _timed(timings, "geodesics"):
                dist = solver.distances(work, keypoints.indices, spectrum=spectrum)
        else:  # independent of the spectrum: beside it, in a second process (hiercorr.beside)
            t0 = time.perf_counter()
            dist, (spectrum, laplacian), timings["geodesics"], _ = run_beside(
                lambda: solver.distances(work, keypoints.indices), solve_spectrum,
                processes=int(cfg["parallel"]["processes"]))
            timings["spectrum_and_geodesics"] = time.perf_counter() - t0
        dist = np.asarray(dist, dtype=np.float64)
        geodesics = dist[:, keypoints.indices]  # the keypoints' block, symmetrised
        geodesics = 0.5 * (geodesics + geodesics.T)
        np.fill_diagonal(geodesics, 0.0)
        if not np.all(np.isfinite(geodesics)):
            raise InvalidMeshError("geodesic distances between keypoints are not finite: is the mesh connected?")
        with _timed(timings, "density"):
            if cfg["density"]["enabled"]:
                cutoff = cfg["density"]["cutoff"]
                if cutoff == "auto":  # relative to the median density (measured: docs/paper-reading.md)
                    cutoff = density_cutoff(n_detected, keypoint_density(geodesics))
                keep = density_filter(geodesics, float(cutoff))
                if int(keep.sum()) < MIN_KEYPOINTS:
                    raise TooFewKeypointsError(
                        f"the density filter (cut-off {cutoff:g}) kept {int(keep.sum())} of {n_detected} "
                        f"keypoints; at least {MIN_KEYPOINTS} are needed: lower [density] cutoff or "
                        "set enabled = false"
                    )
                keypoints = keypoints.subset(keep)
                geodesics = geodesics[np.ix_(keep, keep)]
                dist = dist[keep]
        log.info("keypoints: %d detected, %d kept after the density filter", n_detected, len(keypoints))
        with _timed(timings, "orientation"):  # issue 11: tangent frames for the orientation terms
            from .orientation import keypoint_frames

            directions, normals = keypoint_frames(work.vertices, work.faces, dist, keypoints.indices)
        with _timed(timings, "descriptors"):
            region = self._plugins["region_descriptor"].compute(spectrum, keypoints.indices)
            point = self._plugins["point_descriptor"].compute(spectrum, keypoints.indices)
        with _timed(timings, "tree"):
            tree = build_tree(work, keypoints.indices, geodesics, region.values, self._plugins["clustering"],
                              leaf_area=cfg["tree"]["leaf_area"], max_depth=cfg["tree"]["max_depth"])
        if len(tree) == 1:
            warnings.append(
                "the decomposition tree has a single node: the clustering found fewer than 2 clusters "
                "at the root, so the whole shape is matched as one leaf (one flat IQP)"
            )
        return PreparedShape(
            original=original, mesh=work, to_original=to_original, scale=scale, area_scale=area_scale,
            spectrum=spectrum,
            keypoints=keypoints, geodesics=geodesics, region_descriptors=region, point_descriptors=point,
            tree=tree, n_detected=n_detected, config_digest=self.prepare_digest, version=__version__,
            warnings=tuple(warnings), timings=timings, directions=directions, normals=normals,
            n_descriptor_eigenpairs=spectrum.k, refine_eigenpairs=cfg["spectrum"]["refine_eigenpairs"],
            basis=RefineBasis(laplacian=laplacian),  # the refiners' basis: computed when a refiner asks
        )

    # -- cache ---------------------------------------------------------------------------------
    def _cache_path(self, mesh: Mesh) -> Path | None:
        if self.cache_dir is None:
            return None
        return self.cache_dir / f"{mesh.content_hash[:24]}-{self.prepare_digest}-{__version__}.npz"

    def _cache_lookup(self, mesh: Mesh) -> PreparedShape | None:
        path = self._cache_path(mesh)
        if path is None or not path.exists():
            return None
        try:
            shape = PreparedShape.load(path, expect_version=__version__, expect_config_digest=self.prepare_digest)
        except PreparedShapeError as exc:
            log.warning("rebuilding a bad cache entry %s: %s", path, exc)
            return None
        if shape.original.content_hash != mesh.content_hash:
            log.warning("rebuilding cache entry %s: it holds another mesh", path)
            return None
        shape.basis.keep_at(basis_path(path))
        return shape

    def _cache_store(self, mesh: Mesh, shape: PreparedShape) -> None:
        path = self._cache_path(mesh)
        if path is not None:
            shape.save(path)
            shape.basis.keep_at(basis_path(path))

    # -- matching ------------------------------------------------------------------------------
    def match(self, source: MeshLike, target: MeshLike) -> MatchResult:
        """Find correspondences from ``source`` (the transformed shape) to ``target`` (the null
        shape). With ``[partial] enabled = "auto"`` the partial mode runs where the pair needs
        it, and a target that looks like a part of the source (``[partial] swap``), or that has
        handles the source lacks (glued contacts on the target, ``[partial] swap_glued``), is
        matched the other way and the answer turned back (:attr:`MatchResult.swapped`).

        Parameters
        ----------
        source, target : Mesh, PreparedShape, or path
            As for :meth:`prepare`.

        Returns
        -------
        MatchResult
            Correspondences as vertex ids of the original meshes, with timings, warnings, the
            resolved configuration and the plugin versions.
        """
        timings: dict[str, float] = {}
        with _timed(timings, "prepare_source"):
            a = self.prepare(source)
        with _timed(timings, "prepare_target"):
            b = self.prepare(target)
        with _timed(timings, "partial_check"):
            from .partial_detect import decide_partial

            plan = decide_partial(a, b, self.config["partial"])
        if plan.swap or plan.swap_glued:  # matched the other way, the answer turned back
            from .swap import turn_back

            for w in plan.notes:
                log.warning("%s", w)
            if plan.swap:  # the part given as the target: matched as the source, in partial mode
                partial, notes, part = True, [], True
            else:  # glued contacts on the target: the glued shape as the source, as decided for that order
                back = decide_partial(b, a, {**self.config["partial"], "swap": False, "swap_glued": False})
                partial, notes, part = back.partial, list(back.notes), back.source_is_part
            return turn_back(self._match_prepared(b, a, partial, notes, timings, part=part), a.original, plan.notes[0])
        return self._match_prepared(a, b, plan.partial, list(plan.notes), timings, part=plan.source_is_part)

    def _match_prepared(self, a: PreparedShape, b: PreparedShape, partial: bool, notes: list[str],
                        timings: dict[str, float], *, part: bool = False) -> MatchResult:
        """:meth:`match` of two prepared shapes once the partial mode is decided (``notes``:
        the warnings that say why; ``timings`` filled in; ``part``: the source is a part of the
        target, matched by ``[partial] part_matcher`` in partial mode)."""
        ratio = share = 1.0
        weld_warnings: list[str] = []
        cuts: dict[str, Any] = {}
        if partial:  # issue 15: a part in the whole's units (hiercorr.partial_scale)
            if self.config["partial"]["weld_cut"]:  # issue 15: handles the other shape lacks cut (hiercorr.welds)
                with _timed(timings, "weld_cut"):
                    a, b, weld_warnings, cuts = self._cut_welds(a, b)
            share = a.area_share(b)
            share = min(share, 1.0 / share)  # the smaller shape's share of the larger's area, either way round
            a, ratio = self._in_target_units(a, b)
        settings = self.config["partial"]
        # a glued pair that is still whole, neither shape's area eaten by the glue (a glued target too)
        whole = bool(cuts) and share >= settings["glued_whole_ratio"]
        unfiltered = partial and whole and not settings["glued_whole_filter"]
        a, b, found, (pairs, unmatched, reasons), band_note = self._matched(a, b, partial, part, ratio, timings,
                                                                            welded=bool(cuts), filtered=not unfiltered)
        if unfiltered:
            notes.append(f"the matcher's pairs kept unfiltered: the glued pair is still whole (the smaller keeps "
                         f"{share:.3f} of the larger's area >= glued_whole_ratio {settings['glued_whole_ratio']:g}; "
                         "[partial] glued_whole_filter = false)")
        src = a.keypoint_vertices_original[pairs.source]
        tgt = b.keypoint_vertices_original[pairs.target]
        corr = Correspondences(src, tgt, pairs.level, pairs.cost)
        timings["solver"] = found.solver_seconds
        warnings = [f"source: {w}" for w in a.warnings] + [f"target: {w}" for w in b.warnings] + notes + weld_warnings
        warnings += band_note
        for w in warnings:  # the matcher logged its own as they happened
            log.warning("%s", w)
        warnings += list(found.warnings)
        ra, rb, refiner = self._refined_shapes(a, b, cuts, ratio, timings, warnings)
        slots = {id(s.basis): s.basis for s in (ra, rb)}.values()  # one slot when a shape meets itself
        before = sum(slot.seconds for slot in slots)
        with _timed(timings, "refine"):  # seeded by the pairs kept (after the partial filter)
            dense = self._refine(ra, rb, found if pairs is found.pairs else dataclasses.replace(found, pairs=pairs),
                                 refiner)
        # the refiners' basis, computed (or read) when the refiner first asked: its own stage
        timings["refine_basis"] = sum(slot.seconds for slot in slots) - before
        timings["refine"] -= timings["refine_basis"]
        seed = None
        if dense is not None:  # the sparse pairs re-read from the dense map
            seed, corr = corr, Correspondences(src, dense[src], pairs.level, pairs.cost)
        return MatchResult(
            correspondences=corr,
            keypoint_pairs=np.column_stack([pairs.source, pairs.target]),
            timings=timings, warnings=tuple(warnings), config=self.config,
            plugin_versions=self.plugin_versions, dense=dense, seed=seed,
            unmatched=a.keypoint_vertices_original[unmatched],
            unmatched_reasons=reasons if reasons is not None else ("not_assigned",) * unmatched.size,
            partial=partial,
        )

    def _matched(self, a: PreparedShape, b: PreparedShape, partial: bool, part: bool, ratio: float,
                 timings: dict[str, float], *, welded: bool = False, filtered: bool = True
                 ) -> tuple[PreparedShape, PreparedShape, Any, tuple[Correspondences, np.ndarray, Any], list[str]]:
        """The matcher's answer, filtered in partial mode: the two shapes it was found on, the
        matcher's result, (pairs, unmatched keypoints, their reasons or None) and a note.

        A part in partial mode (``part``) keeping at most ``[partial] local_band_ratio`` of the
        target's area (``ratio``) is matched twice (``local_band`` > 0): with the whole point
        descriptor and with its most local scales on both shapes
        (:func:`hiercorr.partial_scale.local_band`); the answer with more consistent pairs is
        kept (the first on a tie). The solver time is the two's sum. ``welded``: handles were cut
        (glued contacts), so the filter's orientation vote is off (the shapes' tangent frames
        follow the geodesics of the glued meshes). ``filtered`` False: no partial filter even in
        partial mode (a glued pair that is still whole, ``[partial] glued_whole_filter``).
        """
        settings = self.config["partial"]
        matcher = self._part_matcher if partial and part and self._part_matcher is not None else \
            self._plugins["matching"]
        tries = [(a, b)]
        share = float(settings["local_band"])
        if partial and part and share > 0 and ratio <= settings["local_band_ratio"]:
            from .partial_scale import local_band

            la, lb = local_band(a.point_descriptors, share), local_band(b.point_descriptors, share)
            if la is not None and lb is not None:
                tries.append((dataclasses.replace(a, point_descriptors=la), dataclasses.replace(b, point_descriptors=lb)))
        answers = []
        for sa, sb in tries:
            with _timed(timings, "matching"):
                found = matcher.match(sa, sb, self._plugins["solver"])
            kept: tuple[Correspondences, np.ndarray, tuple[str, ...] | None] = (
                found.pairs, np.setdiff1d(np.arange(len(sa.keypoints)), found.pairs.source), None)
            if partial and filtered:  # issue 15: consistent matches only (hiercorr.partial)
                with _timed(timings, "partial"):
                    kept = self._partial(sa, sb, found.pairs, orientation=not welded)
            answers.append((sa, sb, found, kept))
        counts = [len(kept[0]) for _, _, _, kept in answers]
        n = counts.index(max(counts))  # the first on a tie
        seconds = sum(found.solver_seconds for _, _, found, _ in answers)
        sa, sb, found, kept = answers[n]
        if len(tries) > 1:
            log.info("partial: %d consistent pairs with the whole point descriptor, %d with its local band; "
                     "kept the %s", counts[0], counts[1], "local band" if n else "whole descriptor")
        note = [f"the part was matched on the most local {share:g} of its point descriptor's scales ([partial] "
                "local_band), which gave more consistent pairs than the whole descriptor"] if n == 1 else []
        return sa, sb, dataclasses.replace(found, solver_seconds=seconds), kept, note

    def _partial(self, a: PreparedShape, b: PreparedShape, pairs: Correspondences, *,
                 orientation: bool = True) -> tuple[Correspondences, np.ndarray, tuple[str, ...]]:
        """The matcher's pairs filtered by :func:`hiercorr.partial.filter_prepared` (its
        orientation vote as ``[partial] orientation`` says, and off when ``orientation`` is
        False); a pair found again from the anchors gets level -1 and its point-descriptor cost."""
        from scipy.spatial.distance import cdist

        from .partial import filter_prepared

        kp = np.column_stack([pairs.source, pairs.target])
        settings = self.config["partial"]
        pm = filter_prepared(a, b, kp, settings if orientation else {**settings, "orientation": False})
        lookup = {(int(s), int(t)): k for k, (s, t) in enumerate(kp)}
        level = np.full(len(pm.pairs), -1, dtype=np.int64)
        cost = np.empty(len(pm.pairs))
        for n, (s, t) in enumerate(pm.pairs):
            k = lookup.get((int(s), int(t)))
            if k is not None:
                level[n], cost[n] = pairs.level[k], pairs.cost[k]
            else:
                cost[n] = float(cdist(a.point_descriptors.values[s:s + 1], b.point_descriptors.values[t:t + 1])[0, 0])
        out = Correspondences(pm.pairs[:, 0], pm.pairs[:, 1], level, cost)
        return out, pm.unmatched, pm.reasons

    def _cut_welds(self, a: PreparedShape, b: PreparedShape
                   ) -> tuple[PreparedShape, PreparedShape, list[str], dict[str, Any]]:
        """Issue 15: each shape's keypoint distances and tree with the handles the other lacks cut
        (:func:`hiercorr.welds.cut_prepared`; at most one of the two has more), a warning, and
        the cuts made (``"source"`` / ``"target"`` -> :class:`hiercorr.welds.WeldCut`)."""
        from .welds import cut_prepared, surface_genus

        solver = self._plugins["geodesics"]
        if surface_genus(a.mesh) == surface_genus(b.mesh):
            return a, b, [], {}
        if getattr(solver, "uses_spectrum", False):
            return a, b, [f"weld cut skipped: the geodesic solver {self.config['geodesics']['use']!r} needs the "
                          "spectrum, which the cut mesh does not have"], {}
        tree = self.config["tree"]
        out, notes, cuts = [], [], {}
        for role, shape, other in (("source", a, b), ("target", b, a)):
            cut_shape, cut = cut_prepared(shape, other, solver, self._plugins["clustering"],
                                          leaf_area=tree["leaf_area"], max_depth=tree["max_depth"])
            out.append(cut_shape)
            if cut is not None:
                cuts[role] = cut
                notes.append(f"{role}: {len(cut.loops)} handles the other shape lacks were cut before matching "
                             f"(genus {cut.genus_before} -> {cut.genus_after}; glued contacts)")
        return out[0], out[1], notes, cuts

    def _refined_shapes(self, a: PreparedShape, b: PreparedShape, cuts: Mapping[str, Any], ratio: float,
                        timings: dict[str, float], warnings: list[str]) -> tuple[PreparedShape, PreparedShape, Any]:
        """The two shapes the refiner maps between and the refiner: a glued whole pair (weld
        cuts made and ``ratio >= [partial] glued_whole_ratio``) on its cut meshes with the glued
        refiner (:func:`hiercorr.weld_basis.cut_shape`, a warning added); else ``a``, ``b`` with
        the partial refiner for a part (``ratio < 1``) or ``[refine]``."""
        if cuts and self._glued_refiner is not None and ratio >= self.config["partial"]["glued_whole_ratio"]:
            from .weld_basis import cut_shape

            with _timed(timings, "weld_basis"):
                ra = cut_shape(a, cuts["source"]) if "source" in cuts else a
                rb = cut_shape(b, cuts["target"]) if "target" in cuts else b
            note = (f"glued pair refined as a whole shape ({ratio:.3f} of the target's area >= glued_whole_ratio "
                    f"{self.config['partial']['glued_whole_ratio']:g}) on the weld-cut meshes, by "
                    f"{self._glued_refiner.name!r}")
            log.warning("%s", note)
            warnings.append(note)
            return ra, rb, self._glued_refiner
        if ratio < 1.0 and self._partial_refiner is not None:
            return a, b, self._partial_refiner
        return a, b, self._plugins["refine"]

    def _in_target_units(self, a: PreparedShape, b: PreparedShape) -> tuple[PreparedShape, float]:
        """The source expressed in the target's units (:func:`hiercorr.partial_scale.in_target_units`),
        and the area ratio used."""
        from .partial_scale import area_ratio, in_target_units

        part = self.config["partial"]
        ratio = area_ratio(a, b, part["area_ratio"])
        return in_target_units(a, b, ratio, descriptors=part["rescale_descriptors"],
                               region_variance=getattr(self._plugins["region_descriptor"], "variance", None),
                               point_variance=getattr(self._plugins["point_descriptor"], "variance", None)), ratio

    def _refine(self, a: PreparedShape, b: PreparedShape, found: Any, refiner: Any) -> "np.ndarray | None":
        """``refiner``'s working-mesh map, carried to the original meshes (or None)."""
        from .errors import RefinementError

        work = refiner.refine(a, b, found)
        if work is None:
            return None
        work = np.asarray(work)
        n_a, n_b = a.mesh.n_vertices, b.mesh.n_vertices
        if work.shape != (n_a,) or work.dtype.kind not in "iu" or (work.size and (work.min() < 0 or work.max() >= n_b)):
            raise RefinementError(
                f"refiner {getattr(refiner, 'name', self.config['refine']['use'])!r} must return ({n_a},) integer target "
                f"vertices in [0, {n_b - 1}], got {work.dtype} {work.shape}"
            )
        return b.to_original[work[a.from_original]]
