"""The ``Setup`` protocol: what Algorithm 1 (paper Sec. 3.2) needs from a robot cell.

The sampling procedure (``taskpose.sampling.procedure``) drives a cell only
through this protocol and never knows whether it is simulated. A real cell
(a UR arm with a wrist camera and force readings) implements the same methods
as a MuJoCo cell (``taskpose.sim``) or the ``ScriptedSetup`` of the tests
(``taskpose.sampling.scripted``).

One attempt, in the order the procedure calls the methods::

    setup.reset(rng)                          # start of attempt: cell ready, object at start
    T_sensor_marker = setup.detect_marker()   # DetectMarker      (None -> attempt invalid)
    T_world_effector = setup.forward_kinematics()   # ComputeForwardKinematics
    # the procedure computes, with the constant hand_eye = T_effector_sensor,
    #   T_world_grasp_cmd = T_world_effector @ hand_eye @ T_sensor_marker @ T_marker_grasp @ Φ(θ)
    out = setup.grasp_object(T_world_grasp_cmd)     # GraspObject
    check = setup.successful_grasp()          # SuccessfulGrasp (marker on the table? ...)
    out = setup.install_object()              # InstallObject (carry + install + release)
    T = setup.installed_pose()                # SuccessfulInstall, criterion "install_pose"
    ok = setup.part_in_container()            #   or criterion "in_container"
    setup.move_object_to_start()              # MoveObjectToStart

Before the first attempt the procedure teaches the constant marker-to-grasp
offset once (paper Sec. 3.2, Coordinate transformations): after ``reset``,
it detects the marker (T_world_marker = FK · hand_eye · T_sensor_marker) and
asks for the hand-guided canonical grasp, ``teach_canonical_grasp()``,
giving ``T_marker_grasp = inv(T_world_marker) @ T_world_grasp``. The
procedure stores it in the sample log, so a resumed run does not re-teach.
A cell may declare an int ``teach_seed``: it is then taught with that seed
in every run (its samples, validations and executions share one teaching,
whose error, a systematic offset of every grasp, is the cell's, as on a real
cell taught once); without it, each run teaches on its own seed.

Frames and units follow DESIGN.md: ``T_a_b`` is the (4, 4) float64 pose of
frame b in frame a, metres, newtons. Forces are the norm ‖F‖ of the external
force at the end effector (paper: (f_x, f_y, f_z) in the robot frame); the
setup reports the maximum over each stage, and the procedure compares it
with the task's ``f_max[stage]``.

Faults: when the cell itself fails (a simulation with a NaN or exploding
state, a protective stop, a lost connection) a method raises ``SetupFault``.
The procedure then records the attempt as *invalid* (not a sample), calls
``reset`` for the next one and goes on. Failures of the *task* (dropped part,
force over the limit, wrong pose) are not faults: they are reported in the
return values and become failures (y = 0).

Factories: a cell is built by a factory ``factory(task, **options) -> Setup``
(``task`` a ``taskpose.tasks.Task``), found by name in the registry
(``taskpose.setups.registry``: ``sim``, ``scripted``, plugins of the entry-point
group ``taskpose.setups``) or given as ``module:factory``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..tasks import Task

__all__ = ["Setup", "StageOutcome", "Check", "SetupFault", "FAILURE_REASONS"]

#: Reasons a setup may give in ``Check.reason`` (others are allowed; keep them
#: short snake_case words, they end up in the ``reason`` column of the log).
FAILURE_REASONS = ("dropped", "marker_on_table", "marker_lost", "collision", "jammed", "pose_off",
                   "not_in_container")


class SetupFault(RuntimeError):
    """The cell itself failed during an attempt (NaN state, protective stop, ...).

    The attempt is recorded as invalid with ``reason = "fault:<str(exc)>"``;
    keep the message a short word such as ``nan_state``.
    """


@dataclass(frozen=True)
class StageOutcome:
    """What a motion stage reports.

    Attributes
    ----------
    forces : dict stage -> float, newtons
        Maximum of ‖F‖ during each stage the call covered: ``{"grasp": f}``
        from ``grasp_object``; ``{"carry": f, "install": f}`` from
        ``install_object`` (stage names of ``taskpose.tasks.STAGES``).
    dropped : bool
        The part left the gripper during the stage (when the cell can tell).
    collision : bool
        The cell detected a collision by other means than the force limit.
    detail : str
        Free text for logs and debugging (not used by the procedure).
    """

    forces: dict = field(default_factory=dict)
    dropped: bool = False
    collision: bool = False
    detail: str = ""


@dataclass(frozen=True)
class Check:
    """Result of a check (SuccessfulGrasp): ``ok``, and when not, a short ``reason``."""

    ok: bool
    reason: str = ""


@runtime_checkable
class Setup(Protocol):
    """A robot cell that runs one task, real or simulated (paper Sec. 3.2, Algorithm 1).

    Attributes
    ----------
    task : taskpose.tasks.Task
        The task the cell is programmed for (limits, τ_t, τ_r, f_max, criterion).
    name : str
        Short name of the cell, e.g. ``"mujoco"`` or ``"ur5-lab"`` (written to the log).
    version : str
        Version of the cell's model/program; a log is resumed only by the same name and version.
    hand_eye : (4, 4) float
        ``T_effector_sensor``, the hand-eye calibration (camera on the end effector).
    install_goal : (4, 4) float
        Γ, the ground-truth installation pose ``T_target_part`` of the marker-measured
        part frame relative to the target object (paper eq. verif). Only used
        with criterion ``"install_pose"``.
    """

    task: Task
    name: str
    version: str
    hand_eye: np.ndarray
    install_goal: np.ndarray

    def reset(self, rng: np.random.Generator) -> None:
        """Start an attempt: robot at the observation waypoint, part at its start pose.

        All randomness of the attempt (placement jitter, image noise, ...)
        comes from ``rng``, so an attempt is a function of its seed. A real
        cell may ignore ``rng``.
        """
        ...

    def teach_canonical_grasp(self) -> np.ndarray:
        """Hand guiding: ``T_world_grasp`` (4, 4), the canonical grasp of the part at its current pose.

        Called once, after ``reset``, when the marker-to-grasp offset is taught.
        A simulated cell returns the true canonical grasp (part pose · task.T_model_grasp).
        """
        ...

    def detect_marker(self) -> np.ndarray | None:
        """DetectMarker: ``T_sensor_marker`` (4, 4) from the camera, or None if the marker is not seen.

        Implementations take a camera image and call ``taskpose.setups.marker``
        (``detect_marker_pose``), possibly averaging several frames.
        """
        ...

    def forward_kinematics(self) -> np.ndarray:
        """ComputeForwardKinematics: ``T_world_effector`` (4, 4) at the current joint angles."""
        ...

    def grasp_object(self, T_world_grasp_cmd: np.ndarray) -> StageOutcome:
        """GraspObject: approach, close the gripper at ``T_world_grasp_cmd`` (4, 4) and lift.

        Reports ``forces={"grasp": max ‖F‖}``. A commanded pose that is not
        reachable or collides is reported through forces / ``collision``.
        """
        ...

    def successful_grasp(self) -> Check:
        """SuccessfulGrasp: is the part in the gripper after the lift?

        A real cell looks for the marker: found on the table -> ``Check(False,
        "marker_on_table")``. Force limits are checked by the procedure.
        """
        ...

    def install_object(self) -> StageOutcome:
        """InstallObject: carry the part, install it (or drop it in the container), release, retreat.

        Reports ``forces={"carry": max ‖F‖, "install": max ‖F‖}``.
        """
        ...

    def installed_pose(self) -> np.ndarray | None:
        """Γ̂, the installed part's pose ``T_target_part`` (4, 4) measured with its marker; None if not seen.

        Compared with ``install_goal`` by eq. verif (criterion ``"install_pose"``).
        """
        ...

    def part_in_container(self) -> bool | None:
        """Criterion ``"in_container"``: does the part rest inside the container? None if unknown."""
        ...

    def move_object_to_start(self) -> None:
        """MoveObjectToStart: put the part back (a simulated cell may do this in ``reset``)."""
        ...
