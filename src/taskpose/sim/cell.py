"""A MuJoCo cell that runs one task and implements ``taskpose.setups.Setup``.

The cell composes three pieces (the dm_control pattern): its physics with named
accessors (:mod:`taskpose.sim.physics`, on the model of :mod:`taskpose.sim.model`),
the robot program (:mod:`taskpose.sim.program`: the paper's Sec. 4 waypoints and
stages, run by the arm's controller of :mod:`taskpose.sim.controllers`), and the
task's logic (:mod:`taskpose.sim.task_logic`: the install judged by the marker,
tasks 1-3, or the Task 4 drop). The cell draws each attempt's variation, runs the
marker chain and answers the ``Setup`` protocol.

The default arm is six position-servoed slides and hinges (``controllers.SlidesArm``);
the jaws are force driven (pneumatic PGN-100, about 600 N), synchronised by an
equality constraint and speed limited by their flow restrictors (joint damping,
:mod:`taskpose.sim.model`). Each stage reports the maximum tared ‖F‖ the arm's
controller reads.

DetectMarker, the installed pose (tasks 1-3) and the plate's place in the
container (task 4, Algorithm 1's SuccessfulInstall from the marker) come from
the wrist camera: the cell renders the scene (``MUJOCO_GL=egl``), adds sensor
noise and detects the ArUco marker with ``taskpose.setups.marker``. The true
pose is only logged (``diagnosis``), never judged.

Per-attempt variation
---------------------
A real cell never repeats an attempt exactly, so the outcome near a tolerance
edge is random and P(X=1|θ) is a probability, not an indicator (paper Sec. 3.1).
Each ``reset(rng)`` draws, from the attempt's own generator (same seed, same
attempt), in this order:

- the start placement on the stand: ±0.5 mm in x and y, ±0.5° in yaw (uniform; a
  part put back by hand or by the robot; the marker measures and compensates it);
- friction: rubber pads ×U(0.85, 1.15) and the metal part on metal fixtures
  ×U(0.8, 1.2) (rubber and dry steel-on-aluminium coefficients vary by 15-20%
  with wear, dust and oil films);
- grip force ×U(0.9, 1.1) (the pneumatic gripper's supply pressure, ±0.6 bar of 6);
- robot repeatability: every commanded waypoint off by N(0, 0.01 mm) per axis
  (a UR-class arm's ±0.03 mm repeatability as 3σ), unknown to the program;
- camera noise: N(0, 2 grey levels) per pixel and frame (``pixel_noise``).

The same generator then drives, in the attempt's order, the repeatability of
every move, the UR5's force noise and the camera's noise.
``CellOptions(variation=False)`` turns the first four off (tests of the
transform chain and of the deterministic physics).

The UR5 cell (``CellOptions(arm="ur5")``)
-----------------------------------------
The same program on the paper's arm (:mod:`taskpose.sim.ur5`, its controller
``controllers.UR5Arm``): the gripper on a UR5's flange, its base at
``CellLayout.arm_base``, moves through its inverse kinematics within its joint
speed and acceleration caps, and the force the program judges is the paper's
wrench estimated from the joint torques (Sec. 3.2) with the CB3's bias and noise.
Its camera is the D415's colour stream, and the marker chain uses the hand-eye
transform the cell's own chessboard calibration finds (``calibrate_hand_eye``).
Reset also draws the attempt's CB3 wrench offset, after the draws above. The
default cell (``arm="slides"``) is unchanged.
"""
from __future__ import annotations

import numpy as np

from .. import se3
from ..errors import InputError
from ..parts.catalog import _check_version
from ..setups.protocol import Check, StageOutcome
from ..tasks import Task
from .controllers import (CB3_CONTROL_RATE, JOINT_PROFILES, UR5_JOINT_ACCELERATION, UR5_JOINT_JERK,
                          UR5_JOINT_SPEED, SlidesArm, UR5Arm)
from .model import ARMS, MARKER_ROI_UR5, arm_parts_version
from .physics import CellPhysics
from .program import RobotProgram
from .task_logic import InstalledByMarker, PlateInContainer

__all__ = ["MujocoCell", "CellOptions", "UR5Arm", "SlidesArm", "VERSION", "UR5_JOINT_SPEED",
           "UR5_JOINT_ACCELERATION", "CB3_CONTROL_RATE"]

