"""C2F: coarse-to-fine pose estimation with depth-rendering verification (``c2f``).

Stages (:meth:`CoarseToFineEstimator._run`), each with its parameters in the open:

1. **Hypotheses**: point pair feature voting (Drost et al. 2010, "Model globally, match
   locally"; :mod:`~taskpose.estimators.ppf_voting`, compiled, not OpenCV's) on the prepared
   scene thinned to ``ppf_step`` x the diameter and split into Euclidean clusters (DBSCAN), each
   cluster voting on its own and giving its ``n_ppf`` best pose clusters. Each pose is also
   composed with the part's half turns and near-symmetry flips
   (:func:`~taskpose.estimators.verify.flip_candidates`) unless the flip is one of the part's
   own symmetries (``models_info``): votes cannot tell a near-symmetric part from its half turn.
2. **Coarse ranking** (:meth:`~CoarseToFineEstimator._coarse_scores`): every candidate's
   ``coarse_points`` model points looked up in the observed depth image without z-buffer
   (agreement within one PPF step +1, seen through -``behind_weight``, nothing there
   -``miss_weight``); the best of each cluster and then the best others, ``n_refine`` in all, no
   two alike modulo the part's symmetries (:func:`pose_distance`); each moved to the best of a
   grid of shifts across its line of sight (``shift_step``, ``shift_steps``).
3. **Multi-hypothesis ICP**, point-to-plane (Chen & Medioni 1992) with a Tukey kernel, coarse to
   fine: all ``n_refine`` by projective association on the depth image (Blais & Levine 1995;
   the ICP of KinectFusion, Newcombe et al. 2011) with the model at diameter / 40, the
   ``n_polish`` best by nearest-neighbour association (:func:`icp`) at diameter / 80, and the
   winner finally on the model at 1 mm (the dataset's model resolution).
4. **Verification against the observed depth** at the sensor's resolution, after every ICP
   stage: the hypothesis' depth image is rendered (a z-buffer of its front-facing points,
   :func:`render_depth`) and compared pixel by pixel with the depth image of the raw scene
   (:func:`depth_agreement`): agreement within ``depth_tolerance`` counts for it (weighted by
   the agreement of the normals), a pixel where the sensor sees *behind* the rendered surface
   (through where the part would be), or sees the support there, counts against it, an empty
   pixel counts a little against it, one where the scene lies in front is an occlusion and
   counts neither way. These are the model-to-scene and occlusion terms of render-and-compare
   verification (Aldoma et al. 2012, "A global hypotheses verification method for 3D object
   recognition"; the final depth check of Hinterstoisser et al. 2012; the visible-surface test
   of the BOP VSD error). This is what separates a half turn of a part whose one-sided features
   are 5 mm or more high: the turned hypothesis puts a terminal box where the sensor sees the
   flange, and the flange where it sees the box.
5. **Flips of the winner**: the best polished hypothesis turned by each flip (always) and by
   the ``n_turns`` best (coarse score) of the turns about the model's axes in ``turn_step_deg``
   steps, each shifted, refined and verified the same way; one that verifies better wins.

The projective ICP searches its window ring by ring from the projected pixel and stops at the
first ring that cannot hold a nearer point (the whole window's association, at a fraction of
its cost); an ICP distance's steps end when a step turns the part by less than
``icp_tolerance[0]`` and moves its centre by less than ``icp_tolerance[1]``.

The virtual camera needs no intrinsics: the scene is in the sensor frame, so a pinhole at its
origin looking along +z has the sensor's rays whatever its focal length; the focal length is
chosen per image so that a pixel spans ``pixel_size`` (1 mm) at the prepared scene's median
depth, about the D415's pixel over the working range (0.5-1.2 mm at 0.3-0.8 m), so the raw
cloud fills the image with few holes.

CPU only; no learning; deterministic for a given ``seed`` (Open3D's voxel thinning and DBSCAN,
numba kernels without parallel reductions, NumPy's generator).
"""
from __future__ import annotations

import numba
import numpy as np

from ..cloud import PointCloud
from .base import EstimationError, Estimator
from .verify import flip_candidates, rotation_about

__all__ = ["CoarseToFineEstimator", "grid_focal", "render_depth", "DepthView", "depth_agreement", "icp", "pose_distance",
           "VirtualCamera", "thin"]


def thin(points, normals, voxel: float):
    """Voxel-grid thinning of an oriented cloud: the centroid (and mean normal) per voxel (Open3D).

    Parameters
    ----------
    points : (K, 3) float, metres
    normals : (K, 3) float or None, unit normals (averaged per voxel and renormalised)
    voxel : float, metres, the grid's edge

    Returns
    -------
    points (L, 3) float64, normals (L, 3) float64 or None
    """
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
    out = pc.voxel_down_sample(float(voxel))
    p = np.ascontiguousarray(out.points, dtype=np.float64)
    n = np.asarray(out.normals) if normals is not None else None
    if n is not None:
        n = np.ascontiguousarray(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))
    return p, n


def grid_focal(points):
    """The focal length (px) of the pixel grid a depth image's cloud was back-projected from, or None.

    A depth pixel (u, v) with depth z back-projects to x = (u - cx) z / fx, so x / z takes the
    values (u - cx) / fx, 1 / fx apart whatever the depth noise: the smallest gap between the
    distinct values of x / z is 1 / fx. A cloud that is no image's (resampled, voxel-thinned) has
    arbitrarily small gaps: None when the estimate exceeds 1e5 px.

    Parameters
    ----------
    points : (N, 3) float, sensor frame, metres
    """
    p = np.asarray(points, dtype=np.float64)
    p = p[p[:, 2] > 1e-6]
    if len(p) < 100:
        return None
    gaps = np.diff(np.unique(np.round(p[:, 0] / p[:, 2], 9)))
    gaps = gaps[gaps > 0]
    if len(gaps) == 0:
        return None
    f = 1.0 / float(np.percentile(gaps, 1))
    return f if f < 1e5 else None


class VirtualCamera:
    """A pinhole at the sensor origin looking along +z: the sensor's rays, at a resolution of our choice.

    Pixel ``(u, v) = floor(f x / z + cx), floor(f y / z + cy)`` of a point (x, y, z) in the sensor
    frame (metres); linear index ``v * cols + u``.

    Parameters
    ----------
    f : float, focal length, pixels
    cx, cy : float, principal point, pixels (the window's origin is pixel (0, 0))
    shape : (rows, cols)
    pixel_size : float, metres, the span of a pixel at the depth it was chosen for (``for_points``)
    """

    def __init__(self, f: float, cx: float, cy: float, shape, pixel_size: float = 0.0):
        self.f, self.cx, self.cy, self.shape = float(f), float(cx), float(cy), tuple(int(s) for s in shape)
        self.pixel_size = float(pixel_size)  # m, the pixel's span at the depth it was chosen for

    @classmethod
    def for_points(cls, points, pixel_size: float, margin_px: int = 4, max_focal: float | None = None
                   ) -> "VirtualCamera":
        """The camera whose pixel spans ``pixel_size`` (m) at the points' median depth, framing them all.

        With ``max_focal`` (px) the focal length is at most that (pixels no finer than the sensor's,
        :func:`grid_focal`: a finer image of the observed cloud has holes); ``pixel_size`` is then
        the pixel's actual span at the median depth.
        """
        p = np.asarray(points, dtype=np.float64)
        z = p[:, 2]
        zm = float(np.median(z))
        f = zm / float(pixel_size)
        if max_focal is not None and f > float(max_focal):
            f = float(max_focal)
            pixel_size = zm / f
        x, y = p[:, 0] / z, p[:, 1] / z
        cx = -f * float(x.min()) + margin_px
        cy = -f * float(y.min()) + margin_px
        shape = (int(np.ceil(f * (y.max() - y.min()))) + 2 * margin_px + 1,
                 int(np.ceil(f * (x.max() - x.min()))) + 2 * margin_px + 1)
        return cls(f, cx, cy, shape, float(pixel_size))

    def pixels(self, points):
        """Linear pixel index (N,) int64 of each point (N, 3) and whether it falls in the window (N,) bool."""
        p = np.asarray(points, dtype=np.float64)
        z = np.where(p[:, 2] > 1e-6, p[:, 2], np.nan)
        with np.errstate(invalid="ignore"):
            u = np.floor(self.f * p[:, 0] / z + self.cx)
            v = np.floor(self.f * p[:, 1] / z + self.cy)
        inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (v >= 0) & (u < self.shape[1]) & (v < self.shape[0])
        idx = np.where(inside, v * self.shape[1] + u, 0).astype(np.int64)
        return idx, inside


