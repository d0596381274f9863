"""PCL's PCD point-cloud files (the format of the paper's released models and scene clouds).

Header per the PCD v0.7 specification (pointclouds.org, "The PCD file
format"): FIELDS, SIZE, TYPE, COUNT, WIDTH, HEIGHT, VIEWPOINT, POINTS, DATA.
``ascii`` and ``binary`` data are parsed here; ``binary_compressed`` (LZF)
is read through Open3D, which keeps the point order, so organised clouds
(HEIGHT > 1) keep their pixel grid. Colour is PCL's packed ``rgb``/``rgba``
(a float32 or uint32 holding 0x00RRGGBB).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import atomic_write
from ..inputs import ascii_header_lines

__all__ = ["PcdData", "read_pcd", "write_pcd"]


@dataclass(frozen=True)
class PcdData:
    """A PCD cloud in the file's units (PCL: metres).

    Attributes
    ----------
    points : (N, 3) float64, NaN where an organised cloud has no point
    colors : (N, 3) uint8 or None
    normals : (N, 3) float64 or None
    width, height : int (height > 1: organised, N = width * height, row-major)
    """

    points: np.ndarray
    colors: np.ndarray | None
    normals: np.ndarray | None
    width: int
    height: int

    @property
    def organized(self) -> bool:
        return self.height > 1


_NP = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4",
       ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("U", 8): "u8", ("I", 8): "i8"}


_MAX_HEADER_BYTES = 1 << 16
_MAX_VALUES = 1024  # values per point (sum of COUNT); PCL's clouds carry a few dozen at most


def _header(fh, path):
    head: dict[str, list[str]] = {}
    for _, text in ascii_header_lines(fh, path, "PCD", "DATA line", _MAX_HEADER_BYTES):
        text = text.strip()
        if not text or text.startswith("#"):
            continue
        key, *vals = text.split()
        head[key.upper()] = vals
        if key.upper() == "DATA":
            if not vals:
                raise InputError("DATA line names no format", path=path, field="DATA")
            return head


def _unpack_rgb(values) -> np.ndarray:
    v = np.ascontiguousarray(values)
    u = v.view(np.uint32) if v.dtype.itemsize == 4 else v.astype(np.uint32)
    return np.stack([(u >> 16) & 255, (u >> 8) & 255, u & 255], axis=1).astype(np.uint8)


def _layout(head, path):
    """(fields, sizes, types, counts, width, height, points) of a header, each checked."""
    fields = head.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(fields):
        raise InputError(f"PCD has no x, y, z fields (FIELDS {' '.join(fields)[:80]})", path=path)
    try:
        sizes = [int(v) for v in head.get("SIZE", ["4"] * len(fields))]
        types = [t.upper() for t in head.get("TYPE", ["F"] * len(fields))]
        counts = [int(v) for v in head.get("COUNT", ["1"] * len(fields))]
        width = int(head.get("WIDTH", ["0"])[0])
        height = int(head.get("HEIGHT", ["1"])[0])
        n = int(head.get("POINTS", [str(width * height)])[0])
    except (ValueError, IndexError):
        raise InputError("malformed PCD header (SIZE, COUNT, WIDTH, HEIGHT and POINTS are integers)",
                         path=path) from None
    if not len(sizes) == len(types) == len(counts) == len(fields):
        raise InputError(f"FIELDS, SIZE, TYPE and COUNT list {len(fields)}, {len(sizes)}, {len(types)}, "
                         f"{len(counts)} entries", path=path)
    if min(counts) < 1 or sum(counts) > _MAX_VALUES:
        raise InputError(f"COUNT must be 1 or more per field and at most {_MAX_VALUES} in all", path=path,
                         field="COUNT")
    if len(set(fields) - {"_"}) != len([f for f in fields if f != "_"]):
        raise InputError("a field is declared twice", path=path, field="FIELDS")
    if any(counts[fields.index(a)] != 1 for a in "xyz"):
        raise InputError("x, y and z must have COUNT 1", path=path, field="COUNT")
    if min(width, height, n) < 0 or ("WIDTH" in head and n != width * height):
        raise InputError(f"POINTS {n} must be WIDTH x HEIGHT = {width} x {height}", path=path, field="POINTS")
    return fields, sizes, types, counts, width, height, n


def read_pcd(path) -> PcdData:
    """Read a PCD file (ascii, binary or binary_compressed).

    The declared point count is checked against the file's size before
    anything is allocated.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("point cloud file not found", path=path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = _header(fh, path)
        offset = fh.tell()
        fields, sizes, types, counts, width, height, n = _layout(head, path)
        names = []
        dtype = []
        for name, nbytes, typ, cnt in zip(fields, sizes, types, counts):
            try:
                base = _NP[(typ, nbytes)]
            except KeyError:
                raise InputError(f"unsupported PCD field type {typ}{nbytes}", path=path, field=name) from None
            for c in range(cnt):
                key = name if cnt == 1 else f"{name}_{c}"
                if key == "_":
                    key = f"_pad{len(names)}"
                names.append(key)
                dtype.append((key, "<" + base))
        try:
            dt = np.dtype(dtype)
        except ValueError as exc:  # e.g. a field "x_0" next to a field "x" of COUNT 2
            raise InputError(f"bad PCD fields: {exc}", path=path, field="FIELDS") from None
        data = head["DATA"][0].lower()
        available = size - offset
        if data == "binary_compressed":
            return _read_compressed(fh, path, dt, n, width, height, available)
        if data == "ascii":
            if n and 2 * n * len(names) - 1 > available:
                raise InputError(f"declares {n} points of {len(names)} values, but only {available} bytes follow "
                                 "the header", path=path, field="POINTS")
            rec = _parse_ascii(fh.read(), dt, names, n, path)
        elif data == "binary":
            if dt.itemsize * n > available:
                raise InputError(f"declares {n} points of {dt.itemsize} bytes, but only {available} bytes follow "
                                 "the header (truncated?)", path=path, field="POINTS")
            rec = np.frombuffer(fh.read(dt.itemsize * n), dtype=dt)
        else:
            raise InputError(f"unsupported PCD DATA {data!r}", path=path)
    pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    colors = None
    for key in ("rgb", "rgba"):
        if key in rec.dtype.names:
            colors = _unpack_rgb(rec[key])
    normals = None
    if {"normal_x", "normal_y", "normal_z"} <= set(rec.dtype.names):
        normals = np.stack([rec["normal_x"], rec["normal_y"], rec["normal_z"]], axis=1).astype(np.float64)
    return PcdData(pts, colors, normals, width, height)


def _parse_ascii(raw: bytes, dt, names, n: int, path) -> np.ndarray:
    """The structured (n,) records of an ASCII PCD body."""
    import warnings

    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        raise InputError(f"byte 0x{raw[exc.start]:02x} in an ASCII PCD body", path=path) from None
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # numpy's way to say "not a number here"
        try:
            vals = np.fromstring(text, dtype=np.float64, sep=" ") if text.strip() else np.zeros(0)
        except (ValueError, DeprecationWarning):
            raise InputError("the ASCII data holds something that is not a number", path=path) from None
    if vals.size < n * len(names):
        raise InputError(f"{vals.size} values for {n} points of {len(names)} (truncated?)", path=path)
    vals = vals[: n * len(names)].reshape(n, len(names))
    rec = np.zeros(n, dtype=dt)
    with np.errstate(invalid="ignore"):
        for k, key in enumerate(names):
            rec[key] = vals[:, k].astype(dt[key]) if dt[key].kind in "ui" else vals[:, k]
    return rec


def _read_compressed(fh, path, dt, n, width, height, available):
    """A binary_compressed body, its sizes checked before Open3D decompresses it."""
    sizes = fh.read(8)
    if len(sizes) < 8:
        raise InputError("PCD file is truncated", path=path)
    packed, unpacked = int.from_bytes(sizes[:4], "little"), int.from_bytes(sizes[4:], "little")
    if packed > available - 8 or unpacked != dt.itemsize * n:
        raise InputError(f"compressed body of {packed} bytes ({available - 8} present) unpacking to {unpacked} "
                         f"(expected {dt.itemsize * n} for {n} points)", path=path, field="DATA")
    cloud = _read_via_open3d(path, width, height)
    if len(cloud.points) != n:
        raise InputError(f"Open3D read {len(cloud.points)} points of the {n} declared", path=path)
    return cloud


def _read_via_open3d(path, width, height):
    import open3d as o3d

    pc = o3d.io.read_point_cloud(str(path), format="pcd", remove_nan_points=False, remove_infinite_points=False)
    pts = np.asarray(pc.points, dtype=np.float64)
    colors = (np.asarray(pc.colors) * 255).round().astype(np.uint8) if pc.has_colors() else None
    normals = np.asarray(pc.normals, dtype=np.float64) if pc.has_normals() else None
    return PcdData(pts, colors, normals, width, height)


def write_pcd(path, points, colors=None, width: int | None = None, height: int = 1, binary: bool = True) -> None:
    """Write a PCD v0.7 file (x y z [rgb]), atomically.

    Parameters
    ----------
    points : (N, 3) float, metres (NaN allowed in organised clouds)
    colors : (N, 3) uint8 or None, stored as PCL's packed float ``rgb``
    width, height : organised size (default: N x 1)
    """
    p = np.asarray(points, dtype=np.float32)
    n = len(p)
    width = n if width is None else int(width)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        fields.append(("rgb", "<u4"))
    rec = np.zeros(n, dtype=np.dtype(fields))
    rec["x"], rec["y"], rec["z"] = p[:, 0], p[:, 1], p[:, 2]
    if colors is not None:
        c = np.asarray(colors, dtype=np.uint32)
        rec["rgb"] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    names = " ".join(f for f, _ in fields)
    header = ["# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7", f"FIELDS {names}",
              "SIZE " + " ".join("4" for _ in fields), "TYPE " + " ".join("F" if t == "<f4" else "U" for _, t in fields),
              "COUNT " + " ".join("1" for _ in fields), f"WIDTH {width}", f"HEIGHT {height}",
              "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {n}", f"DATA {'binary' if binary else 'ascii'}"]
    with atomic_write(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        if binary:
            fh.write(rec.tobytes())
        else:
            for r in rec:
                vals = [repr(float(r[f])) if t == "<f4" else str(int(r[f])) for f, t in fields]
                fh.write((" ".join(vals) + "\n").encode("ascii"))
