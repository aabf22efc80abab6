"""Reading, writing, cleaning and simplifying meshes, with maps back to the input vertices.

Formats: OFF, PLY, OBJ and STL, each also gzip-compressed (``.off.gz`` ...).

* PLY and STL are read and written through Open3D. Open3D's silent failures (it returns an
  empty or partial mesh and prints a warning) are turned into :class:`MeshIOError` by checking
  the file's own header before and the counts after reading.
* OFF and OBJ are parsed and written here with numpy, because Open3D's readers for them are
  not fit for correspondence work: its OFF reader stores coordinates as float32 and returns a
  partial mesh from a truncated file, its OBJ reader reorders the vertices, and its writers
  keep only six significant digits. Ours round-trip float64 coordinates and vertex order
  exactly.
* STL stores each triangle with its own three corners (float32) and no vertex ids: after
  reading, exactly coincident corners are merged (in order of first appearance) so that the
  mesh is indexed again. Unreferenced vertices and the original vertex order are lost.

Every cleaning and simplification step returns a :class:`VertexMap` that links the output
mesh's vertices with the input's, so that correspondences found on a processed mesh can be
reported on the user's mesh.
"""

from __future__ import annotations

import gzip
import logging
import os
import tempfile
import zlib
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from ._arrays import readonly, set_frozen
from .errors import InvalidMeshError, MeshIOError
from .fileio import atomic_write_bytes, atomic_write_text, check_writable
from .mesh import Mesh
from .params import check_int

__all__ = [
    "SUPPORTED_EXTENSIONS",
    "read_mesh",
    "write_mesh",
    "VertexMap",
    "clean_mesh",
    "largest_component",
    "simplify_mesh",
    "read_vertex_map",
    "write_vertex_map",
]

log = logging.getLogger(__name__)

_BASE_EXTENSIONS = (".off", ".ply", ".obj", ".stl")
SUPPORTED_EXTENSIONS: tuple[str, ...] = _BASE_EXTENSIONS + tuple(e + ".gz" for e in _BASE_EXTENSIONS)
"""File name endings that :func:`read_mesh` and :func:`write_mesh` accept."""


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------
def _o3d():  # noqa: ANN202 - the module
    import open3d as o3d

    return o3d


@contextmanager
def _quiet_open3d() -> Iterator[None]:
    """Silence Open3D's warnings (which it prints to stdout) for the duration of the block."""
    o3d = _o3d()
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        yield