VERSION = "2"
#: The UR5 cell's own version: D415 camera and calibrated hand-eye, flange seated on its face,
#: finger tips in contact for the whole attempt, the UR5's datasheet repeatability; (4) the marker
#: detected in a window of the D415 image (``model.MARKER_ROI_UR5``); (5) its fingers and release
#: heights calibrated to Table 1 (``taskpose.sim.calibration``), and the stop at the force
#: limit (``CellOptions.stop_at_force_limit``: a failing stage's force is its peak up to the stop);
#: (6) version 2's parts with their fixing lugs (``taskpose.parts.catalog``), and one teaching for
#: every run (``CellOptions.teach_seed``).
UR5_CELL_VERSION = "6"


def _trans(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


class CellOptions:
    """Tunable settings of a cell (the task file holds τ, f_max; these are the cell's own).

    release_height : m, part's underside above its seat when the jaws open (tasks 1-3)
    drop_height : m, plate above the container floor when the jaws open (task 4)
    start_jitter : (3,) m, m, rad: half ranges of the start placement in x, y, yaw
    frames : camera frames averaged by DetectMarker; pixel_noise : grey levels (std)
    variation : per-attempt physical variation (module docstring); with it,
    pad_friction_spread, metal_friction_spread, grip_spread : half ranges of the relative factors
    repeatability : m, standard deviation per axis of every commanded waypoint (None: the arm's,
        module docstring)
    arm : "slides" (the default: six slides and hinges, the cell the earlier shipped data came from) or
        "ur5" (the paper's UR5, module docstring)
    joint_speed, joint_acceleration : rad/s, rad/s², caps of every move of the UR5
    joint_profile : the UR5's moves: "quintic" (the default) or "double_s", the jerk-limited
        trapezoid within ``joint_speed``, ``joint_acceleration`` and ``joint_jerk`` (rad/s³)
        (``controllers.UR5Arm.trajectory``: why it is not the default)
    force_noise : the UR5's CB3 wrench bias and noise (module docstring)
    stop_at_force_limit : whether the program stops a stage once its force passed the task's limit
        (``program.RobotProgram.stop_forces``: the attempt's outcome and reason are the same, the
        failing stage reports its peak up to the stop); None: the arm's default, on for the UR5,
        off for the slides (whose logged forces are the earlier shipped data's)
    hand_eye : UR5: "calibrated" (the chain uses the transform the cell's chessboard calibration
        finds, ``MujocoCell.calibrate_hand_eye``; a cell without rendering has no camera to
        calibrate and uses the true one) or "nominal" (the simulator's true transform)
    calibration_views, calibration_seed : the calibration's views and the seed of its waypoints
        and sensor noise (its own stream: the attempts' randomness is unchanged)
    teach_seed : the seed every run teaches the canonical grasp with (``setups.protocol``); None:
        the arm's default, 0 on the UR5 (a cell taught once: its samples, validations and
        executions share one taught grasp and so one teaching error, 0.2-0.3 degrees of tilt
        from the D415, half of Task 1's ry limit), the run's own seed on the slides (as their
        earlier shipped data were made)
    parts_version : the part's geometry (``taskpose.parts.part_spec``); None: the arm's
        (``model.arm_parts_version``: version 1 on the slides, the only one they have, version 2 on the UR5)
    """

    def __init__(self, *, release_height=None, drop_height=0.085, start_jitter=(0.0005, 0.0005, np.deg2rad(0.5)),
                 frames=1, pixel_noise=2.0, open_force=40.0, render=True, variation=True,
                 pad_friction_spread=0.15, metal_friction_spread=0.20, grip_spread=0.10, repeatability=None,
                 arm="slides", joint_speed=UR5_JOINT_SPEED, joint_acceleration=UR5_JOINT_ACCELERATION,
                 joint_profile="quintic", joint_jerk=UR5_JOINT_JERK, stop_at_force_limit=None,
                 force_noise=True, hand_eye="calibrated", calibration_views=15, calibration_seed=0,
                 parts_version=None, teach_seed=None):
        self.release_height = release_height  # None: the cell's own (program.RobotProgram)
        self.drop_height = drop_height
        self.start_jitter = np.asarray(start_jitter, dtype=np.float64)
        self.frames = int(frames)
        self.pixel_noise = float(pixel_noise)
        self.open_force = float(open_force)
        self.render = bool(render)
        self.variation = bool(variation)
        self.pad_friction_spread = float(pad_friction_spread)
        self.metal_friction_spread = float(metal_friction_spread)
        self.grip_spread = float(grip_spread)
        if repeatability is None:  # the arm's own: the slides' 0.01 mm, the UR5 datasheet's ±0.1 mm as 3σ
            from .ur5 import UR5

            repeatability = UR5.repeatability / 3.0 if arm == "ur5" else 1.0e-5
        self.repeatability = float(repeatability)
        if arm not in ARMS:
            raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
        self.arm = arm
        self.joint_speed = float(joint_speed)
        self.joint_acceleration = float(joint_acceleration)
        if not (self.joint_speed > 0 and self.joint_acceleration > 0):
            raise ValueError(f"joint_speed and joint_acceleration must be > 0, got {joint_speed!r}, "
                             f"{joint_acceleration!r}")
        if joint_profile not in JOINT_PROFILES:
            raise ValueError(f"joint_profile must be one of {JOINT_PROFILES}, got {joint_profile!r}")
        self.joint_profile = joint_profile
        self.joint_jerk = float(joint_jerk)
        if not self.joint_jerk > 0:
            raise ValueError(f"joint_jerk must be > 0, got {joint_jerk!r}")
        self.force_noise = bool(force_noise)
        stop = stop_at_force_limit
        self.stop_at_force_limit = (arm == "ur5") if stop is None else bool(stop)
        if hand_eye not in ("calibrated", "nominal"):
            raise ValueError(f"hand_eye must be 'calibrated' or 'nominal', got {hand_eye!r}")
        self.hand_eye = hand_eye
        self.calibration_views = int(calibration_views)
        self.calibration_seed = int(calibration_seed)
        self.parts_version = _check_version(arm_parts_version(arm, parts_version))
        self.teach_seed = (0 if arm == "ur5" else None) if teach_seed is None else int(teach_seed)


class MujocoCell:
    """The simulated cell of ``task`` (a ``taskpose.tasks.Task``); see the module docstring.

    Parameters
    ----------
    task : Task
    options : CellOptions or None (None: ``CellOptions(**kwargs)``)

    Attributes
    ----------
    physics : physics.CellPhysics, the model and its named accessors
    controller : controllers.SlidesArm or controllers.UR5Arm, the arm's controller
    arm : controllers.UR5Arm on the UR5 cell, None on the slides
    program : program.RobotProgram, the waypoints and stages
    task_logic : task_logic.InstalledByMarker (tasks 1-3) or task_logic.PlateInContainer (task 4)
    model, data : the physics' MuJoCo model and data
    hand_eye_true : (4, 4) float, the camera's true ``T_effector_sensor``
    hand_eye : (4, 4) float, the ``T_effector_sensor`` the chain uses (the calibrated one on the UR5)
    calibration : handeye.HandEyeCalibration or None, the cell's own calibration
    teach_seed : int or None, the seed of the cell's one teaching (``CellOptions.teach_seed``)
    K : (3, 3) float, the camera's intrinsics; K_marker : those of the marker's window
    marker : setups.marker.MarkerSpec, the part's ArUco marker
    T_model_marker, T_effector_tcp, T_world_target, install_goal : (4, 4) float, the chain's frames
    """

    name = "mujoco"
    version = VERSION

    def __init__(self, task: Task, options: CellOptions | None = None, **kwargs):
        self.task = task
        self.part = task.part
        self.options = o = options or CellOptions(**kwargs)
        self.teach_seed = o.teach_seed  # None: each run teaches on its own seed (setups.protocol)
        self.physics = CellPhysics(self.part, arm=o.arm, parts_version=o.parts_version, pixel_noise=o.pixel_noise)
        if o.arm != "slides":
            self.version = f"{UR5_CELL_VERSION}-{o.arm}-parts{o.parts_version}"
            if o.joint_profile != "quintic":  # other moves, other outcomes
                self.version += f"-{o.joint_profile}"
        self.model, self.data = self.physics.model, self.physics.data
        self.layout, self.spec = self.physics.layout, self.physics.spec
        self.controller = UR5Arm(self.physics, o) if o.arm == "ur5" else SlidesArm(self.physics, o)
        self.arm = self.controller if o.arm == "ur5" else None
        self.T_model_marker = _trans(z=self.spec.top + 0.0002)
        self.program = RobotProgram(self.physics, self.controller, o, self.T_model_marker)
        self.finger = self.program.finger
        if o.stop_at_force_limit:
            self.program.stop_forces = dict(task.f_max)
        self.T_effector_tcp = self.program.T_effector_tcp
        self.T_world_target = self.program.T_world_target
        self.install_goal = self.program.install_goal
        if self.program.flanged:
            self.task_logic = InstalledByMarker(self.T_world_target, self.install_goal)
        else:
            self.task_logic = PlateInContainer(self.T_world_target, self.spec.size)
        self.hand_eye_true = self.physics.hand_eye_true
        from ..setups.marker import MarkerSpec, camera_matrix

        self.marker = MarkerSpec(marker_id=self.layout.marker_id, size=self.layout.marker_size,
                                 quiet_zone=self.layout.marker_quiet)
        w, h = self.layout.image
        self.K = camera_matrix(w, h, self.layout.fovy)
        # the marker views' window (model.MARKER_ROI_UR5): its K from the compiled camera, so it
        # is exactly what is rendered; the slides render the whole image
        if self.physics.has_marker_window:
            self.K_marker = camera_matrix(MARKER_ROI_UR5, MARKER_ROI_UR5, self.physics.marker_window_fovy)
        else:
            self.K_marker = self.K
        self._rng = np.random.default_rng(0)
        self.controller.rng = self._rng  # one stream for the moves, the force and the camera
        self._grasped = False
        self._diagnosis = ""
        self._T_world_part_start = np.eye(4)
        self.calibration = None
        if o.arm == "ur5" and o.hand_eye == "calibrated" and o.render:
            self.calibration = self.calibrate_hand_eye(o.calibration_views, o.calibration_seed)
            self.hand_eye = self.calibration.T_effector_sensor

    # ------------------------------------------------------------------ the pieces' state, by name
    @property
    def hand_eye(self) -> np.ndarray:
        """``T_effector_sensor`` (4, 4) the program and the marker chain use."""
        return self.program.hand_eye

    @hand_eye.setter
    def hand_eye(self, T):
        self.program.hand_eye = T

    @property
    def trace(self):
        """None, or a list the arm's steps extend with (time s, tared ‖F‖ N): set it to record."""
        return self.controller.trace

    @trace.setter
    def trace(self, value):
        self.controller.trace = value

    @property
    def joint_trace(self):
        """UR5: None, or a list each motion appends (t (n,) s, q (n, 6) rad) to: set it to record."""
        return self.controller.joint_trace

    @joint_trace.setter
    def joint_trace(self, value):
        self.controller.joint_trace = value

    @property
    def penetration_trace(self):
        """UR5: None, or a (roles, roles) float array of the largest penetration (m) of every pair
        of roles (``role_names``) over the steps run: set it to zeros to record."""
        return self.physics.penetration_trace

    @penetration_trace.setter
    def penetration_trace(self, value):
        self.physics.penetration_trace = value

    @property
    def role_names(self) -> list:
        """The geoms' distinct roles (``physics.CellPhysics.role_names``)."""
        return self.physics.role_names

    # ------------------------------------------------------------------ named accessors
    def part_pose(self) -> np.ndarray:
        """True ``T_world_model`` of the part (4, 4)."""
        return self.physics.part_pose()

    def effector_pose(self) -> np.ndarray:
        """The arm's effector pose ``T_world_effector`` (4, 4), true (what forward kinematics gives)."""
        return self.physics.effector_pose()

    def joint_positions(self) -> np.ndarray:
        """The arm's joint positions (6,): UR5 joints in rad (UR's angles), or the slides' x, y, z (m),
        yaw, pitch, roll (rad)."""
        return self.controller.joint_positions()

    def joint_torques(self) -> np.ndarray:
        """UR5: the measured joint torques (6,) N m (servo + gravity feed-forward); slides: the
        actuators' forces."""
        return self.controller.joint_torques()

    def flange_pose(self) -> np.ndarray:
        """``T_world_flange`` (4, 4): the UR5's tool0 from its joints, or the slides' effector."""
        return self.controller.flange_pose()

    def wrench(self) -> np.ndarray:
        """The force the program judges, (3,) N in the world frame, tared: UR5, the last CB3
        estimate from the joint torques (with its noise); slides, the wrist sensor now."""
        return self.controller.wrench()

    def move_to(self, T_world_effector, duration, settle=0.0) -> float:
        """The program's motion primitive: the effector to ``T_world_effector`` (4, 4) in
        ``duration`` s (at least; the UR5 within its caps), then ``settle`` s; the peak tared ‖F‖ (N)."""
        return self.controller.move(np.asarray(T_world_effector, dtype=np.float64), duration, settle=settle)

    def contacts(self) -> list:
        """The active contacts now: (role a, role b, penetration m (> 0: overlapping), normal force N),
        roles as ``"part:spigot"``, ``"target:bore"`` (see ``parts.collision`` and ``parts.fixtures``)."""
        return self.physics.contacts()

    # ------------------------------------------------------------------ Setup protocol
    def reset(self, rng) -> None:
        """A new attempt from ``rng`` (Generator, int or None): its variation drawn in the module
        docstring's order, the part on the stand, the arm at the observation waypoint, the force tared."""
        p, o = self.physics, self.options
        self._rng = np.random.default_rng(rng)
        p.reset_data()
        p.set_tip_contacts(True)
        j = self._rng.uniform(-1.0, 1.0, 3) * (o.start_jitter if o.variation else 0.0)
        p.reset_friction()
        self.program.grip_scale = 1.0
        if o.variation:
            k_pad, k_metal, k_grip = 1.0 + self._rng.uniform(-1.0, 1.0, 3) * (
                o.pad_friction_spread, o.metal_friction_spread, o.grip_spread)
            p.scale_friction(k_pad, k_metal)
            self.program.grip_scale = k_grip
        T_part = self.program.start_pose(j)
        self._T_world_part_start = T_part
        p.set_part_pose(T_part)
        self.program.observe_start()
        p.set_jaw_command(-o.open_force)
        p.forward()
        self.controller.begin_attempt(self._rng)  # the UR5's CB3 wrench offset is drawn here, last
        self.controller.tare()
        self._grasped = False
        self._diagnosis = ""

    def teach_canonical_grasp(self) -> np.ndarray:
        return self.part_pose() @ np.asarray(self.task.T_model_grasp, dtype=np.float64)

    def detect_marker(self):
        if not self.options.render:  # exact marker pose (tests of the transform chain)
            T_world_marker = self.part_pose() @ self.T_model_marker
            return se3.invert(self.effector_pose() @ self.hand_eye_true) @ T_world_marker
        return self.observe_marker()

    def forward_kinematics(self) -> np.ndarray:
        return self.controller.forward_kinematics()

    def grasp_object(self, T_world_grasp_cmd) -> StageOutcome:
        peak, holding = self.program.grasp(T_world_grasp_cmd, self.task.T_model_grasp)
        self._grasped = holding
        return StageOutcome(forces={"grasp": peak}, dropped=not self._grasped)

    def successful_grasp(self) -> Check:
        if not self._grasped:
            return Check(False, "dropped")
        lifted = self.part_pose()[2, 3] - self._T_world_part_start[2, 3]
        if lifted < 0.02:
            return Check(False, "marker_on_table")
        return Check(True)

    def install_object(self) -> StageOutcome:
        carry, install, dropped = self.program.install()
        return StageOutcome(forces={"carry": carry, "install": install}, dropped=dropped)

    def installed_pose(self):
        """SuccessfulInstall of tasks 1-3 (``task_logic.InstalledByMarker``): ``T_target_model``
        (4, 4) from the marker, None if it is not seen; the true pose's errors go to ``diagnosis``."""
        logic = self._logic(InstalledByMarker, "installed_pose")
        self._diagnosis = logic.diagnosis(self.part_pose())
        T_world_model = self._measured_part_pose()
        return None if T_world_model is None else logic.installed_pose(T_world_model)

    def part_in_container(self):
        """SuccessfulInstall of task 4 from the marker (Algorithm 1, ``task_logic.PlateInContainer``):
        the plate's pose measured by the wrist camera puts all its corners inside the container;
        None if the marker is not seen.

        The plate has settled (the program waits 0.25 s at the last waypoint). The true pose's
        verdict goes to ``diagnosis`` only.
        """
        logic = self._logic(PlateInContainer, "part_in_container")
        self._diagnosis = logic.diagnosis(self.part_pose(), self.physics.part_velocity())
        T_world_model = self._measured_part_pose()
        return None if T_world_model is None else logic.in_container(T_world_model)

    def diagnosis(self) -> str:
        """Truth the program cannot see, for the log's ``diag`` column (no commas)."""
        return self._diagnosis

    def move_object_to_start(self) -> None:
        """The next ``reset`` puts the part back on the stand (MoveObjectToStart)."""

    def _logic(self, kind, check):
        if not isinstance(self.task_logic, kind):
            raise TypeError(f"{check}() judges tasks with criterion {kind.criterion!r}; the {self.part} cell's "
                            f"is {self.task_logic.criterion!r}")
        return self.task_logic

    # ------------------------------------------------------------------ the marker chain
    def observe_marker(self):
        """DetectMarker from the camera: ``T_sensor_marker`` (4, 4) from ``options.frames`` noisy
        frames of the marker's window, None if the marker is not found."""
        from ..setups.marker import detect_marker_pose

        frames = self.sensor_frames(self.options.frames, window="marker")
        return detect_marker_pose(frames, self.K_marker, self.marker, min_frames=max(1, self.options.frames - 1))

    def _measured_part_pose(self):
        """``T_world_model`` (4, 4) of the part through the chain (FK, hand-eye, marker), None if the
        marker is not seen; the true pose when the cell does not render."""
        if not self.options.render:
            return self.part_pose()
        T_s_m = self.observe_marker()
        if T_s_m is None:
            return None
        return self.forward_kinematics() @ self.hand_eye @ T_s_m @ se3.invert(self.T_model_marker)

    # ------------------------------------------------------------------ hand-eye calibration
    def calibrate_hand_eye(self, views: int = 15, seed: int = 0):
        """The paper's hand-eye calibration in this cell (``taskpose.sim.handeye``): the arm takes the
        camera to ``views`` waypoints above the chessboard (planned with the nominal transform, as a
        programmer would from the mount's drawing), and at each the program reads its forward
        kinematics and detects the board in a noisy frame; Park & Martin's AX = XB gives
        ``T_effector_sensor``. Every move is simulated (the arm's repeatability included); the
        cell is reset afterwards by the next ``reset``.

        Returns ``handeye.HandEyeCalibration``; raises ``InputError`` when fewer than
        ``handeye.MIN_VIEWS`` views see the board (naming the views that did not).
        """
        from . import handeye

        rng = np.random.default_rng([int(seed), 0x4E7E])
        self.reset(rng)
        T_world_board = self.program.board_pose()
        board = handeye.Chessboard()
        waypoints = handeye.calibration_views(T_world_board, self.hand_eye_true, views, rng)
        fk, seen, missed = [], [], []
        for k, T in enumerate(waypoints):
            self.program.view_board(T)
            T_s_b = handeye.detect_board(self.sensor_frames(1)[0], board, self.K)
            if T_s_b is None:
                missed.append(k)
                continue
            fk.append(self.forward_kinematics())
            seen.append(T_s_b)
        try:
            return handeye.solve_hand_eye(fk, seen, source=f"hand-eye calibration of the {self.part} cell")
        except InputError as exc:
            raise InputError(f"{exc.reason}; the board was not found in views {missed}", path=exc.path,
                             field=exc.field) from None

    # ------------------------------------------------------------------ camera
    def render(self, window: str = "full"):
        """RGB (H, W, 3) uint8 image of the wrist camera: the whole image (``"full"``) or, on the
        UR5, the centred window the marker is detected in (``"marker"``, ``K_marker``)."""
        return self.physics.render(window)

    def sensor_frames(self, n: int = 1, window: str = "full") -> list:
        """``n`` noisy frames of the still scene (``physics.CellPhysics.sensor_frames``), the noise
        drawn from the attempt's generator."""
        return self.physics.sensor_frames(self._rng, n, window)

    def close(self):
        self.physics.close()
