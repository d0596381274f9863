"""Pose estimators behind one interface: the paper's six (ransac, nnsr, hg, st, gc, si) and ppf, fpfh.

>>> from taskpose.estimators import get_estimator
>>> est = get_estimator("gc", gc_threshold=5)   # doctest: +SKIP
>>> est.fit(model_cloud, diameter=0.1).estimate(prepare_scene(scene_cloud).cloud)   # doctest: +SKIP

``run_estimation`` prepares every scene first (``scene.prepare_scene``: the
table and far range removed, 1 mm voxels; ``scene_prep="none"`` turns it off);
direct ``estimate`` calls take the cloud as given.
"""
from .base import (ENTRY_POINT_GROUP, EstimationError, Estimator, PoseEstimate, available_estimators,
                   estimator_class, get_estimator, register_estimator)
from .scene import SCENE_PREPS, prepare_scene

__all__ = ["ENTRY_POINT_GROUP", "EstimationError", "Estimator", "PoseEstimate", "available_estimators",
           "estimator_class", "get_estimator", "register_estimator", "run_estimation", "prepare_scene", "SCENE_PREPS"]


def __getattr__(name):
    if name == "run_estimation":  # imported lazily: it pulls in the dataset reader
        from .run import run_estimation
        return run_estimation
    raise AttributeError(name)
