"""A MuJoCo cell that runs one task and implements ``taskpose.setups.Setup``.

The robot program (paper Sec. 4: approach, close, lift, carry, descend,
release, retreat) is a fixed sequence of waypoints; only the grasp waypoint
moves, to the commanded ``T_world_grasp_cmd``. The arm is six position-servoed
joints (stiff like a UR5 under position control, compliant across the jaws
like its printed finger flange); the jaws are force driven with a ramp to the
full grip force (pneumatic PGN-100, about 600 N), synchronised by an equality
constraint and speed limited by their flow restrictors (joint damping). The
wrist force is the tared reading of a force sensor between the arm and the
gripper (what a wrist F/T sensor measures, including the inertia of the
gripper and the part); each stage reports its maximum norm.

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

Friction is Coulomb, rubber pads 1.0, with noslip: a part grasped off stays off.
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

``CellOptions(variation=False)`` turns the first four off (tests of the
transform chain and of the deterministic physics).

The UR5 cell (``CellOptions(arm="ur5")``)
-----------------------------------------
The same program on the paper's arm (:mod:`taskpose.sim.ur5`): the gripper on
a UR5's flange, its base at ``CellLayout.arm_base``. Every waypoint goes
through the analytic inverse kinematics (the solution nearest the current
joints), a quintic joint move (``movej``) no shorter than the program's
duration and within the joint speed and acceleration caps
(``joint_speed``, ``joint_acceleration``), and the joints' position servos
with velocity feed-forward, sampled at the CB3's 125 Hz control rate. The
force the program judges is the paper's (Sec. 3.2): the external wrench from
the difference between the measured joint torques and the torques the
controller expects from inverse dynamics along the commanded trajectory with
the payload it is told about (the gripper's mass and centre of gravity, as a
CB3 installation holds them; the part is not in it), through the Jacobian
(``ur5.external_wrench``); plus a per-attempt bias and per-sample noise from
the CB3 figure ``ur5.UR5.force_accuracy`` (±10 N read as 3σ: σ = 3.3 N per
axis), tared at the observation waypoint as a CB3 user zeroes the force
(``zero_ftsensor()``) before the task. ``force_noise=False`` leaves the model
error only. The default cell (``arm="slides"``) is unchanged.
"""
from __future__ import annotations

import copy
import math

import numpy as np

from .. import se3
from ..errors import InputError
from ..parts import part_spec
from ..parts.catalog import DEFAULT_PART_VERSION, FlangedPart, _check_version
from ..parts.fixtures import CONTAINER, installed_offset
from ..parts.gripper import PGN100, finger_spec, tcp_offset
from ..setups.protocol import Check, SetupFault, StageOutcome
from ..tasks import Task
from .model import ARM_JOINTS, ARMS, MARKER_ROI_UR5, T_FLANGE_HAND, cell_layout, compile_model, ur5_base_pose, ur5_controller_xml

__all__ = ["MujocoCell", "CellOptions", "UR5Arm", "VERSION", "UR5_JOINT_SPEED", "UR5_JOINT_ACCELERATION",
           "CB3_CONTROL_RATE"]

VERSION = "2"
#: The UR5 cell's own version: D415 camera and calibrated hand-eye, flange seated on its face,
#: finger tips in contact for the whole attempt, the UR5's datasheet repeatability; (4) the marker
#: detected in a window of the D415 image (``model.MARKER_ROI_UR5``).
UR5_CELL_VERSION = "4"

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

#: ``arm="ur5"``: the joint speed cap of every move (rad/s): the UR5 datasheet's 180°/s, all joints.
UR5_JOINT_SPEED = math.pi
#: ``arm="ur5"``: the joint acceleration cap of every move (rad/s²). A UR has no joint acceleration
#: limit of its own (only torque limits); the MoveIt configurations of UR's ROS drivers bound it at
#: 5 rad/s² per joint, "chosen conservatively" (their joint_limits.yaml); URScript's movej default
#: is 1.4 rad/s² (ur5.UR_MOVEJ_DEFAULT_ACCELERATION), a slower program than the one here.
UR5_JOINT_ACCELERATION = 5.0
#: The CB3 controller's cycle (Hz): its joint torques and the wrench are read at this rate.
CB3_CONTROL_RATE = 125.0


