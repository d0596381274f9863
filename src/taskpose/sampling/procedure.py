"""Algorithm 1 of the paper (Sec. 3.2), one attempt at a time, over a ``Setup``.

Each attempt samples a displacement θ of the canonical grasp, locates the
grasp through the marker chain

    T_world_grasp_cmd = T_world_effector · T_effector_sensor · T_sensor_marker · T_marker_grasp · Φ(θ)

(the paper's T^world_effector · T^effector_sensor · T^sensor_marker · T^marker_grasp,
then T̂^world_grasp = T^world_grasp Φ(θ)), grasps, installs, and judges the
result by eq. verif and the force limit of every stage. An attempt ends as

- ``valid`` with y = 1 (success) or y = 0 (failure, with a reason), or
- ``invalid``: the marker was not seen at DetectMarker (before the grasp),
  or the cell faulted (``SetupFault``, non-finite readings). Invalid
  attempts are logged but are not samples. Any later loss of the marker is a
  failure, as in Algorithm 1.

Everything random in an attempt comes from ``item_rng(seed, index)``: θ is
drawn first, then the same generator is handed to ``setup.reset``, so an
attempt is a function of (seed, index) and of nothing else.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .. import se3
from ..parallel import item_rng, item_seed
from ..tasks import STAGES
from ..setups.protocol import Setup, SetupFault

__all__ = ["Attempt", "DESIGNS", "sample_displacement", "grasp_command", "install_errors", "teach_marker_grasp",
           "run_attempt", "attempt", "TEACH_INDEX", "MarkerNotSeen"]

#: Index of the random stream used to teach T_marker_grasp: beyond any attempt index.
TEACH_INDEX = 2**62


class MarkerNotSeen(RuntimeError):
    """The marker could not be seen while teaching the canonical grasp."""


@dataclass(frozen=True)
class Attempt:
    """One attempt of Algorithm 1, as recorded in the sample log.

    Attributes
    ----------
    index : int, attempt number in the run (0-based)
    seed : int, the attempt's own seed (``item_seed(run seed, index)``)
    theta : (6,) float, the sampled displacement (m, rad)
    status : "valid" or "invalid"
    y : int, 1 success, 0 failure (0 as well for invalid attempts, which are no samples)
    reason : str, "" on success; why it failed or was invalid otherwise
    forces : dict stage -> float, N, max ‖F‖ per stage (NaN for stages not reached)
    err_t : float, m; err_r : float, rad; eq. verif errors of the installed pose (NaN if not measured)
    diag : str, what the setup knows but the procedure does not judge (a simulated cell's true
        pose errors or verdict), for diagnosis only; "" if the setup has no ``diagnosis()``
    """

    index: int
    seed: int
    theta: np.ndarray
    status: str
    y: int
    reason: str = ""
    forces: dict = field(default_factory=dict)
    err_t: float = math.nan
    err_r: float = math.nan
    diag: str = ""

    @property
    def valid(self) -> bool:
        return self.status == "valid"


#: Sampling designs of SampleRandomDisplacement; a sample log records its design.
DESIGNS = ("uniform", "centred")
#: The centred design: this share of the draws comes from a normal around the canonical grasp ...
CENTRED_SHARE = 0.5
#: ... with this standard deviation per axis, in half-widths of the limits (truncated to them).
CENTRED_SIGMA = 0.35


def sample_displacement(limits, rng, design: str = "uniform") -> np.ndarray:
    """SampleRandomDisplacement: θ within the task's box of limits (paper Sec. 3.2, Table 1).

    ``uniform`` draws θ uniformly in the box. ``centred`` draws half of the
    samples so and half from a normal around the canonical grasp θ = 0
    (σ = 0.35 half-widths per axis, truncated to the limits): the paper takes
    its samples "around the canonical grasp", pose estimates land there, and
    in six dimensions a uniform design leaves the success region, a few per
    cent of the box, with too few samples to resolve (``scripts/study_validation.py``).
    The Nadaraya-Watson estimate is consistent for any design density that is
    positive over the box, which the uniform half guarantees.

    Parameters
    ----------
    limits : (6, 2) float, [low, high] per axis, m and rad
    rng : numpy Generator; ``uniform`` takes 6 numbers from it, ``centred`` 7
    design : one of ``DESIGNS``

    Returns
    -------
    theta : (6,) float
    """
    from scipy.special import ndtr, ndtri

    lim = np.asarray(limits, dtype=np.float64)
    if design == "uniform":
        return rng.uniform(lim[:, 0], lim[:, 1])
    if design != "centred":
        raise ValueError(f"unknown sampling design {design!r}; known: {', '.join(DESIGNS)}")
    pick, u = rng.random(), rng.random(6)
    if pick >= CENTRED_SHARE:
        return lim[:, 0] + u * (lim[:, 1] - lim[:, 0])
    sigma = CENTRED_SIGMA * (lim[:, 1] - lim[:, 0]) / 2.0
    a, b = ndtr(lim[:, 0] / sigma), ndtr(lim[:, 1] / sigma)  # inverse-CDF draw of the truncated normal
    return np.clip(sigma * ndtri(a + u * (b - a)), lim[:, 0], lim[:, 1])


def grasp_command(T_world_effector, T_effector_sensor, T_sensor_marker, T_marker_grasp, theta) -> np.ndarray:
    """SamplePose: the displaced grasp in the world, (4, 4) (paper Sec. 3.2, Algorithm 1).

    T_world_grasp_cmd = T_world_effector · T_effector_sensor · T_sensor_marker · T_marker_grasp · Φ(θ).
    """
    return se3.compose(T_world_effector, T_effector_sensor, T_sensor_marker, T_marker_grasp, se3.phi(theta))


def install_errors(T_goal, T_measured) -> tuple[float, float]:
    """Eq. verif: (‖t − t̂‖ in m, arccos((tr(R̂ Rᵀ) − 1)/2) in rad) of the installed pose Γ̂ against Γ."""
    return float(se3.translation_error(T_measured, T_goal)), float(se3.rotation_error(T_measured, T_goal))


def _finite_pose(T, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise SetupFault(f"non_finite_{what}")
    return T


def teach_marker_grasp(setup: Setup, rng, detections: int = 5) -> np.ndarray:
    """The constant T_marker_grasp, by hand guiding (paper Sec. 3.2, Coordinate transformations).

    T_marker_grasp = inv(T_world_marker) · T_world_grasp, where
    T_world_marker = T_world_effector · T_effector_sensor · T_sensor_marker
    is measured at the observation waypoint and T_world_grasp is the
    hand-guided canonical grasp (``setup.teach_canonical_grasp()``).

    Parameters
    ----------
    setup : Setup
    rng : numpy Generator, passed to ``setup.reset``
    detections : int, marker detections averaged: the offset is a constant of every
        later sample, so its noise is worth averaging away

    Returns
    -------
    T_marker_grasp : (4, 4) float
    """
    from ..setups.marker import average_poses

    setup.reset(rng)
    seen = [setup.detect_marker() for _ in range(max(1, int(detections)))]
    seen = [_finite_pose(T, "marker") for T in seen if T is not None]
    if not seen:
        raise MarkerNotSeen("the marker is not seen at the observation waypoint; cannot teach the grasp")
    T_sensor_marker = seen[0] if len(seen) == 1 else average_poses(seen)
    T_world_marker = se3.compose(_finite_pose(setup.forward_kinematics(), "fk"),
                                 np.asarray(setup.hand_eye, dtype=np.float64), T_sensor_marker)
    T_world_grasp = _finite_pose(setup.teach_canonical_grasp(), "grasp")
    setup.move_object_to_start()
    return se3.invert(T_world_marker) @ T_world_grasp


def _force(outcome, stage: str) -> float:
    value = float(outcome.forces.get(stage, math.nan))
    if math.isnan(value) or math.isinf(value):
        raise SetupFault(f"non_finite_force_{stage}")
    return value


def _first_failed(*checks) -> str:
    """The reason of the first ``(failed, reason)`` check that failed, in the procedure's order; "" if none."""
    return next((reason for failed, reason in checks if failed), "")