@numba.njit(cache=True)
def _observe(points, flags, f, cx, cy, H, W, merge):
    """Depth image of a cloud: per pixel the mean of the points within ``merge`` (m) of the nearest one,
    and the flag of the nearest one."""
    n = len(points)
    pix = np.full(n, -1, dtype=np.int64)
    zmin = np.zeros(H * W)
    flag = np.zeros(H * W, dtype=np.bool_)
    for i in range(n):
        pz = points[i, 2]
        if pz <= 1e-6:
            continue
        u = int(np.floor(f * points[i, 0] / pz + cx))
        v = int(np.floor(f * points[i, 1] / pz + cy))
        if u < 0 or v < 0 or u >= W or v >= H:
            continue
        k = v * W + u
        pix[i] = k
        if zmin[k] == 0.0 or pz < zmin[k]:
            zmin[k] = pz
            flag[k] = flags[i]
    xyz = np.zeros((H * W, 3))
    cnt = np.zeros(H * W)
    for i in range(n):
        k = pix[i]
        if k >= 0 and points[i, 2] <= zmin[k] + merge:
            xyz[k] += points[i]
            cnt[k] += 1.0
    z = np.zeros(H * W)
    for k in range(H * W):
        if cnt[k] > 0:
            xyz[k] /= cnt[k]
            z[k] = xyz[k, 2]
    return z, xyz, flag


@numba.njit(cache=True)
def _image_normals(z, xyz, H, W, r, max_step):
    """Normals of an organised cloud: the cross product of central differences ``r`` pixels apart
    (one-sided at gaps; a neighbour more than ``max_step`` (m) away in depth is a gap), towards the sensor."""
    nrm = np.zeros((H * W, 3))
    for v in range(H):
        for u in range(W):
            k = v * W + u
            if z[k] <= 0.0:
                continue
            # the differences as scalars (a small array per pixel would be allocated per pixel); the
            # x and y blocks are written out alike, as the other compiled loops inline their arithmetic
            gx0 = gx1 = gx2 = gy0 = gy1 = gy2 = 0.0
            okx = False
            oky = False
            for s in (r, 1):
                if not okx:
                    a = v * W + min(u + s, W - 1)
                    b = v * W + max(u - s, 0)
                    za = z[a] > 0.0 and abs(z[a] - z[k]) <= max_step and a != k
                    zb = z[b] > 0.0 and abs(z[b] - z[k]) <= max_step and b != k
                    if za or zb:
                        hi = a if za else k
                        lo = b if zb else k
                        gx0 = xyz[hi, 0] - xyz[lo, 0]
                        gx1 = xyz[hi, 1] - xyz[lo, 1]
                        gx2 = xyz[hi, 2] - xyz[lo, 2]
                        okx = True
                if not oky:
                    a = min(v + s, H - 1) * W + u
                    b = max(v - s, 0) * W + u
                    za = z[a] > 0.0 and abs(z[a] - z[k]) <= max_step and a != k
                    zb = z[b] > 0.0 and abs(z[b] - z[k]) <= max_step and b != k
                    if za or zb:
                        hi = a if za else k
                        lo = b if zb else k
                        gy0 = xyz[hi, 0] - xyz[lo, 0]
                        gy1 = xyz[hi, 1] - xyz[lo, 1]
                        gy2 = xyz[hi, 2] - xyz[lo, 2]
                        oky = True
            if not (okx and oky):
                continue
            n0 = gx1 * gy2 - gx2 * gy1
            n1 = gx2 * gy0 - gx0 * gy2
            n2 = gx0 * gy1 - gx1 * gy0
            L = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            if L < 1e-15:
                continue
            if n0 * xyz[k, 0] + n1 * xyz[k, 1] + n2 * xyz[k, 2] > 0.0:
                L = -L
            nrm[k, 0] = n0 / L
            nrm[k, 1] = n1 / L
            nrm[k, 2] = n2 / L
    return nrm


@numba.njit(cache=True)
def _render_agreement(mp, mn, T, f, cx, cy, H, W, obs_z, obs_n, obs_bg, zbuf, nbuf, touched, tol, min_cos, miss_w,
                      behind_w, soft, footprint):
    """z-buffer the front-facing model points at pose T, compare with the observed depth (``depth_agreement``).

    Each point covers the pixels its square footprint (side ``footprint`` m, centred on it) overlaps
    (:func:`render_depth`)."""
    n_t = 0
    for i in range(len(mp)):
        # the point and normal transformed and projected inline, as in the other kernels:
        # each kernel is one compiled loop (deliberate repetition; a call per point costs)
        px = T[0, 0] * mp[i, 0] + T[0, 1] * mp[i, 1] + T[0, 2] * mp[i, 2] + T[0, 3]
        py = T[1, 0] * mp[i, 0] + T[1, 1] * mp[i, 1] + T[1, 2] * mp[i, 2] + T[1, 3]
        pz = T[2, 0] * mp[i, 0] + T[2, 1] * mp[i, 1] + T[2, 2] * mp[i, 2] + T[2, 3]
        nx = T[0, 0] * mn[i, 0] + T[0, 1] * mn[i, 1] + T[0, 2] * mn[i, 2]
        ny = T[1, 0] * mn[i, 0] + T[1, 1] * mn[i, 1] + T[1, 2] * mn[i, 2]
        nz = T[2, 0] * mn[i, 0] + T[2, 1] * mn[i, 1] + T[2, 2] * mn[i, 2]
        if pz <= 1e-6 or nx * px + ny * py + nz * pz >= 0.0:
            continue  # behind the sensor, or facing away from it
        uf = f * px / pz + cx
        vf = f * py / pz + cy
        half = 0.5 * footprint * f / pz
        u0 = max(int(np.floor(uf - half)), 0)
        u1 = min(int(np.floor(uf + half)), W - 1)
        v0 = max(int(np.floor(vf - half)), 0)
        v1 = min(int(np.floor(vf + half)), H - 1)
        for v in range(v0, v1 + 1):
            for u in range(u0, u1 + 1):
                k = v * W + u
                if zbuf[k] == 0.0:
                    touched[n_t] = k
                    n_t += 1
                elif pz >= zbuf[k]:
                    continue
                zbuf[k] = pz
                nbuf[k, 0] = nx
                nbuf[k, 1] = ny
                nbuf[k, 2] = nz
    score = 0.0
    counts = np.zeros(5, dtype=np.int64)  # rendered, explained, behind, missing, occluded
    for q in range(n_t):
        k = touched[q]
        zm = zbuf[k]
        zo = obs_z[k]
        counts[0] += 1
        if obs_bg[k]:
            # the sensor sees the support there: the part cannot be there, unless this is its
            # rim touching the support (neither for nor against: the support explains nothing)
            if abs(zo - zm) > tol:
                counts[2] += 1
                score -= behind_w
        elif zo <= 0.0:
            counts[3] += 1
            score -= miss_w
        else:
            d = zo - zm
            if abs(d) <= tol:
                counts[1] += 1
                c = abs(nbuf[k, 0] * obs_n[k, 0] + nbuf[k, 1] * obs_n[k, 1] + nbuf[k, 2] * obs_n[k, 2])
                score += (1.0 if c >= min_cos else 0.5) * (1.0 - soft * (d / tol) ** 2)
            elif d > tol:
                counts[2] += 1
                score -= behind_w
            else:
                counts[4] += 1
        zbuf[k] = 0.0
    return score, counts


