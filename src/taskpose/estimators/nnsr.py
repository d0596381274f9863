"""NNSR: nearest-neighbour similarity ratio selection (Lowe 2004, as evaluated by Yang et al. 2017), RANSAC pose."""
from __future__ import annotations

import numpy as np

from .base import EstimationError
from .kabsch import ransac_rigid
from .ransac import _resolution
from .stage import CorrespondenceEstimator

__all__ = ["NnsrEstimator", "model_to_scene_ratios"]


def model_to_scene_ratios(model_features, scene_features, match_fn=None):
    """Each model keypoint's nearest scene descriptor and Lowe's ratio d1 / d2.

    Returns ``(model index (M,), scene index (M,), ratio (M,))`` over the model
    keypoints with a valid descriptor.
    """
    if match_fn is None:
        from ..features import match as match_fn
    c = match_fn(np.asarray(model_features.descriptors), np.asarray(scene_features.descriptors))
    return c.scene, c.model, c.ratio  # the query side (here the model) is the matcher's "scene" field


class NnsrEstimator(CorrespondenceEstimator):
    """NNSR: the correspondences whose nearest / second-nearest distance ratio is below ``tau_nnsr``, then RANSAC.

    Yang et al. 2017 ("Performance evaluation of 3D correspondence grouping
    algorithms", 3DV; extended as "A performance evaluation of correspondence
    grouping methods for 3D rigid data matching", 2019), which the paper
    follows: NNSR (Lowe 2004) judges a correspondence by the ratio of the
    feature distance of the source keypoint to its nearest target descriptor
    over that to its second-nearest, and keeps those with a ratio below a
    threshold; the evaluation then estimates the rigid transformation from the
    kept set. What is implemented:

    - source = the model (its keypoints are matched to the scene, as the
      evaluation matches source to target): for each model keypoint the
      nearest and second-nearest scene descriptors (L2), ratio = d1 / d2;
      ``direction="scene"`` uses instead the shared stage's scene-to-model
      correspondences and their ratio (on these parts a few model keypoints are
      the nearest neighbour of most distinctive scene descriptors, so that set
      spans 3-4 model points and fixes no pose);
    - selection: ratio < ``tau_nnsr`` (if fewer than ``min_selected`` pass, the
      ``min_selected`` lowest ratios);
    - pose: RANSAC over the selected set (``n_ransac`` 3-point hypotheses,
      inliers within ``d_ransac``, refit on the inliers).

    Measured on rendered single-part scenes (see the tests): Lowe's 0.8 keeps
    too few true matches on these self-similar parts (the second-nearest
    descriptor is often the part's symmetric twin); 0.9 is the default.

    Parameters
    ----------
    tau_nnsr : float in (0, 1], ratio threshold
    direction : "model" or "scene", the query side of the ratio
    min_selected : int >= 3
    n_ransac : int ; d_ransac : float or None, metres (None = 2 x the keypoint voxel)
    **stage : the options every correspondence method shares (``stage.StageOptions``): seed, verify,
        voxel, keypoint_voxel, support_radius, max_correspondences (default 3000), describe_fn, match_fn

    The score is the number of RANSAC inliers of the pose.
    """

    name = "nnsr"

    def __init__(self, *, tau_nnsr: float = 0.9, direction: str = "model", min_selected: int = 3,
                 n_ransac: int = 10000, d_ransac: float | None = None, **stage):
        self.tau_nnsr = tau_nnsr
        self.direction = direction
        self.min_selected = min_selected
        self.n_ransac = n_ransac
        self.d_ransac = d_ransac
        self._init_stage(stage)  # seed, verify and the feature stage: StageOptions

    def _candidates(self, src, dst, corr, model_features, scene_features):
        """(src, dst, ratio) of the correspondences NNSR ranks."""
        if self.direction not in ("model", "scene"):
            raise EstimationError(f"direction must be 'model' or 'scene', got {self.direction!r}")
        have = (self.direction == "model" and model_features is not None and scene_features is not None
                and getattr(model_features, "descriptors", None) is not None
                and getattr(scene_features, "descriptors", None) is not None)
        if not have:
            return src, dst, np.nan_to_num(np.asarray(corr.ratio, dtype=np.float64), nan=1.0)
        m, s, ratio = model_to_scene_ratios(model_features, scene_features, getattr(self, "match_fn", None))
        return (np.asarray(model_features.keypoints, dtype=np.float64)[m],
                np.asarray(scene_features.keypoints, dtype=np.float64)[s], np.nan_to_num(ratio, nan=1.0))

    def _group(self, src, dst, corr, model_features, scene_features, rng):
        src, dst, ratio = self._candidates(src, dst, corr, model_features, scene_features)
        sel = np.flatnonzero(ratio < self.tau_nnsr)
        if len(sel) < max(3, self.min_selected):
            sel = np.argsort(ratio, kind="stable")[:max(3, self.min_selected)]
        if len(sel) < 3:
            raise EstimationError("fewer than 3 correspondences")
        d = self.d_ransac if self.d_ransac is not None else _resolution(self)
        res = ransac_rigid(src[sel], dst[sel], d, max_iterations=int(self.n_ransac), rng=rng, confidence=0.999,
                           keep=self._n_alternatives())
        if res.T is None or res.n_inliers < 3:
            raise EstimationError("RANSAC over the selected correspondences found no pose")
        return res.T, float(res.n_inliers), {"n_selected": int(len(sel)), "n_inliers": res.n_inliers,
                                              "hypotheses": list(res.alternatives)}
