"""Point pair feature voting (Drost et al. 2010, "Model globally, match locally"), compiled with numba.

The hypothesis stage of :mod:`taskpose.estimators.coarse_to_fine`. A model is
described by every ordered pair of its sampled oriented points: the feature
F(m1, m2) = (|d|, angle(n1, d), angle(n2, d), angle(n1, n2)), d = m2 - m1,
quantised (distance step ``distance_step``, angle step ``angle_step``), and
the angle alpha_m about the x axis of the pair in the frame where m1 is the
origin and n1 the x axis. In a scene every reference point s_r is paired with
the scene points within the model's diameter; each pair votes, for every
model pair in its feature bin, for the model point m1 and the rotation
alpha = alpha_s - alpha_m: the pose that puts m1 on s_r with n1 along the scene normal.
Each reference point's accumulator peak is a pose; poses are clustered
(translation within ``cluster_distance``, rotation within ``cluster_angle``)
and ranked by the votes of their cluster (the pose clustering of Drost et al.).

Departures from OpenCV's ``ppf_match_3d`` (what the ``ppf`` method uses): the model is
sampled at the caller's step (``coarse_to_fine`` thins it to 4 % of the diameter, about
1000-1500 points; OpenCV's training time limits ``ppf`` to 300), a bin holding more than
``max_bin`` model pairs keeps a random ``max_bin`` of them with a compensating weight (the
coplanar pairs of a flat face otherwise dominate the voting time), each scene pair also votes
half into the neighbouring alpha bin (against quantisation noise, as Hinterstoisser et al.
2016, "Going further with point pair features", spread votes to neighbouring bins), each reference point gives up to ``peaks_per_ref`` peaks, and the table is dense
(n_dist x n_angle^3 bins) with a CSR list of model pairs per bin. Clustering keeps each
cluster's most voted pose (no averaging).
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["PpfModel", "train_ppf", "vote_ppf", "cluster_poses", "pair_alpha"]


@numba.njit(cache=True, inline="always")
def _align(p, n):
    """Rotation R (3x3) with R n = x and the translation -R p: the frame of an oriented point."""
    # axis = n x e_x = (0, n2, -n1), angle = acos(n0)
    c = min(1.0, max(-1.0, n[0]))
    ay, az = n[2], -n[1]
    s = np.sqrt(ay * ay + az * az)
    R = np.eye(3)
    if s < 1e-9:
        if c < 0:  # n = -x: a half turn about z
            R[0, 0] = -1.0
            R[1, 1] = -1.0
    else:
        ay /= s
        az /= s
        # Rodrigues with axis (0, ay, az), sin = s, cos = c
        C = 1.0 - c
        R[0, 0] = c
        R[0, 1] = -az * s
        R[0, 2] = ay * s
        R[1, 0] = az * s
        R[1, 1] = c + ay * ay * C
        R[1, 2] = ay * az * C
        R[2, 0] = -ay * s
        R[2, 1] = az * ay * C
        R[2, 2] = c + az * az * C
    t = -(R @ p)
    return R, t


@numba.njit(cache=True, inline="always")
def _angle(a, b):
    na = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    nb = np.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    if na < 1e-12 or nb < 1e-12:
        return 0.0
    c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (na * nb)
    return np.arccos(min(1.0, max(-1.0, c)))


@numba.njit(cache=True, inline="always")
def _key(p1, n1, p2, n2, d_step, a_step, n_dist, n_ang):
    d = p2 - p1
    dist = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    kd = int(dist / d_step)
    if kd >= n_dist or dist < 1e-9:
        return -1
    k1 = min(int(_angle(n1, d) / a_step), n_ang - 1)
    k2 = min(int(_angle(n2, d) / a_step), n_ang - 1)
    k3 = min(int(_angle(n1, n2) / a_step), n_ang - 1)
    return ((kd * n_ang + k1) * n_ang + k2) * n_ang + k3


@numba.njit(cache=True, inline="always")
def _alpha(R, t, p2):
    q = R @ p2 + t
    return np.arctan2(q[2], q[1])


@numba.njit(cache=True)
def _train(points, normals, d_step, a_step, n_dist, n_ang):
    m = len(points)
    keys = np.empty(m * (m - 1), dtype=np.int64)
    first = np.empty(m * (m - 1), dtype=np.int32)
    alphas = np.empty(m * (m - 1), dtype=np.float32)
    k = 0
    for i in range(m):
        R, t = _align(points[i], normals[i])
        for j in range(m):
            if i == j:
                continue
            key = _key(points[i], normals[i], points[j], normals[j], d_step, a_step, n_dist, n_ang)
            if key < 0:
                continue
            keys[k] = key
            first[k] = i
            alphas[k] = _alpha(R, t, points[j])
            k += 1
    return keys[:k], first[:k], alphas[:k]


def pair_alpha(p1, n1, p2) -> float:
    """alpha of the pair (p1 with normal n1, p2): the angle about x of p2 in p1's frame (radians)."""
    R, t = _align(np.asarray(p1, dtype=np.float64), np.asarray(n1, dtype=np.float64))
    return float(_alpha(R, t, np.asarray(p2, dtype=np.float64)))


