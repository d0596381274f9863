"""RANSAC over descriptor correspondences (the paper's Sec. 2.2, "RANSAC"; Fischler & Bolles 1981)."""
from __future__ import annotations

from .base import EstimationError
from .kabsch import ransac_rigid
from .stage import CorrespondenceEstimator

__all__ = ["RansacEstimator"]


class RansacEstimator(CorrespondenceEstimator):
    """RANSAC: random 3-correspondence hypotheses, inliers within ``d_ransac``, refit on all inliers.

    As the paper: up to ``n_ransac`` hypotheses, each from three correspondences
    drawn at random; a correspondence is an inlier when the hypothesis maps its
    model point within ``d_ransac`` of its scene point; the final pose is the
    least-squares fit to all inliers of the hypothesis with most inliers.
    Departure: sampling stops early once a better hypothesis is unlikely at
    ``confidence`` (as PCL's sample consensus); ``confidence=None`` draws all.

    Parameters
    ----------
    n_ransac : int, maximum number of hypotheses (N_RANSAC)
    d_ransac : float or None, inlier distance in metres (d_RANSAC); None = 2 x the keypoint voxel
    confidence : float or None
    **stage : the options every correspondence method shares (``stage.StageOptions``): seed, verify,
        voxel, keypoint_voxel, support_radius, max_correspondences (default 3000), describe_fn, match_fn

    The score is the number of inlier correspondences of the final pose.
    """

    name = "ransac"

    def __init__(self, *, n_ransac: int = 2000, d_ransac: float | None = None, confidence: float | None = 0.999, **stage):
        self.n_ransac = n_ransac
        self.d_ransac = d_ransac
        self.confidence = confidence
        self._init_stage(stage)  # seed, verify and the feature stage: StageOptions

    def _group(self, src, dst, corr, model_features, scene_features, rng):
        d = self.d_ransac if self.d_ransac is not None else _resolution(self)
        res = ransac_rigid(src, dst, d, max_iterations=int(self.n_ransac), rng=rng, confidence=self.confidence,
                           keep=self._n_alternatives())
        if res.T is None or res.n_inliers < 3:
            raise EstimationError("RANSAC found no hypothesis with 3 inliers")
        return res.T, float(res.n_inliers), {"n_inliers": res.n_inliers, "iterations": res.iterations,
                                              "hypotheses": list(res.alternatives)}


DISTANCE_FACTOR = 2.0  # model and scene keypoints are sampled independently: a true match is off by ~1 voxel


def _resolution(est) -> float:
    """The default distance threshold of a fitted estimator (metres): 2 x the keypoint spacing.

    Every distance threshold of the six methods defaults to it (d_RANSAC,
    tau_GC, the Hough bin, the SI inlier distance).
    """
    stage = getattr(est, "stage_", None)
    if stage is not None:
        return DISTANCE_FACTOR * float(stage["keypoint_voxel"])
    return DISTANCE_FACTOR * est.diameter_ / 30.0