def run_attempt(setup: Setup, T_marker_grasp, theta, rng, *, index: int = 0, seed: int = 0) -> Attempt:
    """One pass of Algorithm 1's loop body at displacement ``theta``.

    Parameters
    ----------
    setup : Setup
    T_marker_grasp : (4, 4) float, taught by ``teach_marker_grasp``
    theta : (6,) float, the displacement (m, rad)
    rng : numpy Generator, passed to ``setup.reset``
    index, seed : recorded in the Attempt

    Returns
    -------
    Attempt
    """
    task = setup.task
    theta = np.asarray(theta, dtype=np.float64).reshape(6)
    forces = {stage: math.nan for stage in STAGES}

    def done(status, y, reason, err_t=math.nan, err_r=math.nan):
        diagnosis = getattr(setup, "diagnosis", None)
        diag = str(diagnosis()) if callable(diagnosis) else ""
        return Attempt(index=index, seed=seed, theta=theta, status=status, y=y, reason=reason,
                       forces=dict(forces), err_t=err_t, err_r=err_r, diag=diag.replace(",", ";"))

    def failure(reason, **errs):
        setup.move_object_to_start()  # MoveObjectToStart, after Record
        return done("valid", 0, reason, **errs)

    try:
        setup.reset(rng)
        T_sensor_marker = setup.detect_marker()                      # DetectMarker
        if T_sensor_marker is None:
            return done("invalid", 0, "marker_not_seen")
        T_sensor_marker = _finite_pose(T_sensor_marker, "marker")
        T_world_effector = _finite_pose(setup.forward_kinematics(), "fk")   # ComputeForwardKinematics
        T_cmd = grasp_command(T_world_effector, setup.hand_eye, T_sensor_marker, T_marker_grasp, theta)

        out = setup.grasp_object(T_cmd)                               # GraspObject
        forces["grasp"] = _force(out, "grasp")
        # SuccessfulGrasp: force limit, collision, the part still in the gripper
        reason = _first_failed((forces["grasp"] > task.f_max["grasp"], "force_over_limit:grasp"),
                               (out.collision, "collision:grasp"), (out.dropped, "dropped"))
        if reason:
            return failure(reason)
        check = setup.successful_grasp()
        if not check.ok:
            return failure(check.reason or "grasp_failed")

        out = setup.install_object()                                  # InstallObject
        forces["carry"] = _force(out, "carry")
        forces["install"] = _force(out, "install")
        reason = _first_failed((forces["carry"] > task.f_max["carry"], "force_over_limit:carry"),
                               (out.dropped, "dropped"), (out.collision, "collision:install"),
                               (forces["install"] > task.f_max["install"], "force_over_limit:install"))
        if reason:
            return failure(reason)

        if task.criterion == "in_container":                          # SuccessfulInstall
            inside = setup.part_in_container()
            if inside is None:
                return failure("marker_lost")
            if not inside:
                return failure("not_in_container")
            setup.move_object_to_start()
            return done("valid", 1, "")
        T_installed = setup.installed_pose()
        if T_installed is None:
            return failure("marker_lost")
        err_t, err_r = install_errors(setup.install_goal, _finite_pose(T_installed, "installed_pose"))
        if not (err_t <= task.tau_t and err_r <= task.tau_r):
            return failure("pose_off", err_t=err_t, err_r=err_r)
        setup.move_object_to_start()
        return done("valid", 1, "", err_t=err_t, err_r=err_r)
    except SetupFault as exc:
        return done("invalid", 0, f"fault:{exc}" if str(exc) else "fault")


def attempt(setup: Setup, T_marker_grasp, seed: int, index: int, theta=None) -> Attempt:
    """Attempt ``index`` of a run seeded with ``seed``: θ from its own stream unless given.

    The stream ``item_rng(seed, index)`` first draws θ (always, so that giving
    θ leaves the rest of the attempt's randomness unchanged), then drives the
    setup's ``reset``.
    """
    rng = item_rng(seed, index)
    drawn = sample_displacement(setup.task.limits, rng)
    theta = drawn if theta is None else np.asarray(theta, dtype=np.float64)
    return run_attempt(setup, T_marker_grasp, theta, rng, index=index, seed=item_seed(seed, index))
