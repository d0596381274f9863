"""A stereo depth sensor model (active IR stereo such as the RealSense D415).

Applied to a noise-free ray-cast depth image:

1. Disparity noise. A stereo camera measures disparity d = f b / z; matching
   errors of sigma_d pixels give an axial depth error sigma_z = z^2 sigma_d / (f b),
   growing with the square of depth (Intel, "Projectors for D400 series" and
   the D400 datasheet's RMS-error formula; Keselman et al., CVPRW 2017).
   The matching window correlates neighbouring errors: the noise field is
   low-pass filtered and rescaled to sigma_d.
2. Holes at depth edges, where the matching window straddles two surfaces.
3. Holes at grazing angles, where the projected pattern is too stretched:
   dropped with a probability rising from ``grazing_start_deg`` to
   ``grazing_end_deg`` of incidence.
4. Stereo shadow: points seen by the reference (left) imager but hidden from
   the right one, ``baseline`` metres along +x, have no match (found on the
   rectified rows by the ordering constraint, see ``stereo_shadow``).
5. Sparse random dropouts.
6. Quantisation to the depth unit, and the working range.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera

__all__ = ["StereoNoise", "apply_noise", "axial_sigma", "stereo_shadow"]


@dataclass(frozen=True)
class StereoNoise:
    """Parameters of the stereo depth model; defaults approximate a D415 at 848x480.

    Attributes
    ----------
    baseline : m (D415: 55 mm)
    subpixel : disparity noise, pixels RMS (Intel quotes 0.08 typical)
    correlation_px : standard deviation of the Gaussian that correlates the noise, pixels
    edge_jump : relative depth step between neighbours that counts as an edge
    edge_width_px : holes extend up to this many pixels from an edge
    grazing_start_deg, grazing_end_deg : incidence angles where dropping starts / is certain
    dropout : probability of a random missing pixel
    shadow : model the stereo shadow
    min_depth, max_depth : working range, m
    """

    # the sensor's parameters: a list of fields with defaults, alike in shape to other dataclasses, no logic
    baseline: float = 0.055
    subpixel: float = 0.08
    correlation_px: float = 1.0
    edge_jump: float = 0.03
    edge_width_px: int = 2
    grazing_start_deg: float = 72.0
    grazing_end_deg: float = 86.0
    dropout: float = 0.002
    shadow: bool = True
    min_depth: float = 0.16
    max_depth: float = 6.0


def axial_sigma(z, fx: float, noise: StereoNoise = StereoNoise()):
    """Axial depth noise (m, RMS) at depth z (m): z^2 sigma_d / (f b)."""
    return np.asarray(z, dtype=np.float64) ** 2 * noise.subpixel / (fx * noise.baseline)


def _edges(depth, rel_jump):
    z = depth
    edge = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        a = np.take(z, np.arange(1, z.shape[axis]), axis=axis)
        b = np.take(z, np.arange(0, z.shape[axis] - 1), axis=axis)
        jump = np.abs(a - b) > rel_jump * np.maximum(a, b)
        jump |= (a > 0) != (b > 0)
        sl_a = [slice(None)] * 2
        sl_b = [slice(None)] * 2
        sl_a[axis], sl_b[axis] = slice(1, None), slice(0, -1)
        edge[tuple(sl_a)] |= jump
        edge[tuple(sl_b)] |= jump
    return edge


def stereo_shadow(depth, fb: float, tol_px: float = 0.5) -> np.ndarray:
    """Pixels of the reference (left) image that the right imager cannot see.

    With rectified imagers, a point at column u and disparity D = f b / z
    appears at u - D in the right image, on the same row. It is hidden when a
    nearer surface to its right lands on or past that column: some u' > u with
    u' - D(u') <= u - D(u) (a violation of the ordering constraint, which the
    nearer surface wins). One reverse running minimum per row.

    Parameters
    ----------
    depth : (H, W) float, metres z, 0 = nothing
    fb : focal length (px) times baseline (m)

    Returns
    -------
    (H, W) bool
    """
    z = np.asarray(depth, dtype=np.float64)
    disparity = np.where(z > 0, fb / np.where(z > 0, z, 1.0), 0.0)
    x_right = np.arange(z.shape[1], dtype=np.float64)[None, :] - disparity
    # Minimum of x_right over the columns strictly to the right of each pixel.
    rev_min = np.minimum.accumulate(x_right[:, ::-1], axis=1)[:, ::-1]
    right_min = np.full_like(x_right, np.inf)
    right_min[:, :-1] = rev_min[:, 1:]
    return (z > 0) & (right_min < x_right - tol_px)


def apply_noise(depth, cos_incidence, camera: Camera, rng=None, noise: StereoNoise = StereoNoise(),
                quantize: bool = True):
    """Corrupt a noise-free depth image like a stereo depth camera would.

    Parameters
    ----------
    depth : (H, W) float, metres z, 0 = no hit
    cos_incidence : (H, W) float, cosine between view ray and surface normal
    camera : Camera (fx for the disparity, depth_scale for the quantisation)
    rng : numpy Generator, int or None
    noise : StereoNoise
    quantize : round to the depth unit ``camera.depth_scale`` mm

    Returns
    -------
    (H, W) float64 metres, 0 where the sensor gives no depth
    """
    import cv2

    rng = np.random.default_rng(rng)
    z = np.asarray(depth, dtype=np.float64)
    valid = z > 0
    fb = camera.K[0, 0] * noise.baseline
    # 1. Correlated disparity noise, rescaled to the requested RMS.
    eps = rng.standard_normal(z.shape).astype(np.float32)
    if noise.correlation_px > 0:
        k = int(2 * np.ceil(3 * noise.correlation_px) + 1)
        eps = cv2.GaussianBlur(eps, (k, k), noise.correlation_px)
        eps /= max(float(eps.std()), 1e-12)
    disparity = np.where(valid, fb / np.where(valid, z, 1.0), 0.0)
    disparity = disparity + noise.subpixel * eps.astype(np.float64)
    out = np.where(valid & (disparity > 0), fb / np.where(disparity > 0, disparity, 1.0), 0.0)
    drop = ~valid
    # 2. Depth edges, widened by a random 1..edge_width_px.
    edge = _edges(z, noise.edge_jump)
    if noise.edge_width_px > 0 and edge.any():
        grown = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=noise.edge_width_px - 1) \
            if noise.edge_width_px > 1 else edge.astype(np.uint8)
        ring = grown.astype(bool) & ~edge
        edge |= ring & (rng.random(z.shape) < 0.5)
    drop |= edge
    # 3. Grazing angles.
    angle = np.degrees(np.arccos(np.clip(np.asarray(cos_incidence, dtype=np.float64), 0, 1)))
    p = np.clip((angle - noise.grazing_start_deg) / (noise.grazing_end_deg - noise.grazing_start_deg), 0, 1)
    drop |= rng.random(z.shape) < p
    # 4. Stereo shadow: the right imager cannot see the point.
    if noise.shadow:
        drop |= stereo_shadow(z, fb)
    # 5. Random dropouts.
    if noise.dropout > 0:
        drop |= rng.random(z.shape) < noise.dropout
    # 6. Quantisation and range.
    out[drop] = 0.0
    out[(out < noise.min_depth) | (out > noise.max_depth)] = 0.0
    if quantize:
        unit = camera.depth_scale * 1e-3
        out = np.round(out / unit) * unit
    return out
