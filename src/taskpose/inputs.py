"""Reading files that other people wrote: each failure is an ``InputError`` naming file, row or field.

The helpers here are shared by the readers (samples, sample logs, results,
tasks, datasets): text that must be UTF-8, CSV cells of bounded length, JSON
of bounded depth with type-checked values, names that become file names, and
paths that must stay inside their dataset.

Limits (documented caps, all far above what a real file holds):

* ``MAX_FIELD_CHARS``: one CSV cell holds at most 65,536 characters (Python's
  ``csv`` refuses cells over 131,072 characters with ``_csv.Error``; the cap
  makes the refusal an ``InputError`` with its row).
* ``MAX_JSON_DEPTH``: JSON nested deeper than 64 levels is refused (BOP's
  files nest 4 deep; deeper input only costs recursion).
* ``MAX_IMAGE_PIXELS``: an image declaring more than 2^24 pixels (4096 x 4096)
  is refused from its header, before it is decoded.
* ``MIN_NPZ_BYTES``: the members of an ``.npz`` read by ``read_npz`` may declare
  at most max(128 MiB, 2 x the file's size) bytes together.
"""
from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np

from .errors import InputError
from .formats import check_format, header_entry

__all__ = ["MAX_FIELD_CHARS", "MAX_JSON_DEPTH", "MAX_IMAGE_PIXELS", "decode_text", "read_text", "csv_cells",
           "parse_json", "read_json", "check_name", "confined", "image_size", "json_int", "json_number",
           "json_numbers", "read_npz", "MIN_NPZ_BYTES", "read_attempt_log", "ascii_header_lines"]

MAX_FIELD_CHARS = 65_536
MAX_JSON_DEPTH = 64
MAX_IMAGE_PIXELS = 1 << 24
MAX_NAME_CHARS = 128
#: The arrays of an ``.npz`` may unpack to this much, or to twice the file's size (``np.savez`` does not compress).
MIN_NPZ_BYTES = 128 << 20
_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ text and CSV
def read_attempt_log(path, columns: tuple, fmt: str, what: str):
    """The header and the complete rows of an append-only attempt log (``execute``'s, ``validate``'s
    off-axis one): ``# key: value`` lines, a header row equal to ``columns``, rows of that many cells.

    A last line without its newline is a row torn by a kill: it is not read, and ``end`` (the bytes
    up to the last newline) says where a resumed log must be cut before appending.

    Returns
    -------
    meta : dict of the ``# key: value`` lines; records : list of (line number, {column: cell});
    end : int, bytes of the complete lines

    Raises
    ------
    InputError : naming the file and the line, when the header or a row's cell count is wrong, or
        the ``format`` line is not ``fmt`` (``"name version"``; ``formats.check_format``)
    """
    path = Path(path)
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    meta, records, header_seen = {}, [], False
    for number, line in enumerate(decode_text(data[:end], path).splitlines(), 1):
        if line.startswith("#"):
            entry = header_entry(line)
            if entry:
                meta[entry[0]] = entry[1]
            continue
        cells = line.split(",")
        if not header_seen:
            if tuple(cells) != tuple(columns):
                raise InputError(f"expected the header {','.join(columns)}", path=path, row=number)
            header_seen = True
            continue
        if len(cells) != len(columns):
            raise InputError(f"expected {len(columns)} cells, got {len(cells)}", path=path, row=number)
        records.append((number, dict(zip(columns, cells))))
    name, version = fmt.rsplit(" ", 1)
    check_format(meta.get("format"), name, path=path, what=f"a taskpose {what}", versions=(int(version),),
                 required=True)
    return meta, records, end


def ascii_header_lines(fh, path, what: str, end: str, max_bytes: int, first: int = 1):
    """The lines of the ASCII header of a binary file (PLY, PCD) as (line number, text), up to the
    caller's end line; InputError when the file ends before ``end``, the header passes ``max_bytes``
    or a line is not ASCII.

    Parameters
    ----------
    fh : the file, opened in binary mode at the first line to read
    what : the format, for the errors ("PLY"); end : what ends the header ("'end_header'")
    max_bytes : bound on the header's length (a line is read at most this long)
    first : the line number of the first line read
    """
    number = first - 1
    while True:
        line = fh.readline(max_bytes)
        number += 1
        if not line:
            raise InputError(f"{what} header has no {end}", path=path)
        if fh.tell() > max_bytes:
            raise InputError(f"{what} header is longer than {max_bytes} bytes", path=path)
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            raise InputError(f"{what} header is not ASCII text", path=path, row=number) from None
        yield number, text


