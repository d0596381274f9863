"""ArUco markers: make them, see them, measure their pose (paper Sec. 3.2, DetectMarker).

The paper locates the canonical grasp with a 2D ArUco marker on the part
(Garrido-Jurado et al. 2014). Here the same marker serves a simulated cell
(as a texture on the part, rendered by its camera) and a real one (printed).

Conventions
-----------
- Marker frame: origin at the centre of the black square, x to the right and
  y up as the marker image is seen, z out of the marker towards the viewer
  (OpenCV's convention for ``SOLVEPNP_IPPE_SQUARE``).
- Sensor frame: OpenCV's pinhole camera, x right, y down, z forward along the
  optical axis. A camera in another convention (MuJoCo looks along -z with
  y up) converts before composing ``T_sensor_marker``.
- ``size`` is the side of the black square in metres. ``marker_image`` adds a
  white quiet zone around it; its physical side is ``texture_side(spec)``.

OpenCV 5 removed ``estimatePoseSingleMarkers``: the pose comes from
``cv2.solvePnP(..., SOLVEPNP_IPPE_SQUARE)`` on subpixel-refined corners,
followed by a Levenberg-Marquardt refinement.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["MarkerSpec", "marker_image", "texture_side", "marker_corners_3d", "detect_marker_corners", "refine_corners_by_edges",
           "estimate_marker_pose", "detect_marker_pose", "average_poses", "render_marker_view",
           "camera_matrix"]


@dataclass(frozen=True)
class MarkerSpec:
    """Which marker, and how big.

    Attributes
    ----------
    marker_id : int, id in the dictionary
    size : float, metres, side of the black square
    dictionary : str, name of an OpenCV predefined dictionary (``cv2.aruco.DICT_*``)
    quiet_zone : float, white margin on each side, as a fraction of ``size``
    """

    marker_id: int = 0
    size: float = 0.04
    dictionary: str = "DICT_4X4_50"
    quiet_zone: float = 0.25

    def aruco_dictionary(self):
        try:
            code = getattr(cv2.aruco, self.dictionary)
        except AttributeError:
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r}") from None
        return cv2.aruco.getPredefinedDictionary(code)


def texture_side(spec: MarkerSpec) -> float:
    """Side in metres of the image ``marker_image`` makes (black square plus quiet zone)."""
    return spec.size * (1.0 + 2.0 * spec.quiet_zone)


def marker_image(spec: MarkerSpec, pixels: int = 512) -> np.ndarray:
    """The marker as a printable / texture image with its white quiet zone.

    Parameters
    ----------
    spec : MarkerSpec
    pixels : int, side of the black square in pixels

    Returns
    -------
    image : (P, P) uint8, P = pixels · (1 + 2 · quiet_zone) rounded; black 0, white 255.
        Print it so that the black square measures ``spec.size``.
    """
    square = cv2.aruco.generateImageMarker(spec.aruco_dictionary(), int(spec.marker_id), int(pixels), borderBits=1)
    margin = int(round(spec.quiet_zone * pixels))
    return cv2.copyMakeBorder(square, margin, margin, margin, margin, cv2.BORDER_CONSTANT, value=255)


def marker_corners_3d(size: float) -> np.ndarray:
    """(4, 3) float, metres: the square's corners in the marker frame, in ArUco/IPPE_SQUARE order.

    Top-left, top-right, bottom-right, bottom-left as the marker is seen.
    """
    h = 0.5 * size
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def camera_matrix(width: int, height: int, fov_y_deg: float) -> np.ndarray:
    """(3, 3) pinhole K with square pixels and the principal point at the image centre.

    Pixel centres are at integer coordinates (OpenCV), so the centre is ((w-1)/2, (h-1)/2).
    """
    f = 0.5 * height / np.tan(np.deg2rad(fov_y_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def _gray(image) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return image


def _detector(spec: MarkerSpec):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMaxIterations = 50
    params.cornerRefinementMinAccuracy = 0.01
    return cv2.aruco.ArucoDetector(spec.aruco_dictionary(), params)


def refine_corners_by_edges(gray, corners, *, half_width: float = 3.0, samples: int = 40) -> np.ndarray:
    """Corners as intersections of the square's four edges, each fitted to subpixel edge points.

    Along each edge (its middle 80 %), the grey profile across the edge is
    read (bilinear) and the edge placed where it crosses the mean of its
    dark and bright ends; a total-least-squares line through those points,
    and adjacent lines intersected. A projected square's edges stay straight
    (no distortion), so, unlike corner-window refinement, this has no inward
    bias at the convex corners of the black square, and it averages the
    pixel noise of hundreds of edge points.

    Parameters
    ----------
    gray : (H, W) uint8
    corners : (4, 2) float, initial corners (ArUco order), pixels
    half_width : float, pixels, half length of each profile across the edge
    samples : int, profiles per edge

    Returns
    -------
    corners : (4, 2) float64; the input corners where an edge could not be fitted
    """
    from scipy.ndimage import map_coordinates

    img = np.asarray(gray, dtype=np.float64)
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    steps = np.linspace(-half_width, half_width, int(8 * half_width) + 1)
    lines = []
    for k in range(4):
        a, b = c[k], c[(k + 1) % 4]
        d = b - a
        length = np.hypot(*d)
        if length < 8:
            return c
        d = d / length
        n = np.array([-d[1], d[0]])
        s = np.linspace(0.1, 0.9, samples)[:, None]
        base = a + s * (b - a)                                     # (S, 2)
        pts = base[:, None, :] + steps[None, :, None] * n           # (S, P, 2) as (x, y)
        prof = map_coordinates(img, [pts[..., 1], pts[..., 0]], order=1, mode="nearest")
        lo = prof[:, :3].mean(axis=1)
        hi = prof[:, -3:].mean(axis=1)
        level = 0.5 * (lo + hi)
        good = []
        for i in range(len(prof)):
            if abs(hi[i] - lo[i]) < 20:
                continue
            sign = np.sign(hi[i] - lo[i])
            above = sign * (prof[i] - level[i]) > 0
            j = np.flatnonzero(above[1:] & ~above[:-1])
            if len(j) != 1:
                continue
            j = j[0]
            f0, f1 = prof[i, j] - level[i], prof[i, j + 1] - level[i]
            off = steps[j] + (steps[j + 1] - steps[j]) * f0 / (f0 - f1)
            good.append(base[i] + off * n)
        if len(good) < samples // 2:
            return c
        q = np.array(good)
        mean = q.mean(axis=0)
        _, _, vt = np.linalg.svd(q - mean)
        normal = vt[1]
        lines.append((normal, normal @ mean))                      # normal . x = offset
    out = np.empty((4, 2))
    for k in range(4):
        # corner k joins edge k-1 (from corner k-1) and edge k (to corner k+1)
        (n1, o1), (n2, o2) = lines[k - 1], lines[k]
        A = np.array([n1, n2])
        if abs(np.linalg.det(A)) < 1e-6:
            return c
        out[k] = np.linalg.solve(A, [o1, o2])
    if np.abs(out - c).max() > 2.0:
        return c
    return out


def detect_marker_corners(image, spec: MarkerSpec, refine: bool = True) -> np.ndarray | None:
    """Find the marker ``spec.marker_id`` in an image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 (RGB)
    refine : bool, refine ArUco's subpixel corners by edge fitting (``refine_corners_by_edges``)

    Returns
    -------
    corners : (4, 2) float64 pixel coordinates (subpixel refined), or None if not found
        (or found more than once, which is ambiguous).
    """
    gray = _gray(image)
    corners, ids, _ = _detector(spec).detectMarkers(gray)
    if ids is None:
        return None
    hits = [c.reshape(4, 2) for c, i in zip(corners, ids.ravel()) if int(i) == spec.marker_id]
    if len(hits) != 1:
        return None
    found = hits[0].astype(np.float64)
    return refine_corners_by_edges(gray, found) if refine else found


def estimate_marker_pose(corners, K, size: float, dist=None) -> np.ndarray:
    """``T_sensor_marker`` (4, 4) from the four image corners (IPPE square, then LM refinement).

    Parameters
    ----------
    corners : (4, 2) float, pixels, in ArUco order
    K : (3, 3) float, camera matrix
    size : float, metres
    dist : distortion coefficients or None
    """
    obj = marker_corners_3d(size)
    img = np.asarray(corners, dtype=np.float64).reshape(4, 1, 2)
    K = np.asarray(K, dtype=np.float64)
    dist = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise RuntimeError("solvePnP failed on a detected marker")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return T


def average_poses(Ts) -> np.ndarray:
    """Mean of (n, 4, 4) rigid poses: mean translation, chordal L2 mean rotation (scipy ``Rotation.mean``)."""
    Ts = np.asarray(Ts, dtype=np.float64).reshape(-1, 4, 4)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_matrix(Ts[:, :3, :3]).mean().as_matrix()
    T[:3, 3] = Ts[:, :3, 3].mean(axis=0)
    return T


def detect_marker_pose(images, K, spec: MarkerSpec, dist=None, min_frames: int = 1) -> np.ndarray | None:
    """DetectMarker: ``T_sensor_marker`` from one image or the average over several frames.

    Parameters
    ----------
    images : (H, W[, 3]) uint8 image, or a sequence of them (frames of a still scene)
    K : (3, 3) float; spec : MarkerSpec; dist : distortion or None
    min_frames : int, frames in which the marker must be found, else None

    Returns
    -------
    T_sensor_marker : (4, 4) float or None
    """
    frames = [images] if isinstance(images, np.ndarray) and images.ndim in (2, 3) and images.dtype == np.uint8 \
        and not (images.ndim == 3 and images.shape[-1] not in (1, 3, 4)) else list(images)
    poses = []
    for frame in frames:
        corners = detect_marker_corners(frame, spec)
        if corners is not None:
            poses.append(estimate_marker_pose(corners, K, spec.size, dist))
    if len(poses) < max(1, min_frames):
        return None
    return poses[0] if len(poses) == 1 else average_poses(poses)


def render_marker_view(spec: MarkerSpec, K, T_sensor_marker, width: int, height: int, *, supersample: int = 4,
                       background: int = 128, noise_sigma: float = 0.0, rng=None) -> np.ndarray:
    """A synthetic camera image of the flat marker at a known pose (for tests and noise studies).

    The marker texture is warped by the plane homography H = K [r1 r2 t] S
    (S maps texture pixels to marker-plane metres), rendered ``supersample``
    times larger and area-averaged down, which mimics the pixel integration
    of a real sensor; optional Gaussian pixel noise (grey levels).

    Returns
    -------
    image : (height, width) uint8
    """
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_sensor_marker, dtype=np.float64)
    s = int(supersample)
    tex = marker_image(spec, pixels=256)
    P = tex.shape[0]
    side = texture_side(spec)
    # Texture pixel (u, v) centre -> marker-plane point (x right, y up, origin at the centre).
    m = side / P
    S = np.array([[m, 0.0, -side / 2 + m / 2], [0.0, -m, side / 2 - m / 2], [0.0, 0.0, 1.0]])
    # Supersampled image: pixel centres at (s x + (s-1)/2) for original pixel x.
    Ks = np.array([[s, 0.0, (s - 1) / 2.0], [0.0, s, (s - 1) / 2.0], [0.0, 0.0, 1.0]]) @ K
    H = Ks @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ S
    big = cv2.warpPerspective(tex, H, (width * s, height * s), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=int(background))
    img = big.reshape(height, s, width, s).astype(np.float64).mean(axis=(1, 3))
    if noise_sigma > 0:
        img = img + np.random.default_rng(rng).normal(0.0, noise_sigma, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
