"""PLY files of BOP models: vertices (with optional normals and colours) and triangle faces.

BOP stores each object model as ``models/obj_NNNNNN.ply`` in millimetres,
ASCII or binary little-endian, with optional ``nx ny nz`` normals,
``red green blue`` colours and texture coordinates (ignored here). A file
without faces is a point cloud. Units are not converted in this module:
the caller scales (see ``bop.py``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import atomic_write
from ..inputs import ascii_header_lines

__all__ = ["PlyData", "read_ply", "write_ply"]

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


@dataclass(frozen=True)
class PlyData:
    """What a PLY file holds, in the file's units.

    Attributes
    ----------
    vertices : (N, 3) float64
    normals : (N, 3) float64 or None
    colors : (N, 3) uint8 or None
    faces : (F, 3) int64 or None (triangles; polygons are fanned)
    """

    vertices: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    faces: np.ndarray | None = None


_MAX_HEADER_BYTES = 1 << 20  # a header of comments longer than this is not a model file
_CHUNK = 65_536  # ASCII rows parsed per block: bounds the temporary Python objects


def _parse_header(fh, path):
    """(format, elements, header line count); elements are [name, count, [(prop, dtype | (n dtype, item dtype))]]."""
    first = fh.readline(64)
    if first.strip() != b"ply":
        raise InputError("not a PLY file (first line is not 'ply')", path=path)
    fmt = None
    elements: list[list] = []
    n_lines = 1
    for n_lines, text in ascii_header_lines(fh, path, "PLY", "'end_header'", _MAX_HEADER_BYTES, first=2):
        words = text.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                count = int(words[2])
            except ValueError:
                count = -1
            if count < 0:
                raise InputError(f"element count must be a non-negative integer, got {words[2]!r}", path=path,
                                 row=n_lines)
            elements.append([words[1], count, []])
        elif words[0] == "property":
            if not elements:
                raise InputError("PLY property before any element", path=path, row=n_lines)
            try:
                if words[1] == "list" and len(words) == 5:
                    prop = (words[4], (_TYPES[words[2]], _TYPES[words[3]]))
                elif len(words) == 3:
                    prop = (words[2], _TYPES[words[1]])
                else:
                    raise KeyError(words[0])
            except (KeyError, IndexError):
                raise InputError(f"unsupported PLY property line: {' '.join(words)!r}", path=path,
                                 row=n_lines) from None
            if prop[0] in [name for name, _ in elements[-1][2]]:
                raise InputError(f"property {prop[0]!r} declared twice", path=path, row=n_lines)
            elements[-1][2].append(prop)
        else:
            raise InputError(f"malformed or unknown PLY header line: {' '.join(words)[:80]!r}", path=path, row=n_lines)
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"unsupported PLY format {fmt!r}", path=path)
    return fmt, elements, n_lines


def _check_counts(elements, fmt, available: int, path) -> None:
    """Refuse element counts the file is too short to hold, before anything is allocated.

    A binary record takes at least its scalar sizes plus its list counts; an
    ASCII one at least one character and a separator per property.
    """
    need = 0
    for name, count, props in elements:
        if count and not props:
            raise InputError(f"element {name!r} has {count} entries but no properties", path=path)
        if fmt == "ascii":
            least = 2 * len(props)
        else:
            least = sum(np.dtype(t[0] if isinstance(t, tuple) else t).itemsize for _, t in props)
        need += count * least
        if need > available:
            raise InputError(f"the header declares {count} {name} entries (at least {need} bytes), but the file "
                             f"has {available} bytes after its header", path=path)


def _fan(idx: np.ndarray) -> np.ndarray:
    """Triangles (n - 2, 3) of a polygon's vertex indices (n,), fanned from its first vertex."""
    if len(idx) < 3:
        return np.zeros((0, 3), dtype=np.int64)
    return np.stack([np.full(len(idx) - 2, idx[0]), idx[1:-1], idx[2:]], axis=1)


def _read_exact(fh, n: int, path) -> bytes:
    buf = fh.read(n)
    if len(buf) != n:
        raise InputError("PLY file is truncated", path=path)
    return buf


