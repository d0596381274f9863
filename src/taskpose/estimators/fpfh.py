"""FPFH + RANSAC + point-to-plane ICP through Open3D: a stronger global-registration baseline."""
from __future__ import annotations

import contextlib

import numpy as np

from ..cloud import PointCloud
from .base import EstimationError, Estimator

__all__ = ["FpfhEstimator"]


@contextlib.contextmanager
def _one_thread():
    """Run Open3D on one thread, then restore its thread count.

    With more threads Open3D's parallel sums (RANSAC's and ICP's fitness and
    normal equations) change the pose's last bits from run to run; on one
    thread a seed gives the same pose bit for bit, in one process and across
    processes (tests/test_hostile_inputs.py), and nothing is lost:
    ``run_estimation`` parallelises over images.
    """
    import open3d as o3d

    util = o3d.utility
    if not hasattr(util, "set_max_threads"):  # pragma: no cover - Open3D before 0.19
        yield
        return
    before = util.get_max_threads()
    util.set_max_threads(1)
    try:
        yield
    finally:
        util.set_max_threads(before)


def _prepare(points, normals, voxel, normal_radius, feature_radius, viewpoint=None):
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(normals)
    pc = pc.voxel_down_sample(voxel)
    if not pc.has_normals():
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius, max_nn=30))
        if viewpoint is not None:
            pc.orient_normals_towards_camera_location(viewpoint)
    feat = o3d.pipelines.registration.compute_fpfh_feature(
        pc, o3d.geometry.KDTreeSearchParamHybrid(radius=feature_radius, max_nn=100))
    return pc, feat


class FpfhEstimator(Estimator):
    """FPFH features (Rusu et al. 2009), RANSAC on feature matches, point-to-plane ICP (Open3D).

    Open3D's global registration pipeline: model and scene voxel-downsampled
    at ``voxel``, normals within ``2 voxel``, FPFH within ``5 voxel``,
    ``registration_ransac_based_on_feature_matching`` with edge-length (0.9)
    and distance checkers, inlier distance ``1.5 voxel``, then point-to-plane
    ICP at ``icp_distance``. Randomness through Open3D's global seed, set from
    ``seed`` before each estimate, on one Open3D thread (``_one_thread``): the
    same seed gives the same pose, bit for bit.

    Parameters
    ----------
    voxel : float or None, metres; None = diameter / 40
    max_iterations : int, RANSAC iterations (30000: as many poses found as 100000 on the
        benchmark's scenes, 0.97 s instead of 1.25 s per image); confidence : float
    icp : bool, refine with point-to-plane ICP
    seed : int or None

    The score is the fitness of the final pose: the fraction of model points
    with a scene point within the inlier distance.
    """

    name = "fpfh"

    def __init__(self, *, voxel: float | None = None, max_iterations: int = 30000, confidence: float = 0.999,
                 icp: bool = True, seed: int | None = 0):
        self.voxel = voxel
        self.max_iterations = max_iterations
        self.confidence = confidence
        self.icp = icp
        self.seed = seed

    def _fit(self, model: PointCloud) -> None:
        self.voxel_ = float(self.voxel) if self.voxel is not None else self.diameter_ / 40.0
        v = self.voxel_
        with _one_thread():
            self.model_pc_, self.model_fpfh_ = _prepare(model.points, model.normals, v, 2 * v, 5 * v)
        if len(self.model_pc_.points) < 10:
            raise EstimationError("model too small after downsampling")

    def _estimate(self, scene: PointCloud, rng):
        with _one_thread():
            return self._estimate_seeded(scene)

    def _estimate_seeded(self, scene: PointCloud):
        import open3d as o3d

        reg = o3d.pipelines.registration
        v = self.voxel_
        if self.seed is not None:
            o3d.utility.random.seed(int(self.seed))
        scene_pc, scene_fpfh = _prepare(scene.points, scene.normals, v, 2 * v, 5 * v, viewpoint=np.zeros(3))
        if len(scene_pc.points) < 10:
            raise EstimationError(f"scene has {len(scene_pc.points)} points after downsampling")
        dist = 1.5 * v
        res = reg.registration_ransac_based_on_feature_matching(
            self.model_pc_, scene_pc, self.model_fpfh_, scene_fpfh, False, dist,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
            reg.RANSACConvergenceCriteria(int(self.max_iterations), float(self.confidence)))
        T = np.asarray(res.transformation).copy()
        if not np.isfinite(T).all() or len(res.correspondence_set) < 3:
            raise EstimationError("RANSAC on FPFH matches found no pose")
        fitness = float(res.fitness)
        extras = {"ransac_fitness": fitness}
        if self.icp:
            icp = reg.registration_icp(self.model_pc_, scene_pc, dist, T, reg.TransformationEstimationPointToPlane(),
                                       reg.ICPConvergenceCriteria(max_iteration=50))
            if len(icp.correspondence_set) >= 3:
                T = np.asarray(icp.transformation).copy()
                fitness = float(icp.fitness)
                extras["icp_rmse"] = float(icp.inlier_rmse)
        return T, fitness, extras
