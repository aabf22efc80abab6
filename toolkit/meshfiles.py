"""Mesh files: reading, writing, cleaning and simplifying meshes, with maps back to the input vertices.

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
"""

from __future__ import annotations

import gzip
import logging
import os
import tempfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidMeshError, MeshIOError
from .fileio import atomic_write_bytes, check_writable
from .mesh import Mesh, merge_duplicate_vertices

__all__ = [
    "SUPPORTED_EXTENSIONS",
    "read_mesh",
    "write_mesh",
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
        return Mesh(vertices, faces)  # type: ignore[arg-type]  # Mesh converts and validates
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
    keep, new_of_old = merge_duplicate_vertices(v)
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


