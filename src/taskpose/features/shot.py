"""SHOT and colour SHOT descriptors with their local reference frames.

Tombari, Salti and Di Stefano, "Unique Signatures of Histograms for Local
Surface Description", ECCV 2010, and "A combined texture-shape descriptor for
enhanced 3D feature matching", ICIP 2011 (CSHOT). The definitions follow PCL
1.13 (``shot_lrf.hpp``, ``shot.hpp``), which is what the paper benchmarked:

* Local reference frame: the eigenvectors of the covariance of the neighbours
  within the support radius R, each weighted by R - d (the keypoint itself is
  left out); x is the largest-eigenvalue axis, z the smallest; the signs of x
  and z are those pointing at the majority of the neighbours (ties broken by
  the 5 neighbours around the median distance), and y = z x x.
* Histogram: 32 spatial volumes (8 azimuth x 2 elevation x 2 radial shells)
  times 11 bins of the cosine between each neighbour's normal and the LRF's z
  (PCL's 10 bins plus the one for cosine = 1, with PCL's wrap-around of the
  cosine interpolation), quadrilinear interpolation over cosine, radius,
  elevation and azimuth, L2 normalisation.
* CSHOT appends 32 x 31 bins of the CIELab colour distance to the keypoint
  (PCL's 30 colour bins), interpolated the same way; the 1344 values are
  normalised together.

Rows of keypoints with fewer than 5 neighbours (keypoint excluded) are NaN, as
are their LRFs.

The kernels are compiled with numba (cached on disk) and run over keypoints in
parallel; neighbours come from the grid search of ``neighbors.py``.
"""
from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange
from scipy.spatial import cKDTree

from ..errors import InputError
from ._checks import as_keypoints, as_normals, as_points, as_radius
from .neighbors import RadiusGrid, quiet_threading_warning, radius_neighbors

__all__ = ["SHOT_DIM", "CSHOT_DIM", "shot", "cshot", "shot_lrf", "rgb_to_lab"]

NR_SHAPE_BINS = 10        # PCL's nr_shape_bins_; each volume holds NR_SHAPE_BINS + 1 bins
NR_COLOR_BINS = 30        # PCL's nr_color_bins_
NR_VOLUMES = 32           # 8 azimuth x 2 elevation x 2 radial
SHOT_DIM = NR_VOLUMES * (NR_SHAPE_BINS + 1)                 # 352
CSHOT_DIM = SHOT_DIM + NR_VOLUMES * (NR_COLOR_BINS + 1)     # 1344
MIN_NEIGHBOURS = 5

_RAD_45 = math.pi / 4
_RAD_90 = math.pi / 2
_RAD_135 = 3 * math.pi / 4
_RAD_PI_7_8 = 7 * math.pi / 8
_CHUNK = 16384            # keypoints per neighbour query, bounds the CSR arrays' memory


# ---------------------------------------------------------------- colour

def _lab_tables():
    f = np.arange(256, dtype=np.float32) / np.float32(255.0)
    srgb = np.where(f > 0.04045, ((f + np.float32(0.055)) / np.float32(1.055)) ** np.float32(2.4),
                    f / np.float32(12.92)).astype(np.float32)
    g = np.arange(4000, dtype=np.float32) / np.float32(4000.0)
    xyz = np.where(g > 0.008856, g ** np.float32(0.3333),
                   (7.787 * g.astype(np.float64) + 16.0 / 116.0)).astype(np.float32)
    return srgb, xyz


_SRGB_LUT, _XYZ_LUT = _lab_tables()