@numba.njit(cache=True)
def _coarse_kernel(poses, mp, mn, f, cx, cy, H, W, obs_z, obs_bg, tol, miss_w, behind_w):
    """Per pose: the coarse depth agreement of the front-facing model points, looked up without z-buffer."""
    out = np.zeros(len(poses))
    for q in range(len(poses)):
        T = poses[q]
        score = 0.0
        for i in range(len(mp)):
            # the point and normal transformed and projected inline, as in the other kernels:
            # each kernel is one compiled loop (deliberate repetition; a call per point costs)
            px = T[0, 0] * mp[i, 0] + T[0, 1] * mp[i, 1] + T[0, 2] * mp[i, 2] + T[0, 3]
            py = T[1, 0] * mp[i, 0] + T[1, 1] * mp[i, 1] + T[1, 2] * mp[i, 2] + T[1, 3]
            pz = T[2, 0] * mp[i, 0] + T[2, 1] * mp[i, 1] + T[2, 2] * mp[i, 2] + T[2, 3]
            nx = T[0, 0] * mn[i, 0] + T[0, 1] * mn[i, 1] + T[0, 2] * mn[i, 2]
            ny = T[1, 0] * mn[i, 0] + T[1, 1] * mn[i, 1] + T[1, 2] * mn[i, 2]
            nz = T[2, 0] * mn[i, 0] + T[2, 1] * mn[i, 1] + T[2, 2] * mn[i, 2]
            if pz <= 1e-6 or nx * px + ny * py + nz * pz >= 0.0:
                continue
            u = int(np.floor(f * px / pz + cx))
            v = int(np.floor(f * py / pz + cy))
            if u < 0 or v < 0 or u >= W or v >= H:
                continue
            k = v * W + u
            zo = obs_z[k]
            d = zo - pz
            if obs_bg[k]:
                if abs(d) > tol:
                    score -= behind_w
            elif zo <= 0.0:
                score -= miss_w
            elif abs(d) <= tol:
                score += 1.0
            elif d > tol:
                score -= behind_w
        out[q] = score
    return out


@numba.njit(cache=True)
def _rodrigues(w):
    th = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    R = np.eye(3)
    if th < 1e-12:
        return R
    k = w / th
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2], K[1, 0], K[1, 2], K[2, 0], K[2, 1] = -k[2], k[1], k[2], -k[0], -k[1], k[0]
    return R + np.sin(th) * K + (1.0 - np.cos(th)) * (K @ K)


@numba.njit(cache=True)
def _converged(x, T, centre, tol_angle, tol_shift):
    """Whether an ICP step x = (rotation vector, translation), applied on the left to T, turns the
    model by less than ``tol_angle`` (rad) and moves its ``centre`` (model frame) by less than
    ``tol_shift`` (m). (The step's translation alone is no measure: a turn about the sensor's
    origin moves a part 0.5 m away along with it.)"""
    cx = T[0, 0] * centre[0] + T[0, 1] * centre[1] + T[0, 2] * centre[2] + T[0, 3]
    cy = T[1, 0] * centre[0] + T[1, 1] * centre[1] + T[1, 2] * centre[2] + T[1, 3]
    cz = T[2, 0] * centre[0] + T[2, 1] * centre[1] + T[2, 2] * centre[2] + T[2, 3]
    # to first order the centre moves by w x c + t
    mx = x[1] * cz - x[2] * cy + x[3]
    my = x[2] * cx - x[0] * cz + x[4]
    mz = x[0] * cy - x[1] * cx + x[5]
    return (np.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2) < tol_angle
            and np.sqrt(mx * mx + my * my + mz * mz) < tol_shift)


@numba.njit(cache=True)
def _icp_projective(mp, mn, T0, f, cx, cy, H, W, obs_z, obs_xyz, obs_n, obs_bg, dist, kernel, iterations, min_cos,
                    win, prune=True, tol_angle=1e-6, tol_shift=1e-6):
    """Point-to-plane ICP with projective data association and a Tukey kernel.

    Each front-facing model point meets the nearest observed point among the pixels within
    ``win`` of its own (projective association, Blais & Levine 1995, KinectFusion's ICP, widened
    to a window so that edges and holes pull in the image plane too). The window is searched ring
    by ring from the centre; with ``prune`` the search stops when no farther ring can hold a
    nearer point (the same association as the whole window, at a fraction of its cost)."""
    T = T0.copy()
    n_in = 0
    rmse = np.inf
    d2max = dist * dist
    centre = np.zeros(3)
    for i in range(len(mp)):
        centre += mp[i]
    centre /= max(len(mp), 1)
    for _ in range(iterations):
        A = np.zeros((6, 6))
        b = np.zeros(6)
        n_in = 0
        sse = 0.0
        J = np.zeros(6)
        for i in range(len(mp)):
            # the point and normal transformed and projected inline, as in the other kernels:
            # each kernel is one compiled loop (deliberate repetition; a call per point costs)
            px = T[0, 0] * mp[i, 0] + T[0, 1] * mp[i, 1] + T[0, 2] * mp[i, 2] + T[0, 3]
            py = T[1, 0] * mp[i, 0] + T[1, 1] * mp[i, 1] + T[1, 2] * mp[i, 2] + T[1, 3]
            pz = T[2, 0] * mp[i, 0] + T[2, 1] * mp[i, 1] + T[2, 2] * mp[i, 2] + T[2, 3]
            nx = T[0, 0] * mn[i, 0] + T[0, 1] * mn[i, 1] + T[0, 2] * mn[i, 2]
            ny = T[1, 0] * mn[i, 0] + T[1, 1] * mn[i, 1] + T[1, 2] * mn[i, 2]
            nz = T[2, 0] * mn[i, 0] + T[2, 1] * mn[i, 1] + T[2, 2] * mn[i, 2]
            if pz <= 1e-6 or nx * px + ny * py + nz * pz >= 0.0:
                continue
            u = int(np.floor(f * px / pz + cx))
            v = int(np.floor(f * py / pz + cy))
            if u < 0 or v < 0 or u >= W or v >= H:
                continue
            k = -1
            best = d2max
            # rings of pixels around (u, v), nearest first; a point r pixels out lies at least
            # (r - 1) x rho from this one (rho: the span of a pixel across the ray at this point,
            # with 10 % to spare), so once the best is nearer the rest cannot beat it
            rho = 0.9 * pz * pz / (f * np.sqrt(px * px + py * py + pz * pz))
            for ring in range(win + 1):
                if prune and ring >= 2 and best <= ((ring - 1) * rho) ** 2:
                    break
                for vv in range(v - ring, v + ring + 1):
                    if vv < 0 or vv >= H:
                        continue
                    # the ring's top and bottom rows whole, its other rows at both ends
                    stride = 1 if (vv == v - ring or vv == v + ring) else 2 * ring
                    for uu in range(u - ring, u + ring + 1, stride):
                        if uu < 0 or uu >= W:
                            continue
                        kk = vv * W + uu
                        if obs_z[kk] <= 0.0 or obs_bg[kk]:
                            continue
                        ex = px - obs_xyz[kk, 0]
                        ey = py - obs_xyz[kk, 1]
                        ez = pz - obs_xyz[kk, 2]
                        e2 = ex * ex + ey * ey + ez * ez
                        if e2 < best or (e2 == best and k < 0):
                            best = e2
                            k = kk
            if k < 0:
                continue
            qx, qy, qz = obs_xyz[k, 0], obs_xyz[k, 1], obs_xyz[k, 2]
            dx, dy, dz = px - qx, py - qy, pz - qz
            mx, my, mz = obs_n[k, 0], obs_n[k, 1], obs_n[k, 2]
            if nx * mx + ny * my + nz * mz < min_cos:
                continue
            r = dx * mx + dy * my + dz * mz
            w = 1.0
            if kernel > 0.0:
                a = r / kernel
                if a * a >= 1.0:
                    continue
                w = (1.0 - a * a) ** 2
            J[0] = py * mz - pz * my
            J[1] = pz * mx - px * mz
            J[2] = px * my - py * mx
            J[3], J[4], J[5] = mx, my, mz
            for a1 in range(6):
                b[a1] -= w * J[a1] * r
                for a2 in range(6):
                    A[a1, a2] += w * J[a1] * J[a2]
            n_in += 1
            sse += r * r
        if n_in < 6:
            break
        x = np.linalg.solve(A + 1e-12 * np.eye(6), b)
        dT = np.eye(4)
        dT[:3, :3] = _rodrigues(x[:3])
        dT[:3, 3] = x[3:]
        T = dT @ T
        rmse = np.sqrt(sse / n_in)
        if _converged(x, T, centre, tol_angle, tol_shift):
            break
    return T, n_in, rmse


