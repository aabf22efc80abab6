"""Benchmark manifests: which shapes, which pairs, which ground truth (shared/data/README.md).

A manifest is a JSON file::

    {"name": "tosca5k", "description": "...", "source": "citation",
     "shapes": {"cat0": {"mesh": "../meshes/tosca5k/cat0.off", "symmetry": "../maps/..."}},
     "pairs": [{"source": "cat1", "target": "cat0",
                "ground_truth": "../maps/tosca5k/cat1-cat0.txt",
                "ground_truth_symmetric": "../maps/tosca5k/cat1-cat0.sym.txt",
                "transformation": "isometry", "strength": null}]}

Paths are relative to the manifest. ``source`` is the transformed shape (y), ``target`` the
null shape (x). ``ground_truth`` is a map file or ``"identity"``. Further pair keys are kept in
:attr:`PairEntry.extra`, so new data sets need no code.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from hiercorr.errors import HiercorrError, ManifestError

__all__ = ["ManifestError", "ShapeEntry", "PairEntry", "Manifest", "load_manifest", "pair_ground_truth"]

IDENTITY: Literal["identity"] = "identity"



@dataclass(frozen=True)
class ShapeEntry:
    """One shape of a manifest.

    Attributes
    ----------
    name : str
    mesh : Path
        The mesh file (absolute).
    symmetry : Path or None
        Its left/right symmetry map, if any.
    """

    name: str
    mesh: Path
    symmetry: Path | None = None


@dataclass(frozen=True)
class PairEntry:
    """One pair to match: ``source`` (transformed, y) against ``target`` (null, x).

    Attributes
    ----------
    source, target : ShapeEntry
    ground_truth : Path or "identity"
        Map from source vertices to target vertices, or vertex i <-> vertex i.
    ground_truth_symmetric : Path or None
        The symmetric flip of that map, per source vertex.
    transformation : str
        E.g. "isometry", "topology+isometry".
    strength : int or None
        SHREC'10 strength level (1-5), None when not graded.
    extra : dict
        Every further key of the pair, verbatim.
    """

    source: ShapeEntry
    target: ShapeEntry
    ground_truth: Path | Literal["identity"]
    ground_truth_symmetric: Path | None = None
    transformation: str = ""
    strength: int | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        """``"source->target"``."""
        return f"{self.source.name}->{self.target.name}"


@dataclass(frozen=True)
class Manifest:
    """A parsed benchmark manifest.

    Attributes
    ----------
    name, description, source : str
        The data set's name, what it holds, and its citation.
    path : Path
        The manifest file.
    shapes : Mapping[str, ShapeEntry]
    pairs : tuple of PairEntry
    """

    name: str
    description: str
    source: str
    path: Path
    shapes: Mapping[str, ShapeEntry]
    pairs: tuple[PairEntry, ...]

    def __len__(self) -> int:
        return len(self.pairs)


def _file(base: Path, value: Any, where: str, check_exists: bool) -> Path:
    if not isinstance(value, str) or not value:
        raise ManifestError(f"{where} must be a path string, got {value!r}")
    p = (base / value).resolve()
    if check_exists and not p.is_file():
        raise ManifestError(f"{where} names {value!r}, but there is no file {p}")
    return p


def _str(d: Mapping[str, Any], key: str, where: str, required: bool = True) -> str:
    if key not in d:
        if required:
            raise ManifestError(f"{where} has no {key!r} key")
        return ""
    v = d[key]
    if not isinstance(v, str):
        raise ManifestError(f"{where}: {key!r} must be a string, got {v!r}")
    return v


def load_manifest(path: str | os.PathLike[str], *, check_files: bool = True) -> Manifest:
    """Read and check a benchmark manifest.

    Parameters
    ----------
    path : path-like
        The JSON manifest.
    check_files : bool
        Require every mesh and map file it names to exist.

    Returns
    -------
    Manifest
        With every path resolved relative to the manifest's folder.

    Raises
    ------
    ManifestError
        If the file is missing or not JSON, a required key is missing or of the wrong type, a
        pair names an unknown shape, or (with ``check_files``) a named file does not exist.
        The message names the key and the pair or shape.
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ManifestError(f"no manifest at {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"cannot read the manifest {p}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{p} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ManifestError(f"{p}: expected a JSON object at the top, got {type(data).__name__}")
    base = p.resolve().parent
    name = _str(data, "name", f"manifest {p}")
    description = _str(data, "description", f"manifest {p}", required=False)
    source = _str(data, "source", f"manifest {p}", required=False)

    raw_shapes = data.get("shapes")
    if not isinstance(raw_shapes, dict) or not raw_shapes:
        raise ManifestError(f"manifest {p}: 'shapes' must be a non-empty object of name -> entry")
    shapes: dict[str, ShapeEntry] = {}
    for sname, entry in raw_shapes.items():
        where = f"manifest {p}, shape {sname!r}"
        if not isinstance(entry, dict):
            raise ManifestError(f"{where} must be an object with a 'mesh' key, got {entry!r}")
        if "mesh" not in entry:
            raise ManifestError(f"{where} has no 'mesh' key")
        mesh = _file(base, entry["mesh"], f"{where}: 'mesh'", check_files)
        sym = entry.get("symmetry")
        symmetry = None if sym is None else _file(base, sym, f"{where}: 'symmetry'", check_files)
        shapes[sname] = ShapeEntry(sname, mesh, symmetry)

    raw_pairs = data.get("pairs")
    if not isinstance(raw_pairs, list):
        raise ManifestError(f"manifest {p}: 'pairs' must be a list, got {type(raw_pairs).__name__}")
    known_keys = {"source", "target", "ground_truth", "ground_truth_symmetric", "transformation", "strength"}
    pairs: list[PairEntry] = []
    for i, entry in enumerate(raw_pairs):
        where = f"manifest {p}, pair {i}"
        if not isinstance(entry, dict):
            raise ManifestError(f"{where} must be an object, got {entry!r}")
        ends = []
        for key in ("source", "target"):
            ref = _str(entry, key, where)
            if ref not in shapes:
                raise ManifestError(f"{where}: {key!r} names the shape {ref!r}, which 'shapes' does not list")
            ends.append(shapes[ref])
        where = f"manifest {p}, pair {i} ({ends[0].name}->{ends[1].name})"
        if "ground_truth" not in entry:
            raise ManifestError(f"{where} has no 'ground_truth' key (a map file or \"identity\")")
        gt_raw = entry["ground_truth"]
        gt: Path | Literal["identity"] = IDENTITY if gt_raw == IDENTITY else \
            _file(base, gt_raw, f"{where}: 'ground_truth'", check_files)
        gts_raw = entry.get("ground_truth_symmetric")
        gts = None if gts_raw is None else _file(base, gts_raw, f"{where}: 'ground_truth_symmetric'", check_files)
        strength = entry.get("strength")
        if strength is not None and (not isinstance(strength, int) or isinstance(strength, bool)):
            raise ManifestError(f"{where}: 'strength' must be an integer or null, got {strength!r}")
        transformation = _str(entry, "transformation", where, required=False)
        extra = {k: v for k, v in entry.items() if k not in known_keys}
        pairs.append(PairEntry(ends[0], ends[1], gt, gts, transformation, strength, extra))
    return Manifest(name, description, source, p.resolve(), shapes, tuple(pairs))


def _read_map(path: Path) -> NDArray[np.int64]:
    """Read a vertex map with :func:`hiercorr.mapfiles.read_vertex_map`, as a ManifestError."""
    from hiercorr.mapfiles import read_vertex_map

    try:
        return np.asarray(read_vertex_map(path), dtype=np.int64)
    except HiercorrError as exc:
        raise ManifestError(f"cannot read the vertex map {path}: {exc}") from None


def pair_ground_truth(pair: PairEntry, n_source: int,
                      n_target: int | None = None) -> tuple[NDArray[np.int64], NDArray[np.int64] | None]:
    """The ground-truth map of a pair and its symmetric flip.

    Parameters
    ----------
    pair : PairEntry
    n_source : int
        Vertices of the source mesh (the length of the maps).
    n_target : int, optional
        Vertices of the target mesh; when given, map values are checked against it.

    Returns
    -------
    truth : (n_source,) int64
        Image of each source vertex on the target, -1 unknown (``arange`` for "identity").
    symmetric : (n_source,) int64 or None
        The pair's ``ground_truth_symmetric`` map if given, else ``sym[truth]`` from the
        target's symmetry map (-1 where unknown), else None.

    Raises
    ------
    ManifestError
        If a map has the wrong length or values outside the target.
    """
    if pair.ground_truth == IDENTITY:
        truth = np.arange(n_source, dtype=np.int64)
    else:
        truth = _read_map(Path(pair.ground_truth))
    _check_map(truth, n_source, n_target, f"ground truth of {pair.label}")
    symmetric: NDArray[np.int64] | None = None
    if pair.ground_truth_symmetric is not None:
        symmetric = _read_map(pair.ground_truth_symmetric)
        _check_map(symmetric, n_source, n_target, f"symmetric ground truth of {pair.label}")
    elif pair.target.symmetry is not None:
        sym = _read_map(pair.target.symmetry)
        if n_target is not None:
            _check_map(sym, n_target, n_target, f"symmetry map of {pair.target.name}")
        if truth.size and truth.max() >= sym.size:
            raise ManifestError(
                f"the symmetry map of {pair.target.name} has {sym.size} entries, but the ground truth "
                f"of {pair.label} points at vertex {int(truth.max())}"
            )
        symmetric = np.where(truth >= 0, sym[np.maximum(truth, 0)], -1)
    return truth, symmetric


def _check_map(m: NDArray[np.int64], n: int, n_target: int | None, what: str) -> None:
    if m.size != n:
        raise ManifestError(f"the {what} has {m.size} entries, expected one per source vertex ({n})")
    if n_target is not None and m.size and m.max() >= n_target:
        raise ManifestError(f"the {what} points at vertex {int(m.max())}, but the target has {n_target}")