def rgb_to_lab(colors) -> np.ndarray:
    """CIELab (D65) of 8-bit RGB with PCL's lookup tables, normalised as CSHOT uses it.

    Parameters
    ----------
    colors : (N, 3) uint8 RGB

    Returns
    -------
    (N, 3) float32: L / 100, a / 120, b / 120 (L in [0, 1], a and b in [-1, 1]).
    """
    c = np.asarray(colors)
    rgb = _SRGB_LUT[c.astype(np.intp)]
    m = np.array([[0.412453, 0.357580, 0.180423],
                  [0.212671, 0.715160, 0.072169],
                  [0.019334, 0.119193, 0.950227]], dtype=np.float32)
    xyz = rgb @ m.T
    xyz = xyz / np.array([0.95047, 1.0, 1.08883], dtype=np.float32)
    v = _XYZ_LUT[np.minimum((xyz * np.float32(4000)).astype(np.intp), 3999)]
    L = np.minimum(np.float32(116.0) * v[:, 1] - np.float32(16.0), np.float32(100.0))
    a = np.clip(np.float32(500.0) * (v[:, 0] - v[:, 1]), -120, 120)
    b = np.clip(np.float32(200.0) * (v[:, 1] - v[:, 2]), -120, 120)
    return np.stack([L / np.float32(100), a / np.float32(120), b / np.float32(120)], axis=1).astype(np.float32)


# ---------------------------------------------------------------- kernels

@numba.njit(cache=True)
def _local_rf(points, cx, cy, cz, nb, radius, rf):
    """SHOT LRF at (cx, cy, cz) from neighbours ``nb``; writes rows x, y, z into ``rf``.

    Returns False (and NaN rows) when fewer than 5 neighbours besides the centre.
    """
    n = nb.shape[0]
    vij = np.empty((n, 3))
    dist = np.empty(n)
    cov = np.zeros((3, 3))
    wsum = 0.0
    m = 0
    for t in range(n):
        j = nb[t]
        dx = points[j, 0] - cx
        dy = points[j, 1] - cy
        dz = points[j, 2] - cz
        if dx == 0.0 and dy == 0.0 and dz == 0.0:
            continue    # the centre itself (PCL compares coordinates)
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        w = radius - d
        vij[m, 0] = dx
        vij[m, 1] = dy
        vij[m, 2] = dz
        dist[m] = d
        cov[0, 0] += w * dx * dx
        cov[0, 1] += w * dx * dy
        cov[0, 2] += w * dx * dz
        cov[1, 1] += w * dy * dy
        cov[1, 2] += w * dy * dz
        cov[2, 2] += w * dz * dz
        wsum += w
        m += 1
    if m < 5 or not wsum > 0.0:
        rf[:, :] = np.nan
        return False
    cov[1, 0] = cov[0, 1]
    cov[2, 0] = cov[0, 2]
    cov[2, 1] = cov[1, 2]
    cov /= wsum
    for a in range(3):
        for b in range(3):
            if not np.isfinite(cov[a, b]):
                rf[:, :] = np.nan
                return False
    _, evecs = np.linalg.eigh(cov)
    order = np.empty(0, dtype=np.int64)
    axes = np.empty((2, 3))
    for q in range(2):
        col = 2 if q == 0 else 0          # x: largest eigenvalue, z: smallest
        for a in range(3):
            axes[q, a] = evecs[a, col]
        plus = 0
        for t in range(m):
            if vij[t, 0] * axes[q, 0] + vij[t, 1] * axes[q, 1] + vij[t, 2] * axes[q, 2] >= 0.0:
                plus += 1
        plus = 2 * plus - m
        flip = plus < 0
        if plus == 0:
            # PCL's tie rule: the 5 neighbours around the median distance decide.
            if order.shape[0] == 0:
                order = np.argsort(dist[:m])
            med = m // 2
            cnt = 0
            for i in range(-2, 3):
                t = order[med - i]
                if vij[t, 0] * axes[q, 0] + vij[t, 1] * axes[q, 1] + vij[t, 2] * axes[q, 2] > 0.0:
                    cnt += 1
            flip = cnt < 3
        if flip:
            for a in range(3):
                axes[q, a] = -axes[q, a]
    for a in range(3):
        rf[0, a] = axes[0, a]
        rf[2, a] = axes[1, a]
    rf[1, 0] = rf[2, 1] * rf[0, 2] - rf[2, 2] * rf[0, 1]
    rf[1, 1] = rf[2, 2] * rf[0, 0] - rf[2, 0] * rf[0, 2]
    rf[1, 2] = rf[2, 0] * rf[0, 1] - rf[2, 1] * rf[0, 0]
    return True