class DepthView:
    """The observed scene as a depth image of a :class:`VirtualCamera`: depth, points and normals per pixel.

    A pixel holds the mean of the cloud's points within ``merge`` of its nearest one; its normal is
    the cross product of central differences two pixels apart in the image (an organised cloud's
    normals, towards the sensor). ``agreement(T, points, normals)`` renders a model at pose T and
    scores it against the image (``depth_agreement``); ``icp(T, points, normals, distances)``
    refines T by projective point-to-plane ICP. Both run compiled (numba), on scratch buffers
    of the view.
    """

    def __init__(self, scene_points, camera: VirtualCamera, *, merge: float = 0.003, normal_step: int = 2,
                 normals_of=None, background=None):
        self.camera = camera
        H, W = camera.shape
        pts = np.ascontiguousarray(scene_points, dtype=np.float64)
        flags = np.zeros(len(pts), dtype=bool) if background is None else np.asarray(background, dtype=bool)
        self.z, self.xyz, self.background = _observe(pts, flags, camera.f, camera.cx, camera.cy, H, W, float(merge))
        self.normals = _image_normals(self.z, self.xyz, H, W, int(normal_step), 4.0 * float(merge))
        if normals_of is not None:  # better normals of some points (N, 3), (N, 3): they replace the image's
            p, n = normals_of
            idx, inside = camera.pixels(p)
            inside &= np.abs(self.z[idx] - p[:, 2]) <= merge
            self.normals[idx[inside]] = n[inside]
        self._zbuf = np.zeros(H * W)
        self._nbuf = np.zeros((H * W, 3))
        self._touched = np.zeros(0, dtype=np.int64)

    def normals_at(self, points):
        """The image's normal at each point's pixel (N, 3); zeros where the pixel is empty."""
        idx, inside = self.camera.pixels(points)
        out = np.zeros((len(idx), 3))
        out[inside] = self.normals[idx[inside]]
        return out

    def agreement(self, T, points, normals, *, tolerance: float, min_cos: float = 0.7, miss_weight: float = 0.5,
                  behind_weight: float = 1.0, soft: bool = False, footprint: float = 0.0):
        """``(score, counts)`` as :func:`depth_agreement`, of the model (points, outward normals) at pose T."""
        if len(self._touched) < len(self.z):  # each pixel is touched once at most
            self._touched = np.zeros(len(self.z), dtype=np.int64)
        c = self.camera
        score, n = _render_agreement(points, normals, np.ascontiguousarray(T, dtype=np.float64), c.f, c.cx, c.cy,
                                     c.shape[0], c.shape[1], self.z, self.normals, self.background, self._zbuf,
                                     self._nbuf,
                                     self._touched, float(tolerance), float(min_cos), float(miss_weight),
                                     float(behind_weight), float(bool(soft)), float(footprint))
        return float(score), dict(zip(("rendered", "explained", "behind", "missing", "occluded"), map(int, n)))

    def icp(self, T, points, normals, *, distances, iterations: int = 10, kernel: float = 0.0,
            min_cos: float = 0.5, max_window: int = 4, prune: bool = True, tolerance=(1e-6, 1e-6)):
        """T refined once per correspondence distance (m), coarse to fine: ``T, n_inliers, rmse``.

        The association window spans the distance at the camera's nominal pixel size
        (``VirtualCamera.pixel_size``), at most ``max_window`` pixels either side; ``prune``
        stops its search at the first ring that cannot hold a nearer point (False: the whole window).
        A distance's steps end when one turns the model by less than ``tolerance[0]`` (rad) and
        moves its centre by less than ``tolerance[1]`` (m).
        """
        c = self.camera
        T = np.ascontiguousarray(T, dtype=np.float64)
        n, rmse = 0, np.inf
        for dist in distances:
            win = int(np.clip(np.ceil(float(dist) / c.pixel_size), 1, max_window))
            T, n, rmse = _icp_projective(points, normals, T, c.f, c.cx, c.cy, c.shape[0], c.shape[1], self.z,
                                         self.xyz, self.normals, self.background, float(dist), float(kernel or 0.0),
                                         int(iterations), float(min_cos), win, bool(prune),
                                         float(tolerance[0]), float(tolerance[1]))
        return T, int(n), float(rmse)


def depth_agreement(rendered, observed, observed_normals, *, tolerance: float, min_cos: float = 0.7,
                    miss_weight: float = 0.5, behind_weight: float = 1.0, background=None, soft: bool = False):
    """How well a rendered hypothesis agrees with the observed depth image (higher is better).

    Per rendered pixel with model depth ``z_m`` and observed depth ``z_o`` (0: nothing observed),
    ``d = z_o - z_m``:

    - the pixel shows the support (``background``): ``|d| > tolerance`` (the part would hide the
      table the sensor sees, or lie below it) ``-behind_weight``, else 0 (a rim on the table);
    - ``|d| <= tolerance``: explained, ``+1`` when the normals agree (``|cos| >= min_cos``), else
      ``+0.5``; with ``soft`` times ``1 - (d / tolerance)^2`` (an Epanechnikov profile: a 3 mm
      residual at a 4 mm tolerance counts 0.44, so that features a few millimetres high weigh);
    - ``d > tolerance``: the sensor saw through where the part would be, ``-behind_weight``;
    - nothing observed: the part would have been seen there, ``-miss_weight``;
    - ``d < -tolerance``: something in front, an occlusion: 0.

    These are the model-to-scene and occlusion terms of render-and-compare verification
    (Aldoma et al. 2012, "A global hypotheses verification method for 3D object recognition";
    the visible-surface test of the BOP VSD error, Hodan et al. 2016).

    Parameters
    ----------
    rendered : tuple ``(pixels (P,) int, depth (P,) m, normals (P, 3))`` (:func:`render_depth`)
    observed : (H * W,) float, m, the flattened observed depth image (0 = no depth)
    observed_normals : (H * W, 3) float, unit normals of the observed pixels (sensor frame)
    tolerance : float, m
    background : (H * W,) bool or None, pixels of the support plane

    Returns
    -------
    score : float
    counts : dict of int, {"rendered", "explained", "behind", "missing", "occluded"}

    :meth:`DepthView.agreement` computes the same, compiled, rendering as it goes.
    """
    pix, zm, nm = rendered
    pix = np.asarray(pix, dtype=np.int64)
    zo = np.asarray(observed, dtype=np.float64)[pix]
    bg = np.zeros(len(pix), dtype=bool) if background is None else np.asarray(background, dtype=bool)[pix]
    seen = (zo > 0) & ~bg
    d = zo - zm
    explained = seen & (np.abs(d) <= tolerance)
    behind = (seen & (d > tolerance)) | (bg & (np.abs(d) > tolerance))
    missing = (zo <= 0) & ~bg
    cos = np.abs(np.einsum("ij,ij->i", nm[explained], np.asarray(observed_normals)[pix[explained]]))
    gain = np.where(cos >= min_cos, 1.0, 0.5)
    if soft:
        gain = gain * (1.0 - (d[explained] / tolerance) ** 2)
    score = float(gain.sum()) - behind_weight * float(behind.sum()) - miss_weight * float(missing.sum())
    counts = {"rendered": int(len(pix)), "explained": int(explained.sum()), "behind": int(behind.sum()),
              "missing": int(missing.sum()), "occluded": int((seen & (d < -tolerance)).sum())}
    return score, counts


