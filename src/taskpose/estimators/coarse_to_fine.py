"""C2F: coarse-to-fine pose estimation with depth-rendering verification (``c2f``).

Stages, each a function with its parameters in the open:

1. **Hypotheses** from a fast stage: the ``n_ppf`` best poses of PPF voting
   (Drost et al. 2010, OpenCV's ``ppf_match_3d``; :class:`~taskpose.estimators.ppf.PpfEstimator`
   without its ICP), each also composed with the part's half turns and
   near-symmetry flips (:func:`~taskpose.estimators.verify.flip_candidates`)
   unless the flip is one of the part's own symmetries (``models_info``):
   descriptors and votes cannot tell a near-symmetric part from its half turn.
2. **Coarse ranking**: every candidate scored by the model keypoints it brings
   onto scene points with agreeing normals (:func:`~taskpose.estimators.verify.support`),
   the ``n_refine`` best distinct ones kept (non-maximum suppression modulo the
   part's symmetries, :func:`pose_distance`).
3. **Multi-hypothesis ICP** of each kept candidate, point-to-plane (Chen &
   Medioni 1992) with a robust (Tukey) kernel, coarse to fine, ending on the
   full-resolution model (:func:`icp`).
4. **Verification against the observed depth** at the sensor's resolution:
   each refined hypothesis' depth image is rendered (a z-buffer of the model's
   front-facing points, :func:`render_depth`) and compared pixel by pixel with
   the depth image of the scene (:func:`depth_agreement`): agreement within
   ``depth_tolerance`` counts for the hypothesis (weighted by the agreement of
   rendered and observed normals), a pixel where the scene lies *behind* the
   rendered surface (seen through where the part would be) or shows nothing
   counts against it, one where the scene lies in front is an occlusion and
   counts neither way (the free-space reasoning of render-and-compare
   verification: Aldoma et al. 2012, "A global hypotheses verification method
   for 3D object recognition", its model-to-scene and occlusion terms; Hinterstoisser
   et al. 2012's final depth check; the BOP VSD error's visible-surface test).
   This is what separates a half turn of a part whose one-sided features are a
   few millimetres high: the flipped hypothesis puts a terminal box where the
   sensor sees the flange, and the flange where it sees the box.
   The ``n_flip_check`` best refined hypotheses are also turned by each flip,
   refined again and verified the same way.
5. The winner is refined once more on the full-resolution model at the finest scale.

Why the virtual camera needs no intrinsics: the scene is in the sensor frame,
so a pinhole at its origin looking along +z has the sensor's rays whatever its
focal length; the focal length is chosen per image so that a pixel spans
``pixel_size`` at the scene's median depth (1.5 mm: the D415's 0.75-2 mm pixel over the
working range, and above the 1 mm thinning of the prepared scene, so the
observed depth image has no holes).

CPU only; no learning; deterministic for a given ``seed``.
"""
from __future__ import annotations

import numba
import numpy as np

from ..cloud import PointCloud
from .base import EstimationError, Estimator
from .verify import flip_candidates, rotation_about

__all__ = ["CoarseToFineEstimator", "render_depth", "DepthView", "depth_agreement", "icp", "pose_distance",
           "VirtualCamera", "thin"]


def thin(points, normals, voxel: float):
    """Voxel-grid thinning of an oriented cloud (Open3D): ``points (K, 3), normals (K, 3)``."""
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


