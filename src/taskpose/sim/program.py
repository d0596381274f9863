"""The robot program of a cell (paper Sec. 4, Algorithm 1's stages): its waypoints and stages.

A fixed sequence of waypoints; only the grasp waypoint moves, to the commanded
``T_world_grasp_cmd``:

- grasp: pre-grasp 40 mm above the grasp, approach, close (a ramp to the full
  grip force: pneumatic PGN-100, about 600 N, each jaw half), lift 50 mm;
- install: carry to 50 mm above the release waypoint, the release approach (the
  motor caps' last 4 mm slowly, ``FINAL_APPROACH``), open, retreat, and observe
  the installed marker (tasks 1-3) or, from above the container's walls, the
  plate in the container (task 4);
- the hand-eye calibration's views of the chessboard.

The program is written in terms of the cell's physics (:mod:`taskpose.sim.physics`)
and its arm's controller (:mod:`taskpose.sim.controllers`): the same on either arm.
Each stage reports its maximum tared ‖F‖.

How the program fails, by design of the parts, fingers and fixtures
(``taskpose.parts``), in the canonical grasp frame (x closing axis, z up):

- tx: the jaws centre the part along x (pushing it along the start rails) up to
  their opening margin; beyond it a finger lands on the boss (grasp force).
- tz < 0: the finger tips (0.2-0.7 mm above the flange at the canonical grasp)
  crash onto the flange; ry: the tilted fingers' tip corners do the same (motor
  cap 2's fingers are bevelled outside, so only their inner part can).
- rx: motor cap 1 hangs on swivel domes and turns level as its spigot lands on
  the block (slow final approach), so only the narrow finger tips crashing onto
  the flange end it (about 5.5 degrees); motor cap 2's wide finger tips crash at
  about 0.9 degrees; the motor frame's tilted spigot misses its bore.
- ty, rz: the spigot and the anti-rotation pin enter their chamfered bore and hole;
  a lateral error within the chamfers is taken up by the compliant flange, beyond
  it (or a yaw beyond the clearances) the part is pushed onto the block (install
  force). Motor cap 2's spigot leads and its short pin enters after release: a yaw
  within the hole's chamfer turns the dropped cap onto the pin, beyond it the cap
  rests on the pin (pose off).
- tz > 0: the part sits lower in the hand and is pressed onto the block before
  the jaws open at the release height (install force).
- Task 4: the long jaws come down on the start posts (ty), the finger tips on the
  table (tz < 0) or the pads above the plate (tz > 0, dropped), the tilted
  fingers on the pedestal; the plate must come to rest inside the container.

The UR5 cell places these mechanisms by its calibrated geometry
(:mod:`taskpose.sim.calibration`: margins, tip widths and heights, a lower right finger,
release heights), so that each fails at or inside its Table 1 limit.
"""
from __future__ import annotations

import math

import numpy as np

from .. import se3
from ..parts.catalog import FlangedPart
from ..parts.gripper import PGN100, finger_spec, tcp_offset
from .calibration import finger_design, release_height

__all__ = ["RobotProgram", "RELEASE_HEIGHT", "FINAL_APPROACH", "OBSERVE_CONTAINER"]

#: Part's underside above its seat when the jaws open (m): the program releases the part
#: just above the block and lets it drop onto the chamfered spigot and pin.
RELEASE_HEIGHT = {"motor_cap_1": 0.0042, "motor_frame": 0.0034, "motor_cap_2": 0.0035}

#: Slow final approach to the release waypoint: (height m, duration s), 4 mm at 16 mm/s, for the
#: motor caps: a cap tilted about the closing axis (task 1: it turns on the swivel domes) or
#: off across the jaws (task 3: the flange gives way) is steered by the spigot's landing and its
#: bore's chamfer; at the program's full speed (0.3 m/s peak) the spigot wedged in the chamfer
#: before the cap had turned or moved.
FINAL_APPROACH = {"motor_cap_1": (0.004, 0.25), "motor_cap_2": (0.004, 0.25)}

#: Camera-to-marker distance (m) when the camera looks into task 4's container: the fingers
#: stay above its 60 mm walls.
OBSERVE_CONTAINER = 0.20