def decode_text(data: bytes, path) -> str:
    """UTF-8 bytes as text (a leading byte-order mark allowed); InputError at the first bad byte."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        column = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise InputError(f"not UTF-8 text: byte 0x{data[exc.start]:02x} at line {line}, column {column} "
                         "(re-save the file as UTF-8)", path=path) from None


def read_text(path, what: str = "file") -> str:
    """The text of a UTF-8 file; InputError when it is missing, not a file or not UTF-8."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} not found", path=path)
    return decode_text(path.read_bytes(), path)


def csv_cells(line: str, path=None, row: int | None = None) -> list[str]:
    """The cells of one CSV line; InputError for a cell over ``MAX_FIELD_CHARS`` or malformed quoting."""
    try:
        cells = next(csv.reader([line]), [])
    except csv.Error as exc:
        if "field limit" not in str(exc):
            raise InputError(f"malformed CSV: {exc}", path=path, row=row) from None
        cells = [line]  # Python's own cap (131,072) is above ours: same message
    if any(len(c) > MAX_FIELD_CHARS for c in cells):
        raise InputError(f"a field is longer than {MAX_FIELD_CHARS} characters", path=path, row=row)
    return cells


# ------------------------------------------------------------------ JSON
def _depth_exceeds(doc, limit: int) -> bool:
    stack = [(doc, 1)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, (dict, list)):
            if depth > limit:
                return True
            stack.extend((v, depth + 1) for v in (node.values() if isinstance(node, dict) else node))
    return False


def parse_json(text: str, path=None):
    """A JSON document; InputError when malformed or nested deeper than ``MAX_JSON_DEPTH``."""
    try:
        doc = json.loads(text)
    except RecursionError:
        raise InputError(f"JSON nested deeper than {MAX_JSON_DEPTH} levels", path=path) from None
    except ValueError as exc:  # JSONDecodeError, or an integer of more than 4300 digits
        raise InputError(f"malformed JSON: {exc}", path=path) from None
    if _depth_exceeds(doc, MAX_JSON_DEPTH):
        raise InputError(f"JSON nested deeper than {MAX_JSON_DEPTH} levels", path=path)
    return doc


def read_json(path, what: str = "JSON file"):
    """Load a UTF-8 JSON file (``parse_json``); InputError naming the file."""
    return parse_json(read_text(path, what), path)


def json_number(value, path, field: str, *, positive: bool = False) -> float:
    """A finite JSON number (not a bool, not a string) as float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"expected a number, got {_show(value)}", path=path, field=field)
    try:
        out = float(value)
    except OverflowError:
        out = math.inf
    if not math.isfinite(out):
        raise InputError(f"expected a finite number, got {_show(value)}", path=path, field=field)
    if positive and not out > 0:
        raise InputError(f"expected a positive number, got {_show(value)}", path=path, field=field)
    return out


def json_int(value, path, field: str, *, minimum: int | None = 0) -> int:
    """A JSON integer (``3`` or ``3.0``; not a bool or a string), at least ``minimum``."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"expected an integer, got {_show(value)}", path=path, field=field)
    if minimum is not None and value < minimum:
        raise InputError(f"expected an integer >= {minimum}, got {value}", path=path, field=field)
    return value


def json_numbers(value, n: int | None, path, field: str) -> np.ndarray:
    """A flat JSON list of ``n`` finite numbers (any length when ``n`` is None) as (n,) float64."""
    if not isinstance(value, list):
        count = "" if n is None else f"{n} "
        raise InputError(f"expected a list of {count}numbers, got {_show(value)}", path=path, field=field)
    if n is not None and len(value) != n:
        raise InputError(f"expected {n} numbers, got {len(value)}", path=path, field=field)
    return np.array([json_number(v, path, f"{field}[{k}]") for k, v in enumerate(value)], dtype=np.float64)


def _show(value) -> str:
    text = json.dumps(value) if isinstance(value, (str, bool, type(None))) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# ------------------------------------------------------------------ names and paths
def check_name(name, *, path=None, field: str = "name", what: str = "name") -> str:
    """A name safe as a file name: letters, digits, ``_``, ``-``, ``.``; not starting with ``.``.

    Output files are named after tasks and methods; a name with ``/`` or a
    leading ``.`` could write outside the output folder or hide a file.
    """
    if not isinstance(name, str):
        raise InputError(f"{what} must be a string, got {_show(name)}", path=path, field=field)
    if len(name) > MAX_NAME_CHARS or not _NAME.fullmatch(name):
        raise InputError(f"{what} {_show(name)} is not a safe name: use letters, digits, '_', '-' and '.' "
                         f"(not first), at most {MAX_NAME_CHARS} characters", path=path, field=field)
    return name