def _trans(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _quat_from_R(R):
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def _min_jerk(n):
    s = (np.arange(1, n + 1)) / n
    return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5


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
    arm : "slides" (the default: six slides and hinges, the cell the shipped data come from) or
        "ur5" (the paper's UR5, module docstring)
    joint_speed, joint_acceleration : rad/s, rad/s², caps of every move of the UR5
    force_noise : the UR5's CB3 wrench bias and noise (module docstring)
    hand_eye : UR5: "calibrated" (the chain uses the transform the cell's chessboard calibration
        finds, ``MujocoCell.calibrate_hand_eye``; a cell without rendering has no camera to
        calibrate and uses the true one) or "nominal" (the simulator's true transform)
    calibration_views, calibration_seed : the calibration's views and the seed of its waypoints
        and sensor noise (its own stream: the attempts' randomness is unchanged)
    parts_version : the part's geometry (``taskpose.parts.part_spec``); the slides cell has version 1 only
    """

    def __init__(self, *, release_height=None, drop_height=0.085, start_jitter=(0.0005, 0.0005, np.deg2rad(0.5)),
                 frames=1, pixel_noise=2.0, open_force=40.0, render=True, variation=True,
                 pad_friction_spread=0.15, metal_friction_spread=0.20, grip_spread=0.10, repeatability=None,
                 arm="slides", joint_speed=UR5_JOINT_SPEED, joint_acceleration=UR5_JOINT_ACCELERATION,
                 force_noise=True, hand_eye="calibrated", calibration_views=15, calibration_seed=0,
                 parts_version=DEFAULT_PART_VERSION):
        self.release_height = release_height  # None: the part's own (RELEASE_HEIGHT)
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
        self.force_noise = bool(force_noise)
        if hand_eye not in ("calibrated", "nominal"):
            raise ValueError(f"hand_eye must be 'calibrated' or 'nominal', got {hand_eye!r}")
        self.hand_eye = hand_eye
        self.calibration_views = int(calibration_views)
        self.calibration_seed = int(calibration_seed)
        self.parts_version = _check_version(parts_version)


class MujocoCell:
    """The simulated cell of ``task`` (a ``taskpose.tasks.Task``); see the module docstring.

    Parameters
    ----------
    task : Task
    options : CellOptions or None
    """

    name = "mujoco"
    version = VERSION

    def __init__(self, task: Task, options: CellOptions | None = None, **kwargs):
        import mujoco

        self._mj = mujoco
        self.task = task
        self.part = task.part
        self.options = options or CellOptions(**kwargs)
        self.layout = cell_layout(self.part, self.options.arm)
        self.spec = part_spec(self.part, self.options.parts_version)
        self.finger = finger_spec(self.part)
        # each cell owns its model (it switches some contacts on and off during an attempt)
        if self.options.arm == "slides":
            if self.options.parts_version != 1:
                raise ValueError("the slides cell has version-1 parts only; use arm='ur5'")
            self.model = copy.copy(compile_model(self.part))
        else:
            self.model = copy.copy(compile_model(self.part, self.options.arm, self.options.parts_version))
            self.version = f"{UR5_CELL_VERSION}-{self.options.arm}-parts{self.options.parts_version}"
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._ids = {
            "part": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "part"),
            "hand": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand"),
            "arm": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand"),
            "target": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target"),
            "ft": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ft"),
            "cam": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "wrist_cam"),
            "roi": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "wrist_roi"),  # -1: none (slides)
        }
        self._qadr_part = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "part_free")]
        self._vadr_part = m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "part_free")]
        self._qadr_jaw = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "jaw_l")]
        # the UR5's physics and controller (None: the slides)
        self.arm = UR5Arm(m, self.data, self.layout, self.options) if self.options.arm == "ur5" else None
        self._qadr_arm = self.arm.qadr if self.arm is not None else np.array(
            [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ARM_JOINTS])
        self._cmd = np.zeros(6)  # arm joint targets: x, y, z, yaw, pitch, roll
        self.T_effector_tcp = _trans(z=-tcp_offset(self.part))
        # part geoms the finger bodies may touch: only until the jaws have closed (see grasp_object)
        from .model import GRIP

        self._grip_bit = GRIP
        part_geoms = np.flatnonzero(m.geom_bodyid == self._ids["part"])
        self._tip_geoms = part_geoms[(m.geom_conaffinity[part_geoms] & GRIP) > 0]
        self._tip_affinity = m.geom_conaffinity[self._tip_geoms].copy()
        # friction of the pads and of the part (its priority makes its friction that of its contacts)
        self._pad_geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"pad_{s}") for s in "lr"])
        self._part_geoms = part_geoms
        self._friction0 = m.geom_friction.copy()
        self._grip_scale = 1.0
        from ..parts.collision import part_collision

        roles = {f"part_{k}": p.role for k, p in enumerate(part_collision(self.part, self.options.parts_version))}
        self._geom_role = self._roles_of_geoms()
        self.role_names = sorted(set(self._geom_role))
        self._role_id = np.array([self.role_names.index(r) for r in self._geom_role])
        #: set to a (roles, roles) float array of zeros to record the largest penetration (m) of every
        #: pair of roles (``role_names``) over the steps run; None: off
        self.penetration_trace = None
        self._is_boss = np.array([roles.get(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)), "") in
                                  ("boss", "plate") for g in self._tip_geoms], dtype=bool)
        # hand-eye: the camera's pose in the effector (hand) frame, OpenCV axes (z forward, y down)
        T_e_cam = np.eye(4)
        T_e_cam[:3, :3] = _R_from_quat(m.cam_quat[self._ids["cam"]])
        T_e_cam[:3, 3] = m.cam_pos[self._ids["cam"]]
        self.hand_eye_true = T_e_cam @ np.diag([1.0, -1.0, -1.0, 1.0])
        self.hand_eye = self.hand_eye_true  # what the program's chain uses (calibrated below on the UR5)
        self.T_world_target = _trans(*self.layout.target)
        self.T_model_marker = _trans(z=self.spec.top + 0.0002)
        self.install_goal = installed_offset(self.part) if isinstance(self.spec, FlangedPart) else np.eye(4)
        from ..setups.marker import MarkerSpec, camera_matrix

        self.marker = MarkerSpec(marker_id=self.layout.marker_id, size=self.layout.marker_size,
                                 quiet_zone=self.layout.marker_quiet)
        w, h = self.layout.image
        self.K = camera_matrix(w, h, self.layout.fovy)
        # the marker views' window (model.MARKER_ROI_UR5): its K from the compiled camera, so it
        # is exactly what is rendered; the slides render the whole image
        if self._ids["roi"] >= 0:
            self.K_marker = camera_matrix(MARKER_ROI_UR5, MARKER_ROI_UR5, float(m.cam_fovy[self._ids["roi"]]))
        else:
            self.K_marker = self.K
        self._renderers = {}
        self._rng = np.random.default_rng(0)
        self._grasped = False
        self._diagnosis = ""
        self._T_world_part_start = np.eye(4)
        self._tare = np.zeros(3)
        self.trace = None  # set to a list to record (time, |F|) for debugging
        self.joint_trace = None  # UR5: set to a list to record (t (n,), q (n, 6)) per motion, every step
        self._force_bias = np.zeros(3)
        self._last_force = np.zeros(3)
        self._last_raw = np.zeros((1, 3))
        self._tick = 0
        self.calibration = None
        if self.arm is not None and self.options.hand_eye == "calibrated" and self.options.render:
            self.calibration = self.calibrate_hand_eye(self.options.calibration_views,
                                                       self.options.calibration_seed)
            self.hand_eye = self.calibration.T_effector_sensor

    # ------------------------------------------------------------------ geometry helpers
    def part_pose(self) -> np.ndarray:
        """True ``T_world_model`` of the part (4, 4)."""
        d, i = self.data, self._ids["part"]
        T = np.eye(4)
        T[:3, :3] = d.xmat[i].reshape(3, 3)
        T[:3, 3] = d.xpos[i]
        return T

    def effector_pose(self) -> np.ndarray:
        """The arm's flange pose ``T_world_effector`` (what forward kinematics gives)."""
        d, i = self.data, self._ids["arm"]
        T = np.eye(4)
        T[:3, :3] = d.xmat[i].reshape(3, 3)
        T[:3, 3] = d.xpos[i]
        return T

    # ------------------------------------------------------------------ named accessors
    def joint_positions(self) -> np.ndarray:
        """The arm's joint positions (6,): UR5 joints in rad (UR's angles), or the slides' x, y, z (m),
        yaw, pitch, roll (rad)."""
        return self.data.qpos[self._qadr_arm].copy()

    def joint_torques(self) -> np.ndarray:
        """UR5: the measured joint torques (6,) N m (servo + gravity feed-forward); slides: the
        actuators' forces."""
        if self.arm is not None:
            return self.arm.joint_torques()
        return self.data.actuator_force[2:8].copy()

    def flange_pose(self) -> np.ndarray:
        """``T_world_flange`` (4, 4): the UR5's tool0 from its joints, or the slides' effector."""
        if self.arm is not None:
            return self.arm.flange_pose()
        return self.effector_pose()

    def wrench(self) -> np.ndarray:
        """The force the program judges, (3,) N in the world frame, tared: UR5, the last CB3
        estimate from the joint torques (with its noise); slides, the wrist sensor now."""
        if self.arm is not None:
            return self._last_force.copy()
        return self._force_world() - self._tare

    def move_to(self, T_world_effector, duration, settle=0.0) -> float:
        """The program's motion primitive: the effector to ``T_world_effector`` (4, 4) in
        ``duration`` s (at least; the UR5 within its caps), then ``settle`` s; the peak tared ‖F‖ (N)."""
        return self._move(np.asarray(T_world_effector, dtype=np.float64), duration, settle=settle)

    def _start_pose(self, jitter):
        s = self.spec
        T = _trans(*self.layout.stand) @ _trans(z=-s.bottom)
        T = T @ _trans(jitter[0], jitter[1], 0.0)
        c, sn = math.cos(jitter[2]), math.sin(jitter[2])
        R = np.eye(4)
        R[:2, :2] = [[c, -sn], [sn, c]]
        return T @ R

    def _observation_effector(self, T_world_model_nominal, distance=None):
        """Effector pose with the camera straight above the marker at the viewing distance (m)."""
        m_w = (T_world_model_nominal @ self.T_model_marker)[:3, 3]
        T_e_cam = self.hand_eye
        cam_off = T_e_cam[:3, 3]
        p = m_w - cam_off + np.array([0.0, 0.0, self.layout.camera_distance if distance is None else distance])
        return _trans(*p)

    def _set_arm(self, T):
        """Place the arm exactly at effector pose ``T`` (joints and their targets)."""
        if self.arm is not None:
            self._cmd = self.arm.joints_for(T, self.arm.home)
            self.data.qpos[self._qadr_arm] = self._cmd
            self.data.qvel[self.arm.dadr] = 0.0
            self.data.ctrl[2:8] = self._cmd
            return
        self._cmd = _joints_from_pose(T)
        self.data.qpos[self._qadr_arm] = self._cmd
        self.data.ctrl[2:8] = self._cmd

    def _roles_of_geoms(self) -> list:
        """Each geom's part and role, e.g. ``"part:spigot"``, ``"target:bore"``, ``"finger:pad"``."""
        from ..parts.collision import part_collision
        from ..parts.fixtures import container, motor_block, start_stand
        from ..parts.gripper import finger_pieces

        mj, m = self._mj, self.model
        pieces = {"part": part_collision(self.part, self.options.parts_version), "stand": start_stand(self.part),
                  "target": motor_block(self.part) if isinstance(self.spec, FlangedPart) else container(),
                  "finger_l": finger_pieces(self.part)[0], "finger_r": finger_pieces(self.part)[0]}
        out = []
        for g in range(m.ngeom):
            name = mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g) or ""
            body, _, k = name.rpartition("_")
            if body in pieces and k.isdigit():
                out.append(f"{body.split('_')[0]}:{pieces[body][int(k)].role}")
            elif name.startswith(("foot_", "pad_")):
                out.append(f"{'part' if name.startswith('foot') else 'finger'}:{name.split('_')[0]}")
            else:
                out.append(name or f"geom{g}")
        return out

    def _trace_penetration(self):
        d = self.data
        n = d.ncon
        if n:
            c = d.contact
            a, b = self._role_id[c.geom1[:n]], self._role_id[c.geom2[:n]]
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            np.maximum.at(self.penetration_trace, (lo, hi), -c.dist[:n])

    def contacts(self) -> list:
        """The active contacts now: (role a, role b, penetration m (> 0: overlapping), normal force N),
        roles as ``"part:spigot"``, ``"target:bore"`` (see ``parts.collision`` and ``parts.fixtures``)."""
        mj, m, d = self._mj, self.model, self.data
        out, f = [], np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            mj.mj_contactForce(m, d, i, f)
            a, b = sorted((self._geom_role[c.geom1], self._geom_role[c.geom2]))
            out.append((a, b, float(-c.dist), float(f[0])))
        return out

    # ------------------------------------------------------------------ Setup protocol
    def reset(self, rng) -> None:
        mj, m, d = self._mj, self.model, self.data
        self._rng = np.random.default_rng(rng)
        mj.mj_resetData(m, d)
        m.geom_conaffinity[self._tip_geoms] = self._tip_affinity
        o = self.options
        j = self._rng.uniform(-1.0, 1.0, 3) * (o.start_jitter if o.variation else 0.0)
        m.geom_friction[:] = self._friction0
        self._grip_scale = 1.0
        if o.variation:
            k_pad, k_metal, k_grip = 1.0 + self._rng.uniform(-1.0, 1.0, 3) * (
                o.pad_friction_spread, o.metal_friction_spread, o.grip_spread)
            m.geom_friction[self._pad_geoms, 0] *= k_pad
            m.geom_friction[self._part_geoms, 0] *= k_metal
            self._grip_scale = k_grip
        T_part = self._start_pose(j)
        self._T_world_part_start = T_part
        q = self._qadr_part
        d.qpos[q:q + 3] = T_part[:3, 3]
        d.qpos[q + 3:q + 7] = _quat_from_R(T_part[:3, :3])
        T_obs = self._observation_effector(self._start_pose(np.zeros(3)))
        self._set_arm(T_obs)
        d.ctrl[:2] = -self.options.open_force
        mj.mj_forward(m, d)
        if self.arm is not None:  # the CB3's wrench offset of this attempt (zeroed by the tare below)
            self._tick = 0
            self._tare = np.zeros(3)
            acc = self.arm.arm.force_accuracy if o.force_noise else 0.0
            self._force_bias = self._rng.uniform(-acc, acc, 3)
            self._hold(0.05)
            self._tare = self._last_raw.mean(axis=0)  # zero_ftsensor(): the mean of the hold's readings
            self._last_force = self._last_raw[-1] - self._tare
        else:
            self._hold(0.05)
            self._tare = self._force_world()
        self._grasped = False
        self._diagnosis = ""

    def teach_canonical_grasp(self) -> np.ndarray:
        return self.part_pose() @ np.asarray(self.task.T_model_grasp, dtype=np.float64)

    def detect_marker(self):
        if not self.options.render:  # exact marker pose (tests of the transform chain)
            T_world_marker = self.part_pose() @ self.T_model_marker
            return se3.invert(self.effector_pose() @ self.hand_eye_true) @ T_world_marker
        return self._detect()

    def forward_kinematics(self) -> np.ndarray:
        if self.arm is not None:  # the controller's kinematics from the joint encoders
            return self.arm.flange_pose() @ T_FLANGE_HAND
        return self.effector_pose()

    def grasp_object(self, T_world_grasp_cmd) -> StageOutcome:
        T_cmd = np.asarray(T_world_grasp_cmd, dtype=np.float64) @ se3.invert(
            np.asarray(self.task.T_model_grasp, dtype=np.float64))
        T_e = T_cmd @ se3.invert(self.T_effector_tcp)
        pre = _trans(z=0.04) @ T_e
        peak = 0.0
        peak = max(peak, self._move(pre, 0.35))
        peak = max(peak, self._move(T_e, 0.20))
        peak = max(peak, self._grip(close=True, duration=0.05, hold=0.28))
        # Once the pads hold the part, the finger tips (0.3-1 mm above its flange) are out of
        # play; their contacts would only add a rubber-creep artefact of the soft pad contacts.
        if self.arm is None:  # the UR5 cell keeps them on (its stiff contacts do not creep)
            m = self.model
            m.geom_conaffinity[self._tip_geoms] = self._tip_affinity & ~self._grip_bit
            m.geom_conaffinity[self._tip_geoms[self._is_boss]] = self._tip_affinity[self._is_boss]
        lift = _trans(z=0.05) @ T_e
        peak = max(peak, self._move(lift, 0.25))
        self._grasped = self._holding()
        return StageOutcome(forces={"grasp": peak}, dropped=not self._grasped)

    def successful_grasp(self) -> Check:
        if not self._grasped:
            return Check(False, "dropped")
        lifted = self.part_pose()[2, 3] - self._T_world_part_start[2, 3]
        if lifted < 0.02:
            return Check(False, "marker_on_table")
        return Check(True)

    def _install_tcp(self):
        if isinstance(self.spec, FlangedPart):
            T_world_model = self.T_world_target @ self.install_goal
            h = self.options.release_height
            return _trans(z=RELEASE_HEIGHT[self.part] if h is None else h) @ T_world_model
        return self.T_world_target @ _trans(z=self.options.drop_height - self.spec.bottom)

    def install_object(self) -> StageOutcome:
        T_release = self._install_tcp() @ se3.invert(self.T_effector_tcp)
        above = _trans(z=0.05) @ T_release
        carry = self._move(above, 0.50)
        dropped = not self._holding()
        slow = FINAL_APPROACH.get(self.part)
        if slow is None:
            install = self._move(T_release, 0.30)
        else:  # the last millimetres slowly, so the lead-ins have time to steer the part
            install = self._move(_trans(z=slow[0]) @ T_release, 0.30)
            install = max(install, self._move(T_release, slow[1]))
        install = max(install, self._grip(close=False, duration=0.05, hold=0.15))
        install = max(install, self._move(above, 0.20))
        if isinstance(self.spec, FlangedPart):  # to the waypoint where the camera sees the installed marker
            target_nominal = self.T_world_target @ self.install_goal
            install = max(install, self._move(self._observation_effector(target_nominal), 0.35, settle=0.05))
        else:  # the plate settles in the container; the camera looks from above the walls
            install = max(install, self._move(_trans(z=0.08) @ above, 0.25, settle=0.10))
            rest = self.T_world_target @ _trans(z=-self.spec.bottom)
            install = max(install, self._move(self._observation_effector(rest, OBSERVE_CONTAINER), 0.25,
                                              settle=0.10))
        return StageOutcome(forces={"carry": carry, "install": install}, dropped=dropped)

    def installed_pose(self):
        E = se3.invert(self.install_goal) @ se3.invert(self.T_world_target) @ self.part_pose()
        self._diagnosis = (f"true_err_t={np.linalg.norm(E[:3, 3]):.6g};"
                           f"true_err_r={se3.rotation_error(E[:3, :3], np.eye(3)):.6g}")
        if not self.options.render:
            T_world_model = self.part_pose()
        else:
            T_s_m = self._detect()
            if T_s_m is None:
                return None
            T_world_model = self.forward_kinematics() @ self.hand_eye @ T_s_m @ se3.invert(self.T_model_marker)
        return se3.invert(self.T_world_target) @ T_world_model

    def _plate_inside(self, T_target_model):
        """The plate's eight corners inside the container's inner volume.

        Tolerances cover the marker's measurement at 0.2 m (about 1 mm and 1 degree, so up to
        3 mm at the plate's far corners): 1 mm across the walls, 5 mm below the floor.
        """
        sx, sy, sz = self.spec.size
        corners = np.array([[x, y, z, 1.0] for x in (-sx / 2, sx / 2) for y in (-sy / 2, sy / 2)
                            for z in (-sz / 2, sz / 2)])
        p = (T_target_model @ corners.T).T[:, :3]
        ix, iy = CONTAINER.inner
        return bool((np.abs(p[:, 0]) <= ix / 2 + 1e-3).all() and (np.abs(p[:, 1]) <= iy / 2 + 1e-3).all()
                    and (p[:, 2] >= -5e-3).all() and (p[:, 2] <= CONTAINER.height).all())

    def part_in_container(self):
        """SuccessfulInstall of task 4 from the marker (Algorithm 1): the plate's pose measured by the
        wrist camera puts all its corners inside the container; None if the marker is not seen.

        The plate has settled (the program waits 0.25 s at the last waypoint). The true pose's
        verdict goes to ``diagnosis`` only.
        """
        T_true = se3.invert(self.T_world_target) @ self.part_pose()
        v = self.data.qvel[self._vadr_part:self._vadr_part + 6]
        self._diagnosis = f"true_inside={int(self._plate_inside(T_true) and np.linalg.norm(v[:3]) < 0.02)}"
        if not self.options.render:
            return self._plate_inside(T_true)
        T_s_m = self._detect()
        if T_s_m is None:
            return None
        T_world_model = self.forward_kinematics() @ self.hand_eye @ T_s_m @ se3.invert(self.T_model_marker)
        return self._plate_inside(se3.invert(self.T_world_target) @ T_world_model)

    def diagnosis(self) -> str:
        """Truth the program cannot see, for the log's ``diag`` column (no commas)."""
        return self._diagnosis

    def move_object_to_start(self) -> None:
        """The next ``reset`` puts the part back on the stand (MoveObjectToStart)."""

    # ------------------------------------------------------------------ physics
    def _force_world(self):
        d = self.data
        R = d.site_xmat[self._ids["ft"]].reshape(3, 3)
        return R @ d.sensordata[:3]

    def _check_state(self):
        """A NaN, infinite or exploding state (MuJoCo resets such a state itself and counts a
        warning) is a fault of the cell, not a failure of the task."""
        d, W = self.data, self._mj.mjtWarning
        bad = sum(d.warning[w].number for w in (W.mjWARN_BADQPOS, W.mjWARN_BADQVEL, W.mjWARN_BADQACC))
        if bad or not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()) or np.abs(d.qvel).max() > 1e3:
            raise SetupFault("nan_state")

    def _run(self, q, ctrl):
        """Step with per-step arm joint targets (n, 6) and jaw forces (n,); return the peak tared |F| (N)."""
        mj, m, d = self._mj, self.model, self.data
        n = len(q)
        f = np.empty((n, 3))
        R = np.empty((n, 9))
        sid = self._ids["ft"]
        for k in range(n):
            d.ctrl[2:8] = q[k]
            d.ctrl[0] = ctrl[k]
            d.ctrl[1] = ctrl[k]
            mj.mj_step(m, d)
            f[k] = d.sensordata[:3]
            R[k] = d.site_xmat[sid]
        self._check_state()
        if not np.isfinite(f).all():
            raise SetupFault("nan_state")
        fw = np.einsum("kij,kj->ki", R.reshape(n, 3, 3), f) - self._tare
        mag = np.linalg.norm(fw, axis=1)
        if self.trace is not None:
            self.trace.extend(zip((d.time - (n - 1 - np.arange(n)) * m.opt.timestep).tolist(), mag.tolist()))
        return float(mag.max()) if n else 0.0

    def _move(self, T_target, duration, settle=0.0):
        if self.arm is not None:
            return self._move_ur5(T_target, duration, settle)
        d = self.data
        n = max(1, int(round(duration / self.model.opt.timestep)))
        q0 = self._cmd.copy()
        q1 = _joints_from_pose(T_target)
        if self.options.variation and self.options.repeatability > 0:  # where the arm really goes
            q1[:3] += self._rng.normal(0.0, self.options.repeatability, 3)
        s = _min_jerk(n)
        q = q0[None] + s[:, None] * (q1 - q0)[None]
        self._cmd = q1
        peak = self._run(q, np.full(n, d.ctrl[0]))
        if settle > 0:
            peak = max(peak, self._hold(settle))
        return peak

    def _hold(self, duration):
        d = self.data
        n = max(1, int(round(duration / self.model.opt.timestep)))
        if self.arm is not None:
            return self._run_ur5(*self._still(n), np.full(n, d.ctrl[0]))
        return self._run(np.repeat(self._cmd[None], n, 0), np.full(n, d.ctrl[0]))

    def _grip(self, close, duration, hold):
        """Ramp the jaw force (each jaw half the grip force) to closed or open, then hold."""
        d = self.data
        n = max(1, int(round(duration / self.model.opt.timestep)))
        c0 = d.ctrl[0]
        c1 = 0.5 * PGN100.grip_force * self._grip_scale if close else -self.options.open_force
        ctrl = c0 + (c1 - c0) * np.arange(1, n + 1) / n
        if self.arm is not None:
            peak = self._run_ur5(*self._still(n), ctrl)
        else:
            peak = self._run(np.repeat(self._cmd[None], n, 0), ctrl)
        return max(peak, self._hold(hold))

    # ------------------------------------------------------------------ the UR5's program and wrench
    def _still(self, n):
        q = np.repeat(self._cmd[None], n, 0)
        z = np.zeros_like(q)
        return q, z, z

    def _move_ur5(self, T_target, duration, settle):
        """movej to the effector pose: IK nearest the current joints, a quintic joint move."""
        d, o = self.data, self.options
        T = np.array(T_target, dtype=np.float64)
        if o.variation and o.repeatability > 0:  # where the arm really goes
            T[:3, 3] += self._rng.normal(0.0, o.repeatability, 3)
        q1 = self.arm.joints_for(T, self._cmd)
        traj = self.arm.trajectory(self._cmd, q1, duration, self.model.opt.timestep)
        self._cmd = q1
        n = len(traj.t) - 1
        peak = self._run_ur5(traj.q[1:], traj.qd[1:], traj.qdd[1:], np.full(n, d.ctrl[0]))
        if settle > 0:
            peak = max(peak, self._hold(settle))
        return peak

    def _run_ur5(self, q, qd, qdd, jaw):
        """Step along the commanded joint trajectory (n, 6) x 3 with jaw forces (n,); the CB3 reads
        the joint torques every control cycle; return the peak tared ‖F‖ (N) of the estimates."""
        mj, m, d, arm = self._mj, self.model, self.data, self.arm
        n = len(q)
        ctrl = arm.servo_ctrl(q, qd)
        every = arm.every
        picks, taus, qs = [], [], []
        trace = self.joint_trace is not None
        if trace:
            qt = np.empty((n, 6))
        sadr, qadr, dadr, kv = arm.sadr, arm.qadr, arm.dadr, arm.kv
        for k in range(n):
            d.ctrl[2:8] = ctrl[k]
            d.ctrl[0] = jaw[k]
            d.ctrl[1] = jaw[k]
            sample = (self._tick + 1) % every == 0
            if sample:
                q0, v0 = d.qpos[qadr], d.qvel[dadr]
            mj.mj_step(m, d)
            self._tick += 1
            if self.penetration_trace is not None:
                self._trace_penetration()
            if sample:
                # The joint torque the servo transmits over the step. implicitfast integrates the
                # servo's velocity term implicitly: the step applies kv·Δv less than the sensor's
                # explicit value (kv·h·q̈: 3 N m at the shoulder at 5 rad/s², 6 N at the flange).
                picks.append(k)
                taus.append(d.sensordata[sadr] - kv * (d.qvel[dadr] - v0))
                qs.append(q0)
            if trace:
                qt[k] = d.qpos[qadr]
        self._check_state()
        if trace:
            self.joint_trace.append((d.time - (n - 1 - np.arange(n)) * m.opt.timestep, qt))
        if not picks:
            self._last_raw = self._last_force[None] + self._tare
            return float(np.linalg.norm(self._last_force))
        picks = np.array(picks)
        qs, taus = np.array(qs), np.array(taus)
        F = arm.estimate_forces(qs, taus, arm.expected_torques(q[picks], qd[picks], qdd[picks]))
        if not np.isfinite(F).all():
            raise SetupFault("nan_state")
        if self.options.force_noise:
            F = F + self._force_bias + self._rng.normal(0.0, arm.force_sigma, F.shape)
        self._last_raw = F
        fw = F - self._tare
        self._last_force = fw[-1]
        mag = np.linalg.norm(fw, axis=1)
        if self.trace is not None:
            t = d.time - (n - 1 - picks) * m.opt.timestep
            self.trace.extend(zip(t.tolist(), mag.tolist()))
        return float(mag.max())

    def _holding(self) -> bool:
        """Jaw position says a part is between the pads (the jaws did not close past its faces)."""
        q = self.data.qpos[self._qadr_jaw]
        return bool(q < self.finger.margin + 0.001)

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
        from .model import BOARD_POSITION

        rng = np.random.default_rng([int(seed), 0x4E7E])
        self.reset(rng)
        T_world_board = _trans(*BOARD_POSITION)
        T_world_board[2, 3] += 0.0004  # the printed sheet's face
        board = handeye.Chessboard()
        waypoints = handeye.calibration_views(T_world_board, self.hand_eye_true, views, rng)
        fk, seen, missed = [], [], []
        for k, T in enumerate(waypoints):
            self._move(T, 0.6, settle=0.3)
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
        cam = self._ids["roi"] if window == "marker" and self._ids["roi"] >= 0 else self._ids["cam"]
        if cam not in self._renderers:
            w, h = self.layout.image if cam == self._ids["cam"] else (MARKER_ROI_UR5, MARKER_ROI_UR5)
            renderer = self._mj.Renderer(self.model, height=h, width=w)
            option = self._mj.MjvOption()
            option.geomgroup[:] = [1, 0, 0, 0, 0, 0]
            option.sitegroup[:] = [0, 0, 0, 0, 0, 0]
            self._renderers[cam] = (renderer, option)
        renderer, option = self._renderers[cam]
        renderer.update_scene(self.data, camera=cam, scene_option=option)
        return renderer.render()

    def sensor_frames(self, n: int = 1, window: str = "full") -> list:
        """``n`` frames of the still scene as the camera delivers them (``window`` as in
        :meth:`render`): the rendered image with independent N(0, ``pixel_noise``) grey levels
        per pixel and frame, uint8. The UR5's D415 frames are grey (H, W): the detectors convert
        to grey first, and the grey of three channels with independent noise has noise
        σ·|(0.299, 0.587, 0.114)| = 0.668 σ, drawn directly (a third of the cost); the slides' are RGB."""
        sigma = self.options.pixel_noise
        if self.arm is None:
            img = self.render(window).astype(np.float64)
            return [np.clip(np.rint(img + self._rng.normal(0.0, sigma, img.shape) if sigma else img), 0, 255)
                    .astype(np.uint8) for _ in range(n)]
        import cv2

        gray = cv2.cvtColor(self.render(window), cv2.COLOR_RGB2GRAY).astype(np.float32)
        frames = []
        for _ in range(n):
            noisy = gray + np.float32(0.668 * sigma) * self._rng.standard_normal(gray.shape, dtype=np.float32) \
                if sigma else gray
            frames.append(np.clip(np.rint(noisy), 0, 255).astype(np.uint8))
        return frames

    def _detect(self):
        from ..setups.marker import detect_marker_pose

        frames = self.sensor_frames(self.options.frames, window="marker")
        return detect_marker_pose(frames, self.K_marker, self.marker, min_frames=max(1, self.options.frames - 1))

    def close(self):
        for renderer, _ in self._renderers.values():
            renderer.close()
        self._renderers = {}


class UR5Arm:
    """The UR5 in a cell: named accessors of its physics, and its controller (IK, quintic joint
    moves, servo targets with velocity feed-forward, inverse dynamics with the told payload, the
    wrench from the joint torques). Built by ``MujocoCell`` with ``CellOptions(arm="ur5")``.

    Attributes
    ----------
    arm : ur5.ArmDescription (ur5.UR5)
    T_world_base : (4, 4) float, the base (DH frame 0) in the world
    home : (6,) rad, the ``home`` keyframe's joints
    kp, kv : (6,) the position servos' gains (N m/rad, N m s/rad)
    payload_mass : kg; payload_com : (3,) m in the flange frame: what the controller is told
        (the gripper: hand and fingers)
    force_sigma : N, per-axis standard deviation of the wrench estimate's noise
    every : int, simulation steps per CB3 control cycle
    """

    def __init__(self, model, data, layout, options):
        import mujoco

        from . import ur5

        self._mj, self._ur5 = mujoco, ur5
        self.model, self.data, self.options = model, data, options
        self.arm = ur5.UR5
        names = self.arm.joint_names
        jid = [model.joint(f"ur5_{n}_joint").id for n in names]
        self.qadr = np.array([model.jnt_qposadr[j] for j in jid])
        self.dadr = np.array([model.jnt_dofadr[j] for j in jid])
        act = np.array([model.actuator(f"ur5_{n}").id for n in names])
        if not np.array_equal(act, np.arange(2, 8)):
            raise RuntimeError("the UR5 cell expects the arm's servos at ctrl[2:8]")
        self.kp = model.actuator_gainprm[act, 0].copy()
        self.kv = -model.actuator_biasprm[act, 2].copy()
        self.sadr = np.array([model.sensor_adr[model.sensor(f"ur5_{n}_torque").id] for n in names])
        self.flange_body = model.body("ur5_wrist_3_link").id
        self.T_world_base = ur5_base_pose(layout)
        self.T_base_world = se3.invert(self.T_world_base)
        self.home = model.key("home").qpos[self.qadr].copy()
        # the payload a CB3 user enters: the gripper's mass and centre of gravity (flange frame)
        scratch = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, scratch, model.key("home").id)
        mujoco.mj_forward(model, scratch)
        hand = model.body("hand").id
        Rf = scratch.xmat[self.flange_body].reshape(3, 3)
        self.payload_mass = float(model.body_subtreemass[hand])
        self.payload_com = Rf.T @ (scratch.subtree_com[hand] - scratch.xpos[self.flange_body])
        self._ctrl_model = mujoco.MjModel.from_xml_string(
            ur5_controller_xml(layout, self.payload_mass, self.payload_com))
        self._ctrl_model.opt.timestep = model.opt.timestep
        self._ctrl_data = mujoco.MjData(self._ctrl_model)
        self.force_sigma = self.arm.force_accuracy / 3.0
        self.every = max(1, int(round(1.0 / (CB3_CONTROL_RATE * model.opt.timestep))))

    # physics: named accessors
    def joint_positions(self) -> np.ndarray:
        """(6,) rad."""
        return self.data.qpos[self.qadr].copy()

    def joint_velocities(self) -> np.ndarray:
        """(6,) rad/s."""
        return self.data.qvel[self.dadr].copy()

    def joint_torques(self) -> np.ndarray:
        """(6,) N m, the joints' measured torques (``jointactuatorfrc``: servo and gravity feed-forward)."""
        return self.data.sensordata[self.sadr].copy()

    def flange_pose(self) -> np.ndarray:
        """``T_world_flange`` (4, 4) from the joint positions (the controller's forward kinematics)."""
        return self.T_world_base @ self._ur5.forward_kinematics(self.data.qpos[self.qadr])

    # controller
    def joints_for(self, T_world_effector, q_near) -> np.ndarray:
        """IK of the effector (hand) pose, the solution nearest ``q_near`` (6,); unreachable: a fault."""
        T = self.T_base_world @ np.asarray(T_world_effector, dtype=np.float64) @ T_FLANGE_HAND.T
        try:
            return self._ur5.inverse_kinematics(T, q_near=q_near)
        except self._ur5.UnreachablePoseError:
            raise SetupFault("unreachable") from None

    def trajectory(self, q0, q1, duration, dt):
        """The quintic joint move q0 -> q1, no shorter than ``duration`` and within the caps; its
        duration a whole number of steps."""
        o = self.options
        dq = np.abs(np.asarray(q1) - np.asarray(q0))
        T = max(float(duration), float(np.max(15.0 / 8.0 * dq / o.joint_speed)),
                float(np.max(np.sqrt(10.0 / math.sqrt(3.0) * dq / o.joint_acceleration))), dt)
        T = math.ceil(T / dt - 1e-9) * dt
        return self._ur5.joint_trajectory(q0, q1, T * (1 + 1e-12), dt, max_acceleration=o.joint_acceleration)

    def servo_ctrl(self, q, qd):
        return self._ur5.servo_target(q, qd, self.kp, self.kv)

    def expected_torques(self, q, qd, qdd) -> np.ndarray:
        """(n, 6) N m: inverse dynamics of the controller's model (arm and told payload) at the
        commanded positions, speeds and accelerations."""
        mj, m, d = self._mj, self._ctrl_model, self._ctrl_data
        out = np.empty((len(q), 6))
        for k in range(len(q)):
            d.qpos[:] = q[k]
            d.qvel[:] = qd[k]
            d.qacc[:] = qdd[k]
            mj.mj_inverse(m, d)
            out[k] = d.qfrc_inverse
        return out

    def jacobians(self, q) -> np.ndarray:
        """(n, 6, 6): ``ur5.jacobian`` at each row of ``q`` (n, 6), batched (the same DH product)."""
        q = np.asarray(q, dtype=np.float64)
        n = len(q)
        T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
        z = np.empty((6, n, 3))
        o = np.empty((6, n, 3))
        for i, (off, a, d, alpha) in enumerate(self.arm.dh):
            z[i], o[i] = T[:, :3, 2], T[:, :3, 3]
            th = q[:, i] + off
            ct, st, ca, sa = np.cos(th), np.sin(th), math.cos(alpha), math.sin(alpha)
            A = np.zeros((n, 4, 4))
            A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st * ca, st * sa, a * ct
            A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st, ct * ca, -ct * sa, a * st
            A[:, 2, 1], A[:, 2, 2], A[:, 2, 3], A[:, 3, 3] = sa, ca, d, 1.0
            T = T @ A
        p = T[:, :3, 3]
        r = p[None] - o
        J = np.empty((n, 6, 6))
        J[:, 0, :] = (z[..., 1] * r[..., 2] - z[..., 2] * r[..., 1]).T
        J[:, 1, :] = (z[..., 2] * r[..., 0] - z[..., 0] * r[..., 2]).T
        J[:, 2, :] = (z[..., 0] * r[..., 1] - z[..., 1] * r[..., 0]).T
        J[:, 3:, :] = z.transpose(1, 2, 0)
        return J

    def estimate_forces(self, q, tau_measured, tau_expected) -> np.ndarray:
        """(n, 3) N, world frame: the force part of the external wrench (paper Sec. 3.2,
        ``ur5.external_wrench``: Jᵀ F = τ_measured − τ_expected) at each sample, batched; samples
        near a singularity (condition number over 1e8) go through ``ur5.external_wrench``'s least squares."""
        J = self.jacobians(q)
        dtau = np.asarray(tau_measured, dtype=np.float64) - np.asarray(tau_expected, dtype=np.float64)
        cond = np.linalg.cond(J)
        ok = cond < 1e8
        W = np.zeros((len(q), 6))
        if ok.any():
            W[ok] = np.linalg.solve(np.swapaxes(J[ok], 1, 2), dtau[ok][..., None])[..., 0]
        for k in np.flatnonzero(~ok):
            W[k] = self._ur5.external_wrench(J[k], tau_measured[k], tau_expected[k])
        return W[:, :3] @ self.T_world_base[:3, :3].T


def _joints_from_pose(T):
    """Arm joint values (x, y, z, yaw, pitch, roll) of effector pose T: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    R = T[:3, :3]
    pitch = math.asin(-max(-1.0, min(1.0, R[2, 0])))
    yaw = math.atan2(R[1, 0], R[0, 0])
    roll = math.atan2(R[2, 1], R[2, 2])
    return np.array([T[0, 3], T[1, 3], T[2, 3], yaw, pitch, roll])


def _R_from_quat(q):
    import mujoco

    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64))
    return R.reshape(3, 3)