@numba.njit(cache=True, inline="always")
def _two_bins(v, upper, centre, width):
    """A value's linear split between its bin and the neighbouring one along the radius or the elevation.

    ``upper``: ``v`` is in the upper of the two bins, whose centre is ``centre``; ``width`` is a
    bin's width. Returns ``(own weight, neighbour weight, side)``: side -1 when the neighbour is
    the lower bin, +1 the upper, 0 none (``v`` beyond its bin's centre, away from the other bin).
    PCL's interpolateSingleChannel, written once for both axes.
    """
    d = (v - centre) / width
    if upper:
        if v > centre:
            return 1.0 - d, 0.0, 0
        return 1.0 + d, -d, -1
    if v < centre:
        return 1.0 + d, 0.0, 0
    return 1.0 - d, d, 1


@numba.njit(cache=True, inline="always")
def _vote(hist, base, nbins, bd, desc, self_w, r_vol, r_w, i_vol, i_w, a_vol, a_w):
    """One neighbour's votes in one channel (PCL interpolateSingleChannel's bin arithmetic)."""
    step = int(math.floor(bd + 0.5))
    frac = bd - step
    stride = nbins + 1
    vol = base + desc * stride
    if frac > 0:
        hist[vol + (step + 1) % nbins] += frac
    else:
        hist[vol + (step - 1 + nbins) % nbins] += -frac
    if r_vol >= 0:
        hist[base + r_vol * stride + step] += r_w
    if i_vol >= 0:
        hist[base + i_vol * stride + step] += i_w
    if a_vol >= 0:
        hist[base + a_vol * stride + step] += a_w
    hist[vol + step] += (1.0 - abs(frac)) + self_w


