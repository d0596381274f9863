"""Image files of a dataset, each reader beside its writer: colour images, depth PNGs, masks.

Depth is BOP's convention (also the RealSense default): a single-channel uint16 PNG
holding depth in units of ``depth_scale`` millimetres. Every reader checks the
image's size from its header (``check_image_size``) before decoding it: a small PNG
can declare 20000 x 20000 pixels. Writes are atomic (temporary file, then rename).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import atomic_write
from ..inputs import MAX_IMAGE_PIXELS, image_size

__all__ = ["check_image_size", "read_image", "write_image", "read_depth_png", "write_depth_png", "read_mask",
           "write_mask", "write_bytes"]


def check_image_size(path, expected=None) -> tuple[int, int]:
    """(width, height) from the image's header, refused when it is not ``expected`` or over the pixel cap.

    Checked before decoding: a small PNG can declare 20000 x 20000 pixels.
    """
    w, h = image_size(path)
    if w * h > MAX_IMAGE_PIXELS:
        raise InputError(f"image of {w} x {h} pixels is over the cap of {MAX_IMAGE_PIXELS} pixels", path=path)
    if expected is not None and expected[0] and (w, h) != tuple(expected):
        raise InputError(f"image is {w} x {h} pixels, the camera's resolution is {expected[0]} x {expected[1]}",
                         path=path)
    return w, h


def _decode(path, expected_size, missing: str, undecodable: str) -> np.ndarray:
    """The image at ``path`` as OpenCV decodes it (unchanged depth and channels), its size checked first."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(missing, path=path)
    check_image_size(path, expected_size)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(undecodable, path=path)
    return img


def write_bytes(path, data: bytes, durable: bool = True) -> None:
    """Write a file atomically (temporary file, then rename). ``durable=False`` skips the fsync:
    still never half a file after a crash of the process, only after one of the machine."""
    if durable:
        with atomic_write(path, "wb") as fh:
            fh.write(data)
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def read_depth_png(path, depth_scale: float, expected_size=None) -> np.ndarray:
    """A BOP depth PNG as metres: (H, W) float64, 0 where there is no measurement.

    The file must be a single-channel 16-bit PNG (BOP stores depth * 1/depth_scale mm)
    of ``expected_size`` (width, height) pixels when given (``check_image_size``).
    """
    img = _decode(path, expected_size, "depth image not found", "cannot decode the depth image")
    if img.dtype != np.uint16 or img.ndim != 2:
        chans = 1 if img.ndim == 2 else img.shape[2]
        raise InputError(f"depth must be a single-channel uint16 PNG, got {img.dtype} with {chans} channel(s)",
                         path=path)
    return img.astype(np.float64) * (float(depth_scale) * 1e-3)


def write_depth_png(path, depth_m, depth_scale: float, durable: bool = True) -> None:
    """Store metres as uint16 units of ``depth_scale`` mm (values beyond the range become 0)."""
    import cv2

    units = np.round(np.asarray(depth_m, dtype=np.float64) * (1e3 / depth_scale))
    units[(units < 0) | (units > 65535) | ~np.isfinite(units)] = 0
    ok, buf = cv2.imencode(".png", units.astype(np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, 3])
    write_bytes(path, buf.tobytes(), durable)


def read_image(path, expected_size=None) -> np.ndarray:
    """An RGB (or gray, returned as RGB) image: (H, W, 3) uint8 (size checked as in ``check_image_size``)."""
    img = _decode(path, expected_size, "image not found", "image not found or not decodable")
    if img.dtype == np.uint16:
        img = (img / 257).astype(np.uint8)
    if img.ndim == 2:
        return np.repeat(img[:, :, None], 3, axis=2)
    return np.ascontiguousarray(img[:, :, 2::-1])


def write_image(path, rgb, quality: int = 95, durable: bool = True) -> None:
    """Write an RGB image (JPEG or PNG by suffix) atomically."""
    import cv2

    path = Path(path)
    bgr = np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8)[:, :, ::-1]) if np.ndim(rgb) == 3 else rgb
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if path.suffix.lower() in (".jpg", ".jpeg") else \
        [cv2.IMWRITE_PNG_COMPRESSION, 3]
    ok, buf = cv2.imencode(path.suffix, bgr, params)
    write_bytes(path, buf.tobytes(), durable)


def read_mask(path, expected_size=None) -> np.ndarray:
    """A mask PNG as (H, W) bool, True where the first channel is non-zero."""
    img = _decode(path, expected_size, "visibility mask not found", "visibility mask not found or not decodable")
    return (img if img.ndim == 2 else img[:, :, 0]) > 0


def write_mask(path, mask, durable: bool = False) -> None:
    """Write a (H, W) bool mask as an 8-bit PNG (255 inside), atomically (no fsync by default: a dataset
    build re-renders an image whose files are missing)."""
    import cv2

    ok, buf = cv2.imencode(".png", np.asarray(mask).astype(np.uint8) * 255)
    write_bytes(path, buf.tobytes(), durable)
