"""HG: Hough 3D grouping with local reference frames (Tombari & Di Stefano 2010; PCL's Hough3DGrouping)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .base import EstimationError
from .kabsch import best_group_fit
from .ransac import _resolution
from .stage import CorrespondenceEstimator

__all__ = ["HoughEstimator", "hough_model_votes", "hough_scene_votes", "HoughSpace", "hough_peaks"]


def hough_model_votes(model_points, model_lrf) -> tuple[np.ndarray, np.ndarray]:
    """Vector from each model keypoint to the model reference point, in the keypoint's LRF.

    Parameters
    ----------
    model_points : (K, 3) float, model keypoints (metres)
    model_lrf : (K, 3, 3) float, LRF rows = x, y, z axes (model frame)

    Returns
    -------
    votes : (K, 3) float, v_k = R_k (c - p_k) ; centroid : (3,) float, the reference point c
    (the mass centroid of the keypoints, as Tombari & Di Stefano and PCL)
    """
    pts = np.asarray(model_points, dtype=np.float64)
    c = pts.mean(axis=0)
    return np.einsum("kij,kj->ki", np.asarray(model_lrf, dtype=np.float64), c - pts), c


def hough_scene_votes(scene_points, scene_lrf, model_votes) -> np.ndarray:
    """Scene position of the reference point voted by each correspondence: s + R_s^T v_m.

    scene_points (M, 3), scene_lrf (M, 3, 3) rows = axes, model_votes (M, 3) -> (M, 3).
    """
    return np.asarray(scene_points) + np.einsum("mji,mj->mi", np.asarray(scene_lrf), np.asarray(model_votes))


@dataclass
class HoughSpace:
    """A sparse 3D accumulator over the box of the votes, PCL's HoughSpace3D.

    ``counts = ceil((max - min) / bin_size)`` bins per axis; votes outside are dropped.
    """

    origin: np.ndarray
    bin_size: float
    counts: np.ndarray
    index: np.ndarray   # (B,) sorted linear indices of non-empty bins
    value: np.ndarray   # (B,) accumulated weight
    voters: list        # voters[b] : voter ids of bin index[b]

    @classmethod
    def vote(cls, votes, bin_size: float, weights=None, interpolate: bool = True) -> "HoughSpace":
        """Accumulate ``votes`` (M, 3); trilinear interpolation spreads each over 2x2x2 bins."""
        votes = np.asarray(votes, dtype=np.float64)
        m = len(votes)
        w = np.ones(m) if weights is None else np.asarray(weights, dtype=np.float64)
        lo, hi = votes.min(axis=0), votes.max(axis=0)
        counts = np.ceil((hi - lo) / bin_size).astype(np.int64)
        rel = votes - lo
        centre = np.floor(rel / bin_size).astype(np.int64)  # (M, 3)
        strides = np.array([1, counts[0], counts[0] * counts[1]], dtype=np.int64)
        if interpolate:
            offset = rel - (centre + 0.5) * bin_size
            cw = 1.0 - np.abs(offset) / bin_size                 # weight of the central bin per axis
            step = np.where(offset < 0, -1, np.where(offset > 0, 1, 0))
            cells, cweights, ids = [], [], []
            for corner in range(8):
                pick = np.array([(corner >> a) & 1 for a in range(3)])
                cell = centre + pick * step
                wa = np.where(pick == 1, 1.0 - cw, cw)
                # a vote exactly at a bin centre (step 0) goes wholly to the central bin
                wa = np.where((pick == 1) & (step == 0), 0.0, wa)
                cells.append(cell)
                cweights.append(w * wa.prod(axis=1))
                ids.append(np.arange(m))
            cell = np.concatenate(cells)
            cwt = np.concatenate(cweights)
            vid = np.concatenate(ids)
            central = np.zeros(len(cell), dtype=bool)
            central[:m] = True
        else:
            cell, cwt, vid = centre, w, np.arange(m)
            central = np.ones(m, dtype=bool)
        # PCL drops a vote whose central bin is out of range, and any neighbour bin out of range
        central_ok = ((centre >= 0) & (centre < counts)).all(axis=1)
        ok = ((cell >= 0) & (cell < counts)).all(axis=1) & central_ok[vid]
        if interpolate:
            ok &= (cwt > 0) | central
        lin = (cell[ok] * strides).sum(axis=1)
        index, inv = np.unique(lin, return_inverse=True)
        value = np.bincount(inv, weights=cwt[ok], minlength=len(index))
        order = np.argsort(inv, kind="stable")
        bounds = np.searchsorted(inv[order], np.arange(len(index) + 1))
        vids = vid[ok][order]
        voters = [np.unique(vids[bounds[b]:bounds[b + 1]]) for b in range(len(index))]
        return cls(lo, float(bin_size), counts, index, value, voters)

    def value_at(self, lin: np.ndarray) -> np.ndarray:
        pos = np.searchsorted(self.index, lin)
        pos = np.minimum(pos, len(self.index) - 1)
        return np.where(self.index[pos] == lin, self.value[pos], 0.0)


def hough_peaks(space: HoughSpace, relative_threshold: float) -> list[tuple[float, np.ndarray]]:
    """Local maxima (no face neighbour larger) at or above ``relative_threshold`` x the maximum.

    Returns ``[(value, voter ids)]`` in order of bin index, as PCL's findMaxima.
    """
    if len(space.index) == 0:
        return []
    thr = relative_threshold * space.value.max()
    counts = space.counts
    strides = np.array([1, counts[0], counts[0] * counts[1]], dtype=np.int64)
    coords = np.stack([(space.index // strides[a]) % counts[a] for a in range(3)], axis=1)
    is_max = space.value >= thr
    for a in range(3):
        for sgn in (-1, 1):
            nb = coords[:, a] + sgn
            inside = (nb >= 0) & (nb < counts[a])
            nval = space.value_at(space.index + sgn * strides[a])
            is_max &= ~(inside & (space.value < nval))
    return [(float(space.value[b]), space.voters[b]) for b in np.flatnonzero(is_max)]


class HoughEstimator(CorrespondenceEstimator):
    """HG: each correspondence votes for the model reference point in the scene; the best peak is the pose.

    Tombari & Di Stefano 2010 ("Object recognition in 3D scenes with
    occlusions and clutter by Hough voting"), as PCL's Hough3DGrouping: the
    reference point is the centroid of the model keypoints; each model keypoint
    stores the vector to it in its local reference frame; a correspondence
    transforms that vector with the scene keypoint's LRF and votes the
    reference position into a 3D accumulator of ``bin_size`` bins spanning the
    votes, with trilinear interpolation; local maxima at or above
    ``relative_threshold`` x the largest bin are the peaks; the voters of each
    peak are refined by RANSAC (inlier distance = bin size, at most 10000
    hypotheses). Departures: of several peaks the one with most RANSAC inliers
    is the pose (PCL returns all), only the ``max_peaks`` highest are refined,
    the pose is the least-squares refit on the inliers, and RANSAC stops
    early at 0.999 confidence. Correspondences with an undefined LRF (NaN) do
    not vote. The other peaks' poses are offered to the verification stage
    (``verify``, see ``stage``).

    Parameters
    ----------
    bin_size : float or None, metres; None = 2 x the keypoint voxel
    relative_threshold : float in (0, 1]
    interpolate : bool, trilinear votes (PCL's use_interpolation)
    max_peaks : int
    **stage : the options every correspondence method shares (``stage.StageOptions``): seed, verify,
        voxel, keypoint_voxel, support_radius, max_correspondences (default 3000), describe_fn, match_fn

    The score is the number of RANSAC inliers of the chosen peak.
    """

    name = "hg"

    def __init__(self, *, bin_size: float | None = None, relative_threshold: float = 0.5, interpolate: bool = True,
                 max_peaks: int = 10, ransac_iterations: int = 10000, **stage):
        self.bin_size = bin_size
        self.relative_threshold = relative_threshold
        self.interpolate = interpolate
        self.max_peaks = max_peaks
        self.ransac_iterations = ransac_iterations
        self._init_stage(stage)  # seed, verify and the feature stage: StageOptions

    def _fit_method(self) -> None:
        f = self.model_features_
        self.model_votes_, self.reference_point_ = hough_model_votes(f.keypoints, f.lrf)

    def _group(self, src, dst, corr, model_features, scene_features, rng):
        if scene_features is None or model_features is None:
            raise EstimationError("Hough grouping needs the LRFs of model and scene features")
        model_votes = getattr(self, "model_votes_", None)
        if model_votes is None or model_features is not getattr(self, "model_features_", None):
            model_votes, _ = hough_model_votes(model_features.keypoints, model_features.lrf)
        v = hough_scene_votes(dst, np.asarray(scene_features.lrf)[corr.scene], model_votes[corr.model])
        ok = np.flatnonzero(np.isfinite(v).all(axis=1))
        if len(ok) < 3:
            raise EstimationError("fewer than 3 correspondences with a defined LRF")
        b = self.bin_size if self.bin_size is not None else _resolution(self)
        space = HoughSpace.vote(v[ok], b, interpolate=self.interpolate)
        peaks = hough_peaks(space, self.relative_threshold)
        if not peaks:
            raise EstimationError("no Hough peak")
        peaks.sort(key=lambda p: -p[0])
        tried = [(value, idx) for value, idx in ((v, ok[voters]) for v, voters in peaks[:self.max_peaks])
                 if len(idx) >= 3]
        k, res, others = best_group_fit([idx for _, idx in tried], src, dst, b, max_iterations=self.ransac_iterations,
                                        rng=rng)
        if res is None:
            raise EstimationError("no Hough peak with 3 voters")
        value, idx = tried[k]
        return res.T, float(res.n_inliers), {"n_peaks": len(peaks), "peak_votes": value, "n_voters": int(len(idx)),
                                              "n_inliers": res.n_inliers, "hypotheses": others}
