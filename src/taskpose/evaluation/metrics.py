"""Pose metrics: task success probability and the usual pose errors.

One small pure function per metric, all with the argument order of the BOP
toolkit's ``pose_error.py`` (estimate, then ground truth, then model points).
Poses are ``(4, 4)`` rigid transforms ``T_sensor_model`` (DESIGN.md); the
distance metrics return the unit of their inputs (metres inside taskpose),
``re`` returns degrees and ``mspd`` pixels, as in the BOP toolkit, so the
numbers agree with it. θ̂ itself, the grasp residual, is ``taskpose.se3.grasp_residual``
(ground truth first, as the paper writes it); ``resolve_symmetry`` takes it through the
task's and the part's symmetries.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from ..se3 import invert, phi_inv, rotation_error

__all__ = ["Resolved", "resolve_symmetry", "limit_extent", "success_probability", "adc", "add", "adi", "re", "te", "mssd", "mspd",
           "transform_points", "project_points", "symmetry_transforms"]


def _pose(T, name):
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected a (4, 4) pose, got shape {T.shape}")
    return T


def _points(points):
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"points: expected a non-empty (N, 3) array, got shape {pts.shape}")
    return pts


def transform_points(T, points):
    """Apply the (4, 4) pose ``T`` to ``points`` of shape (N, 3); returns (N, 3)."""
    T = _pose(T, "T")
    return _points(points) @ T[:3, :3].T + T[:3, 3]


def project_points(points, K, T):
    """Pinhole projection of model ``points`` (N, 3) posed by ``T`` with intrinsics ``K`` (3, 3): (N, 2) px."""
    P = transform_points(T, points) @ np.asarray(K, dtype=np.float64).T
    return P[:, :2] / P[:, 2:3]


def symmetry_transforms(symmetries=None):
    """The identity followed by the given symmetries, as an (S + 1, 4, 4) array.

    ``symmetries`` are transforms in the model frame (BOP convention: the
    ground truth ``T_gt`` and ``T_gt @ S`` show the same object), or None.
    """
    eye = np.eye(4)[None]
    if symmetries is None:
        return eye
    sym = np.asarray(symmetries, dtype=np.float64).reshape(-1, 4, 4)
    return np.concatenate([eye, sym]) if len(sym) else eye


def limit_extent(theta, limits) -> np.ndarray:
    """How far each θ lies out towards the limits: max over axes of θ_k / high_k (θ_k >= 0) or θ_k / low_k.

    1 on the boundary of the box of sampling limits, below 1 inside it.

    Parameters
    ----------
    theta : (..., 6) float
    limits : (6, 2) float, [low, high] per axis with low < 0 < high

    Returns
    -------
    (...,) float
    """
    th = np.asarray(theta, dtype=np.float64)
    lim = np.asarray(limits, dtype=np.float64)
    return np.max(np.where(th >= 0, th / lim[:, 1], th / lim[:, 0]), axis=-1)


class Resolved(NamedTuple):
    """θ̂ after the symmetries: the residual, and the task and object symmetries it went through."""

    theta: np.ndarray
    symmetry: int
    object_symmetry: int


def resolve_symmetry(T_est, T_gt, T_model_grasp=None, symmetries=None, limits=None, object_symmetries=None):
    """θ̂ of the equivalent grasp that a symmetry-aware robot program executes.

    Two kinds of symmetry make other grasps equivalent to the canonical one:

    - the part's own (``object_symmetries``, model frame, BOP's ``models_info``): an
      estimate ``T_est`` and ``T_est · S_m`` show the same part, so the program may grasp
      at ``T_est · S_m · G``, whose residual is Φ⁻¹(G⁻¹ · T_gt⁻¹ · T_est · S_m · G). The
      program chooses on the estimate's side (it cannot see the truth), which is why S_m
      acts on the right;
    - the task's (``symmetries``, grasp frame, the task file's): grasping the true part at
      ``G · S_g`` is the same task (a parallel gripper turned half about its approach axis
      over a container), so the residual is taken from the nearest such grasp: S_g⁻¹ · D.

    Of all combinations the one nearest the canonical grasp is taken: the smallest
    ``limit_extent`` (inside the sampling limits when any is), ties and the no-limits case
    by the smallest rotation angle, then translation. The rule does not look at any task
    model, so the θ̂ that ``evaluate`` scores and ``execute`` runs in the cell is one and
    the same, and p can be recomputed from it.

    Parameters
    ----------
    T_est, T_gt : (4, 4) float
    T_model_grasp : (4, 4) float or None
    symmetries : (S, 4, 4) float or None, task-equivalent grasps in the grasp frame
    limits : (6, 2) float or None, the task's sampling limits
    object_symmetries : (M, 4, 4) float or None, the part's symmetries in the model frame

    Returns
    -------
    Resolved(theta (6,), symmetry, object_symmetry): indices 0 for the identity, k for
    the k-th of ``symmetries`` / ``object_symmetries``
    """
    G = np.eye(4) if T_model_grasp is None else _pose(T_model_grasp, "T_model_grasp")
    lhs = invert(symmetry_transforms(symmetries)) @ invert(_pose(T_gt, "T_gt") @ G)      # (S, 4, 4)
    rhs = _pose(T_est, "T_est") @ symmetry_transforms(object_symmetries) @ G              # (M, 4, 4)
    # se3.grasp_residual batched over both symmetry sets (the identities' entry is that residual)
    thetas = phi_inv(lhs[:, None] @ rhs[None]).reshape(-1, 6)                             # task-major
    angle = np.linalg.norm(thetas[:, 3:], axis=1)
    shift = np.linalg.norm(thetas[:, :3], axis=1)
    extent = limit_extent(thetas, limits) if limits is not None else np.zeros(len(thetas))
    # lexsort: the last key is the primary one; rounding keeps float noise from deciding ties
    best = int(np.lexsort((shift, np.round(angle, 12), np.round(extent, 12)))[0])
    return Resolved(thetas[best], best // len(rhs), best % len(rhs))


def success_probability(T_est, T_gt, model, T_model_grasp=None, symmetries=None, limits=None,
                        object_symmetries=None):
    """P(X = 1 | θ̂) of a pose estimate under a task model (paper Sec. 4, Performance indicators).

    Parameters
    ----------
    T_est : (4, 4) float or None
        The estimate; None (a missing or failed estimate) scores 0.
    T_gt : (4, 4) float, the ground truth
    model : object with ``predict_proba(theta (M, 6)) -> (M,)``, e.g. a fitted ``SuccessModel``
    T_model_grasp : (4, 4) float, default identity
    symmetries : (S, 4, 4) float or None
        Task-equivalent grasps, in the grasp frame: grasping at ``G · S``
        instead of ``G`` is the same task. p is that of the equivalent grasp
        ``resolve_symmetry`` picks (the BOP-style model-frame symmetry
        ``G S G⁻¹`` applied to the ground truth).
    limits : (6, 2) float or None, the task's limits for ``resolve_symmetry``;
        default the model's ``limits_`` when it has them
    object_symmetries : (M, 4, 4) float or None, the part's own symmetries (model frame)

    Returns
    -------
    p : float in [0, 1]
    """
    if T_est is None:
        return 0.0
    T_est = _pose(T_est, "T_est")
    if not np.isfinite(T_est).all():
        return 0.0
    limits = getattr(model, "limits_", None) if limits is None else limits
    theta = resolve_symmetry(T_est, T_gt, T_model_grasp, symmetries, limits, object_symmetries).theta
    p = np.asarray(model.predict_proba(theta[None]), dtype=np.float64).reshape(-1)
    if len(p) != 1:
        raise ValueError(f"model.predict_proba returned {len(p)} values for 1 pose")
    return float(np.clip(p[0], 0.0, 1.0)) if np.isfinite(p[0]) else 0.0


def adc(T_est, T_gt, points):
    """Average distance of corresponding model points (paper eq. ADC; BOP's ADD).

    ε_ADC = 1/|M| Σ_x ‖T_est x − T_gt x‖ (Hinterstoisser et al., ACCV 2012).

    Parameters
    ----------
    T_est, T_gt : (4, 4) float
    points : (N, 3) float, model points in the model frame

    Returns
    -------
    float, the unit of the points (metres)
    """
    d = transform_points(T_est, points) - transform_points(T_gt, points)
    return float(np.linalg.norm(d, axis=1).mean())


add = adc  # the BOP toolkit's name


def adi(T_est, T_gt, points):
    """ADD-S / ADI: mean distance from each ground-truth point to its nearest estimated point.

    Hinterstoisser et al., ACCV 2012, for objects with indistinguishable
    views; the direction (ground truth to estimate) is the BOP toolkit's.
    Returns the unit of the points.
    """
    est = transform_points(T_est, points)
    dist, _ = cKDTree(est).query(transform_points(T_gt, points), k=1)
    return float(dist.mean())


def re(R_est, R_gt):
    """Rotation error in DEGREES, as the BOP toolkit: arccos((tr(R_est R_gtᵀ) − 1) / 2).

    Accepts (3, 3) rotations or (4, 4) poses. Computed through the rotation
    vector, which equals the arccos formula but keeps precision near 0.
    """
    return float(np.degrees(rotation_error(R_est, R_gt)))


def te(t_est, t_gt):
    """Translation error ‖t_gt − t_est‖ in the unit of its inputs ((3,) vectors or (4, 4) poses)."""
    t_est = np.asarray(t_est, dtype=np.float64)
    t_gt = np.asarray(t_gt, dtype=np.float64)
    t_est = t_est[:3, 3] if t_est.shape == (4, 4) else t_est.reshape(3)
    t_gt = t_gt[:3, 3] if t_gt.shape == (4, 4) else t_gt.reshape(3)
    return float(np.linalg.norm(t_gt - t_est))


def mssd(T_est, T_gt, points, symmetries=None):
    """Maximum symmetry-aware surface distance (BOP Challenge 2019).

    min over symmetries S of max_x ‖T_est x − T_gt S x‖, in the unit of the
    points. ``symmetries`` (S, 4, 4) are model-frame transforms (the identity
    is always included).
    """
    est = transform_points(T_est, points)
    T_gt = _pose(T_gt, "T_gt")
    return float(min(np.linalg.norm(est - transform_points(T_gt @ S, points), axis=1).max()
                     for S in symmetry_transforms(symmetries)))


def mspd(T_est, T_gt, K, points, symmetries=None):
    """Maximum symmetry-aware projection distance in PIXELS (BOP Challenge 2019).

    min over symmetries S of max_x ‖π(K, T_est x) − π(K, T_gt S x)‖.
    """
    est = project_points(points, K, T_est)
    T_gt = _pose(T_gt, "T_gt")
    return float(min(np.linalg.norm(est - project_points(points, K, T_gt @ S), axis=1).max()
                     for S in symmetry_transforms(symmetries)))
