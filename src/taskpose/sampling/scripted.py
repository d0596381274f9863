"""A scripted cell: the reference implementation of ``Setup``, without physics.

``ScriptedSetup`` keeps exact frames (robot FK, hand-eye, part on the table,
marker on the part) so the marker chain of Algorithm 1 can be checked to
machine precision, and decides each attempt's outcome either from an
analytic success function p(θ) of the *true* displacement (with the
attempt's rng) or from a script of outcomes. It is used by the tests, by
``taskpose sample --setup scripted`` and as an example for real cells.

Outcome words of a script: ``success``, ``marker_not_seen``, ``fault``,
``force:grasp``, ``force:carry``, ``force:install``, ``collision``,
``marker_on_table``, ``dropped``, ``pose_off``, ``marker_lost``,
``not_in_container``.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .. import se3
from ..setups.marker import MarkerSpec, camera_matrix, detect_marker_pose, render_marker_view
from ..setups.protocol import Check, SetupFault, StageOutcome
from ..success.synthetic import gaussian_success
from ..tasks import Task

__all__ = ["ScriptedSetup", "OUTCOMES"]

OUTCOMES = ("success", "marker_not_seen", "fault", "force:grasp", "force:carry", "force:install", "collision",
            "marker_on_table", "dropped", "pose_off", "marker_lost", "not_in_container")


class ScriptedSetup:
    """A cell with exact kinematics whose outcomes are scripted or drawn from p(θ).

    Parameters
    ----------
    task : Task
    success : callable (6,) -> float, optional
        p(θ) of the true displacement; default ``gaussian_success(task)`` (``taskpose.success.synthetic``).
    script : sequence of outcome words, or callable rng -> word, optional
        Replaces ``success``. A sequence gives word k to the k-th ``reset``
        after ``teach_canonical_grasp`` (so to attempt k of an in-process run;
        resets before teaching succeed); a callable is called at each
        ``reset`` with the attempt's rng and works in any process.
    marker_noise : (float, float)
        Standard deviations (m, rad) of Gaussian noise on each detected marker pose.
    render : bool
        Render the marker into a synthetic 640x480 image and detect it with
        ``taskpose.setups.marker`` instead of returning the exact pose.
    placement : (float, float)
        Half ranges (m, rad) of the part's random placement on the table per attempt.
    """

    name = "scripted"
    version = "1"

    def __init__(self, task: Task, *, success=None, script: Sequence[str] | Callable | None = None,
                 marker_noise=(0.0, 0.0), render: bool = False, placement=(0.02, 0.3)):
        self.task = task
        self.success = gaussian_success(task) if success is None else success
        self.script = script
        self.marker_noise = tuple(float(v) for v in marker_noise)
        self.render = bool(render)
        self.placement = tuple(float(v) for v in placement)
        # Fixed, deliberately non-trivial frames.
        self.hand_eye = se3.phi([0.03, -0.05, 0.08, 0.02, -0.03, 1.57])            # T_effector_sensor
        self.T_part_marker = se3.phi([0.012, -0.004, 0.021, 0.0, 0.0, 0.4])      # marker on the part's top
        self.install_goal = se3.phi([0.0, 0.0, 0.05, 0.0, 0.0, 0.0])             # Γ = T_target_part
        self.marker_spec = MarkerSpec(marker_id=int(task.obj_id) % 50, size=0.04)
        self.K = camera_matrix(640, 480, 45.0)
        self._T_part_home = se3.phi([0.5, 0.1, 0.0, 0.0, 0.0, 0.0])
        self.resets = 0
        self._taught = False
        self._word = None
        self.attempt_state: dict = {}

    # --- helpers -----------------------------------------------------------
    def _observation_pose(self) -> np.ndarray:
        # Effector 0.35 m above the part, camera looking down at the marker.
        T_world_sensor = self.T_world_part @ self.T_part_marker @ se3.phi([0.004, -0.003, 0.35, np.pi, 0.0, 0.0])
        return T_world_sensor @ se3.invert(self.hand_eye)

    def _drawn_word(self, theta_true) -> str:
        if self._rng.random() < float(self.success(theta_true)):
            return "success"
        return "not_in_container" if self.task.criterion == "in_container" else "pose_off"

    def true_displacement(self, T_world_grasp_cmd) -> np.ndarray:
        """θ actually executed: Φ⁻¹(inv(T_world_grasp) · T_world_grasp_cmd), (6,)."""
        T_world_grasp = self.T_world_part @ self.task.T_model_grasp
        return se3.phi_inv(se3.invert(T_world_grasp) @ T_world_grasp_cmd)

    # --- Setup protocol ----------------------------------------------------
    def reset(self, rng) -> None:
        self._rng = rng
        dx, dy = rng.uniform(-self.placement[0], self.placement[0], 2)
        yaw = rng.uniform(-self.placement[1], self.placement[1])
        self.T_world_part = self._T_part_home @ se3.phi([dx, dy, 0.0, 0.0, 0.0, yaw])
        self.T_world_effector = self._observation_pose()
        self._word = None
        self.attempt_state = {}
        if callable(self.script):
            self._word = str(self.script(rng))
        elif self.script is not None:
            # Word k of a sequence belongs to the k-th reset after teaching (in-process runs).
            if self._taught:
                self._word = str(self.script[self.resets % len(self.script)])
                self.resets += 1
            else:
                self._word = "success"

    def teach_canonical_grasp(self) -> np.ndarray:
        self._taught = True
        return self.T_world_part @ self.task.T_model_grasp

    def detect_marker(self):
        if self._word == "marker_not_seen":
            return None
        T_sensor_world = se3.invert(self.T_world_effector @ self.hand_eye)
        T = T_sensor_world @ self.T_world_part @ self.T_part_marker
        if self.render:
            image = render_marker_view(self.marker_spec, self.K, T, 640, 480, noise_sigma=2.0,
                                       rng=self._rng.integers(2**31))
            T = detect_marker_pose(image, self.K, self.marker_spec)
            if T is None:
                return None
        st, sr = self.marker_noise
        if st > 0 or sr > 0:
            T = T @ se3.phi(np.r_[self._rng.normal(0, st, 3), self._rng.normal(0, sr, 3)])
        return T

    def forward_kinematics(self) -> np.ndarray:
        return self.T_world_effector.copy()

    def grasp_object(self, T_world_grasp_cmd) -> StageOutcome:
        theta_true = self.true_displacement(T_world_grasp_cmd)
        self.attempt_state["theta_true"] = theta_true
        if self._word is None:
            self._word = self._drawn_word(theta_true)
        self.T_world_effector = np.asarray(T_world_grasp_cmd, dtype=np.float64).copy()
        if self._word == "fault":
            raise SetupFault("nan_state")
        f = self.task.f_max
        return StageOutcome(forces={"grasp": 2 * f["grasp"] if self._word == "force:grasp" else 0.3 * f["grasp"]},
                            collision=self._word == "collision")

    def successful_grasp(self) -> Check:
        if self._word == "marker_on_table":
            return Check(False, "marker_on_table")
        return Check(True)

    def install_object(self) -> StageOutcome:
        f = self.task.f_max
        return StageOutcome(forces={
            "carry": 2 * f["carry"] if self._word == "force:carry" else 0.2 * f["carry"],
            "install": 2 * f["install"] if self._word == "force:install" else 0.4 * f["install"]},
            dropped=self._word == "dropped")

    def installed_pose(self):
        if self._word == "marker_lost":
            return None
        if self._word == "success":
            return self.install_goal @ se3.phi([0.1 * self.task.tau_t, 0, 0, 0, 0, 0.1 * self.task.tau_r])
        return self.install_goal @ se3.phi([3 * self.task.tau_t, 0, 0, 0, 0, 0])

    def part_in_container(self):
        if self._word == "marker_lost":
            return None
        return self._word == "success"

    def move_object_to_start(self) -> None:
        self.T_world_effector = self._observation_pose()