class VirtualCamera:
    """A pinhole at the sensor origin looking along +z, ``f`` px focal length, a window of pixels.

    Pixel (u, v) = (f x / z + cx, f y / z + cy), rounded down; ``shape`` (rows, cols).
    """

    def __init__(self, f: float, cx: float, cy: float, shape, pixel_size: float = 0.0):
        self.f, self.cx, self.cy, self.shape = float(f), float(cx), float(cy), tuple(int(s) for s in shape)
        self.pixel_size = float(pixel_size)  # m, the pixel's span at the depth it was chosen for

    @classmethod
    def for_points(cls, points, pixel_size: float, margin_px: int = 4) -> "VirtualCamera":
        """The camera whose pixel spans ``pixel_size`` (m) at the points' median depth, framing them all."""
        p = np.asarray(points, dtype=np.float64)
        z = p[:, 2]
        f = float(np.median(z)) / float(pixel_size)
        x, y = p[:, 0] / z, p[:, 1] / z
        cx = -f * float(x.min()) + margin_px
        cy = -f * float(y.min()) + margin_px
        shape = (int(np.ceil(f * (y.max() - y.min()))) + 2 * margin_px + 1,
                 int(np.ceil(f * (x.max() - x.min()))) + 2 * margin_px + 1)
        return cls(f, cx, cy, shape, pixel_size)

    def pixels(self, points):
        """Linear pixel index (N,) of each point and whether it falls inside the window (N,) bool."""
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
            gx = np.zeros(3)
            gy = np.zeros(3)
            okx = False
            oky = False
            for s in (r, 1):
                if not okx:
                    a = v * W + min(u + s, W - 1)
                    b = v * W + max(u - s, 0)
                    za = z[a] > 0.0 and abs(z[a] - z[k]) <= max_step and a != k
                    zb = z[b] > 0.0 and abs(z[b] - z[k]) <= max_step and b != k
                    if za and zb:
                        gx = xyz[a] - xyz[b]
                        okx = True
                    elif za:
                        gx = xyz[a] - xyz[k]
                        okx = True
                    elif zb:
                        gx = xyz[k] - xyz[b]
                        okx = True
                if not oky:
                    a = min(v + s, H - 1) * W + u
                    b = max(v - s, 0) * W + u
                    za = z[a] > 0.0 and abs(z[a] - z[k]) <= max_step and a != k
                    zb = z[b] > 0.0 and abs(z[b] - z[k]) <= max_step and b != k
                    if za and zb:
                        gy = xyz[a] - xyz[b]
                        oky = True
                    elif za:
                        gy = xyz[a] - xyz[k]
                        oky = True
                    elif zb:
                        gy = xyz[k] - xyz[b]
                        oky = True
            if not (okx and oky):
                continue
            n0 = gx[1] * gy[2] - gx[2] * gy[1]
            n1 = gx[2] * gy[0] - gx[0] * gy[2]
            n2 = gx[0] * gy[1] - gx[1] * gy[0]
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
                      behind_w):
    """z-buffer the front-facing model points at pose T, compare with the observed depth (``depth_agreement``)."""
    n_t = 0
    for i in range(len(mp)):
        px = T[0, 0] * mp[i, 0] + T[0, 1] * mp[i, 1] + T[0, 2] * mp[i, 2] + T[0, 3]
        py = T[1, 0] * mp[i, 0] + T[1, 1] * mp[i, 1] + T[1, 2] * mp[i, 2] + T[1, 3]
        pz = T[2, 0] * mp[i, 0] + T[2, 1] * mp[i, 1] + T[2, 2] * mp[i, 2] + T[2, 3]
        nx = T[0, 0] * mn[i, 0] + T[0, 1] * mn[i, 1] + T[0, 2] * mn[i, 2]
        ny = T[1, 0] * mn[i, 0] + T[1, 1] * mn[i, 1] + T[1, 2] * mn[i, 2]
        nz = T[2, 0] * mn[i, 0] + T[2, 1] * mn[i, 1] + T[2, 2] * mn[i, 2]
        if pz <= 1e-6 or nx * px + ny * py + nz * pz >= 0.0:
            continue  # behind the sensor, or facing away from it
        u = int(np.floor(f * px / pz + cx))
        v = int(np.floor(f * py / pz + cy))
        if u < 0 or v < 0 or u >= W or v >= H:
            continue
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
                score += 1.0 if c >= min_cos else 0.5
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
def _icp_projective(mp, mn, T0, f, cx, cy, H, W, obs_z, obs_xyz, obs_n, obs_bg, dist, kernel, iterations, min_cos,
                    win):
    """Point-to-plane ICP with projective data association and a Tukey kernel.

    Each front-facing model point meets the nearest observed point among the pixels within
    ``win`` of its own (projective association, Blais & Levine 1995, KinectFusion's ICP, widened
    to a window so that edges and holes pull in the image plane too)."""
    T = T0.copy()
    n_in = 0
    rmse = np.inf
    d2max = dist * dist
    for _ in range(iterations):
        A = np.zeros((6, 6))
        b = np.zeros(6)
        n_in = 0
        sse = 0.0
        J = np.zeros(6)
        for i in range(len(mp)):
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
            for vv in range(max(v - win, 0), min(v + win + 1, H)):
                for uu in range(max(u - win, 0), min(u + win + 1, W)):
                    kk = vv * W + uu
                    if obs_z[kk] <= 0.0 or obs_bg[kk]:
                        continue
                    ex = px - obs_xyz[kk, 0]
                    ey = py - obs_xyz[kk, 1]
                    ez = pz - obs_xyz[kk, 2]
                    e2 = ex * ex + ey * ey + ez * ez
                    if e2 <= best:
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
        if np.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2) < 1e-6 and np.sqrt(x[3] ** 2 + x[4] ** 2 + x[5] ** 2) < 1e-6:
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
                  behind_weight: float = 1.0):
        """``(score, counts)`` as :func:`depth_agreement`, of the model (points, outward normals) at pose T."""
        if len(self._touched) < len(points):
            self._touched = np.zeros(len(points), dtype=np.int64)
        c = self.camera
        score, n = _render_agreement(points, normals, np.ascontiguousarray(T, dtype=np.float64), c.f, c.cx, c.cy,
                                     c.shape[0], c.shape[1], self.z, self.normals, self.background, self._zbuf,
                                     self._nbuf,
                                     self._touched, float(tolerance), float(min_cos), float(miss_weight),
                                     float(behind_weight))
        return float(score), dict(zip(("rendered", "explained", "behind", "missing", "occluded"), map(int, n)))

    def icp(self, T, points, normals, *, distances, iterations: int = 10, kernel: float = 0.0,
            min_cos: float = 0.5, max_window: int = 4):
        """T refined once per correspondence distance (m), coarse to fine: ``T, n_inliers, rmse``.

        The association window spans the distance at the camera's nominal pixel size
        (``VirtualCamera.pixel_size``), at most ``max_window`` pixels either side.
        """
        c = self.camera
        T = np.ascontiguousarray(T, dtype=np.float64)
        n, rmse = 0, np.inf
        for dist in distances:
            win = int(np.clip(np.ceil(float(dist) / c.pixel_size), 1, max_window))
            T, n, rmse = _icp_projective(points, normals, T, c.f, c.cx, c.cy, c.shape[0], c.shape[1], self.z,
                                         self.xyz, self.normals, self.background, float(dist), float(kernel or 0.0),
                                         int(iterations), float(min_cos), win)
        return T, int(n), float(rmse)


