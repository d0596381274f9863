"""PPF: point pair features (Drost et al. 2010) through OpenCV's ``cv2.ppf_match_3d``, with ICP."""
from __future__ import annotations

import hashlib

import numpy as np

from ..cloud import PointCloud
from .base import EstimationError, Estimator
from .refine import icp_refine, support_fraction

__all__ = ["PpfEstimator", "thin_to"]

# Trained detectors by (model hash, parameters). OpenCV's PPF3DDetector cannot be
# written to disk from Python, so the cache lives in the process: each worker
# trains once per object and reuses the tables for every image.
_DETECTORS: dict[str, object] = {}


def thin_to(points, normals, max_points: int, start: float):
    """Voxel-thin an oriented cloud until at most ``max_points`` remain (grows the voxel by 1.25x).

    Returns ``points (K,3), normals (K,3), voxel``.
    """
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.normals = o3d.utility.Vector3dVector(normals)
    v = start
    out = pc.voxel_down_sample(v)
    while len(out.points) > max_points:
        v *= 1.25
        out = pc.voxel_down_sample(v)
    n = np.asarray(out.normals)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return np.asarray(out.points), n, v


def _normals(points, radius, viewpoint=None):
    """Normals towards the sensor (scenes) or outward (models): PPF needs both sides to agree."""
    from ..features import estimate_normals

    if viewpoint is not None:
        return estimate_normals(points, radius=radius, k=30, viewpoint=viewpoint)
    return estimate_normals(points, radius=radius, k=30, outward=True)


class PpfEstimator(Estimator):
    """Drost et al. 2010 ("Model globally, match locally") via ``cv2.ppf_match_3d``, refined by ICP.

    The model (oriented points) is thinned to at most ``max_model_points``
    before training: OpenCV's training time grows much faster than the square
    of the point count (0.5 s at 200 points, 50 s at 600 on this class of
    machine). The scene is voxel-downsampled at ``scene_voxel``, normals are
    estimated towards the sensor, and ``PPF3DDetector.match`` votes with every
    ``1/scene_sample_step``-th point. The ``n_hypotheses`` best poses are
    refined by point-to-plane ICP (``refine.icp_refine``, when ``icp``) and the
    one supported by most model points wins. Departure: OpenCV's own
    ``ppf_match_3d.ICP`` diverged on partial views here (metres off), so
    Open3D's ICP is used.

    Parameters
    ----------
    relative_sampling_step, relative_distance_step : training parameters, relative to the diameter
    relative_scene_distance : float, scene sampling relative to the diameter
    scene_sample_step : int, use every k-th scene point as a reference point
    max_model_points : int
    scene_voxel : float or None, metres; None = diameter / 50
    n_hypotheses : int ; icp : bool ; seed : int or None (the method is deterministic)
    relative_support_distance : float, the score's distance relative to the diameter

    The score is the fraction of model points with a scene point (of the scene as
    given, not the PPF-thinned one) within ``relative_support_distance x diameter``
    at the pose.

    Defaults tuned on whole, prepared images (``scene.prepare_scene``; 16 single and
    multi images of the benchmark dataset): ``relative_scene_distance`` 0.04 -> 0.025
    (a denser scene sampling), ``n_hypotheses`` 3 -> 10 and the score's distance
    diameter / 50 -> diameter / 100 on the 1 mm scene: the parts look alike after a
    half turn or upside down, and only a tight score tells the right hypothesis from
    its flip (ADC within 10 % of the diameter: 0 -> 25 % of the images; ADI: 75 -> 88 %).
    """

    name = "ppf"

    def __init__(self, *, relative_sampling_step: float = 0.04, relative_distance_step: float = 0.05,
                 relative_scene_distance: float = 0.025, scene_sample_step: int = 5, max_model_points: int = 300,
                 scene_voxel: float | None = None, n_hypotheses: int = 10, icp: bool = True,
                 relative_support_distance: float = 0.01, seed: int | None = 0):
        self.relative_sampling_step = relative_sampling_step
        self.relative_distance_step = relative_distance_step
        self.relative_scene_distance = relative_scene_distance
        self.scene_sample_step = scene_sample_step
        self.max_model_points = max_model_points
        self.scene_voxel = scene_voxel
        self.n_hypotheses = n_hypotheses
        self.icp = icp
        self.relative_support_distance = relative_support_distance
        self.seed = seed

    def _fit(self, model: PointCloud) -> None:
        import cv2

        normals = model.normals if model.normals is not None else _normals(model.points, self.diameter_ / 30)
        pts, nrm, _ = thin_to(model.points, normals, int(self.max_model_points), self.diameter_ / 50)
        self.model_pc_ = np.hstack([pts, nrm]).astype(np.float32)
        self.model_points_ = model.points
        key = hashlib.sha256(self.model_pc_.tobytes()).hexdigest() + repr(
            (self.relative_sampling_step, self.relative_distance_step))
        det = _DETECTORS.get(key)
        if det is None:
            det = cv2.ppf_match_3d.PPF3DDetector(float(self.relative_sampling_step),
                                                 float(self.relative_distance_step))
            det.trainModel(self.model_pc_)
            _DETECTORS[key] = det
        self.detector_ = det
        self.cache_key_ = key

    def _estimate(self, scene: PointCloud, rng):
        import open3d as o3d

        v = self.scene_voxel if self.scene_voxel is not None else self.diameter_ / 50
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene.points)).voxel_down_sample(v)
        pts = np.asarray(pc.points)
        if len(pts) < 10:
            raise EstimationError(f"scene has {len(pts)} points after downsampling")
        nrm = _normals(pts, 3 * v, viewpoint=np.zeros(3))
        scene_pc = np.hstack([pts, nrm]).astype(np.float32)
        results = self.detector_.match(scene_pc, 1.0 / float(self.scene_sample_step),
                                       float(self.relative_scene_distance))
        if not results:
            raise EstimationError("PPF voting gave no pose")
        results = list(results[:int(self.n_hypotheses)])
        model = PointCloud(self.model_pc_[:, :3].astype(np.float64), self.model_pc_[:, 3:].astype(np.float64),
                           None, "model")
        support = float(self.relative_support_distance) * self.diameter_
        best = None
        for r in results:
            T = np.asarray(r.pose, dtype=np.float64)
            if not np.isfinite(T).all():
                continue
            if self.icp:
                T, _, _ = icp_refine(T, model, scene, voxel=v)
            s = support_fraction(T, model.points, scene.points, support)
            if best is None or s > best[1]:
                best = (T, s, int(r.numVotes))
        if best is None:
            raise EstimationError("PPF poses were not finite")
        T, s, votes = best
        return T, s, {"num_votes": votes, "n_scene_points": len(pts)}
