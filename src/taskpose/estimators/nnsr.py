"""NNSR: nearest-neighbour similarity ratio grouping (Lowe 2004, as evaluated by Yang et al. 2017)."""
from __future__ import annotations

import numpy as np

from .base import EstimationError
from .kabsch import residuals, rigid_fit
from .ransac import _resolution
from .stage import CorrespondenceEstimator

__all__ = ["NnsrEstimator"]


class NnsrEstimator(CorrespondenceEstimator):
    """NNSR: keep correspondences whose descriptor distance ratio is below ``tau_nnsr``; fit the pose to them.

    Yang et al. 2017 ("Performance evaluation of 3D correspondence grouping
    algorithms", 3DV) define NNSR as the correspondences whose ratio of the
    nearest to the second-nearest descriptor distance, d1/d2, is below a
    threshold (Lowe's test); the paper follows that evaluation. What is
    implemented: select ``ratio < tau_nnsr``; the pose is the least-squares rigid
    fit (Kabsch) to the whole selected set, with no robust step: NNSR is a
    grouping by descriptor distinctiveness alone, which is what the paper's
    comparison measures. If fewer than ``min_selected`` pass, the
    ``min_selected`` most distinctive are used (so every image gets a pose).

    Parameters
    ----------
    tau_nnsr : float in (0, 1], ratio threshold
    min_selected : int >= 3
    seed : int or None (unused; the method is deterministic)
    voxel, keypoint_voxel, support_radius, max_correspondences, describe_fn, match_fn : the feature stage

    The score is the number of selected correspondences within the default
    distance threshold (2 x the keypoint voxel) of the fitted pose.
    """

    name = "nnsr"

    def __init__(self, *, tau_nnsr: float = 0.8, min_selected: int = 3, seed: int | None = 0, voxel=None,
                 keypoint_voxel=None, support_radius=None, max_correspondences: int | None = 3000,
                 describe_fn=None, match_fn=None):
        self.tau_nnsr = tau_nnsr
        self.min_selected = min_selected
        self.seed = seed
        self.voxel = voxel
        self.keypoint_voxel = keypoint_voxel
        self.support_radius = support_radius
        self.max_correspondences = max_correspondences
        self.describe_fn = describe_fn
        self.match_fn = match_fn

    def _group(self, src, dst, corr, model_features, scene_features, rng):
        ratio = np.nan_to_num(corr.ratio, nan=1.0)
        sel = np.flatnonzero(ratio < self.tau_nnsr)
        if len(sel) < max(3, self.min_selected):
            sel = np.argsort(ratio, kind="stable")[:max(3, self.min_selected)]
        if len(sel) < 3:
            raise EstimationError("fewer than 3 correspondences")
        T = rigid_fit(src[sel], dst[sel])
        support = int((residuals(T, src[sel], dst[sel]) < _resolution(self)).sum())
        return T, float(support), {"n_selected": int(len(sel)), "n_inliers": support}
