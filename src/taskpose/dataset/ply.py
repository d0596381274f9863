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


def _parse_header(fh, path):
    first = fh.readline()
    if first.strip() != b"ply":
        raise InputError("not a PLY file (first line is not 'ply')", path=path)
    fmt = None
    elements: list[list] = []  # [name, count, [(prop name, dtype | (count dtype, item dtype))]]
    while True:
        line = fh.readline()
        if not line:
            raise InputError("PLY header has no 'end_header'", path=path)
        words = line.decode("ascii", "replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property":
            if not elements:
                raise InputError("PLY property before any element", path=path)
            try:
                if words[1] == "list":
                    elements[-1][2].append((words[4], (_TYPES[words[2]], _TYPES[words[3]])))
                else:
                    elements[-1][2].append((words[2], _TYPES[words[1]]))
            except (KeyError, IndexError):
                raise InputError(f"unsupported PLY property line: {line.decode().strip()!r}", path=path) from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"unsupported PLY format {fmt!r}", path=path)
    return fmt, elements


def _read_element_binary(fh, count, props, endian, path):
    if all(not isinstance(t, tuple) for _, t in props):
        dtype = np.dtype([(name, endian + t) for name, t in props])
        buf = fh.read(dtype.itemsize * count)
        if len(buf) != dtype.itemsize * count:
            raise InputError("PLY file is truncated", path=path)
        return np.frombuffer(buf, dtype=dtype), None
    # Face lists: usually every list has the same length (triangles, 6 texture coordinates): read
    # them as one structured array with the lengths of the first face, and check every count.
    pos = fh.tell()
    fields, lengths = [], []
    for pname, t in props:
        if isinstance(t, tuple):
            n = int(np.frombuffer(fh.read(np.dtype(t[0]).itemsize), endian + t[0])[0])
            fh.read(np.dtype(t[1]).itemsize * n)
            fields += [(f"{pname}__n", endian + t[0]), (pname, endian + t[1], (n,))]
            lengths.append((pname, n))
        else:
            fh.read(np.dtype(t).itemsize)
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
                n = int(np.frombuffer(fh.read(np.dtype(t[0]).itemsize), endian + t[0])[0])
                idx = np.frombuffer(fh.read(np.dtype(t[1]).itemsize * n), endian + t[1]).astype(np.int64)
                if pname in ("vertex_indices", "vertex_index"):
                    faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, n - 1))
            else:
                fh.read(np.dtype(t).itemsize)
    return None, np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def read_ply(path) -> PlyData:
    """Read a PLY mesh or point cloud (ASCII or binary).

    Raises
    ------
    InputError
        When the file is missing, not PLY, truncated, or has no x, y, z.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("model file not found", path=path)
    with open(path, "rb") as fh:
        fmt, elements = _parse_header(fh, path)
        vertex, faces = None, None
        if fmt == "ascii":
            rest = fh.read().decode("ascii", "replace").split("\n")
            row = 0
            for name, count, props in elements:
                lines = rest[row:row + count]
                row += count
                if len(lines) < count:
                    raise InputError("PLY file is truncated", path=path)
                if name == "vertex":
                    vals = np.array([ln.split()[:len(props)] for ln in lines], dtype=np.float64).reshape(count, -1)
                    vertex = {pname: vals[:, k] for k, (pname, _) in enumerate(props)}
                elif name == "face":
                    tri = []
                    for ln in lines:
                        idx = [int(v) for v in ln.split()]
                        n = idx[0]
                        tri.extend([idx[1], idx[1 + k], idx[2 + k]] for k in range(1, n - 1))
                    faces = np.asarray(tri, dtype=np.int64).reshape(-1, 3)
        else:
            endian = "<" if fmt == "binary_little_endian" else ">"
            for name, count, props in elements:
                rec, lists = _read_element_binary(fh, count, props, endian, path)
                if name == "vertex":
                    vertex = {pname: rec[pname].astype(np.float64) for pname, _ in props}
                elif name == "face":
                    faces = lists
    if vertex is None or not {"x", "y", "z"} <= set(vertex):
        raise InputError("PLY file has no vertex x, y, z", path=path)
    xyz = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1)
    normals = np.stack([vertex[k] for k in ("nx", "ny", "nz")], axis=1) if {"nx", "ny", "nz"} <= set(vertex) else None
    colors = None
    for keys in (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue")):
        if set(keys) <= set(vertex):
            colors = np.clip(np.stack([vertex[k] for k in keys], axis=1), 0, 255).astype(np.uint8)
            break
    if faces is not None and len(faces) and (faces.min() < 0 or faces.max() >= len(xyz)):
        raise InputError("PLY face refers to a vertex that does not exist", path=path)
    return PlyData(xyz, normals, colors, faces if faces is not None and len(faces) else None)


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