def confined(relative, base, root, *, path=None, field: str = "path") -> Path:
    """``base / relative`` resolved (symlinks followed), refused unless it lies inside ``root``.

    Parameters
    ----------
    relative : str, a path read from a file (must be relative)
    base : folder it is relative to (the folder of the file that names it)
    root : folder it must stay in (the dataset)
    path, field : where it was read, for the error
    """
    if not isinstance(relative, str) or not relative or "\x00" in relative:
        raise InputError(f"expected a relative path, got {_show(relative)}", path=path, field=field)
    if Path(relative).is_absolute():
        raise InputError(f"absolute path {_show(relative)} refused: paths in a dataset are relative to it",
                         path=path, field=field)
    target = (Path(base) / relative).resolve()
    inside = Path(root).resolve()
    if not target.is_relative_to(inside):
        raise InputError(f"{_show(relative)} resolves to {target}, outside the dataset {inside}", path=path,
                         field=field)
    return target


# ------------------------------------------------------------------ images
def image_size(path) -> tuple[int, int]:
    """(width, height) of an image from its header, without decoding it (PNG; other formats via Pillow)."""
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(33)
    if head.startswith(_PNG_SIGNATURE):
        if len(head) < 24 or head[12:16] != b"IHDR":
            raise InputError("PNG without an IHDR header", path=path)
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return 0, 0
    try:
        with Image.open(path) as img:
            return tuple(int(v) for v in img.size)
    except Exception:  # noqa: BLE001 - any failure to identify it means: not an image
        raise InputError("not a readable image", path=path) from None


# ------------------------------------------------------------------ .npz
def read_npz(path, members: dict, *, what: str = ".npz file", others: str = "refuse") -> dict:
    """Arrays of an ``.npz``, each member's dtype and shape checked from its header before its data is read.

    Parameters
    ----------
    path : the file
    members : dict name -> (dtype kinds, shape), e.g. ``{"keypoints": ("f", (None, 3))}``; a
        None in the shape is any length, a None shape any number of dimensions; every member is
        required
    what : what the file is, for the errors ("feature cache")
    others : "refuse" (a member outside ``members`` is refused unread) or "skip" (ignored unread)

    Returns
    -------
    dict name -> ndarray

    Raises
    ------
    InputError : naming the file and the member: not a zip of ``.npy``, a member missing or
        outside the format, a header of another dtype or shape, declared sizes over
        max(``MIN_NPZ_BYTES``, 2 x the file's size), object arrays (never unpickled), corrupt data
    """
    import zipfile
    import zlib

    from numpy.lib import format as npy

    path = Path(path)
    try:
        cap = max(MIN_NPZ_BYTES, 2 * path.stat().st_size)
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise InputError(f"not a readable {what}: {exc}", path=path) from None
    with zf:
        infos = {i.filename: i for i in zf.infolist()}
        extra = sorted(set(infos) - {f"{k}.npy" for k in members})
        if extra and others == "refuse":
            raise InputError(f"not a {what}: {len(extra)} member(s) outside its format, not read: "
                             f"{', '.join(extra[:5])}", path=path, field=extra[0])
        for key in members:
            if f"{key}.npy" not in infos:
                raise InputError(f"missing array; not a {what}", path=path, field=key)
        total = sum(infos[f"{k}.npy"].file_size for k in members)
        if total > cap:
            raise InputError(f"members unpack to {total} bytes, over the cap of {cap} for a file of this size",
                             path=path)
        out = {}
        for key, (kinds, shape_want) in members.items():
            info = infos[f"{key}.npy"]
            try:
                with zf.open(info) as fh:
                    version = npy.read_magic(fh)
                    if version not in ((1, 0), (2, 0)):
                        raise ValueError(f".npy version {version} is not supported")
                    header = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
                    shape, _, dtype = header(fh)
                    if dtype.kind not in kinds or dtype.hasobject or (shape_want is not None and (
                            len(shape) != len(shape_want)
                            or any(w is not None and n != w for n, w in zip(shape, shape_want)))):
                        want = ("any shape" if shape_want is None else
                                "x".join("N" if w is None else str(w) for w in shape_want) or "a scalar")
                        raise InputError(f"expected {want} of kind {kinds!r}, the header says {dtype.str} "
                                         f"{shape}", path=path, field=key)
                    if int(np.prod(shape, dtype=np.int64)) * dtype.itemsize > info.file_size:
                        raise ValueError(f"header declares {shape} but the member holds {info.file_size} bytes")
                with zf.open(info) as fh:
                    out[key] = npy.read_array(fh, allow_pickle=False)
            except InputError:
                raise
            except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error, NotImplementedError) as exc:
                raise InputError(f"unreadable array: {exc}", path=path, field=key) from None
    return out
