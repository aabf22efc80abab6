"""Vertex-map files (ground truth, symmetry and dense maps): ``#`` header lines, then one
0-based vertex id a line, ``-1`` for unknown.
"""

from __future__ import annotations

import gzip
import logging
import os
import zlib
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._arrays import readonly
from .errors import InvalidMeshError, MeshIOError
from .fileio import atomic_write_text

__all__ = [
    "read_vertex_map",
    "write_vertex_map",
]

log = logging.getLogger(__name__)
# ---------------------------------------------------------------------------------------------
# vertex map files
# ---------------------------------------------------------------------------------------------
def read_vertex_map(path: str | os.PathLike[str], *, n_vertices: int | None = None) -> NDArray[np.int64]:
    """Read a vertex map file: ``#`` header lines, then one 0-based int per line, -1 unknown.

    Parameters
    ----------
    path : str or path-like
        The map file (``.txt``; ``.gz`` compressed files are accepted too).
    n_vertices : int, optional
        If given, the number of lines the map must have.

    Returns
    -------
    (n,) int64, read-only
        Line ``i`` is the image of vertex ``i``; ``-1`` means unknown.

    Raises
    ------
    MeshIOError
        If the file is missing or a folder, holds anything but integers >= -1 after the header,
        is empty, or has not ``n_vertices`` lines.
    """
    p = Path(path)
    if not p.exists():
        raise MeshIOError(f"{p}: no such vertex map file")
    if p.is_dir():
        raise MeshIOError(f"{p}: is a folder, expected a vertex map file")
    try:
        data = p.read_bytes()
        if p.suffix.lower() == ".gz":
            data = gzip.decompress(data)
        text = data.decode("utf-8")
    except (OSError, EOFError, zlib.error, UnicodeDecodeError) as exc:
        raise MeshIOError(f"{p}: cannot read the vertex map file: {exc}") from None
    lines = [ln.strip() for ln in text.splitlines()]
    body = [ln for ln in lines if ln and not ln.startswith("#")]
    if not body:
        raise MeshIOError(f"{p}: the vertex map file holds no entries")
    try:
        values = np.array([int(ln) for ln in body], dtype=np.int64)
    except ValueError:
        bad = next(ln for ln in body if not ln.lstrip("-").isdigit())
        raise MeshIOError(
            f"{p}: bad vertex map line {bad[:40]!r}: expected one integer per line"
        ) from None
    if values.min() < -1:
        raise MeshIOError(
            f"{p}: vertex map entries must be 0-based vertex indices or -1 (unknown), got "
            f"{int(values.min())}"
        )
    if n_vertices is not None and values.size != n_vertices:
        raise MeshIOError(f"{p}: the vertex map has {values.size} entries, expected {n_vertices}")
    return readonly(values)


def write_vertex_map(values: ArrayLike, path: str | os.PathLike[str], *, header: str = "",
                     force: bool = False) -> Path:
    """Write a vertex map in the format of :func:`read_vertex_map`, atomically.

    Parameters
    ----------
    values : (n,) array_like of int
        Image of each vertex, or -1 for unknown.
    path : str or path-like
        Target file.
    header : str, optional
        Text for the ``#`` header lines (one per line of the text).
    force : bool, default False
        Overwrite an existing file.

    Returns
    -------
    Path

    Raises
    ------
    InvalidMeshError
        If ``values`` is not a 1-D integer array with entries >= -1.
    OutputExistsError
        If the file exists and ``force`` is False.
    """
    arr = np.asarray(values)
    if arr.ndim != 1 or arr.dtype.kind not in "iu" or (arr.size and arr.min() < -1):
        raise InvalidMeshError(
            f"a vertex map must be a 1-D array of ints >= -1, got shape {arr.shape} dtype {arr.dtype}"
        )
    head = "".join(f"# {ln}\n" for ln in header.splitlines())
    body = "\n".join(map(str, arr.astype(np.int64).tolist()))
    return atomic_write_text(Path(path), head + body + ("\n" if arr.size else ""), force=force)