class PpfModel:
    """The trained table of a model: its sampled points and the CSR lists of pairs per feature bin.

    Attributes: points (M, 3), normals (M, 3), d_step (m), a_step (rad), n_dist, n_ang,
    offsets (n_bins + 1,) int64, first (P,) int32 model point of each pair, alpha (P,) float32.
    """

    def __init__(self, points, normals, d_step, a_step, n_dist, n_ang, offsets, first, alpha, weight):
        self.points, self.normals = points, normals
        self.d_step, self.a_step, self.n_dist, self.n_ang = float(d_step), float(a_step), int(n_dist), int(n_ang)
        self.offsets, self.first, self.alpha, self.weight = offsets, first, alpha, weight


def train_ppf(points, normals, *, diameter: float, distance_step: float, angle_step: float,
              max_bin: int = 256, seed: int = 0) -> PpfModel:
    """The PPF table of a sampled oriented model (points and outward unit normals, model frame, metres).

    Pairs farther apart than ``diameter`` are left out (no scene pair of the object is longer).
    A bin holding more than ``max_bin`` pairs keeps a random ``max_bin`` of them, each voting
    with the weight count / max_bin: the expected votes stay the same, and the bins of coplanar
    pairs of a flat face (tens of thousands of pairs, little information) no longer dominate the
    voting time.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    nrm = np.ascontiguousarray(normals, dtype=np.float64)
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    n_dist = int(np.ceil(diameter / distance_step)) + 1
    n_ang = int(np.ceil(np.pi / angle_step))
    keys, first, alpha = _train(pts, nrm, float(distance_step), float(angle_step), n_dist, n_ang)
    n_bins = n_dist * n_ang ** 3
    priority = np.random.default_rng(seed).random(len(keys))
    order = np.lexsort((priority, keys))
    keys, first, alpha = keys[order], first[order], alpha[order]
    starts = np.searchsorted(keys, np.arange(n_bins + 1))
    counts = np.diff(starts)
    rank = np.arange(len(keys)) - starts[keys]
    keep = rank < int(max_bin)
    keys, first, alpha = keys[keep], first[keep], alpha[keep]
    weight = np.maximum(counts[keys] / float(max_bin), 1.0).astype(np.float32)
    offsets = np.searchsorted(keys, np.arange(n_bins + 1)).astype(np.int64)
    return PpfModel(pts, nrm, distance_step, angle_step, n_dist, n_ang, offsets, first.astype(np.int32),
                    alpha.astype(np.float32), weight)


@numba.njit(cache=True)
def _vote(s_pts, s_nrm, refs, nb_ptr, nb_idx, m_pts, m_nrm, offsets, first, alphas, weights, d_step, a_step,
          n_dist, n_ang, n_alpha, peaks_per_ref, peak_ratio):
    n_model = len(m_pts)
    acc = np.zeros((n_model, n_alpha), dtype=np.float32)
    a_bin = 2.0 * np.pi / n_alpha
    out_r = np.empty(len(refs) * peaks_per_ref, dtype=np.int64)
    out_m = np.empty(len(refs) * peaks_per_ref, dtype=np.int64)
    out_a = np.empty(len(refs) * peaks_per_ref, dtype=np.float64)
    out_v = np.empty(len(refs) * peaks_per_ref, dtype=np.float64)
    k = 0
    for ri in range(len(refs)):
        r = refs[ri]
        R, t = _align(s_pts[r], s_nrm[r])
        acc[:, :] = 0.0
        for q in range(nb_ptr[ri], nb_ptr[ri + 1]):
            j = nb_idx[q]
            if j == r:
                continue
            key = _key(s_pts[r], s_nrm[r], s_pts[j], s_nrm[j], d_step, a_step, n_dist, n_ang)
            if key < 0:
                continue
            a_s = _alpha(R, t, s_pts[j])
            for e in range(offsets[key], offsets[key + 1]):
                a = a_s - alphas[e]
                if a < -np.pi:
                    a += 2.0 * np.pi
                elif a >= np.pi:
                    a -= 2.0 * np.pi
                x = (a + np.pi) / a_bin
                b = int(x)
                if b >= n_alpha:
                    b = n_alpha - 1
                frac = x - b
                b2 = b + 1 if frac >= 0.5 else b - 1  # the neighbouring bin nearer to alpha
                if b2 >= n_alpha:
                    b2 = 0
                elif b2 < 0:
                    b2 = n_alpha - 1
                w = weights[e]
                acc[first[e], b] += w
                acc[first[e], b2] += 0.5 * w
        # the peaks of this reference point's accumulator
        best = 0.0
        for i in range(n_model):
            for b in range(n_alpha):
                if acc[i, b] > best:
                    best = acc[i, b]
        if best <= 0:
            continue
        for _ in range(peaks_per_ref):
            bi, bb, bv = -1, -1, 0.0
            for i in range(n_model):
                for b in range(n_alpha):
                    if acc[i, b] > bv:
                        bv = acc[i, b]
                        bi = i
                        bb = b
            if bi < 0 or bv < peak_ratio * best:
                break
            out_r[k] = r
            out_m[k] = bi
            out_a[k] = -np.pi + (bb + 0.5) * a_bin
            out_v[k] = bv
            k += 1
            acc[bi, bb] = 0.0
    return out_r[:k], out_m[:k], out_a[:k], out_v[:k]


@numba.njit(cache=True)
def _poses(s_pts, s_nrm, m_pts, m_nrm, refs, mids, alphas):
    n = len(refs)
    out = np.zeros((n, 4, 4))
    for k in range(n):
        Rs, ts = _align(s_pts[refs[k]], s_nrm[refs[k]])
        Rm, tm = _align(m_pts[mids[k]], m_nrm[mids[k]])
        c, s = np.cos(alphas[k]), np.sin(alphas[k])
        Rx = np.eye(3)
        Rx[1, 1] = c
        Rx[1, 2] = -s
        Rx[2, 1] = s
        Rx[2, 2] = c
        # scene = Rs^T (Rx (Rm m + tm) - ts)
        R = Rs.T @ Rx @ Rm
        t = Rs.T @ (Rx @ tm - ts)
        out[k, :3, :3] = R
        out[k, :3, 3] = t
        out[k, 3, 3] = 1.0
    return out


def vote_ppf(model: PpfModel, scene_points, scene_normals, *, reference_step: int = 5, n_alpha: int = 30,
             peaks_per_ref: int = 3, peak_ratio: float = 0.9, max_distance: float | None = None, rng=None):
    """Poses voted by the scene's reference points: ``(poses (K, 4, 4), votes (K,))``, unclustered.

    Parameters
    ----------
    model : PpfModel
    scene_points, scene_normals : (N, 3), sensor frame, sampled like the model (``distance_step``),
        normals towards the sensor
    reference_step : every k-th scene point is a reference point (a random offset from ``rng``)
    n_alpha : bins of the rotation about the pair's x axis
    peaks_per_ref, peak_ratio : each reference point gives up to this many peaks of at least
        ``peak_ratio`` x its highest
    max_distance : m, scene pairs farther apart are not formed (default: the table's range)
    """
    from scipy.spatial import cKDTree

    s_pts = np.ascontiguousarray(scene_points, dtype=np.float64)
    s_nrm = np.ascontiguousarray(scene_normals, dtype=np.float64)
    s_nrm = s_nrm / np.maximum(np.linalg.norm(s_nrm, axis=1, keepdims=True), 1e-12)
    rng = np.random.default_rng(rng)
    start = int(rng.integers(0, max(1, int(reference_step))))
    refs = np.arange(start, len(s_pts), max(1, int(reference_step)), dtype=np.int64)
    reach = float(max_distance) if max_distance is not None else model.d_step * (model.n_dist - 1)
    lists = cKDTree(s_pts).query_ball_point(s_pts[refs], reach)
    lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    ptr = np.zeros(len(refs) + 1, dtype=np.int64)
    np.cumsum(lens, out=ptr[1:])
    idx = np.fromiter((j for x in lists for j in x), dtype=np.int64, count=int(ptr[-1]))
    r, m, a, v = _vote(s_pts, s_nrm, refs, ptr, idx, model.points, model.normals, model.offsets, model.first,
                       model.alpha, model.weight, model.d_step, model.a_step, model.n_dist, model.n_ang, int(n_alpha),
                       int(peaks_per_ref), float(peak_ratio))
    return _poses(s_pts, s_nrm, model.points, model.normals, r, m, a), v


def cluster_poses(poses, votes, *, distance: float, angle: float, centre=None, max_clusters: int = 50):
    """Greedy clustering of voted poses, best first (the pose clustering of Drost et al.).

    A pose joins the first cluster (by descending votes) whose seed is within ``distance``
    (m, at the model point ``centre``) and ``angle`` (rad); a cluster's votes are the sum
    of its members'. Returns the seeds' poses ``(C, 4, 4)`` and cluster votes ``(C,)``,
    most voted first, at most ``max_clusters``.
    """
    poses = np.asarray(poses, dtype=np.float64)
    votes = np.asarray(votes, dtype=np.float64)
    if len(poses) == 0:
        return np.zeros((0, 4, 4)), np.zeros(0)
    c = np.zeros(3) if centre is None else np.asarray(centre, dtype=np.float64)
    order = np.argsort(-votes, kind="stable")
    P = poses[order]
    V = votes[order]
    pos = np.einsum("kij,j->ki", P[:, :3, :3], c) + P[:, :3, 3]
    seeds, sums = [], []
    cos_min = np.cos(angle)
    assigned = np.zeros(len(P), dtype=bool)
    for k in range(len(P)):
        if assigned[k]:
            continue
        # every unassigned pose near seed k joins it
        near = ~assigned & (np.linalg.norm(pos - pos[k], axis=1) <= distance)
        tr = np.einsum("ij,kij->k", P[k, :3, :3], P[:, :3, :3])  # trace(R_k^T R)
        near &= (tr - 1.0) / 2.0 >= cos_min
        assigned |= near
        seeds.append(P[k])
        sums.append(float(V[near].sum()))
    seeds, sums = np.asarray(seeds), np.asarray(sums)
    keep = np.argsort(-sums, kind="stable")[:int(max_clusters)]
    return seeds[keep], sums[keep]