def depth_agreement(rendered, observed, observed_normals, *, tolerance: float, min_cos: float = 0.7,
                    miss_weight: float = 0.5, behind_weight: float = 1.0):
    """How well a rendered hypothesis agrees with the observed depth image (higher is better).

    Per rendered pixel with model depth ``z_m`` and observed depth ``z_o`` (0 = nothing observed):

    - ``|z_o - z_m| <= tolerance``: explained, +1 when the normals agree (``|cos| >= min_cos``), else +0.5;
    - ``z_o > z_m + tolerance``: the sensor saw through where the part would be, ``-behind_weight``;
    - nothing observed: the part would have been seen there (or the table was removed there, or
      the sensor dropped out), ``-miss_weight``;
    - ``z_o < z_m - tolerance``: something in front, an occlusion: 0.

    ``rendered`` is ``(pixels (P,), depth (P,), normals (P, 3))`` (:func:`render_depth`), ``observed``
    the flattened depth image and ``observed_normals`` its normals. Returns ``(score, counts)`` with
    counts {"rendered", "explained", "behind", "missing", "occluded"}. (:meth:`DepthView.agreement`
    computes the same, compiled.)
    """
    pix, zm, nm = rendered
    zo = observed[pix]
    seen = zo > 0
    d = zo - zm
    explained = seen & (np.abs(d) <= tolerance)
    behind = seen & (d > tolerance)
    missing = ~seen
    cos = np.abs(np.einsum("ij,ij->i", nm[explained], observed_normals[pix[explained]]))
    agree = np.where(cos >= min_cos, 1.0, 0.5)
    score = float(agree.sum()) - behind_weight * float(behind.sum()) - miss_weight * float(missing.sum())
    counts = {"rendered": int(len(pix)), "explained": int(explained.sum()), "behind": int(behind.sum()),
              "missing": int(missing.sum()), "occluded": int((seen & (d < -tolerance)).sum())}
    return score, counts


