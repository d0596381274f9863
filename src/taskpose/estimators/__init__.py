"""Pose estimators behind one interface: the paper's six (ransac, nnsr, hg, st, gc, si) and ppf, fpfh.

>>> from taskpose.estimators import get_estimator
>>> est = get_estimator("gc", gc_threshold=5)   # doctest: +SKIP
>>> est.fit(model_cloud, diameter=0.1).estimate(scene_cloud)   # doctest: +SKIP
"""
from .base import (ENTRY_POINT_GROUP, EstimationError, Estimator, PoseEstimate, available_estimators,
                   estimator_class, get_estimator, register_estimator)

__all__ = ["ENTRY_POINT_GROUP", "EstimationError", "Estimator", "PoseEstimate", "available_estimators",
           "estimator_class", "get_estimator", "register_estimator", "run_estimation"]


def __getattr__(name):
    if name == "run_estimation":  # imported lazily: it pulls in the dataset reader
        from .run import run_estimation
        return run_estimation
    raise AttributeError(name)