@numba.njit(parallel=True, cache=True)
def _shot_kernel(points, normals, lab, centres, centre_lab, indptr, nb, radius, mode, out, lrfs):
    """mode 0: LRF only; 1: SHOT (352); 2: CSHOT (1344)."""
    r14 = radius / 4.0
    r12 = radius / 2.0
    r34 = radius * 3.0 / 4.0
    K = centres.shape[0]
    dim = out.shape[1]
    for k in prange(K):
        cx = centres[k, 0]
        cy = centres[k, 1]
        cz = centres[k, 2]
        idx = nb[indptr[k]:indptr[k + 1]]
        rf = lrfs[k]
        ok = _local_rf(points, cx, cy, cz, idx, radius, rf)
        if mode == 0:
            continue
        if not ok or idx.shape[0] < MIN_NEIGHBOURS:
            out[k, :] = np.nan
            continue
        hist = np.zeros(dim)
        for t in range(idx.shape[0]):
            j = idx[t]
            nx = normals[j, 0]
            ny = normals[j, 1]
            nz = normals[j, 2]
            if not (np.isfinite(nx) and np.isfinite(ny) and np.isfinite(nz)):
                continue
            dx = points[j, 0] - cx
            dy = points[j, 1] - cy
            dz = points[j, 2] - cz
            distance = math.sqrt(dx * dx + dy * dy + dz * dz)
            if abs(distance) < 1e-15:
                continue
            cosine = nx * rf[2, 0] + ny * rf[2, 1] + nz * rf[2, 2]
            cosine = min(1.0, max(-1.0, cosine))
            bd_shape = (1.0 + cosine) * NR_SHAPE_BINS / 2.0
            x = dx * rf[0, 0] + dy * rf[0, 1] + dz * rf[0, 2]
            y = dx * rf[1, 0] + dy * rf[1, 1] + dz * rf[1, 2]
            z = dx * rf[2, 0] + dy * rf[2, 1] + dz * rf[2, 2]
            if abs(y) < 1e-30:
                y = 0.0
            if abs(x) < 1e-30:
                x = 0.0
            if abs(z) < 1e-30:
                z = 0.0
            # Volume index, PCL's bit layout: azimuth sector, elevation half, radial shell.
            bit4 = 1 if (y > 0 or (y == 0.0 and x < 0)) else 0
            if x > 0 or (x == 0.0 and y > 0):
                bit3 = 1 - bit4
            else:
                bit3 = bit4
            desc = ((bit4 << 3) + (bit3 << 2)) << 1
            if x * y > 0 or x == 0.0:
                desc += 0 if abs(x) >= abs(y) else 4
            else:
                desc += 4 if abs(x) > abs(y) else 0
            desc += 1 if z > 0 else 0
            desc += 2 if distance > r12 else 0

            self_w = 0.0
            # radial: the outer shell's neighbour is the inner one (desc - 2), and back
            upper = distance > r12
            own, r_w, side = _two_bins(distance, upper, r34 if upper else r14, r12)
            self_w += own
            r_vol = desc + 2 * side if side != 0 else -1
            # elevation: the lower half's neighbour is the upper one (desc + 1), and back
            inc_cos = min(1.0, max(-1.0, z / distance))
            inc = math.acos(inc_cos)
            upper = inc > _RAD_90 or (abs(inc - _RAD_90) < 1e-30 and z <= 0)
            own, i_w, side = _two_bins(inc, upper, _RAD_135 if upper else _RAD_45, _RAD_90)
            self_w += own
            i_vol = desc - side if side != 0 else -1
            # azimuth
            a_vol = -1
            a_w = 0.0
            if y != 0.0 or x != 0.0:
                az = math.atan2(y, x)
                sel = desc >> 2
                ad = (az - (-_RAD_PI_7_8 + _RAD_45 * sel)) / _RAD_45
                ad = max(-0.5, min(ad, 0.5))
                if ad > 0:
                    self_w += 1.0 - ad
                    a_vol = (desc + 4) % NR_VOLUMES
                    a_w = ad
                else:
                    self_w += 1.0 + ad
                    a_vol = (desc - 4 + NR_VOLUMES) % NR_VOLUMES
                    a_w = -ad
            _vote(hist, 0, NR_SHAPE_BINS, bd_shape, desc, self_w, r_vol, r_w, i_vol, i_w, a_vol, a_w)
            if mode == 2:
                cd = (abs(centre_lab[k, 0] - lab[j, 0])
                      + (abs(centre_lab[k, 1] - lab[j, 1]) + abs(centre_lab[k, 2] - lab[j, 2])) / 2.0) / 3.0
                cd = min(1.0, max(0.0, cd))
                _vote(hist, SHOT_DIM, NR_COLOR_BINS, cd * NR_COLOR_BINS, desc, self_w,
                      r_vol, r_w, i_vol, i_w, a_vol, a_w)
        norm = 0.0
        for q in range(dim):
            norm += hist[q] * hist[q]
        norm = math.sqrt(norm)
        for q in range(dim):
            out[k, q] = hist[q] / norm if norm > 0 else np.nan


# ---------------------------------------------------------------- public API