def _read_element_binary(fh, count, props, endian, path):
    if all(not isinstance(t, tuple) for _, t in props):
        dtype = np.dtype([(name, endian + t) for name, t in props])
        return np.frombuffer(_read_exact(fh, dtype.itemsize * count, path), dtype=dtype), None
    if count == 0:
        return None, np.zeros((0, 3), dtype=np.int64)
    # Face lists: usually every list has the same length (triangles, 6 texture coordinates): read
    # them as one structured array with the lengths of the first face, and check every count.
    pos = fh.tell()
    fields, lengths = [], []
    for pname, t in props:
        if isinstance(t, tuple):
            n = int(np.frombuffer(_read_exact(fh, np.dtype(t[0]).itemsize, path), endian + t[0])[0])
            _read_exact(fh, np.dtype(t[1]).itemsize * n, path)
            fields += [(f"{pname}__n", endian + t[0]), (pname, endian + t[1], (n,))]
            lengths.append((pname, n))
        else:
            _read_exact(fh, np.dtype(t).itemsize, path)
            fields.append((pname, endian + t))
    fh.seek(pos)
    rec_dtype = np.dtype(fields)
    buf = fh.read(rec_dtype.itemsize * count)
    if len(buf) == rec_dtype.itemsize * count:
        rec = np.frombuffer(buf, dtype=rec_dtype)
        names = dict(lengths)
        key = "vertex_indices" if "vertex_indices" in names else "vertex_index"
        if all(np.all(rec[f"{pname}__n"] == n) for pname, n in lengths) and names.get(key) == 3:
            return None, rec[key].astype(np.int64)
    fh.seek(pos)
    faces = []
    for _ in range(count):
        for pname, t in props:
            if isinstance(t, tuple):
                n = int(np.frombuffer(_read_exact(fh, np.dtype(t[0]).itemsize, path), endian + t[0])[0])
                idx = np.frombuffer(_read_exact(fh, np.dtype(t[1]).itemsize * n, path), endian + t[1])
                if pname in ("vertex_indices", "vertex_index"):
                    faces.append(_fan(idx.astype(np.int64)))
            else:
                _read_exact(fh, np.dtype(t).itemsize, path)
    return None, np.concatenate(faces) if faces else np.zeros((0, 3), dtype=np.int64)


def _ascii_vertices(lines, k: int, path, first_row: int) -> np.ndarray:
    """(len(lines), k) float64 of the first ``k`` numbers of each line, parsed in blocks."""
    out = np.empty((len(lines), k), dtype=np.float64)
    for start in range(0, len(lines), _CHUNK):
        block = [ln.split()[:k] for ln in lines[start:start + _CHUNK]]
        try:
            out[start:start + len(block)] = np.array(block, dtype=np.float64).reshape(len(block), k)
        except ValueError:
            for j, cells in enumerate(block):  # find the row to name
                if len(cells) != k:
                    raise InputError(f"expected {k} values, got {len(cells)}", path=path,
                                     row=first_row + start + j) from None
                try:
                    [float(c) for c in cells]
                except ValueError:
                    raise InputError(f"not a number in {' '.join(cells)[:80]!r}", path=path,
                                     row=first_row + start + j) from None
            raise
    return out


def _ascii_faces(lines, path, first_row: int) -> np.ndarray:
    """(F, 3) int64 triangles of ASCII face lines ``n i1 .. in``; polygons fanned."""
    tri = []
    for j, ln in enumerate(lines):
        try:
            idx = [int(v) for v in ln.split()]
        except ValueError:
            raise InputError("face indices must be integers", path=path, row=first_row + j) from None
        if not idx or idx[0] < 0 or len(idx) < 1 + idx[0]:
            raise InputError("expected a vertex count and that many indices", path=path, row=first_row + j)
        tri.append(_fan(np.asarray(idx[1:1 + idx[0]], dtype=np.int64)))
    return np.concatenate(tri) if tri else np.zeros((0, 3), dtype=np.int64)


def _read_ascii(fh, elements, path, first_row: int):
    try:
        rest = fh.read().decode("ascii").split("\n")
    except UnicodeDecodeError as exc:
        raise InputError(f"byte 0x{exc.object[exc.start]:02x} in an ASCII PLY body", path=path) from None
    vertex, faces = None, None
    row = 0
    for name, count, props in elements:
        lines = rest[row:row + count]
        if len(lines) < count:
            raise InputError("PLY file is truncated", path=path)
        if name == "vertex":
            vals = _ascii_vertices(lines, len(props), path, first_row + row)
            vertex = {pname: vals[:, k] for k, (pname, _) in enumerate(props)}
        elif name == "face":
            faces = _ascii_faces(lines, path, first_row + row)
        row += count
    return vertex, faces