def render_depth(T_sensor_model, model_points, model_normals, camera: VirtualCamera, footprint: float = 0.0):
    """The model's depth image at a pose: a z-buffer of its front-facing points.

    A point is drawn when its normal faces the sensor (``n . p < 0``, the sensor at the origin)
    and it lies in front of it (z > 0); it covers the pixels its square footprint overlaps (side
    ``footprint`` m, centred on it: a surfel splat; 0: the pixel it falls in); per pixel the
    nearest drawn point wins (the first of equal depths). The reference implementation of what :meth:`DepthView.agreement` renders,
    with the same arithmetic.

    Parameters
    ----------
    T_sensor_model : (4, 4) float, metres
    model_points : (M, 3) float, model frame, metres
    model_normals : (M, 3) float, unit outward normals, model frame
    camera : VirtualCamera
    footprint : float, m, side of the square a point covers (the model's sampling: no holes)

    Returns
    -------
    pixels : (P,) int64, linear pixel indices (row * width + column), ascending
    depth : (P,) float64, metres
    normals : (P, 3) float64, sensor frame
    """
    T = np.asarray(T_sensor_model, dtype=np.float64)
    m = np.asarray(model_points, dtype=np.float64)
    mn = np.asarray(model_normals, dtype=np.float64)
    # the compiled kernels' arithmetic, term by term, so that both put a point in the same pixel
    p = np.stack([T[i, 0] * m[:, 0] + T[i, 1] * m[:, 1] + T[i, 2] * m[:, 2] + T[i, 3] for i in range(3)], axis=1)
    n = np.stack([T[i, 0] * mn[:, 0] + T[i, 1] * mn[:, 1] + T[i, 2] * mn[:, 2] for i in range(3)], axis=1)
    facing = n[:, 0] * p[:, 0] + n[:, 1] * p[:, 1] + n[:, 2] * p[:, 2]
    keep = (p[:, 2] > 1e-6) & (facing < 0.0)
    # the pixels each point's footprint overlaps
    z = np.where(keep, p[:, 2], 1.0)
    uf = camera.f * p[:, 0] / z + camera.cx
    vf = camera.f * p[:, 1] / z + camera.cy
    half = 0.5 * float(footprint) * camera.f / z
    rows, cols = camera.shape
    u0 = np.maximum(np.floor(uf - half), 0)
    u1 = np.minimum(np.floor(uf + half), cols - 1)
    v0 = np.maximum(np.floor(vf - half), 0)
    v1 = np.minimum(np.floor(vf + half), rows - 1)
    keep &= (u0 <= u1) & (v0 <= v1)
    idx = np.flatnonzero(keep)
    nu, nv = (u1 - u0 + 1)[idx].astype(np.int64), (v1 - v0 + 1)[idx].astype(np.int64)
    pt, pixel = [], []
    for dv in range(int(nv.max()) if len(idx) else 0):
        for du in range(int(nu.max())):
            sel = (dv < nv) & (du < nu)
            pt.append(idx[sel])
            pixel.append(((v0[idx[sel]] + dv) * cols + u0[idx[sel]] + du).astype(np.int64))
    if not pt:
        return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, 3))
    pt, pixel = np.concatenate(pt), np.concatenate(pixel)
    # by pixel, then depth, then point: per pixel the nearest, the first point of equal depths (the kernels' rule)
    order = np.lexsort((pt, p[pt, 2], pixel))
    first = np.ones(len(order), dtype=bool)
    first[1:] = pixel[order][1:] != pixel[order][:-1]
    win = order[first]
    return pixel[win], p[pt[win], 2], n[pt[win]]


def pose_distance(A, B, symmetries=()):
    """Distance of two poses, the smaller over the part's symmetries: ``(translation m, rotation rad)``.

    Between A and B S for each S in ``[I, *symmetries]``: the distance of the frames' origins
    (metres) and the angle of ``A_R^T (B S)_R`` (radians, 0 to pi); the S with the smallest
    ``translation + 0.1 m x rotation`` is taken (a 1 degree turn weighs like 1.7 mm).

    Parameters
    ----------
    A, B : (4, 4) float, poses (metres)
    symmetries : sequence of (4, 4), model-frame symmetries (BOP ``symmetries_discrete``)
    """
    best = (np.inf, np.inf)
    for S in [np.eye(4), *symmetries]:
        Bs = np.asarray(B, dtype=np.float64) @ np.asarray(S, dtype=np.float64)
        dt = float(np.linalg.norm(A[:3, 3] - Bs[:3, 3]))
        c = (np.trace(A[:3, :3].T @ Bs[:3, :3]) - 1.0) / 2.0
        dr = float(np.arccos(np.clip(c, -1.0, 1.0)))
        if dt + dr * 0.1 < best[0] + best[1] * 0.1:
            best = (dt, dr)
    return best