def _trans(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


class RobotProgram:
    """The waypoints and stages of the program of ``physics``' cell, run by ``controller``.

    Parameters
    ----------
    physics : physics.CellPhysics
    controller : controllers.SlidesArm or controllers.UR5Arm
    options : cell.CellOptions (``release_height``, ``drop_height``, ``open_force``)
    T_model_marker : (4, 4) float, the marker in the part's model frame

    Attributes
    ----------
    T_effector_tcp : (4, 4) float, the grasp frame (tool centre point) in the effector frame
    T_world_target : (4, 4) float, the installation target's frame (block top / container floor)
    install_goal : (4, 4) float, ``T_target_model`` of the part perfectly installed (tasks 1-3;
        identity for task 4)
    hand_eye : (4, 4) float, ``T_effector_sensor`` the program plans the camera's views with (the
        cell's calibrated one once it has it)
    grip_scale : float, this attempt's grip force factor (the supply pressure's)
    stop_forces : None, or dict stage -> N: the stop at the force limit. A stage ends after the
        motion in which its peak tared ‖F‖ passed the stage's limit (Algorithm 1 judges the
        attempt failed by that force whatever the rest of the stage does; not a fault, unlike a
        robot's protective stop in ``setups.protocol``), so only the rest's simulation is saved:
        the stage reports its peak up to the stop, and an install stage after a carry over its
        limit or a drop is not run (0 N)
    """

    def __init__(self, physics, controller, options, T_model_marker):
        from ..parts.fixtures import installed_offset

        self.physics, self.controller, self.options = physics, controller, options
        self.part, self.spec, self.layout = physics.part, physics.spec, physics.layout
        design = finger_design(self.part, physics.arm_name)
        self.finger = finger_spec(self.part, design)
        self.flanged = isinstance(self.spec, FlangedPart)
        self.T_effector_tcp = _trans(z=-tcp_offset(self.part, design=design))
        calibrated = release_height(self.part, physics.arm_name)
        self.release_height = RELEASE_HEIGHT.get(self.part) if calibrated is None else calibrated
        self.T_world_target = _trans(*self.layout.target)
        self.install_goal = installed_offset(self.part) if self.flanged else np.eye(4)
        self.T_model_marker = T_model_marker
        self.hand_eye = physics.hand_eye_true
        self.grip_scale = 1.0
        self.stop_forces = None

    def _stop(self, stage, peak) -> bool:
        """Whether the stop at the force limit ends ``stage`` at ``peak`` N (``stop_forces``)."""
        return self.stop_forces is not None and peak > self.stop_forces[stage]

    # ------------------------------------------------------------------ waypoints
    def start_pose(self, jitter=(0.0, 0.0, 0.0)) -> np.ndarray:
        """``T_world_model`` (4, 4) of the part on the start stand, placed off by ``jitter``
        (3,): x, y (m) and yaw (rad)."""
        s = self.spec
        T = _trans(*self.layout.stand) @ _trans(z=-s.bottom)
        T = T @ _trans(jitter[0], jitter[1], 0.0)
        c, sn = math.cos(jitter[2]), math.sin(jitter[2])
        R = np.eye(4)
        R[:2, :2] = [[c, -sn], [sn, c]]
        return T @ R

    def observation_pose(self, T_world_model_nominal, distance=None) -> np.ndarray:
        """Effector pose (4, 4) with the camera straight above the marker of a part at
        ``T_world_model_nominal``, at ``distance`` m (None: the layout's viewing distance)."""
        m_w = (T_world_model_nominal @ self.T_model_marker)[:3, 3]
        T_e_cam = self.hand_eye
        cam_off = T_e_cam[:3, 3]
        p = m_w - cam_off + np.array([0.0, 0.0, self.layout.camera_distance if distance is None else distance])
        return _trans(*p)

    def release_tcp(self) -> np.ndarray:
        """``T_world_tcp`` (4, 4) where the jaws open: the part's underside ``release_height`` above
        its seat (tasks 1-3), the plate ``drop_height`` above the container floor (task 4)."""
        if self.flanged:
            T_world_model = self.T_world_target @ self.install_goal
            h = self.options.release_height
            return _trans(z=self.release_height if h is None else h) @ T_world_model
        return self.T_world_target @ _trans(z=self.options.drop_height - self.spec.bottom)

    # ------------------------------------------------------------------ stages
    def observe_start(self) -> None:
        """The arm placed at the observation waypoint above the part's nominal start pose."""
        self.controller.place(self.observation_pose(self.start_pose(np.zeros(3))))

    def holding(self) -> bool:
        """Jaw position says a part is between the pads (the jaws did not close past its faces)."""
        q = self.physics.jaw_position()
        return bool(q < self.finger.margin + 0.001)

    def grip(self, close, duration, hold) -> float:
        """Ramp the jaw force (each jaw half the grip force) over ``duration`` s to closed or open,
        then hold ``hold`` s; the peak tared ‖F‖ (N)."""
        n = max(1, int(round(duration / self.physics.timestep)))
        c0 = self.physics.jaw_command()
        c1 = 0.5 * PGN100.grip_force * self.grip_scale if close else -self.options.open_force
        ctrl = c0 + (c1 - c0) * np.arange(1, n + 1) / n
        peak = self.controller.step_jaws(ctrl)
        return max(peak, self.controller.hold(hold))

    def grasp(self, T_world_grasp_cmd, T_model_grasp):
        """GraspObject: pre-grasp, approach, close, lift, to the commanded grasp ``T_world_grasp_cmd``
        (4, 4) of the task's ``T_model_grasp`` (4, 4).

        Returns
        -------
        peak : float, N, the stage's peak tared ‖F‖
        holding : bool, the part between the pads after the lift
        """
        move = self.controller.move
        T_cmd = np.asarray(T_world_grasp_cmd, dtype=np.float64) @ se3.invert(
            np.asarray(T_model_grasp, dtype=np.float64))
        T_e = T_cmd @ se3.invert(self.T_effector_tcp)
        pre = _trans(z=0.04) @ T_e
        peak = 0.0
        for step in (lambda: move(pre, 0.35), lambda: move(T_e, 0.20),
                     lambda: self.grip(close=True, duration=0.05, hold=0.28)):
            peak = max(peak, step())
            if self._stop("grasp", peak):
                return peak, self.holding()
        if not self.physics.tip_contacts_after_grasp:  # the pads hold the part (physics docstring)
            self.physics.set_tip_contacts(False)
        lift = _trans(z=0.05) @ T_e
        peak = max(peak, move(lift, 0.25))
        return peak, self.holding()

    def install(self):
        """InstallObject: carry above the release waypoint, the release approach, open, retreat,
        and the move to the waypoint where the camera sees the installed marker.

        Returns
        -------
        carry, install : float, N, the stages' peak tared ‖F‖
        dropped : bool, the part no longer between the pads at the end of the carry
        """
        move = self.controller.move
        T_release = self.release_tcp() @ se3.invert(self.T_effector_tcp)
        above = _trans(z=0.05) @ T_release
        carry = move(above, 0.50)
        dropped = not self.holding()
        if self.stop_forces is not None and (dropped or self._stop("carry", carry)):
            return carry, 0.0, dropped  # failed by the carry: the install stage is not run
        slow = FINAL_APPROACH.get(self.part)
        if slow is None:
            steps = [lambda: move(T_release, 0.30)]
        else:  # the last millimetres slowly, so the lead-ins have time to steer the part
            steps = [lambda: move(_trans(z=slow[0]) @ T_release, 0.30), lambda: move(T_release, slow[1])]
        steps += [lambda: self.grip(close=False, duration=0.05, hold=0.15), lambda: move(above, 0.20)]
        if self.flanged:  # to the waypoint where the camera sees the installed marker
            target_nominal = self.T_world_target @ self.install_goal
            steps.append(lambda: move(self.observation_pose(target_nominal), 0.35, settle=0.05))
        else:  # the plate settles in the container; the camera looks from above the walls
            rest = self.T_world_target @ _trans(z=-self.spec.bottom)
            steps += [lambda: move(_trans(z=0.08) @ above, 0.25, settle=0.10),
                      lambda: move(self.observation_pose(rest, OBSERVE_CONTAINER), 0.25, settle=0.10)]
        install = None
        for step in steps:
            peak = step()
            install = peak if install is None else max(install, peak)
            if self._stop("install", install):
                break
        return carry, install, dropped

    # ------------------------------------------------------------------ hand-eye calibration
    def board_pose(self) -> np.ndarray:
        """``T_world_board`` (4, 4): the calibration chessboard's face (``model.BOARD_POSITION``)."""
        from .model import BOARD_POSITION

        T_world_board = _trans(*BOARD_POSITION)
        T_world_board[2, 3] += 0.0004  # the printed sheet's face
        return T_world_board

    def view_board(self, T_world_effector) -> None:
        """The calibration's move to one view of the chessboard, then still for the camera."""
        self.controller.move(T_world_effector, 0.6, settle=0.3)
