"""Rigid transforms: the paper's Φ / Φ⁻¹, composition, pose errors, grasp residual.

Conventions (DESIGN.md): metres and radians; ``T_a_b`` is the (4, 4) pose of
frame b in frame a; θ = (tx, ty, tz, rx, ry, rz) with (rx, ry, rz) a rotation
vector (axis · angle, |r| <= π). Every function is batched over leading axes.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "phi", "phi_inv", "compose", "invert", "rotation_error", "translation_error",
    "grasp_residual", "is_rigid",
]


def _check_last(a, shape, name):
    a = np.asarray(a, dtype=np.float64)
    if a.shape[a.ndim - len(shape):] != shape:
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, shape))}), got {a.shape}")
    return a


def phi(theta):
    """Φ(θ): 6-vectors to homogeneous matrices (paper Sec. 3.2).

    Parameters
    ----------
    theta : array-like of shape (..., 6)
        (tx, ty, tz) in metres, (rx, ry, rz) a rotation vector in radians.

    Returns
    -------
    T : ndarray of shape (..., 4, 4)
    """
    theta = _check_last(theta, (6,), "theta")
    lead = theta.shape[:-1]
    flat = theta.reshape(-1, 6)
    T = np.zeros((flat.shape[0], 4, 4))
    T[:, :3, :3] = Rotation.from_rotvec(flat[:, 3:]).as_matrix()
    T[:, :3, 3] = flat[:, :3]
    T[:, 3, 3] = 1.0
    return T.reshape(*lead, 4, 4)


def phi_inv(T):
    """Φ⁻¹: homogeneous matrices to 6-vectors with |r| <= π.

    The rotation vector goes through a unit quaternion (2·atan2(|v|, w)),
    which is accurate near 0 and near π, unlike arccos of the trace. At
    exactly π the sign of the axis is not unique; any valid one is returned.
    """
    T = _check_last(T, (4, 4), "T")
    lead = T.shape[:-2]
    flat = T.reshape(-1, 4, 4)
    out = np.empty((flat.shape[0], 6))
    out[:, :3] = flat[:, :3, 3]
    out[:, 3:] = Rotation.from_matrix(flat[:, :3, :3]).as_rotvec()
    return out.reshape(*lead, 6)


def compose(*Ts):
    """Product T1 @ T2 @ ... of (..., 4, 4) transforms, broadcast over leading axes."""
    if not Ts:
        raise ValueError("compose: give at least one transform")
    out = _check_last(Ts[0], (4, 4), "T[0]")
    for k, T in enumerate(Ts[1:], 1):
        out = out @ _check_last(T, (4, 4), f"T[{k}]")
    return out


def invert(T):
    """Inverse of rigid transforms, (..., 4, 4), using R^T rather than a general inverse."""
    T = _check_last(T, (4, 4), "T")
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def rotation_error(R_est, R_gt):
    """Angle of R_est R_gtᵀ in radians (paper eq. verif: arccos((tr(R̂Rᵀ) − 1)/2)).

    Computed through the rotation vector of R̂Rᵀ, which equals the arccos
    formula but keeps full precision near 0 and π. Accepts (..., 3, 3) or
    (..., 4, 4) inputs.
    """
    R_est = np.asarray(R_est, dtype=np.float64)[..., :3, :3]
    R_gt = np.asarray(R_gt, dtype=np.float64)[..., :3, :3]
    D = R_est @ np.swapaxes(R_gt, -1, -2)
    lead = D.shape[:-2]
    return Rotation.from_matrix(D.reshape(-1, 3, 3)).magnitude().reshape(lead)


def translation_error(t_est, t_gt):
    """‖t_est − t_gt‖ (paper eq. verif). Accepts (..., 3) vectors or (..., 4, 4) poses."""
    t_est = np.asarray(t_est, dtype=np.float64)
    t_gt = np.asarray(t_gt, dtype=np.float64)
    if t_est.shape[-2:] == (4, 4):
        t_est = t_est[..., :3, 3]
    if t_gt.shape[-2:] == (4, 4):
        t_gt = t_gt[..., :3, 3]
    return np.linalg.norm(t_est - t_gt, axis=-1)


def grasp_residual(T_sensor_model_gt, T_sensor_model_est, T_model_grasp=None):
    """θ̂ of a pose estimate: the grasp displacement a robot would execute (paper Sec. 4).

    θ̂ = Φ⁻¹( (T_sensor_model_gt T_model_grasp)⁻¹ (T_sensor_model_est T_model_grasp) ),
    the paper's Φ⁻¹(T^grasp_sensor Υ̂) when model and grasp frames coincide.

    Parameters
    ----------
    T_sensor_model_gt, T_sensor_model_est : array-like of shape (..., 4, 4)
    T_model_grasp : array-like of shape (4, 4) or (..., 4, 4), default identity

    Returns
    -------
    theta_hat : ndarray of shape (..., 6), metres and radians
    """
    gt = _check_last(T_sensor_model_gt, (4, 4), "T_sensor_model_gt")
    est = _check_last(T_sensor_model_est, (4, 4), "T_sensor_model_est")
    G = np.eye(4) if T_model_grasp is None else _check_last(T_model_grasp, (4, 4), "T_model_grasp")
    return phi_inv(invert(gt @ G) @ (est @ G))


def is_rigid(T, atol=1e-6):
    """True where T is a finite homogeneous rigid transform (orthonormal, det +1, last row 0 0 0 1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape[-2:] != (4, 4):
        return np.zeros(T.shape[:-2] if T.ndim >= 2 else (), dtype=bool)
    finite = np.isfinite(T).all(axis=(-1, -2))
    Tf = np.where(np.isfinite(T), T, 0.0)
    R = Tf[..., :3, :3]
    ortho = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(axis=(-1, -2)) <= atol
    det = np.abs(np.linalg.det(R) - 1.0) <= atol
    last = np.abs(Tf[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1) <= atol
    return finite & ortho & det & last