def icp(T, source_points, source_normals, target_points, target_normals, *, distances, iterations: int = 10,
        kernel: float = 0.0, min_cos: float = 0.5, max_points: int = 3000, tree=None, tolerance=(1e-6, 1e-6)):
    """Point-to-plane ICP of a model onto a scene with nearest-neighbour association, coarse to fine.

    Chen & Medioni 1992 ("Object modelling by registration of multiple range images"), linearised
    as in Low 2004 (TR04-004, small-angle least squares): at each step the front-facing source
    points (normal towards the sensor at the current pose, the sensor at the origin) meet their
    nearest target point within the stage's distance whose normal agrees (cos >= ``min_cos``),
    and the 6-vector (rotation vector, translation) minimising the weighted squared point-to-plane
    residuals is applied on the left. A Tukey biweight of ``kernel`` (m; 0: none) down-weighs
    clutter. Once per correspondence distance, at most ``iterations`` steps each, on at most
    ``max_points`` source points (an even subset of the front-facing ones).

    Parameters
    ----------
    T : (4, 4) float, initial pose of the source in the target's (sensor) frame, metres
    source_points, source_normals : (M, 3) float, model frame, metres; unit outward normals
    target_points, target_normals : (N, 3) float, sensor frame, metres; unit normals towards the sensor
    distances : sequence of float, metres, correspondence distances, coarse to fine
    tree : scipy.spatial.cKDTree of ``target_points`` or None (built here)
    tolerance : (rad, m), a distance's steps end at one that turns the model by less than the
        first and moves its centre by less than the second (``_converged``)

    Returns
    -------
    T : (4, 4) float64, refined pose
    n_inliers : int, correspondences of the last step
    rmse : float, metres, unweighted point-to-plane RMS of the last step (inf when fewer than 6 pairs)
    """
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=np.float64).copy()
    source_points = np.asarray(source_points, dtype=np.float64)
    source_normals = np.asarray(source_normals, dtype=np.float64)
    target_points = np.asarray(target_points, dtype=np.float64)
    target_normals = np.asarray(target_normals, dtype=np.float64)
    if tree is None:
        tree = cKDTree(target_points)
    centre = source_points.mean(axis=0) if len(source_points) else np.zeros(3)
    n_in, rmse = 0, np.inf
    for dist in distances:
        for _ in range(int(iterations)):
            p = source_points @ T[:3, :3].T + T[:3, 3]
            n = source_normals @ T[:3, :3].T
            front = np.flatnonzero(np.einsum("ij,ij->i", n, p) < 0)
            if len(front) > max_points:  # an even subset: the fit needs no more
                front = front[np.linspace(0, len(front) - 1, int(max_points)).astype(np.int64)]
            p, n = p[front], n[front]
            dd, j = tree.query(p, distance_upper_bound=float(dist))
            ok = np.isfinite(dd)
            jj = j[ok]
            q, nq, p, n = target_points[jj], target_normals[jj], p[ok], n[ok]
            agree = np.einsum("ij,ij->i", n, nq) >= min_cos
            q, nq, p = q[agree], nq[agree], p[agree]
            if len(p) < 6:
                return T, len(p), np.inf
            r = np.einsum("ij,ij->i", p - q, nq)
            w = np.ones_like(r) if not kernel else np.clip(1.0 - (r / kernel) ** 2, 0.0, None) ** 2
            J = np.hstack([np.cross(p, nq), nq])
            A = (J * w[:, None]).T @ J
            x = np.linalg.solve(A + 1e-12 * np.eye(6), -(J * w[:, None]).T @ r)
            dT = np.eye(4)
            dT[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
            dT[:3, 3] = x[3:]
            T = dT @ T
            n_in, rmse = int(len(p)), float(np.sqrt(np.mean(r ** 2)))
            if _converged(x, T, centre, float(tolerance[0]), float(tolerance[1])):
                break
    return T, n_in, rmse


class CoarseToFineEstimator(Estimator):
    """PPF hypotheses and their flips, multi-hypothesis ICP, verification by rendered depth (module docstring).

    ``run_estimation`` calls :meth:`estimate_raw` (the raw cloud: the verification sees the
    table); :meth:`Estimator.estimate` on an already prepared scene verifies against that scene.

    Parameters
    ----------
    n_ppf : int, PPF pose clusters taken per scene cluster (most votes first)
    ppf_step : float, PPF sampling and distance step, relative to the diameter
    ppf_angle_deg : float, PPF angle step, degrees
    ppf_reference_step : int, every k-th sampled scene point is a PPF reference point
    ppf_max_bin : int, model pairs kept per PPF feature bin (``ppf_voting.train_ppf``)
    coarse_points : int, model points of the coarse ranking (a fixed random subset of the PPF sampling)
    n_refine : int, distinct candidates refined by ICP after the coarse ranking
    n_polish : int, of those, the best (by depth agreement) refined again at a finer scale
    icp_voxel, polish_voxel : float or None, m, model sampling of the first two ICP stages
        (None: diameter / 40, diameter / 80)
    fine_voxel : float, m, model sampling of the last stage (the dataset's 1 mm model resolution)
    icp_distances, polish_distances, fine_distances : sequences of float, m, correspondence
        distances of the three stages, coarse to fine
    icp_kernel : float, m, Tukey kernel of the ICP residuals
    icp_iterations : int, least-squares steps per correspondence distance
    icp_tolerance : (rad, m), a distance's steps end at one turning the model by less than the first
        and moving its centre by less than the second
    icp_window : int, pixels, widest search window of the projective association
    nn_stages : stages ("icp", "polish", "fine") that associate nearest neighbours, not by projection
    nn_max_points : int, model points used per nearest-neighbour ICP step (an even subset)
    render_voxel : float, m, model sampling rendered for the verification
    render_footprint : float, m, side of the square each rendered point covers (0: its pixel only)
    pixel_size : float, m, the virtual camera's pixel at the scene's median depth
    sensor_pixels : bool, pixels no finer than the sensor's (:func:`grid_focal` of the raw cloud)
    depth_tolerance : float, m, depth agreement of rendered and observed pixels
    soft_agreement : bool, weigh agreeing pixels by ``1 - (d / depth_tolerance)^2`` (``depth_agreement``)
    miss_weight, behind_weight : float, penalties of ``depth_agreement`` per pixel
    min_pixels : int, a hypothesis rendering fewer pixels is rejected
    shift_step : float, relative to the diameter, and shift_steps : int, the grid of shifts
        across the line of sight (2 shift_steps + 1 per side)
    nms_distance : float, relative to the diameter, and nms_angle_deg : float, degrees: two
        candidates closer in both are alike
    segment_gap : float, in PPF steps, DBSCAN distance of the scene clusters (0: one cluster)
    min_segment_points : int, and min_segment_share : float, of the model's PPF points: smaller
        scene clusters do not vote
    view_range : float, m, observed points farther from the sensor are left out of the depth image
    turn_step_deg : float, degrees, and n_turns : int, the turns of step 5
    polish_flips : bool, step 5 polishes every flip and turn before comparing it with the polished
        winner (else only those that already beat it after the first ICP stage)
    normal_radius : float, m, scene normal estimation radius
    min_scene_points : int, fewer prepared scene points is an EstimationError
    seed : int or None, seed of the PPF reference points' offset

    The score is the winner's depth agreement divided by its rendered pixels (at most 1).
    """

    name = "c2f"

    def __init__(self, *, n_ppf: int = 30, ppf_step: float = 0.04, ppf_angle_deg: float = 12.0,
                 ppf_reference_step: int = 5, ppf_max_bin: int = 256, coarse_points: int = 400, n_refine: int = 8, n_polish: int = 3,
                 icp_voxel=None, polish_voxel=None, fine_voxel: float = 0.001,
                 icp_distances=(0.008, 0.004), polish_distances=(0.004, 0.002), fine_distances=(0.005, 0.0025, 0.0015),
                 icp_kernel: float = 0.004, render_voxel: float = 0.001, pixel_size: float = 0.001,
                 depth_tolerance: float = 0.004, miss_weight: float = 0.5, behind_weight: float = 1.0,
                 shift_step: float = 0.06, shift_steps: int = 2, min_pixels: int = 100,
                 nms_distance: float = 0.2, nms_angle_deg: float = 30.0, segment_gap: float = 2.0,
                 min_segment_points: int = 20, min_segment_share: float = 0.05, view_range: float = 1.0, turn_step_deg: float = 30.0,
                 n_turns: int = 3, icp_window: int = 6, nn_stages=("polish", "fine"),
                 icp_iterations: int = 10, nn_max_points: int = 3000, soft_agreement: bool = False,
                 normal_radius: float = 0.004, min_scene_points: int = 30, render_footprint: float = 0.0,
                 sensor_pixels: bool = False, polish_flips: bool = False, icp_tolerance=(1e-6, 1e-6),
                 seed: int | None = 0):
        self.n_ppf = n_ppf
        self.ppf_step = ppf_step
        self.ppf_angle_deg = ppf_angle_deg
        self.ppf_reference_step = ppf_reference_step
        self.ppf_max_bin = ppf_max_bin
        self.coarse_points = coarse_points
        self.n_refine = n_refine
        self.n_polish = n_polish
        self.icp_voxel = icp_voxel
        self.polish_voxel = polish_voxel
        self.fine_voxel = fine_voxel
        self.icp_distances = icp_distances
        self.polish_distances = polish_distances
        self.fine_distances = fine_distances
        self.icp_kernel = icp_kernel
        self.render_voxel = render_voxel
        self.pixel_size = pixel_size
        self.depth_tolerance = depth_tolerance
        self.miss_weight = miss_weight
        self.behind_weight = behind_weight
        self.shift_step = shift_step
        self.shift_steps = shift_steps
        self.min_pixels = min_pixels
        self.nms_distance = nms_distance
        self.nms_angle_deg = nms_angle_deg
        self.segment_gap = segment_gap
        self.min_segment_points = min_segment_points
        self.min_segment_share = min_segment_share
        self.view_range = view_range
        self.turn_step_deg = turn_step_deg
        self.n_turns = n_turns
        self.icp_window = icp_window
        self.nn_stages = nn_stages
        self.icp_iterations = icp_iterations
        self.nn_max_points = nn_max_points
        self.soft_agreement = soft_agreement
        self.normal_radius = normal_radius
        self.min_scene_points = min_scene_points
        self.render_footprint = render_footprint
        self.sensor_pixels = sensor_pixels
        self.polish_flips = polish_flips
        self.icp_tolerance = icp_tolerance
        self.seed = seed

    # ----------------------------------------------------------------- fit
    def _fit(self, model: PointCloud) -> None:
        from .ppf import _normals
        from .ppf_voting import train_ppf

        d = self.diameter_
        normals = model.normals if model.normals is not None else _normals(model.points, d / 30)
        pts = model.points
        step = float(self.ppf_step) * d
        self.ppf_points_ = thin(pts, normals, step)
        self.ppf_model_ = train_ppf(*self.ppf_points_, diameter=d, distance_step=step,
                                    angle_step=np.radians(float(self.ppf_angle_deg)), max_bin=int(self.ppf_max_bin))
        kp, kn = self.ppf_points_
        pick = np.random.default_rng(0).permutation(len(kp))[:int(self.coarse_points)]
        self.coarse_model_ = (kp[np.sort(pick)], kn[np.sort(pick)])
        self.icp_model_ = thin(pts, normals, self.icp_voxel or d / 40)
        self.polish_model_ = thin(pts, normals, self.polish_voxel or d / 80)
        self.fine_model_ = thin(pts, normals, self.fine_voxel)
        self.render_model_ = thin(pts, normals, self.render_voxel)
        sym = self.info_.get("symmetries")
        self.symmetries_ = np.zeros((0, 4, 4)) if sym is None else np.asarray(sym, dtype=np.float64).reshape(-1, 4, 4)
        # a flip that is (nearly) one of the part's own symmetries looks the same: nothing to tell apart
        flips = [F for F in flip_candidates(kp, d) if not any(self._same(F, S) for S in self.symmetries_)]
        self.flips_ = np.asarray(flips, dtype=np.float64).reshape(-1, 4, 4)
        # the flips, then turns about the model's x, y, z axes through its centre in steps of turn_step_deg
        centre = 0.5 * (kp.min(axis=0) + kp.max(axis=0))
        turns = list(self.flips_)
        step = float(self.turn_step_deg)
        for axis in np.eye(3):
            for k in range(1, int(round(360.0 / step))):
                R = rotation_about(axis, np.radians(k * step), centre)
                if not any(self._same(R, U) for U in [np.eye(4), *turns, *self.symmetries_]):
                    turns.append(R)
        self.turns_ = np.asarray(turns, dtype=np.float64).reshape(-1, 4, 4)

    # ------------------------------------------------------------ estimate
    def estimate_raw(self, cloud: PointCloud, scene_prep: str = "table", plane_from: PointCloud | None = None):
        """The pose from the raw cloud of the whole image (or its crop): the scene preparation done here.

        The hypotheses and the ICP see the prepared scene (``scene.prepare_scene``: table and far
        range removed, 1 mm voxels); the verification sees the raw depth within ``view_range``,
        table included, so that a hypothesis that would hide the table where the sensor sees it
        is seen through. ``run_estimation`` calls this for methods that have it.

        Parameters
        ----------
        cloud : PointCloud, sensor frame, metres: every valid depth pixel of the image (or crop)
        scene_prep : "table" or "none" (``scene.prepare_scene``)
        plane_from : PointCloud or None, the whole image's cloud when ``cloud`` is a crop

        Returns
        -------
        PoseEstimate ; its time includes the scene preparation. A failed one (reason set) on a
        scene without valid depth, with too few points after its preparation, or where no
        hypothesis shows ``min_pixels`` pixels.
        """
        import time

        from .base import PoseEstimate

        self._check_fitted()
        t0 = time.perf_counter()
        try:
            pts, observed, support = self._prepare_raw(cloud, scene_prep, plane_from)
            T, score, extras = self._run(pts, observed, np.random.default_rng(self.seed), background=support)
        except EstimationError as exc:
            return PoseEstimate.failed(str(exc), time.perf_counter() - t0)
        return PoseEstimate(np.asarray(T, dtype=np.float64), float(score), time.perf_counter() - t0, extras)

    def _prepare_raw(self, cloud: PointCloud, scene_prep: str = "table", plane_from: PointCloud | None = None):
        """``(prepared points (N, 3), observed points (M, 3), support (M,) bool or None)`` of a raw cloud."""
        from .scene import plane_distance, prepare_scene

        pts = np.asarray(cloud.points, dtype=np.float64)
        finite = np.isfinite(pts).all(axis=1) & (pts[:, 2] > 0)
        if finite.sum() < 3:
            raise EstimationError("scene has no valid depth")
        cloud = cloud.select(finite)
        prep = prepare_scene(cloud, scene_prep, plane_from=plane_from)
        near = np.linalg.norm(cloud.points, axis=1) <= float(self.view_range)
        observed = cloud.points[near]
        support = None
        if prep.plane is not None:  # the support and the band above it that the preparation removed
            support = plane_distance(observed, prep.plane) <= float(prep.stats.get("band_max_used", 0.004))
        return prep.cloud.points, observed, support

    def _estimate(self, scene: PointCloud, rng):
        """On an already prepared scene (``Estimator.estimate``): verified against the same points,
        so a removed table counts as nothing observed (``estimate_raw`` is the method's own entry)."""
        return self._run(scene.points, scene.points, rng)

    def _scene(self, pts, observed, background=None):
        """What every stage needs of one image: the prepared points (N, 3), their normals towards the
        sensor (N, 3), a k-d tree of them and the observed depth image (:class:`DepthView`)."""
        from types import SimpleNamespace

        from scipy.spatial import cKDTree

        from .ppf import _normals

        pts = np.ascontiguousarray(pts, dtype=np.float64)
        if len(pts) < int(self.min_scene_points):
            raise EstimationError(f"scene has {len(pts)} points after its preparation, "
                                  f"at least {int(self.min_scene_points)} needed")
        extent = pts.max(axis=0) - pts.min(axis=0)
        if np.sort(extent)[1] < 1e-4:  # all on a line (or a point): no surface, no normals
            raise EstimationError(f"scene points span a line ({extent.max() * 1000:.1f} mm): no surface")
        nrm = _normals(pts, self.normal_radius, viewpoint=np.zeros(3))
        max_f = grid_focal(observed) if self.sensor_pixels else None
        view = DepthView(observed, VirtualCamera.for_points(pts, self.pixel_size, max_focal=max_f),
                         normals_of=(pts, nrm), background=background)
        return SimpleNamespace(pts=pts, nrm=nrm, tree=cKDTree(pts), view=view)

    def _refine(self, T, stage: str, sc):
        """``(depth agreement, T)`` after one ICP stage ("icp", "polish" or "fine") from T on scene ``sc``.

        A stage in ``nn_stages`` associates nearest neighbours (:func:`icp`: edges pull across the
        line of sight), the others project (:meth:`DepthView.icp`). A diverged fit (non-finite, or
        moved by more than half the diameter) keeps its start.
        """
        model, dists = {"icp": (self.icp_model_, self.icp_distances),
                        "polish": (self.polish_model_, self.polish_distances),
                        "fine": (self.fine_model_, self.fine_distances)}[stage]
        if stage in self.nn_stages:
            U, _, _ = icp(T, *model, sc.pts, sc.nrm, tree=sc.tree, distances=dists, kernel=self.icp_kernel,
                          iterations=int(self.icp_iterations), max_points=int(self.nn_max_points),
                          tolerance=self.icp_tolerance)
        else:
            U, _, _ = sc.view.icp(T, *model, distances=dists, kernel=self.icp_kernel,
                                  iterations=int(self.icp_iterations), max_window=int(self.icp_window),
                                  tolerance=self.icp_tolerance)
        if not np.isfinite(U).all() or np.linalg.norm(U[:3, 3] - T[:3, 3]) > 0.5 * self.diameter_:
            U = T
        return self._agreement(sc.view, U)[0], U

    def _run(self, pts, observed, rng, background=None):
        """The stages on the prepared points ``pts`` (N, 3), verified against the ``observed`` points
        (M, 3) (``background`` (M,) bool: those of the support, where no part can be).

        Returns ``(T (4, 4), score, extras)``; raises EstimationError."""
        import time

        clock = time.perf_counter
        timing = {}
        t = clock()

        def lap(name):
            nonlocal t
            now = clock()
            timing[name] = round(now - t, 4)
            t = now

        sc = self._scene(pts, observed, background)
        view = sc.view
        lap("view")
        hyps = self._ppf_poses(sc.pts, sc.nrm, rng)
        lap("ppf")
        if not hyps:
            raise EstimationError("PPF voting gave no pose (no scene segment large enough for the model)")
        flips = [np.eye(4), *self.flips_]
        cands = np.stack([H @ F for H, _ in hyps for F in flips])
        segment = np.repeat([lab for _, lab in hyps], len(flips))
        scores = self._coarse_scores(cands, view)
        order = np.argsort(-scores, kind="stable")
        # the best candidate of each segment first (a partly hidden target scores below whole
        # objects), then the best of the rest; no two alike (``_distinct``)
        chosen, seen = [], set()
        for k in order:
            if segment[k] not in seen and len(chosen) < int(self.n_refine):
                seen.add(segment[k])
                chosen.append(cands[k])
        for k in order:
            if len(chosen) >= int(self.n_refine):
                break
            if all(self._distinct(cands[k], U) for U in chosen):
                chosen.append(cands[k])
        lap("coarse")

        def refine(T, stage):
            return self._refine(T, stage, sc)

        refined = sorted((refine(T, "icp") for T in self._best_shifts(chosen, view)), key=lambda c: -c[0])
        trace = getattr(self, "trace_", None)
        if trace is not None:
            trace.append(("chosen", list(chosen)))
            trace.append(("refined", list(refined)))
        lap("refine")
        polished = sorted((refine(T, "polish") for _, T in refined[:int(self.n_polish)]), key=lambda c: -c[0])
        lap("polish")
        if trace is not None:
            trace.append(("polished", list(polished)))
        # the best hypothesis turned by each flip (always tried) and by the best of the other turns
        # about the model axes, each shifted over a grid across the line of sight (a turn about the
        # model's centre keeps the offset of a wrong fit), refined and verified the same way
        best_score, best = polished[0]
        alts = self._best_shifts([best @ F for F in self.turns_], view)
        alt_scores = self._coarse_scores(alts, view)
        n_flips = len(self.flips_)
        tries = list(range(n_flips)) + [n_flips + k for k in np.argsort(-alt_scores[n_flips:], kind="stable")
                                        [:int(self.n_turns)]]
        for k in tries:
            s, U = refine(alts[k], "icp")
            if self.polish_flips or s > best_score:  # polished or not, compared with a polished incumbent
                s, U = refine(U, "polish")
                if s > best_score:
                    best_score, best = s, U
        lap("flips")
        if not np.isfinite(best_score):
            raise EstimationError(f"no hypothesis shows {int(self.min_pixels)} pixels in the depth image")
        _, best = refine(best, "fine")
        lap("fine")
        score, counts = self._agreement(view, best)
        return best, score / max(counts["rendered"], 1), {
            "n_hypotheses": len(hyps), "n_refined": len(refined), "agreement": counts, "timing": timing}

    def _ppf_poses(self, scene_points, scene_normals, rng) -> list:
        """PPF pose clusters of each segment of the scene, most voted first within each segment.

        The PPF-sampled scene (normals: the mean of ``scene_normals`` per voxel) is split into Euclidean
        clusters (DBSCAN, ``segment_gap`` x the PPF step; the objects on the table, once it is
        removed: PCL's Euclidean cluster extraction of its recognition tutorials). Each segment
        votes on its own (its points pair only with each other) and gives its ``n_ppf`` best pose
        clusters, so that a partly occluded target among larger objects still gets hypotheses.

        Returns ``[(T (4, 4), segment label), ...]``.
        """
        import open3d as o3d

        from .ppf_voting import cluster_poses, vote_ppf

        d = self.diameter_
        step = float(self.ppf_step) * d
        pts, nrm = thin(scene_points, scene_normals, step)
        if len(pts) < 10:
            return []
        if self.segment_gap:
            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            labels = np.asarray(pc.cluster_dbscan(eps=float(self.segment_gap) * step, min_points=3))
        else:
            labels = np.zeros(len(pts), dtype=int)
        centre = self.ppf_points_[0].mean(axis=0)
        out = []
        for lab in np.unique(labels[labels >= 0]):
            sel = np.flatnonzero(labels == lab)
            if len(sel) < max(int(self.min_segment_points), float(self.min_segment_share) * len(self.ppf_points_[0])):
                continue  # too small to hold a useful part of the model
            poses, votes = vote_ppf(self.ppf_model_, pts[sel], nrm[sel], reference_step=int(self.ppf_reference_step),
                                    rng=rng)
            seeds, _ = cluster_poses(poses, votes, distance=0.1 * d,
                                     angle=np.radians(2 * float(self.ppf_angle_deg)), centre=centre,
                                     max_clusters=int(self.n_ppf))
            out.extend((T, int(lab)) for T in seeds)
        return out

    def _coarse_scores(self, poses, view):
        """Per pose (K, 4, 4): a coarse ``depth_agreement`` of the sampled model points, without z-buffer.

        Each front-facing model point (normal towards the sensor) is looked up in the observed
        depth image: within one PPF step of the observed depth +1, behind it (seen through) or on
        the support off its depth ``-behind_weight``, nothing observed ``-miss_weight``, in front
        of it (occluded) 0. Self-occlusion is ignored.
        """
        kp, kn = self.coarse_model_
        c = view.camera
        return _coarse_kernel(np.ascontiguousarray(poses, dtype=np.float64), kp, kn, c.f, c.cx, c.cy, c.shape[0],
                              c.shape[1], view.z, view.background, float(self.ppf_step) * self.diameter_,
                              float(self.miss_weight), float(self.behind_weight))

    def _best_shifts(self, poses, view):
        """Each pose moved by the translation of a grid across its line of sight that scores best
        (``_coarse_scores``): (K, 4, 4)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        step = float(self.shift_step) * self.diameter_
        g = np.arange(-int(self.shift_steps), int(self.shift_steps) + 1) * step
        out = []
        for T in poses:
            c = T[:3, 3] / np.linalg.norm(T[:3, 3])
            a = np.cross(c, [1.0, 0.0, 0.0] if abs(c[0]) < 0.9 else [0.0, 1.0, 0.0])
            a /= np.linalg.norm(a)
            b = np.cross(c, a)
            shifts = (g[:, None, None] * a + g[None, :, None] * b).reshape(-1, 3)
            cands = np.repeat(T[None], len(shifts), axis=0)
            cands[:, :3, 3] += shifts
            out.append(cands)
        cands = np.concatenate(out)
        scores = self._coarse_scores(cands, view).reshape(len(poses), -1)
        return cands.reshape(len(poses), -1, 4, 4)[np.arange(len(poses)), np.argmax(scores, axis=1)]

    def _same(self, A, B) -> bool:
        dt, dr = pose_distance(A, B)
        return dt < 0.02 * self.diameter_ and dr < np.radians(5.0)

    def _distinct(self, A, B) -> bool:
        """Whether two candidates are worth refining both: their model centres ``nms_distance`` x diameter
        apart, or their rotations ``nms_angle_deg`` apart (modulo the part's symmetries)."""
        c = self.ppf_points_[0].mean(axis=0)
        dt = float(np.linalg.norm(A[:3, :3] @ c + A[:3, 3] - B[:3, :3] @ c - B[:3, 3]))
        dr = pose_distance(A, B, self.symmetries_)[1]
        return dt > float(self.nms_distance) * self.diameter_ or dr > np.radians(float(self.nms_angle_deg))

    def _agreement(self, view, T):
        """``(score, counts)`` of the depth agreement; -inf for a pose showing less than ``min_pixels``."""
        score, counts = view.agreement(T, *self.render_model_, tolerance=self.depth_tolerance,
                                       miss_weight=self.miss_weight, behind_weight=self.behind_weight,
                                       soft=self.soft_agreement, footprint=float(self.render_footprint))
        return (score if counts["rendered"] >= int(self.min_pixels) else -np.inf), counts
