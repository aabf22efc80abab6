"""PreparedShape: all per-shape work of the pipeline, computed once, saved and reloaded."""

from __future__ import annotations

import functools
import io
import json
import logging
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ._arrays import readonly, set_frozen
from .errors import PreparedShapeError
from .mesh import Mesh
from .refine_basis import RefineBasis
from .results import Descriptors, Keypoints, Spectrum
from .tree import DecompositionTree

__all__ = ["PreparedShape", "FORMAT_VERSION"]

log = logging.getLogger(__name__)

FORMAT_VERSION = 3
"""Version of the saved file layout; bumped when it changes (2: orientation frames; 3: the
spectrum holds the prepared eigenpairs only, the refiners' basis lives beside it,
:mod:`hiercorr.refine_basis`). Files of format 2 are still read (see :meth:`PreparedShape.load`)."""

READ_FORMATS = (2, 3)
"""The file formats :meth:`PreparedShape.load` reads."""


@dataclass(frozen=True, eq=False)
class PreparedShape:
    """Everything the matcher needs about one shape.

    Attributes
    ----------
    original : Mesh
        The user's mesh, as read (correspondences are reported on it).
    mesh : Mesh
        The working mesh: cleaned, largest component, simplified, and scaled to unit area.
    to_original : (n_w,) int64
        For each working-mesh vertex, the nearest original vertex.
    scale : float
        sqrt(area) of the working mesh before scaling: multiply normalised distances by it to
        get the user's units.
    area_scale : float
        sqrt of the same mesh's noise-robust area (:func:`hiercorr.preprocess.smoothed_area`,
        ``[preprocess] area_smoothing``), which the partial mode compares between two shapes;
        0 (a shape made without it) means :attr:`scale`. See :attr:`comparable_scale`.
    spectrum : Spectrum
        Laplace-Beltrami eigenpairs of the working mesh, as prepared (``[spectrum]
        n_eigenpairs``): the descriptors' and spectral distances'. The refiners' larger basis is
        :attr:`refine_spectrum`.
    keypoints : Keypoints
        Keypoints on the working mesh that survived the density filter.
    geodesics : (k, k) float64
        Geodesic distances among the keypoints (unit-area units), symmetric, zero diagonal.
    region_descriptors : Descriptors
        Region descriptor (HKS by default) at each keypoint, (k, d1).
    point_descriptors : Descriptors
        Point descriptor (WKS by default) at each keypoint, (k, d2).
    tree : DecompositionTree
        The decomposition tree over the keypoints.
    n_detected : int
        Keypoints found before the density filter.
    config_digest : str
        Digest of the configuration sections that shape preparation depends on.
    version : str
        hiercorr version that made it.
    warnings : tuple of str
        Problems met while preparing (e.g. components dropped).
    timings : Mapping[str, float]
        Seconds per preparation stage.
    directions : (k, k, 3) float64 or None
        Unit tangent direction at each keypoint towards every other keypoint
        (:func:`hiercorr.orientation.keypoint_frames`); None when not computed (then the
        matcher's orientation terms are off for this shape).
    normals : (k, 3) float64 or None
        Outward unit normal at each keypoint (with ``directions``).
    n_descriptor_eigenpairs : int
        How many of ``spectrum``'s eigenpairs the descriptors and spectral distances were
        computed from (:attr:`descriptor_spectrum`); 0 means all of them.
    refine_eigenpairs : int
        Eigenpairs of the refiners' basis (:attr:`refine_spectrum`; ``[spectrum]
        refine_eigenpairs``); at most ``spectrum.k`` (0 included) means no extension.
    basis : RefineBasis
        The slot that computes and keeps the refiners' basis (by default a new, empty one;
        ``dataclasses.replace`` hands the same slot to the copy).
    """

    original: Mesh
    mesh: Mesh
    to_original: NDArray[np.int64]
    scale: float
    spectrum: Spectrum
    keypoints: Keypoints
    geodesics: NDArray[np.float64]
    region_descriptors: Descriptors
    point_descriptors: Descriptors
    tree: DecompositionTree
    n_detected: int
    config_digest: str
    version: str
    warnings: tuple[str, ...] = ()
    timings: Mapping[str, float] = field(default_factory=dict)
    directions: NDArray[np.float64] | None = None
    normals: NDArray[np.float64] | None = None
    n_descriptor_eigenpairs: int = 0
    refine_eigenpairs: int = 0
    basis: RefineBasis = field(default_factory=RefineBasis, repr=False)
    area_scale: float = 0.0

    def __post_init__(self) -> None:
        set_frozen(self, "refine_eigenpairs", int(self.refine_eigenpairs))
        set_frozen(self, "area_scale", float(self.area_scale))
        if not (self.area_scale >= 0.0 and np.isfinite(self.area_scale)):
            raise PreparedShapeError(f"area_scale must be a finite number >= 0, got {self.area_scale!r}")
        set_frozen(self, "to_original", readonly(self.to_original, np.int64))
        set_frozen(self, "geodesics", readonly(self.geodesics, np.float64))
        set_frozen(self, "warnings", tuple(self.warnings))
        set_frozen(self, "timings", dict(self.timings))
        k = len(self.keypoints)
        if self.geodesics.shape != (k, k):
            raise PreparedShapeError(f"geodesics must be ({k}, {k}), got {self.geodesics.shape}")
        if self.to_original.shape != (self.mesh.n_vertices,):
            raise PreparedShapeError("to_original must map every working-mesh vertex")
        if (self.directions is None) != (self.normals is None):
            raise PreparedShapeError("directions and normals must be given together, got only one of them")
        if self.directions is not None:
            set_frozen(self, "directions", readonly(self.directions, np.float64))
            set_frozen(self, "normals", readonly(self.normals, np.float64))  # type: ignore[arg-type]  # numpy/matplotlib stubs are stricter than the code needs
            if self.directions.shape != (k, k, 3) or self.normals.shape != (k, 3):  # type: ignore[union-attr]  # numpy/matplotlib stubs are stricter than the code needs
                raise PreparedShapeError(
                    f"directions must be ({k}, {k}, 3) and normals ({k}, 3), got "
                    f"{self.directions.shape} and {self.normals.shape}"  # type: ignore[union-attr]  # numpy/matplotlib stubs are stricter than the code needs
                )

    @property
    def descriptor_spectrum(self) -> Spectrum:
        """The eigenpairs the descriptors and spectral distances were computed from: the first
        ``n_descriptor_eigenpairs`` of :attr:`spectrum` (all of them when that is 0)."""
        return self.spectrum.truncated(self.n_descriptor_eigenpairs or self.spectrum.k)

    @property
    def refine_spectrum(self) -> Spectrum:
        """The refiners' basis: :attr:`spectrum` extended to ``refine_eigenpairs`` eigenpairs
        (:func:`hiercorr.spectral.extend_spectrum`; the first ``spectrum.k`` are the prepared
        ones), computed on first use and kept (:class:`hiercorr.refine_basis.RefineBasis`);
        :attr:`spectrum` itself when no extension is asked for.

        Raises
        ------
        SpectralError
            If the extra eigenpairs cannot be computed.
        """
        return self.basis.get(self)

    @property
    def comparable_scale(self) -> float:
        """sqrt(area) in the user's units for comparing two shapes' sizes: :attr:`area_scale`
        when set, else :attr:`scale`."""
        return self.area_scale if self.area_scale > 0 else self.scale

    def area_share(self, other: PreparedShape) -> float:
        """This shape's area over ``other``'s, both by :attr:`comparable_scale` (the noise-robust
        area in the user's units), unclipped: the one formula the partial mode's detection, its
        rescaling, its refiners and the pipeline's glued-pair test read."""
        return float((self.comparable_scale / other.comparable_scale) ** 2)

    @property
    def has_orientation(self) -> bool:
        """True when the orientation frames (``directions``, ``normals``) are present."""
        return self.directions is not None

    @functools.cached_property
    def triples(self) -> NDArray[np.float64] | None:
        """(k, k, k) float64, read-only: every triple orientation of the keypoints
        (:func:`hiercorr.orientation.triple_table` of :attr:`directions` and :attr:`normals`),
        which the matchers' orientation terms and consistency step read; None without frames.

        A function of this shape alone: computed once, on first use (about 5 ms and 8 x k^3
        bytes, 8 MB at 100 keypoints), kept with the shape and not saved.
        :meth:`hiercorr.Pipeline.prepare` computes it when the configured matcher reads it
        (``reads_triples``), so that no match pays it (issue 13).
        """
        if self.directions is None or self.normals is None:
            return None
        from .orientation import triple_table

        table = triple_table(self.directions, self.normals)
        table.flags.writeable = False
        return table

    @property
    def keypoint_vertices_original(self) -> NDArray[np.int64]:
        """(k,) int64: the keypoints as vertex indices of the original mesh."""
        return self.to_original[self.keypoints.indices]

    @functools.cached_property
    def from_original(self) -> NDArray[np.int64]:
        """(n_original,) int64: the nearest working-mesh vertex of each original vertex
        (Euclidean, in the original's coordinates; computed once per shape, not saved)."""
        from scipy.spatial import cKDTree

        placed = np.asarray(self.original.vertices)[self.to_original]
        _, idx = cKDTree(placed).query(np.asarray(self.original.vertices), k=1)
        return readonly(np.asarray(idx, dtype=np.int64), np.int64)

    # -- saving --------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the prepared shape to ``path`` (a NumPy ``.npz``; no pickles), atomically.

        Returns
        -------
        Path
            The path written.
        """
        from .fileio import atomic_write_bytes

        meta = {
            "format": FORMAT_VERSION, "version": self.version, "config_digest": self.config_digest,
            "scale": self.scale, "area_scale": self.area_scale, "n_detected": self.n_detected, "warnings": list(self.warnings),
            "timings": dict(self.timings), "tree": self.tree.to_dict(),
            "n_descriptor_eigenpairs": self.n_descriptor_eigenpairs,
            "refine_eigenpairs": self.refine_eigenpairs,
            "region_descriptor": self.region_descriptors.name,
            "point_descriptor": self.point_descriptors.name,
        }
        arrays = {
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
            "original_vertices": self.original.vertices, "original_faces": self.original.faces,
            "mesh_vertices": self.mesh.vertices, "mesh_faces": self.mesh.faces,
            "to_original": self.to_original,
            "eigenvalues": self.spectrum.eigenvalues, "eigenvectors": self.spectrum.eigenvectors,
            "mass": self.spectrum.mass,
            "kp_indices": self.keypoints.indices, "kp_responses": self.keypoints.responses,
            "geodesics": self.geodesics,
            "region_values": self.region_descriptors.values, "region_scales": self.region_descriptors.scales,
            "point_values": self.point_descriptors.values, "point_scales": self.point_descriptors.scales,
        }
        if self.directions is not None:
            arrays["directions"] = self.directions
            arrays["normals"] = self.normals
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]  # numpy/matplotlib stubs are stricter than the code needs
        return atomic_write_bytes(Path(path), buf.getvalue(), force=True)

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, expect_version: str | None = None,
             expect_config_digest: str | None = None) -> "PreparedShape":
        """Read a prepared shape written by :meth:`save`.

        Parameters
        ----------
        path : path-like
        expect_version, expect_config_digest : str, optional
            When given, a file made by another hiercorr version or preparation config is
            refused.

        Raises
        ------
        PreparedShapeError
            If the file is missing, corrupt, of another format, version or config.

        Notes
        -----
        A file of format 2 held the refiners' basis in its spectrum (its first
        ``n_descriptor_eigenpairs`` the prepared ones): it is split into :attr:`spectrum` and a
        basis already in memory, the same numbers as format 3 gives.
        """
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
            meta = json.loads(bytes(data.pop("meta")).decode())
        except FileNotFoundError:
            raise PreparedShapeError(f"no prepared shape at {p}") from None
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
            raise PreparedShapeError(f"{p} is not a readable prepared shape: {exc}") from None
        if meta.get("format") not in READ_FORMATS:
            raise PreparedShapeError(
                f"{p} has file format {meta.get('format')!r}; this hiercorr reads formats {list(READ_FORMATS)}"
            )
        if expect_version is not None and meta.get("version") != expect_version:
            raise PreparedShapeError(
                f"{p} was made by hiercorr {meta.get('version')}, this is {expect_version}; prepare it again"
            )
        if expect_config_digest is not None and meta.get("config_digest") != expect_config_digest:
            raise PreparedShapeError(
                f"{p} was prepared with another configuration (digest {meta.get('config_digest')}, "
                f"expected {expect_config_digest}); prepare it again"
            )
        try:
            spectrum = Spectrum(data["eigenvalues"], data["eigenvectors"], data["mass"])
            n_desc = int(meta.get("n_descriptor_eigenpairs", 0))
            refine_k, full = int(meta.get("refine_eigenpairs", 0)), None
            if meta["format"] == 2 and 0 < n_desc < spectrum.k:  # the basis came with the spectrum
                full, spectrum, refine_k = spectrum, spectrum.truncated(n_desc), spectrum.k
                log.info("%s: prepared-shape format 2; its %d eigenpairs split into the prepared %d and the "
                         "refiners' basis", p, full.k, n_desc)
            shape = cls(
                original=Mesh(data["original_vertices"], data["original_faces"]),
                mesh=Mesh(data["mesh_vertices"], data["mesh_faces"]),
                to_original=data["to_original"], scale=float(meta["scale"]),
                area_scale=float(meta.get("area_scale", 0.0)),
                spectrum=spectrum,
                keypoints=Keypoints(data["kp_indices"], data["kp_responses"]),
                geodesics=data["geodesics"],
                region_descriptors=Descriptors(data["region_values"], meta["region_descriptor"], data["region_scales"]),
                point_descriptors=Descriptors(data["point_values"], meta["point_descriptor"], data["point_scales"]),
                tree=DecompositionTree.from_dict(meta["tree"]),
                n_detected=int(meta["n_detected"]), config_digest=str(meta["config_digest"]),
                version=str(meta["version"]), warnings=tuple(meta.get("warnings", ())),
                timings=meta.get("timings", {}),
                n_descriptor_eigenpairs=n_desc, refine_eigenpairs=refine_k,
                directions=data.get("directions"), normals=data.get("normals"),
            )
        except PreparedShapeError:
            raise
        except Exception as exc:  # any malformed content: refuse, never trust
            raise PreparedShapeError(f"{p} is not a valid prepared shape: {type(exc).__name__}: {exc}") from None
        if full is not None:
            shape.basis.give(full)
        return shape

    def __repr__(self) -> str:
        return (f"PreparedShape(vertices={self.mesh.n_vertices}, keypoints={len(self.keypoints)}/"
                f"{self.n_detected}, tree_nodes={len(self.tree)})")