def read_ply(path) -> PlyData:
    """Read a PLY mesh or point cloud (ASCII or binary).

    The element counts of the header are checked against the file's size
    before anything is allocated.

    Raises
    ------
    InputError
        When the file is missing, not PLY, truncated, declares more data than
        it holds, has no x, y, z or a non-finite vertex.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("model file not found", path=path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        fmt, elements, n_header = _parse_header(fh, path)
        _check_counts(elements, fmt, size - fh.tell(), path)
        for name, _, props in elements:
            if name == "vertex" and any(isinstance(t, tuple) for _, t in props):
                raise InputError("vertex element with a list property is not supported", path=path)
        vertex, faces = None, None
        if fmt == "ascii":
            vertex, faces = _read_ascii(fh, elements, path, n_header + 1)
        else:
            endian = "<" if fmt == "binary_little_endian" else ">"
            for name, count, props in elements:
                rec, lists = _read_element_binary(fh, count, props, endian, path)
                if name == "vertex":
                    vertex = {pname: rec[pname] for pname, _ in props}
                elif name == "face":
                    faces = lists
    if vertex is None or not {"x", "y", "z"} <= set(vertex):
        raise InputError("PLY file has no vertex x, y, z", path=path)
    xyz = _stack(vertex, ("x", "y", "z"))
    if not np.isfinite(xyz).all():
        raise InputError(f"vertex {int(np.argmin(np.isfinite(xyz).all(1)))} is not finite", path=path)
    normals = _stack(vertex, ("nx", "ny", "nz")) if {"nx", "ny", "nz"} <= set(vertex) else None
    colors = None
    for keys in (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue")):
        if set(keys) <= set(vertex):
            colors = np.clip(_stack(vertex, keys), 0, 255).astype(np.uint8)
            break
    if faces is not None and len(faces) and (faces.min() < 0 or faces.max() >= len(xyz)):
        raise InputError("PLY face refers to a vertex that does not exist", path=path)
    return PlyData(xyz, normals, colors, faces if faces is not None and len(faces) else None)


def _stack(vertex: dict, keys) -> np.ndarray:
    """(N, len(keys)) float64 of the named vertex properties (one float64 copy, whatever their type)."""
    out = np.empty((len(vertex[keys[0]]), len(keys)), dtype=np.float64)
    for k, key in enumerate(keys):
        out[:, k] = vertex[key]
    return out


def write_ply(path, vertices, normals=None, colors=None, faces=None) -> None:
    """Write a binary little-endian PLY atomically (BOP's format).

    Parameters
    ----------
    vertices : (N, 3) float, in the file's units (BOP: mm)
    normals : (N, 3) float or None
    colors : (N, 3) uint8 or None
    faces : (F, 3) int or None
    """
    v = np.asarray(vertices, dtype=np.float32)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    if colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.empty(len(v), dtype=np.dtype(fields))
    rec["x"], rec["y"], rec["z"] = v[:, 0], v[:, 1], v[:, 2]
    if normals is not None:
        n = np.asarray(normals, dtype=np.float32)
        rec["nx"], rec["ny"], rec["nz"] = n[:, 0], n[:, 1], n[:, 2]
    if colors is not None:
        c = np.asarray(colors, dtype=np.uint8)
        rec["red"], rec["green"], rec["blue"] = c[:, 0], c[:, 1], c[:, 2]
    names = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", "comment units: mm", f"element vertex {len(v)}"]
    header += [f"property {names[t]} {n}" for n, t in fields]
    if faces is not None:
        f = np.asarray(faces, dtype=np.int32)
        header += [f"element face {len(f)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    with atomic_write(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(rec.tobytes())
        if faces is not None:
            frec = np.empty(len(f), dtype=np.dtype([("n", "u1"), ("i", "<i4", (3,))]))
            frec["n"], frec["i"] = 3, f
            fh.write(frec.tobytes())