def render_depth(T_sensor_model, model_points, model_normals, camera: VirtualCamera):
    """The model's depth at a pose: a z-buffer of its front-facing points (normals towards the sensor).

    Returns pixels (P,) int linear indices, depth (P,) metres, normals (P, 3) sensor frame, of the
    rendered pixels (the reference implementation of what :meth:`DepthView.agreement` renders).
    """
    R, t = T_sensor_model[:3, :3], T_sensor_model[:3, 3]
    p = model_points @ R.T + t
    n = model_normals @ R.T
    keep = (np.einsum("ij,ij->i", n, p) < 0) & (p[:, 2] > 1e-6)
    idx, inside = camera.pixels(p)
    keep &= inside
    sel = np.flatnonzero(keep)
    order = np.lexsort((p[sel, 2], idx[sel]))
    first = np.ones(len(order), dtype=bool)
    first[1:] = idx[sel][order][1:] != idx[sel][order][:-1]
    win = sel[order[first]]
    return idx[win], p[win, 2], n[win]


def pose_distance(A, B, symmetries=()):
    """(translation m, rotation rad) between two poses, the smaller over the part's symmetries S (A vs B S)."""
    best = (np.inf, np.inf)
    for S in [np.eye(4), *symmetries]:
        Bs = B @ S
        dt = float(np.linalg.norm(A[:3, 3] - Bs[:3, 3]))
        c = (np.trace(A[:3, :3].T @ Bs[:3, :3]) - 1.0) / 2.0
        dr = float(np.arccos(np.clip(c, -1.0, 1.0)))
        if dt + dr * 0.1 < best[0] + best[1] * 0.1:
            best = (dt, dr)
    return best


def icp_nn(T, source_points, source_normals, tree, target_points, target_normals, *, distances,
           iterations: int = 10, kernel: float = 0.0, min_cos: float = 0.5, max_points: int = 3000):
    """Point-to-plane ICP with nearest-neighbour association (Chen & Medioni 1992) on a k-d tree of the scene.

    The front-facing source (model) points at the current pose meet their nearest target
    (scene) point within the distance whose normal agrees (cos >= ``min_cos``); a Tukey
    biweight of ``kernel`` (m) weighs the residuals. Once per correspondence distance (m),
    at most ``iterations`` linearised least-squares steps each, on at most ``max_points``
    source points (an even subset of the front-facing ones).

    Returns ``T (4, 4), n_inliers, rmse (m)`` of the last step.
    """
    from scipy.spatial.transform import Rotation

    T = np.asarray(T, dtype=np.float64).copy()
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
            if np.linalg.norm(x[:3]) < 1e-6 and np.linalg.norm(x[3:]) < 1e-6:
                break
    return T, n_in, rmse


