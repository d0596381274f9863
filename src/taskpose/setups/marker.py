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
followed by a Levenberg-Marquardt refinement. ArUco's own corner refinement
leaves corners ~0.15 px inside the square (1.2 mm of depth error for a 4 cm
marker at 0.35 m); ``refine_corners_by_edges`` fits the four edges instead.

Choosing marker and camera: the tilt of a small, nearly fronto-parallel
marker is the weakly observed part of its pose (error ∝ z² / (f · size²)).
Measured with ``pose_noise`` on synthetic views (2 grey levels of pixel
noise, one frame; RMS / max over 30 views)::

    4 cm at 0.35 m, 640x480, 45 deg vertical FOV   0.05 / 0.09 mm   0.11 / 0.27 deg
    5 cm at 0.25 m, 640x480, 30 deg                0.014 / 0.035 mm 0.026 / 0.072 deg
    6 cm at 0.25 m, 640x480, 30 deg                0.009 / 0.021 mm 0.016 / 0.050 deg

Task 1's tightest limits (±1 mm, ±0.5 deg) ask for less than 0.2 mm and
0.1 deg: a 5 cm marker seen from 0.25 m by a 30 deg camera is enough.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["MarkerSpec", "marker_image", "texture_side", "marker_corners_3d", "detect_marker_corners", "refine_corners_by_edges",
           "estimate_marker_pose", "detect_marker_pose", "average_poses", "render_marker_view",
           "camera_matrix", "pose_noise"]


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


def texture_side(spec: MarkerSpec, pixels: int | None = None) -> float:
    """Side in metres of the image ``marker_image`` makes (black square plus quiet zone).

    ``pixels``: the black square's side in the image; its quiet zone is a whole number of
    pixels, so the printed side that makes the square measure ``spec.size`` is
    ``size · P / pixels`` (``P`` the image's side). None: the nominal ``size · (1 + 2 · quiet_zone)``.
    """
    if pixels is None:
        return spec.size * (1.0 + 2.0 * spec.quiet_zone)
    return spec.size * (int(pixels) + 2 * int(round(spec.quiet_zone * int(pixels)))) / int(pixels)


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


def refine_corners_by_edges(gray, corners, *, half_width: float = 3.6, samples: int = 40,
                            blur_sigma: float = 1.2) -> np.ndarray:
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
    blur_sigma : float, pixels; a Gaussian blur first smooths the aliased edge
        so that the bilinear profile's half-level crossing is unbiased (measured:
        halves the corner error of sharp renders; a symmetric blur does not move an edge)

    Returns
    -------
    corners : (4, 2) float64; the input corners where an edge could not be fitted
    """
    c = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    # Work on the marker's neighbourhood only (blur and profiles), then shift back.
    pad = int(np.ceil(half_width + 4 * blur_sigma + 2))
    gray = np.asarray(gray)
    x0, y0 = (max(int(np.floor(v)) - pad, 0) for v in c.min(axis=0))
    x1 = min(int(np.ceil(c[:, 0].max())) + pad + 1, gray.shape[1])
    y1 = min(int(np.ceil(c[:, 1].max())) + pad + 1, gray.shape[0])
    img = gray[y0:y1, x0:x1].astype(np.float64)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    origin = np.array([x0, y0], dtype=np.float64)
    return _refine_in_window(img, c - origin, half_width, samples) + origin


def _refine_in_window(img, c, half_width, samples):
    from scipy.ndimage import map_coordinates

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
        sign = np.sign(hi - lo)[:, None]
        above = sign * (prof - level[:, None]) > 0
        cross = above[:, 1:] & ~above[:, :-1]                       # dark-to-bright steps
        ok = (cross.sum(axis=1) == 1) & (np.abs(hi - lo) >= 20)      # one clean edge, enough contrast
        if ok.sum() < samples // 2:
            return c
        rows = np.flatnonzero(ok)
        j = cross[rows].argmax(axis=1)
        f0 = prof[rows, j] - level[rows]
        f1 = prof[rows, j + 1] - level[rows]
        off = steps[j] + (steps[j + 1] - steps[j]) * f0 / (f0 - f1)
        good = base[rows] + off[:, None] * n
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
    side = texture_side(spec, 256)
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


def pose_noise(spec: MarkerSpec, K, width: int, height: int, T_sensor_marker, *, views: int = 50, frames: int = 1,
               noise_sigma: float = 2.0, jitter=(0.01, 0.2), seed: int = 0) -> dict:
    """Error statistics of ``detect_marker_pose`` on synthetic views near a nominal pose.

    Each view moves the marker by up to ``jitter`` (m, rad) about the nominal
    ``T_sensor_marker``, renders ``frames`` noisy images and detects; errors
    are against the true pose.

    Returns
    -------
    dict with ``t_rms``, ``t_max`` (m), ``r_rms``, ``r_max`` (rad), ``missed`` (views not detected)
    """
    from .. import se3

    rng = np.random.default_rng(seed)
    et, er, missed = [], [], 0
    for _ in range(views):
        T = np.asarray(T_sensor_marker, dtype=np.float64) @ se3.phi(
            np.r_[rng.uniform(-jitter[0], jitter[0], 3), rng.uniform(-jitter[1], jitter[1], 3)])
        images = [render_marker_view(spec, K, T, width, height, noise_sigma=noise_sigma, rng=rng) for _ in range(frames)]
        Te = detect_marker_pose(images, K, spec)
        if Te is None:
            missed += 1
            continue
        et.append(se3.translation_error(Te, T))
        er.append(se3.rotation_error(Te, T))
    et, er = np.array(et), np.array(er)
    return {"t_rms": float(np.sqrt(np.mean(et**2))), "t_max": float(et.max()),
            "r_rms": float(np.sqrt(np.mean(er**2))), "r_max": float(er.max()), "missed": missed}