def _run(points, normals, colors, keypoints, radius, mode):
    pts = as_points(points)
    r = as_radius(radius)
    centres, kidx = as_keypoints(keypoints, pts)
    if mode >= 1:
        nrm = as_normals(normals, len(pts))
    else:
        nrm = np.zeros((1, 3))
    lab = np.zeros((1, 3))
    centre_lab = np.zeros((1, 3))
    if mode == 2:
        if colors is None:
            raise InputError("colours are required for CSHOT", field="colors")
        col = np.asarray(colors)
        if col.shape != pts.shape:
            raise InputError(f"expected shape {pts.shape} to match the points, got {col.shape}", field="colors")
        if col.dtype != np.uint8:
            if col.size and (not np.isfinite(col).all() or col.min() < 0 or col.max() > 255):
                raise InputError("expected 8-bit RGB values in 0..255", field="colors")
            col = col.astype(np.uint8)
        lab = rgb_to_lab(col).astype(np.float64)
    dim = {0: 1, 1: SHOT_DIM, 2: CSHOT_DIM}[mode]
    K = len(centres)
    out = np.empty((K, dim), dtype=np.float32)
    lrfs = np.empty((K, 3, 3))
    if K == 0:
        return out, lrfs
    grid = RadiusGrid(pts, r)
    if mode == 2:
        # The keypoint's own colour; for positions, that of the nearest surface point.
        kk = kidx if kidx is not None else cKDTree(pts).query(centres, workers=-1)[1]
        centre_lab = np.ascontiguousarray(lab[kk])
    for s in range(0, K, _CHUNK):
        e = min(K, s + _CHUNK)
        if grid.usable:
            indptr, nb = grid.query(centres[s:e])
        else:
            indptr, nb = radius_neighbors(pts, centres[s:e], r, method="kdtree")
        with quiet_threading_warning():
            _shot_kernel(pts, nrm, lab, centres[s:e], centre_lab[s:e] if mode == 2 else centre_lab,
                         indptr, nb, r, mode, out[s:e], lrfs[s:e])
    return out, lrfs


def shot(points, normals, keypoints, radius: float, return_lrf: bool = False):
    """SHOT descriptors (Tombari et al. 2010, PCL 1.13 ``SHOTEstimation``).

    Parameters
    ----------
    points : (N, 3) float, metres; the full-resolution surface (PCL's search surface)
    normals : (N, 3) float, unit normals of ``points``; NaN rows are skipped, as PCL does
    keypoints : (K,) int indices into ``points``, or (K, 3) float positions, metres
    radius : float, support radius R, metres (also the LRF radius)
    return_lrf : bool, also return the local reference frames

    Returns
    -------
    descriptors : (K, 352) float32, unit L2 norm; NaN rows where a keypoint has fewer
        than 5 neighbours besides itself within R
    lrf : (K, 3, 3) float64, rows = x, y, z axes in the cloud's frame (right-handed);
        NaN where the descriptor is NaN. Only when ``return_lrf``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> pts = np.c_[rng.uniform(-0.01, 0.01, (500, 2)), np.zeros(500)]
    >>> d = shot(pts, np.tile([0.0, 0.0, 1.0], (500, 1)), [0, 1], 0.005)
    >>> d.shape, bool(np.allclose(np.linalg.norm(d, axis=1), 1))
    ((2, 352), True)
    """
    desc, lrfs = _run(points, normals, None, keypoints, radius, mode=1)
    return (desc, lrfs) if return_lrf else desc


def cshot(points, normals, colors, keypoints, radius: float, return_lrf: bool = False):
    """Colour SHOT descriptors (Tombari et al. 2011, PCL 1.13 ``SHOTColorEstimation``).

    Parameters
    ----------
    points, normals, keypoints, radius, return_lrf : as in :func:`shot`
    colors : (N, 3) uint8 RGB of ``points``

    Returns
    -------
    descriptors : (K, 1344) float32: 352 shape values, then 992 colour values (CIELab
        L1-like distance to the keypoint's colour, 31 bins per volume), unit L2 norm
        over all 1344; NaN rows as in :func:`shot`
    lrf : (K, 3, 3) float64, only when ``return_lrf``
    """
    desc, lrfs = _run(points, normals, colors, keypoints, radius, mode=2)
    return (desc, lrfs) if return_lrf else desc


def shot_lrf(points, keypoints, radius: float) -> np.ndarray:
    """SHOT local reference frames alone (PCL ``SHOTLocalReferenceFrameEstimation``).

    Parameters
    ----------
    points : (N, 3) float, metres
    keypoints : (K,) int indices or (K, 3) float positions, metres
    radius : float, metres

    Returns
    -------
    (K, 3, 3) float64, rows = x, y, z axes; NaN where fewer than 5 neighbours besides the keypoint.
    """
    return _run(points, None, None, keypoints, radius, mode=0)[1]