def icp(T, source_points, source_normals, target_points, target_normals, *, distances, iterations: int = 10,
        kernel: float | None = None, front_only: bool = True):
    """Point-to-plane ICP of the source (model) onto the target (scene), once per correspondence distance.

    Chen & Medioni 1992 through Open3D's ``registration_icp``; with ``kernel`` (m) a Tukey
    biweight on the residuals (robust to clutter and occluders). With ``front_only`` only
    the source points whose normal faces the sensor at the initial pose take part (the
    hidden side of the model has no scene points, and its nearest ones are wrong), and the
    target is cropped to the source's bounding sphere plus the largest distance.

    Returns ``T (4, 4), fitness (inlier share of the source points used), rmse (m)`` of the last stage.
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    T = np.asarray(T, dtype=np.float64).copy()
    src, nrm = np.asarray(source_points), np.asarray(source_normals)
    if front_only:
        p = src @ T[:3, :3].T + T[:3, 3]
        keep = np.einsum("ij,ij->i", nrm @ T[:3, :3].T, p) < 0
        if keep.sum() >= 10:
            src, nrm = src[keep], nrm[keep]
    p = src @ T[:3, :3].T + T[:3, 3]
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    radius = float(np.linalg.norm(p - centre, axis=1).max()) + max(distances)
    near = np.flatnonzero(((target_points - centre) ** 2).sum(axis=1) <= radius ** 2)
    if len(near) < 10:
        return T, 0.0, np.inf
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    source.normals = o3d.utility.Vector3dVector(nrm)
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target_points[near]))
    target.normals = o3d.utility.Vector3dVector(target_normals[near])
    est = (reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=float(kernel))) if kernel
           else reg.TransformationEstimationPointToPlane())
    fitness, rmse = 0.0, np.inf
    for dist in distances:
        res = reg.registration_icp(source, target, float(dist), T, est,
                                   reg.ICPConvergenceCriteria(max_iteration=int(iterations)))
        if len(res.correspondence_set) >= 6:
            T = np.asarray(res.transformation).copy()
            fitness, rmse = float(res.fitness), float(res.inlier_rmse)
    return T, fitness, rmse


class CoarseToFineEstimator(Estimator):
    """PPF hypotheses and their flips, multi-hypothesis ICP, verification by rendered depth (module docstring).

    Parameters
    ----------
    n_ppf : int, PPF pose clusters taken (most votes first)
    ppf_step : float, PPF sampling and distance step relative to the diameter
    ppf_angle_deg : float, PPF angle step (degrees)
    ppf_reference_step : int, every k-th sampled scene point is a PPF reference point
    coarse_points : int, model points of the coarse ranking (a fixed random subset of the PPF sampling)
    n_refine : int, distinct candidates refined by ICP after the coarse ranking
    n_polish : int, of those, the best (by depth agreement) refined again at a finer scale
    icp_voxel, polish_voxel, fine_voxel : float or None, m, model sampling of the three ICP stages
        (None: diameter / 40, diameter / 80; the fine stage's 1 mm is the fused model's resolution)
    icp_distances, polish_distances, fine_distances : correspondence distances (m), coarse to fine
    icp_kernel : float, m, Tukey kernel of the ICP residuals
    render_voxel : float, m, model points rendered for the verification
    pixel_size : float, m, the virtual camera's pixel at the scene's median depth
    depth_tolerance : float, m, depth agreement of rendered and observed pixels
    miss_weight, behind_weight : penalties of ``depth_agreement``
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
                 icp_iterations: int = 10, nn_max_points: int = 3000, seed: int | None = 0):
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

        The methods see the prepared scene (``scene.prepare_scene``: table, far range removed, 1 mm
        voxels); the verification sees the raw depth, table included, so that a hypothesis that
        hides the table where the sensor sees it is seen through (run_estimation calls this).

        Parameters
        ----------
        cloud : PointCloud, sensor frame, metres: every valid depth pixel
        scene_prep : "table" or "none" (``scene.prepare_scene``)
        plane_from : the whole image's cloud when ``cloud`` is a crop (``prepare_scene``)

        Returns
        -------
        PoseEstimate (its time includes the scene preparation)
        """
        import time

        from .base import PoseEstimate
        from .scene import plane_distance, prepare_scene

        self._check_fitted()
        t0 = time.perf_counter()
        pts = cloud.points
        finite = np.isfinite(pts).all(axis=1) & (pts[:, 2] > 0)
        if finite.sum() < 3:
            return PoseEstimate.failed("scene has no valid depth", time.perf_counter() - t0)
        cloud = cloud.select(finite)
        prep = prepare_scene(cloud, scene_prep, plane_from=plane_from)
        prepared = prep.cloud
        if len(prepared) < 3:
            return PoseEstimate.failed("scene has no points after its preparation", time.perf_counter() - t0)
        near = np.linalg.norm(cloud.points, axis=1) <= float(self.view_range)
        observed = cloud.points[near]
        support = None
        if prep.plane is not None:  # the support and the band above it that the preparation removed
            support = plane_distance(observed, prep.plane) <= float(prep.stats.get("band_max_used", 0.004))
        try:
            T, score, extras = self._run(prepared.points, observed, np.random.default_rng(self.seed),
                                         background=support)
        except EstimationError as exc:
            return PoseEstimate.failed(str(exc), time.perf_counter() - t0)
        return PoseEstimate(np.asarray(T, dtype=np.float64), float(score), time.perf_counter() - t0, extras)

    def _estimate(self, scene: PointCloud, rng):
        return self._run(scene.points, scene.points, rng)

    def _run(self, pts, observed, rng, background=None):
        """The stages on the prepared points ``pts`` (N, 3), verified against the ``observed`` points
        (``background`` (M,) bool: those of the support, where no part can be)."""
        import time

        clock = time.perf_counter
        timing = {}
        t = clock()

        def lap(name):
            nonlocal t
            now = clock()
            timing[name] = round(now - t, 4)
            t = now

        from .ppf import _normals

        from scipy.spatial import cKDTree

        nrm = _normals(pts, 0.004, viewpoint=np.zeros(3))
        tree = cKDTree(pts)
        view = DepthView(observed, VirtualCamera.for_points(pts, self.pixel_size), normals_of=(pts, nrm),
                         background=background)
        lap("view")
        hyps = self._ppf_poses(pts, nrm, rng)
        lap("ppf")
        if not hyps:
            raise EstimationError("PPF voting gave no pose")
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
            model, dists = {"icp": (self.icp_model_, self.icp_distances),
                            "polish": (self.polish_model_, self.polish_distances),
                            "fine": (self.fine_model_, self.fine_distances)}[stage]
            if stage in self.nn_stages:  # nearest-neighbour association: edges pull across the line of sight
                U, _, _ = icp_nn(T, *model, tree, pts, nrm, distances=dists, kernel=self.icp_kernel,
                                 iterations=int(self.icp_iterations), max_points=int(self.nn_max_points))
            else:  # projective association
                U, _, _ = view.icp(T, *model, distances=dists, kernel=self.icp_kernel,
                                   iterations=int(self.icp_iterations), max_window=int(self.icp_window))
            if not np.isfinite(U).all() or np.linalg.norm(U[:3, 3] - T[:3, 3]) > 0.5 * self.diameter_:
                U = T  # diverged (too few correspondences): keep the start
            return self._agreement(view, U)[0], U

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
            if s > best_score:
                s, U = refine(U, "polish")
                if s > best_score:
                    best_score, best = s, U
        lap("flips")
        _, best = refine(best, "fine")
        score, counts = self._agreement(view, best)
        lap("fine")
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
                                       miss_weight=self.miss_weight, behind_weight=self.behind_weight)
        return (score if counts["rendered"] >= int(self.min_pixels) else -np.inf), counts