def _split_extension(path: Path) -> tuple[str, bool]:
    """Return the inner extension (``.off`` ...) and whether the file is gzip-compressed."""
    suffixes = [s.lower() for s in path.suffixes]
    gz = bool(suffixes) and suffixes[-1] == ".gz"
    inner = suffixes[-2] if gz and len(suffixes) >= 2 else (suffixes[-1] if suffixes and not gz else "")
    if inner not in _BASE_EXTENSIONS:
        raise MeshIOError(
            f"{path}: unsupported mesh file extension {''.join(path.suffixes[-2:]) or '(none)'!r}; "
            f"expected one of {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    return inner, gz


def _make_mesh(path: Path, vertices: ArrayLike, faces: ArrayLike) -> Mesh:
    try:
        return Mesh(vertices, faces)
    except InvalidMeshError as exc:
        raise InvalidMeshError(f"{path}: {exc}") from None


def _text_lines(path: Path, data: bytes, kind: str) -> list[str]:
    """Decode ``data`` as text and return its lines with comments and blank lines removed."""
    if b"\x00" in data[:4096]:
        raise MeshIOError(f"{path}: not a text {kind} file (binary content); the file is garbage "
                          f"or a binary variant that is not supported")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        try:
            text = data.decode("latin-1")
        except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes every byte
            raise MeshIOError(f"{path}: not a text {kind} file") from None
    lines = (ln.split("#", 1)[0].strip() for ln in text.splitlines())
    return [ln for ln in lines if ln]


def _merge_duplicate_vertices(
    vertices: NDArray[np.float64],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Group exactly equal vertex positions, numbering the groups by first appearance.

    Parameters
    ----------
    vertices : (n, 3) float64

    Returns
    -------
    keep : (k,) int64
        The first input vertex of each group, increasing.
    new_of_old : (n,) int64
        The group of each input vertex.
    """
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return first[order].astype(np.int64), rank[inverse].astype(np.int64)


def _triangulate(polygons: list[list[int]]) -> NDArray[np.int64]:
    """Fan-triangulate polygons given as lists of vertex indices; (m, 3) int64."""
    sizes = np.fromiter((len(p) for p in polygons), dtype=np.int64, count=len(polygons))
    if sizes.size and np.all(sizes == 3):
        return np.asarray(polygons, dtype=np.int64).reshape(-1, 3)
    tris: list[tuple[int, int, int]] = []
    for p in polygons:
        tris.extend((p[0], p[k], p[k + 1]) for k in range(1, len(p) - 1))
    return np.asarray(tris, dtype=np.int64).reshape(-1, 3)


# ---------------------------------------------------------------------------------------------
# format readers: each takes the (decompressed) bytes or a real file and returns arrays
# ---------------------------------------------------------------------------------------------
def _read_off(path: Path, data: bytes) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    lines = _text_lines(path, data, "OFF")
    if not lines:
        raise InvalidMeshError(f"{path}: the file is empty (no header, vertices or faces)")
    head = lines[0].split()
    keyword = head[0]
    if keyword.upper() not in ("OFF", "COFF", "NOFF", "CNOFF"):
        if keyword.upper().endswith("OFF"):
            raise MeshIOError(f"{path}: OFF variant {keyword!r} is not supported; expected 'OFF'")
        raise MeshIOError(f"{path}: not an OFF file: expected the header 'OFF', got {keyword[:40]!r}")
    rest = head[1:]
    pos = 1
    if not rest:
        if len(lines) < 2:
            raise MeshIOError(f"{path}: truncated OFF file: the counts line is missing")
        rest = lines[1].split()
        pos = 2
    try:
        nv, nf = int(rest[0]), int(rest[1])
    except (ValueError, IndexError):
        raise MeshIOError(
            f"{path}: bad OFF counts line: expected '<n_vertices> <n_faces> <n_edges>', "
            f"got {' '.join(rest)[:60]!r}"
        ) from None
    if nv < 0 or nf < 0:
        raise MeshIOError(f"{path}: bad OFF counts: expected non-negative numbers, got {nv} {nf}")
    body = lines[pos:]
    if len(body) < nv + nf:
        n_vl = min(len(body), nv)
        raise MeshIOError(
            f"{path}: truncated OFF file: the header announces {nv} vertices and {nf} faces, "
            f"found {n_vl} vertex lines and {max(0, len(body) - nv)} face lines"
        )
    try:
        vertices = np.array([ln.split()[:3] for ln in body[:nv]], dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise MeshIOError(
            f"{path}: bad OFF vertex lines: expected three numbers per vertex line"
        ) from None
    polys: list[list[int]] = []
    try:
        for i, ln in enumerate(body[nv:nv + nf]):
            tok = ln.split()
            k = int(tok[0])
            if k < 3 or len(tok) < k + 1:
                raise MeshIOError(
                    f"{path}: bad or truncated OFF face line {i}: expected a count >= 3 and "
                    f"that many indices, got {ln[:60]!r}"
                )
            polys.append([int(t) for t in tok[1:k + 1]])
    except ValueError:
        raise MeshIOError(f"{path}: bad OFF face line {i}: expected integers, got {ln[:60]!r}") from None
    faces = _triangulate(polys) if polys else np.zeros((0, 3), dtype=np.int64)
    return vertices, faces


def _read_obj(path: Path, data: bytes) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    lines = _text_lines(path, data, "OBJ")
    if not lines:
        raise InvalidMeshError(f"{path}: the file is empty (no vertices or faces)")
    vlines = [ln for ln in lines if ln.startswith("v ") or ln.startswith("v\t")]
    flines = [ln for ln in lines if ln.startswith("f ") or ln.startswith("f\t")]
    known = ("v", "vt", "vn", "vp", "f", "l", "p", "g", "o", "s", "usemtl", "mtllib", "cstype",
             "deg", "curv", "surf", "parm", "end")
    unknown = [ln for ln in lines[:200] if ln.split()[0] not in known]
    if unknown and not vlines:
        raise MeshIOError(f"{path}: not an OBJ file: unexpected line {unknown[0][:60]!r}")
    try:
        vertices = np.array([ln.split()[1:4] for ln in vlines], dtype=np.float64).reshape(-1, 3)
    except ValueError:
        raise MeshIOError(f"{path}: bad OBJ vertex line: expected 'v x y z'") from None
    n = vertices.shape[0]
    polys: list[list[int]] = []
    try:
        for ln in flines:
            idx = [int(t.split("/", 1)[0]) for t in ln.split()[1:]]
            if len(idx) < 3:
                raise MeshIOError(f"{path}: bad OBJ face line {ln[:60]!r}: fewer than 3 vertices")
            polys.append(idx)
    except ValueError:
        raise MeshIOError(f"{path}: bad OBJ face line {ln[:60]!r}: expected vertex indices") from None
    if not polys:
        return vertices, np.zeros((0, 3), dtype=np.int64)
    faces = _triangulate(polys)
    if np.any(faces == 0):
        raise MeshIOError(f"{path}: bad OBJ face: index 0 (OBJ indices start at 1)")
    # 1-based positive indices, negative ones count back from the end of the vertex list
    # (relative to the whole list, which is right for files whose faces follow all vertices).
    faces = np.where(faces > 0, faces - 1, faces + n)
    return vertices, faces


def _read_ply_header(path: Path, data: bytes) -> tuple[int, int]:
    """Return the vertex and face counts announced by a PLY header."""
    if not data.startswith(b"ply"):
        raise MeshIOError(f"{path}: not a PLY file: expected the magic 'ply', got {data[:8]!r}")
    end = data.find(b"end_header", 0, 1 << 16)
    if end < 0:
        raise MeshIOError(f"{path}: truncated or corrupt PLY file: no 'end_header' line")
    nv = nf = 0
    for ln in data[:end].decode("latin-1").splitlines():
        tok = ln.split()
        if len(tok) == 3 and tok[0] == "element":
            try:
                count = int(tok[2])
            except ValueError:
                raise MeshIOError(f"{path}: bad PLY header line {ln!r}") from None
            if tok[1] == "vertex":
                nv = count
            elif tok[1] == "face":
                nf = count
    return nv, nf


def _read_with_open3d(path: Path, real: Path, kind: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    o3d = _o3d()
    try:
        with _quiet_open3d():
            m = o3d.io.read_triangle_mesh(str(real), enable_post_processing=False)
    except Exception as exc:  # Open3D raises RuntimeError / UnicodeDecodeError on garbage
        raise MeshIOError(f"{path}: Open3D could not read the {kind} file: {exc}") from None
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.triangles, dtype=np.int64)


def _read_ply(path: Path, real: Path, data: bytes) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    nv, nf = _read_ply_header(path, data)
    if nv == 0:
        raise InvalidMeshError(f"{path}: the mesh is empty: the PLY header announces 0 vertices")
    if nf == 0:
        raise InvalidMeshError(
            f"{path}: the mesh has {nv} vertices but no faces: expected a triangle mesh, got a "
            "point cloud"
        )
    v, f = _read_with_open3d(path, real, "PLY")
    if v.shape[0] != nv or f.shape[0] < nf:
        raise MeshIOError(
            f"{path}: truncated or corrupt PLY file: the header announces {nv} vertices and "
            f"{nf} faces, Open3D read {v.shape[0]} vertices and {f.shape[0]} triangles"
        )
    return v, f


def _read_stl(path: Path, real: Path, data: bytes) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    ascii_stl = data.lstrip()[:5].lower() == b"solid" and b"facet" in data[:4096]
    if not ascii_stl:
        if len(data) < 84:
            raise MeshIOError(f"{path}: truncated or not an STL file: {len(data)} bytes, a binary "
                              "STL has at least 84")
        n_tri = int(np.frombuffer(data[80:84], dtype="<u4")[0])
        if n_tri == 0:
            raise InvalidMeshError(f"{path}: the mesh is empty: the STL file holds 0 triangles")
        if len(data) != 84 + 50 * n_tri:
            raise MeshIOError(
                f"{path}: truncated or corrupt binary STL file: {n_tri} triangles need "
                f"{84 + 50 * n_tri} bytes, the file has {len(data)}"
            )
    v, f = _read_with_open3d(path, real, "STL")
    if v.shape[0] == 0 or f.shape[0] == 0:
        raise MeshIOError(f"{path}: Open3D read no triangles from the STL file (corrupt file?)")
    keep, new_of_old = _merge_duplicate_vertices(v)
    return v[keep], new_of_old[f]


# ---------------------------------------------------------------------------------------------
# public reading and writing
# ---------------------------------------------------------------------------------------------
def read_mesh(path: str | os.PathLike[str]) -> Mesh:
    """Read a triangle mesh from an OFF, PLY, OBJ or STL file, optionally gzip-compressed.

    Parameters
    ----------
    path : str or path-like
        A file whose name ends in one of :data:`SUPPORTED_EXTENSIONS`.

    Returns
    -------
    Mesh
        Vertices in file order (STL: merged corners in order of first appearance); polygons
        are fan-triangulated.

    Raises
    ------
    MeshIOError
        If the file is missing, a folder, has an unsupported extension, or its content is
        unreadable, truncated or garbage.
    InvalidMeshError
        If the file is empty, holds points but no faces, or its arrays do not make a valid mesh
        (NaN coordinates, face indices out of range).
    """
    p = Path(path)
    inner, gz = _split_extension(p)
    if not p.exists():
        raise MeshIOError(f"{p}: no such file")
    if p.is_dir():
        raise MeshIOError(f"{p}: is a folder, expected a mesh file")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MeshIOError(f"{p}: cannot read the file: {exc.strerror or exc}") from None
    if gz:
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as exc:
            raise MeshIOError(f"{p}: not a valid gzip file: {exc}") from None
    if not data.strip():
        raise InvalidMeshError(f"{p}: the file is empty: expected a triangle mesh")
    if inner == ".off":
        v, f = _read_off(p, data)
    elif inner == ".obj":
        v, f = _read_obj(p, data)
    else:
        with tempfile.TemporaryDirectory(prefix="hiercorr-") as tmp:
            real = p
            if gz:
                real = Path(tmp) / f"mesh{inner}"
                real.write_bytes(data)
            reader = _read_ply if inner == ".ply" else _read_stl
            v, f = reader(p, real, data)
    mesh = _make_mesh(p, v, f)
    log.debug("read %s: %d vertices, %d faces", p, mesh.n_vertices, mesh.n_faces)
    return mesh


def _format_rows(fmt: str, rows: NDArray) -> str:
    """Format each row of a 2-D array with ``fmt`` (one line per row)."""
    if rows.shape[0] == 0:
        return ""
    return (("\n".join([fmt] * rows.shape[0]) % tuple(rows.ravel().tolist())) + "\n")


def _off_bytes(mesh: Mesh) -> bytes:
    tri = np.column_stack([np.full(mesh.n_faces, 3, dtype=np.int64), mesh.faces])
    text = (f"OFF\n{mesh.n_vertices} {mesh.n_faces} 0\n"
            + _format_rows("%.17g %.17g %.17g", mesh.vertices)
            + _format_rows("%d %d %d %d", tri))
    return text.encode("ascii")


def _obj_bytes(mesh: Mesh) -> bytes:
    text = (f"# written by hiercorr\n# {mesh.n_vertices} vertices, {mesh.n_faces} faces\n"
            + _format_rows("v %.17g %.17g %.17g", mesh.vertices)
            + _format_rows("f %d %d %d", mesh.faces + 1))
    return text.encode("ascii")


def _open3d_bytes(mesh: Mesh, inner: str) -> bytes:
    o3d = _o3d()
    m = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.array(mesh.vertices)),
        o3d.utility.Vector3iVector(np.array(mesh.faces, dtype=np.int32)),
    )
    if inner == ".stl":
        m.compute_triangle_normals()  # STL stores a normal per facet
    with tempfile.TemporaryDirectory(prefix="hiercorr-") as tmp:
        real = Path(tmp) / f"mesh{inner}"
        with _quiet_open3d():
            ok = o3d.io.write_triangle_mesh(
                str(real), m, write_ascii=False, compressed=False, write_vertex_normals=False,
                write_vertex_colors=False, write_triangle_uvs=False,
            )
        if not ok or not real.exists():
            raise MeshIOError(f"Open3D could not write a {inner} file")
        return real.read_bytes()


def write_mesh(mesh: Mesh, path: str | os.PathLike[str], *, force: bool = False) -> Path:
    """Write ``mesh`` to an OFF, PLY, OBJ or STL file (gzip-compressed for ``.gz``), atomically.

    OFF and OBJ are text with 17 significant digits and PLY is binary float64, so these round
    trips through :func:`read_mesh` give back the same vertices (order and values) and faces.
    STL is binary float32 without vertex ids: coordinates are rounded and unreferenced
    vertices are lost.

    Parameters
    ----------
    mesh : Mesh
        The mesh to write.
    path : str or path-like
        Target file; its name must end in one of :data:`SUPPORTED_EXTENSIONS`.
    force : bool, default False
        Overwrite an existing file.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    OutputExistsError
        If the file exists and ``force`` is False.
    MeshIOError
        If the extension is not supported or the file cannot be written.
    """
    p = Path(path)
    inner, gz = _split_extension(p)
    check_writable(p, force)
    if inner == ".off":
        data = _off_bytes(mesh)
    elif inner == ".obj":
        data = _obj_bytes(mesh)
    else:
        data = _open3d_bytes(mesh, inner)
    if gz:
        data = gzip.compress(data, compresslevel=6, mtime=0)
    atomic_write_bytes(p, data, force=force)
    log.debug("wrote %s: %d vertices, %d faces", p, mesh.n_vertices, mesh.n_faces)
    return p


# ---------------------------------------------------------------------------------------------
# vertex maps
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class VertexMap:
    """A processed mesh and the maps between its vertices and those of the input mesh.

    Parameters
    ----------
    mesh : Mesh
        The output mesh (``n_out`` vertices).
    to_input : (n_out,) array_like of int
        For each output vertex, an input vertex: the one it came from, or the nearest one for
        a new vertex.
    from_input : (n_in,) array_like of int
        For each input vertex, the output vertex it became, or the nearest output vertex if it
        was removed.
    report : dict of str to int
        What was removed, e.g. ``{"duplicate_vertices": 2, "degenerate_faces": 1}``.

    Raises
    ------
    InvalidMeshError
        If the maps have the wrong shape or point outside the meshes.
    """

    mesh: Mesh
    to_input: NDArray[np.int64]
    from_input: NDArray[np.int64]
    report: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        to_in = np.asarray(self.to_input)
        from_in = np.asarray(self.from_input)
        if to_in.ndim != 1 or to_in.shape[0] != self.mesh.n_vertices:
            raise InvalidMeshError(
                f"to_input must have shape ({self.mesh.n_vertices},) (one entry per output "
                f"vertex), got {to_in.shape}"
            )
        if from_in.ndim != 1 or from_in.shape[0] == 0:
            raise InvalidMeshError(f"from_input must have shape (n_in,) with n_in >= 1, got {from_in.shape}")
        for name, arr, n in (("to_input", to_in, from_in.shape[0]),
                             ("from_input", from_in, self.mesh.n_vertices)):
            if arr.dtype.kind not in "iu":
                raise InvalidMeshError(f"{name} must hold integers, got dtype {arr.dtype}")
            if arr.size and (arr.min() < 0 or arr.max() >= n):
                raise InvalidMeshError(
                    f"{name} must hold indices in [0, {n - 1}], got values in "
                    f"[{int(arr.min())}, {int(arr.max())}]"
                )
        set_frozen(self, "to_input", readonly(to_in, np.int64))
        set_frozen(self, "from_input", readonly(from_in, np.int64))
        set_frozen(self, "report", {str(k): int(v) for k, v in dict(self.report).items()})

    @property
    def n_input(self) -> int:
        """Number of vertices of the input mesh."""
        return int(self.from_input.shape[0])

    @classmethod
    def identity(cls, mesh: Mesh) -> "VertexMap":
        """The map of a step that changed nothing."""
        ids = np.arange(mesh.n_vertices, dtype=np.int64)
        return cls(mesh=mesh, to_input=ids, from_input=ids, report={})

    def compose(self, other: "VertexMap") -> "VertexMap":
        """Chain this map (input -> ``self.mesh``) with ``other`` (``self.mesh`` -> its mesh).

        Returns
        -------
        VertexMap
            The map from this map's input to ``other.mesh``; the reports are added up.

        Raises
        ------
        InvalidMeshError
            If ``other`` does not start from a mesh with ``self.mesh.n_vertices`` vertices.
        """
        if other.n_input != self.mesh.n_vertices:
            raise InvalidMeshError(
                f"cannot compose vertex maps: the second map starts from a mesh with "
                f"{other.n_input} vertices, the first ends on one with {self.mesh.n_vertices}"
            )
        report = dict(self.report)
        for k, v in other.report.items():
            report[k] = report.get(k, 0) + v
        return VertexMap(
            mesh=other.mesh,
            to_input=self.to_input[other.to_input],
            from_input=other.from_input[self.from_input],
            report=report,
        )


def _nearest(points: NDArray[np.float64], queries: NDArray[np.float64]) -> NDArray[np.int64]:
    """Index into ``points`` of the nearest point to each query; (q,) int64.

    Near-ties (within 1e-9 of the points' extent, as when decimation puts a vertex at an edge's
    midpoint) go to the smaller index, so the map does not depend on rounding noise (and so
    not on the units or the position of the mesh).
    """
    k = min(2, points.shape[0])
    dist, idx = cKDTree(points).query(queries, k=k)
    if k == 1:
        return np.asarray(idx, dtype=np.int64).reshape(-1)
    extent = float(np.ptp(points, axis=0).max()) if points.size else 1.0
    tie = (dist[:, 1] - dist[:, 0]) <= 1e-9 * max(extent, np.finfo(float).tiny)
    best = np.where(tie, np.minimum(idx[:, 0], idx[:, 1]), idx[:, 0])
    return np.asarray(best, dtype=np.int64)


def _submesh_map(mesh: Mesh, vertices: NDArray[np.float64], faces: NDArray[np.int64],
                 rep_of_input: NDArray[np.int64], report: dict[str, int]) -> VertexMap:
    """Keep the vertices that ``faces`` references, renumbered in input order.

    ``rep_of_input`` sends each input vertex to its representative input vertex (itself, or
    the vertex it was merged into); ``faces`` index input vertices (representatives only).
    """
    n = mesh.n_vertices
    used = np.zeros(n, dtype=bool)
    used[faces.ravel()] = True
    kept = np.flatnonzero(used).astype(np.int64)
    new_id = np.full(n, -1, dtype=np.int64)
    new_id[kept] = np.arange(kept.size)
    if kept.size == 0:
        raise InvalidMeshError("no face is left after cleaning: the mesh is entirely degenerate")
    out = _make_mesh(Path("<mesh>"), vertices[kept], new_id[faces])
    from_input = new_id[rep_of_input]
    lost = from_input < 0
    if lost.any():
        from_input[lost] = _nearest(out.vertices, mesh.vertices[lost])
    return VertexMap(mesh=out, to_input=kept, from_input=from_input, report=report)


def clean_mesh(mesh: Mesh) -> VertexMap:
    """Merge duplicated vertices and drop degenerate, duplicated faces and unreferenced vertices.

    Steps, in order: vertices with exactly equal coordinates are merged into the first of them;
    faces with a repeated vertex index or zero area (area <= 1e-14 times the squared bounding
    box diagonal) are dropped; faces over the same vertex set as an earlier face are dropped;
    vertices that no face references are dropped. The kept vertices keep their input order.

    Parameters
    ----------
    mesh : Mesh
        The input mesh (not modified).

    Returns
    -------
    VertexMap
        ``report`` counts ``duplicate_vertices``, ``degenerate_faces``, ``duplicate_faces`` and
        ``unreferenced_vertices``. A merged vertex maps to the kept one; a dropped vertex to
        the nearest kept vertex.

    Raises
    ------
    InvalidMeshError
        If no face is left.
    """
    v = mesh.vertices
    keep, group = _merge_duplicate_vertices(v)
    rep = keep[group]  # representative input vertex of each input vertex
    faces = rep[mesh.faces]
    n_dup_v = mesh.n_vertices - keep.size

    repeated = ((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2])
                | (faces[:, 2] == faces[:, 0]))
    p = v[faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    degenerate = repeated | (area <= 1e-14 * mesh.bbox_diagonal ** 2)
    faces = faces[~degenerate]

    _, first = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    unique_faces = np.zeros(faces.shape[0], dtype=bool)
    unique_faces[first] = True
    n_dup_f = int((~unique_faces).sum())
    faces = faces[unique_faces]

    referenced = np.zeros(mesh.n_vertices, dtype=bool)
    referenced[faces.ravel()] = True
    n_unref = int(keep.size - referenced[keep].sum())
    report = {
        "duplicate_vertices": int(n_dup_v),
        "degenerate_faces": int(degenerate.sum()),
        "duplicate_faces": n_dup_f,
        "unreferenced_vertices": n_unref,
    }
    result = _submesh_map(mesh, v, faces, rep, report)
    if any(report.values()):
        log.info("clean_mesh: %s", report)
    return result


def largest_component(mesh: Mesh) -> VertexMap:
    """Keep the connected component of largest area.

    Parameters
    ----------
    mesh : Mesh
        The input mesh (not modified).

    Returns
    -------
    VertexMap
        ``report`` counts ``dropped_components``, ``dropped_vertices`` and ``dropped_faces``;
        a dropped vertex maps to the nearest kept vertex.
    """
    labels = mesh.components
    if mesh.n_components == 1:
        return VertexMap.identity(mesh)
    face_keep = labels[mesh.faces[:, 0]] == 0
    faces = mesh.faces[face_keep]
    ids = np.arange(mesh.n_vertices, dtype=np.int64)
    report = {
        "dropped_components": mesh.n_components - 1,
        "dropped_vertices": int((labels != 0).sum()),
        "dropped_faces": int((~face_keep).sum()),
    }
    log.info("largest_component: %s", report)
    return _submesh_map(mesh, mesh.vertices, faces, ids, report)


SIMPLIFY_TOLERANCE = 0.10
"""Relative distance of :func:`simplify_mesh`'s vertex count from its target within which one
decimation pass is accepted. The face budget from Euler's formula lands within 0.1 % on closed
TOSCA shapes (cat0 27,894 -> 10,002 vertices at a 10,000 target); a second, corrected pass runs
only when the first misses by more than this (the old loop ran up to six passes to reach 2 %:
a quadric decimation of cat0 costs 0.55 s, a tenth of its preparation)."""


def _face_budget(mesh: Mesh, target: int) -> int:
    """Triangles that a mesh of ``target`` vertices with ``mesh``'s topology has (Euler).

    ``V - E + F = chi`` and ``2 E = 3 F + B`` (``B`` boundary edges) give
    ``F = 2 V - 2 chi - B``; ``chi`` is kept by decimation and the boundary, a curve, shrinks
    with the square root of the vertex ratio.
    """
    f = mesh.faces
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    keys = e[:, 0] * np.int64(mesh.n_vertices) + e[:, 1]
    _, counts = np.unique(keys[e[:, 0] != e[:, 1]], return_counts=True)
    chi = mesh.n_vertices - counts.size + mesh.n_faces
    boundary = int(np.count_nonzero(counts == 1)) * np.sqrt(target / mesh.n_vertices)
    return max(int(round(2 * target - 2 * chi - boundary)), 4)


def simplify_mesh(mesh: Mesh, target_vertices: int) -> VertexMap:
    """Simplify ``mesh`` to about ``target_vertices`` vertices by quadric edge collapse.

    Uses Open3D's ``simplify_quadric_decimation`` (Garland & Heckbert) once, with the face
    budget that Euler's formula gives for the target on the mesh's own topology (Euler
    characteristic, boundary length); only if the vertex count then misses the target by more
    than :data:`SIMPLIFY_TOLERANCE` (10 %) is the budget corrected by the observed ratio and
    the decimation run a second time. Then :func:`clean_mesh` on the result. Deterministic:
    the same mesh gives the same output. Maps are by nearest neighbour: ``to_input`` sends each
    output vertex to the nearest input vertex, ``from_input`` each input vertex to the nearest
    output vertex.

    Parameters
    ----------
    mesh : Mesh
        The input mesh (not modified).
    target_vertices : int
        Wanted number of vertices, >= 4. A mesh already at or under it is returned unchanged
        with identity maps.

    Returns
    -------
    VertexMap
        ``report`` holds ``removed_vertices``.

    Raises
    ------
    ConfigError
        If ``target_vertices`` is not an int >= 4.
    """
    target = check_int("simplify_mesh", "target_vertices", target_vertices, low=4)
    if mesh.n_vertices <= target:
        return VertexMap.identity(mesh)
    o3d = _o3d()
    src = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.array(mesh.vertices)),
        o3d.utility.Vector3iVector(np.array(mesh.faces, dtype=np.int32)),
    )
    budget = _face_budget(mesh, target)
    for attempt in range(2):
        with _quiet_open3d():
            out = src.simplify_quadric_decimation(target_number_of_triangles=budget)
            out.remove_unreferenced_vertices()
        ov = np.asarray(out.vertices, dtype=np.float64)
        of = np.asarray(out.triangles, dtype=np.int64)
        log.debug("simplify_mesh pass %d: %d faces -> %d vertices (target %d)",
                  attempt, budget, ov.shape[0], target)
        if abs(ov.shape[0] - target) <= SIMPLIFY_TOLERANCE * target or ov.shape[0] == 0 or attempt:
            break
        budget = max(int(round(budget * target / ov.shape[0])), 4)
    simplified = _make_mesh(Path("<simplified>"), ov, of)
    cleaned = clean_mesh(simplified)
    out_mesh = cleaned.mesh
    result = VertexMap(
        mesh=out_mesh,
        to_input=_nearest(mesh.vertices, out_mesh.vertices),
        from_input=_nearest(out_mesh.vertices, mesh.vertices),
        report={"removed_vertices": mesh.n_vertices - out_mesh.n_vertices},
    )
    log.info("simplify_mesh: %d -> %d vertices (target %d)", mesh.n_vertices,
             out_mesh.n_vertices, target)
    return result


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
