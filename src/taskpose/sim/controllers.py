"""The arms' controllers: how a commanded effector pose becomes joint targets, steps and a force reading.

One class per arm, with one small interface, so that the robot program
(:mod:`taskpose.sim.program`) never asks which arm it runs on:

- ``place(T)``: put the arm exactly at an effector pose (joints and their targets);
- ``move(T, duration, settle)``: go there in at least ``duration`` s, hold ``settle`` s; the
  peak tared ‖F‖ (N) on the way;
- ``hold(duration)``, ``step_jaws(jaw)``: stand still (with the jaws' forces ramped);
- ``begin_attempt(rng)``, ``tare()``: the attempt's generator, then zero the force at rest;
- ``wrench()``: the tared force the program judges now; ``forward_kinematics()``,
  ``flange_pose()``, ``joint_positions()``, ``joint_torques()``: what the controller reads.

Every commanded waypoint is off by the arm's repeatability, N(0, ``repeatability``) per axis,
unknown to the program, drawn from the attempt's generator.

``SlidesArm``: six position-servoed joints (x, y, z, yaw, pitch, roll), stiff like a UR5 under
position control, compliant across the jaws like its printed finger flange; minimum-jerk moves;
the force is the tared reading of a force sensor between the arm and the gripper (what a wrist
F/T sensor measures, including the inertia of the gripper and the part).

``UR5Arm``: the paper's arm (:mod:`taskpose.sim.ur5`). Every waypoint goes through the analytic
inverse kinematics (the solution nearest the current joints), a quintic joint move (``movej``)
no shorter than the program's duration and within the joint speed and acceleration caps
(``joint_speed``, ``joint_acceleration``), and the joints' position servos with velocity
feed-forward, sampled at the CB3's 125 Hz control rate. The force the program judges is the
paper's (Sec. 3.2): the external wrench from the difference between the measured joint torques
and the torques the controller expects from inverse dynamics along the commanded trajectory
with the payload it is told about (the gripper's mass and centre of gravity, as a CB3
installation holds them; the part is not in it), through the Jacobian (``ur5.external_wrench``);
plus a per-attempt bias and per-sample noise from the CB3 figure ``ur5.UR5.force_accuracy``
(±10 N read as 3σ: σ = 3.3 N per axis), tared at the observation waypoint as a CB3 user zeroes
the force (``zero_ftsensor()``) before the task. ``force_noise=False`` leaves the model error only.
"""
from __future__ import annotations

import math

import numpy as np

from .. import se3
from ..setups.protocol import SetupFault
from .model import ARM_JOINTS, T_FLANGE_HAND, ur5_base_pose, ur5_controller_xml

__all__ = ["SlidesArm", "UR5Arm", "UR5_JOINT_SPEED", "UR5_JOINT_ACCELERATION", "CB3_CONTROL_RATE"]

#: ``arm="ur5"``: the joint speed cap of every move (rad/s): the UR5 datasheet's 180°/s, all joints.
UR5_JOINT_SPEED = math.pi
#: ``arm="ur5"``: the joint acceleration cap of every move (rad/s²). A UR has no joint acceleration
#: limit of its own (only torque limits); the MoveIt configurations of UR's ROS drivers bound it at
#: 5 rad/s² per joint, "chosen conservatively" (their joint_limits.yaml); URScript's movej default
#: is 1.4 rad/s² (ur5.UR_MOVEJ_DEFAULT_ACCELERATION), a slower program than the one here.
UR5_JOINT_ACCELERATION = 5.0
#: ``arm="ur5"``, ``joint_profile="double_s"``: the jerk cap of every move (rad/s³): the
#: acceleration ramps over a/j = 33 ms at 5 rad/s², two periods of the 10 Hz servos.
UR5_JOINT_JERK = 150.0
#: The UR5's joint move profiles: the quintic (minimum-jerk shape) or the double-S.
JOINT_PROFILES = ("quintic", "double_s")
#: The CB3 controller's cycle (Hz): its joint torques and the wrench are read at this rate.
CB3_CONTROL_RATE = 125.0


def _steps(duration, dt) -> int:
    return max(1, int(round(duration / dt)))


def _min_jerk(n):
    s = (np.arange(1, n + 1)) / n
    return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5


def _joints_from_pose(T):
    """Arm joint values (x, y, z, yaw, pitch, roll) of effector pose T: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    R = T[:3, :3]
    pitch = math.asin(-max(-1.0, min(1.0, R[2, 0])))
    yaw = math.atan2(R[1, 0], R[0, 0])
    roll = math.atan2(R[2, 1], R[2, 2])
    return np.array([T[0, 3], T[1, 3], T[2, 3], yaw, pitch, roll])


class SlidesArm:
    """The slides cell's arm: six position-servoed joints (x, y, z, yaw, pitch, roll) fixed to the
    world, minimum-jerk moves, the force from the wrist sensor (module docstring).

    Parameters
    ----------
    physics : physics.CellPhysics
    options : cell.CellOptions (``variation``, ``repeatability``)

    Attributes
    ----------
    qadr : (6,) int, the joints' qpos addresses
    cmd : (6,) float, the joint targets now (m, m, m, rad, rad, rad)
    rng : numpy Generator, the attempt's (``begin_attempt``)
    trace : None, or a list the steps extend with (time s, tared ‖F‖ N) per step
    joint_trace : None (the slides record no joint trace)
    """

    def __init__(self, physics, options):
        import mujoco

        self._mj = mujoco
        self.physics, self.options = physics, options
        self.model, self.data = physics.model, physics.data
        m = self.model
        self.qadr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]
                              for j in ARM_JOINTS])
        self.cmd = np.zeros(6)
        self.rng = np.random.default_rng(0)
        self.trace = None
        self.joint_trace = None
        self._tare = np.zeros(3)

    # readings
    def joint_positions(self) -> np.ndarray:
        """(6,): x, y, z (m), yaw, pitch, roll (rad)."""
        return self.data.qpos[self.qadr].copy()

    def joint_torques(self) -> np.ndarray:
        """(6,) the actuators' forces (N, N m)."""
        return self.data.actuator_force[2:8].copy()

    def flange_pose(self) -> np.ndarray:
        """``T_world_flange`` (4, 4): the slides' effector."""
        return self.physics.effector_pose()

    def forward_kinematics(self) -> np.ndarray:
        """``T_world_effector`` (4, 4) as the controller reads it (the slides' joints are the pose)."""
        return self.physics.effector_pose()

    def wrench(self) -> np.ndarray:
        """(3,) N, world frame: the wrist sensor now, tared."""
        return self.physics.force_world() - self._tare

    # attempt
    def begin_attempt(self, rng) -> None:
        """The attempt's generator (numpy Generator): the repeatability's draws."""
        self.rng = rng

    def tare(self) -> None:
        """Hold still 0.05 s, then zero the wrist sensor."""
        self.hold(0.05)
        self._tare = self.physics.force_world()

    # motion
    def place(self, T_world_effector) -> None:
        """Put the arm exactly at effector pose ``T_world_effector`` (4, 4): joints and targets."""
        self.cmd = _joints_from_pose(T_world_effector)
        self.data.qpos[self.qadr] = self.cmd
        self.data.ctrl[2:8] = self.cmd

    def move(self, T_target, duration, settle=0.0) -> float:
        """Minimum-jerk joint move to ``T_target`` (4, 4) in ``duration`` s (where the arm really
        goes: off by its repeatability), then ``settle`` s still; the peak tared ‖F‖ (N)."""
        d, o = self.data, self.options
        n = _steps(duration, self.model.opt.timestep)
        q0 = self.cmd.copy()
        q1 = _joints_from_pose(T_target)
        if o.variation and o.repeatability > 0:  # where the arm really goes
            q1[:3] += self.rng.normal(0.0, o.repeatability, 3)
        s = _min_jerk(n)
        q = q0[None] + s[:, None] * (q1 - q0)[None]
        self.cmd = q1
        peak = self.step(q, np.full(n, d.ctrl[0]))
        if settle > 0:
            peak = max(peak, self.hold(settle))
        return peak

    def hold(self, duration) -> float:
        """Stand still ``duration`` s at the joint targets, jaws as commanded; the peak tared ‖F‖ (N)."""
        n = _steps(duration, self.model.opt.timestep)
        return self.step(np.repeat(self.cmd[None], n, 0), np.full(n, self.data.ctrl[0]))

    def step_jaws(self, jaw) -> float:
        """Stand still one step per jaw force of ``jaw`` (n,) N; the peak tared ‖F‖ (N)."""
        return self.step(np.repeat(self.cmd[None], len(jaw), 0), jaw)

    def step(self, q, jaw) -> float:
        """Step with per-step joint targets ``q`` (n, 6) and jaw forces ``jaw`` (n,) N; the peak tared ‖F‖ (N)."""
        mj, m, d = self._mj, self.model, self.data
        n = len(q)
        f = np.empty((n, 3))
        R = np.empty((n, 9))
        sid = self.physics.ft_site
        for k in range(n):
            d.ctrl[2:8] = q[k]
            d.ctrl[0] = jaw[k]
            d.ctrl[1] = jaw[k]
            mj.mj_step(m, d)
            f[k] = d.sensordata[:3]
            R[k] = d.site_xmat[sid]
        self.physics.check_state()
        if not np.isfinite(f).all():
            raise SetupFault("nan_state")
        fw = np.einsum("kij,kj->ki", R.reshape(n, 3, 3), f) - self._tare
        mag = np.linalg.norm(fw, axis=1)
        if self.trace is not None:
            self.trace.extend(zip((d.time - (n - 1 - np.arange(n)) * m.opt.timestep).tolist(), mag.tolist()))
        return float(mag.max()) if n else 0.0


class UR5Arm:
    """The UR5 in a cell: named accessors of its physics, and its controller (IK, quintic joint
    moves, servo targets with velocity feed-forward, inverse dynamics with the told payload, the
    wrench from the joint torques; module docstring).

    Parameters
    ----------
    physics : physics.CellPhysics of a UR5 cell
    options : cell.CellOptions (``variation``, ``repeatability``, ``joint_speed``,
        ``joint_acceleration``, ``force_noise``)

    Attributes
    ----------
    arm : ur5.ArmDescription (ur5.UR5)
    qadr, dadr : (6,) int, the joints' qpos and dof addresses; sadr : (6,) their torque sensors'
    T_world_base : (4, 4) float, the base (DH frame 0) in the world
    home : (6,) rad, the ``home`` keyframe's joints
    kp, kv : (6,) the position servos' gains (N m/rad, N m s/rad)
    payload_mass : kg; payload_com : (3,) m in the flange frame: what the controller is told
        (the gripper: hand and fingers)
    force_sigma : N, per-axis standard deviation of the wrench estimate's noise
    every : int, simulation steps per CB3 control cycle
    cmd : (6,) rad, the joint targets now
    rng : numpy Generator, the attempt's (``begin_attempt``)
    trace : None, or a list the steps extend with (time s, tared ‖F‖ N) per CB3 reading
    joint_trace : None, or a list each motion appends (t (n,) s, q (n, 6) rad) to, every step
    """

    def __init__(self, physics, options):
        import mujoco

        from . import ur5

        self._mj, self._ur5 = mujoco, ur5
        self.physics, self.options = physics, options
        model = physics.model
        self.model, self.data = model, physics.data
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
        self.T_world_base = ur5_base_pose(physics.layout)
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
            ur5_controller_xml(physics.layout, self.payload_mass, self.payload_com))
        self._ctrl_model.opt.timestep = model.opt.timestep
        self._ctrl_data = mujoco.MjData(self._ctrl_model)
        self.force_sigma = self.arm.force_accuracy / 3.0
        self.every = max(1, int(round(1.0 / (CB3_CONTROL_RATE * model.opt.timestep))))
        self.cmd = np.zeros(6)
        self.rng = np.random.default_rng(0)
        self.trace = None
        self.joint_trace = None
        # the CB3's wrench estimate: its zero, this attempt's bias, the last tared reading, the
        # last readings untared (n, 3), and the simulation steps since the attempt began
        self._tare = np.zeros(3)
        self._force_bias = np.zeros(3)
        self._last_force = np.zeros(3)
        self._last_raw = np.zeros((1, 3))
        self._tick = 0

    # physics: named accessors
    def joint_positions(self) -> np.ndarray:
        """(6,) rad (UR's angles)."""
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

    def forward_kinematics(self) -> np.ndarray:
        """``T_world_effector`` (4, 4): the controller's kinematics from the joint encoders."""
        return self.flange_pose() @ T_FLANGE_HAND

    def wrench(self) -> np.ndarray:
        """(3,) N, world frame: the last CB3 estimate from the joint torques, tared (with its noise)."""
        return self._last_force.copy()

    # attempt
    def begin_attempt(self, rng) -> None:
        """The attempt's generator (numpy Generator: repeatability, force noise) and the CB3's
        wrench offset of this attempt, drawn from it (zeroed by ``tare``)."""
        self.rng = rng
        self._tick = 0
        self._tare = np.zeros(3)
        acc = self.arm.force_accuracy if self.options.force_noise else 0.0
        self._force_bias = self.rng.uniform(-acc, acc, 3)

    def tare(self) -> None:
        """Hold still 0.05 s, then ``zero_ftsensor()``: the mean of the hold's readings."""
        self.hold(0.05)
        self._tare = self._last_raw.mean(axis=0)
        self._last_force = self._last_raw[-1] - self._tare

    # controller
    def joints_for(self, T_world_effector, q_near) -> np.ndarray:
        """IK of the effector (hand) pose, the solution nearest ``q_near`` (6,); unreachable: a fault."""
        T = self.T_base_world @ np.asarray(T_world_effector, dtype=np.float64) @ T_FLANGE_HAND.T
        try:
            return self._ur5.inverse_kinematics(T, q_near=q_near)
        except self._ur5.UnreachablePoseError:
            raise SetupFault("unreachable") from None

    def trajectory(self, q0, q1, duration, dt):
        """The joint move q0 -> q1 (``options.joint_profile``: the double-S within the speed,
        acceleration and jerk caps, or the quintic), no shorter than ``duration``; its duration a
        whole number of steps.

        Why the quintic stays the default: the servos (PD with velocity feed-forward, no
        acceleration feed-forward) pass a commanded acceleration through (2ζωs + ω²)/(s + ω)², which
        overshoots a step by 13.5 % and a ramp over a/j = 33 ms by about 12 % at 10 Hz; the quintic's
        smooth acceleration is tracked within 0.2 %. Measured on the simulated joints (CB3 cycle),
        the double-S at 5 rad/s² and 150 rad/s³ peaks at 5.4-5.6 rad/s², and planned at 4.7 rad/s²
        so that it stays near the cap it is only 6-7 % shorter per attempt than the quintic. And the
        CB3 estimate, which expects the commanded acceleration, reads the tracking error as force:
        at 4.7 rad/s² and 150 rad/s³ the canonical grasp of task 1 failed 7 of 30 times by the
        grasp force limit (30 of 30 with the quintic), and task 1's single-axis successes moved
        from 47 to 41 of 72."""
        o = self.options
        if o.joint_profile == "double_s":
            caps = dict(speed=o.joint_speed, acceleration=o.joint_acceleration, jerk=o.joint_jerk)
            T = max(float(duration), self._ur5.double_s_duration(q0, q1, **caps), dt)
            T = math.ceil(T / dt - 1e-9) * dt
            return self._ur5.double_s_trajectory(q0, q1, dt, duration=T, **caps)
        dq = np.abs(np.asarray(q1) - np.asarray(q0))
        T = max(float(duration), float(np.max(15.0 / 8.0 * dq / o.joint_speed)),
                float(np.max(np.sqrt(10.0 / math.sqrt(3.0) * dq / o.joint_acceleration))), dt)
        T = math.ceil(T / dt - 1e-9) * dt
        return self._ur5.joint_trajectory(q0, q1, T * (1 + 1e-12), dt, max_acceleration=o.joint_acceleration)

    def servo_ctrl(self, q, qd):
        """The servos' targets (n, 6) for commanded positions and speeds (velocity feed-forward)."""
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

    # motion
    def place(self, T_world_effector) -> None:
        """Put the arm exactly at effector pose ``T_world_effector`` (4, 4): the IK solution nearest
        ``home``, joints, speeds and targets."""
        self.cmd = self.joints_for(T_world_effector, self.home)
        self.data.qpos[self.qadr] = self.cmd
        self.data.qvel[self.dadr] = 0.0
        self.data.ctrl[2:8] = self.cmd

    def move(self, T_target, duration, settle=0.0) -> float:
        """movej to the effector pose ``T_target`` (4, 4) (where the arm really goes: off by its
        repeatability): IK nearest the current joints, a quintic joint move of at least ``duration``
        s, then ``settle`` s still; the peak tared ‖F‖ (N) of the CB3's estimates."""
        d, o = self.data, self.options
        T = np.array(T_target, dtype=np.float64)
        if o.variation and o.repeatability > 0:  # where the arm really goes
            T[:3, 3] += self.rng.normal(0.0, o.repeatability, 3)
        q1 = self.joints_for(T, self.cmd)
        traj = self.trajectory(self.cmd, q1, duration, self.model.opt.timestep)
        self.cmd = q1
        n = len(traj.t) - 1
        peak = self.step(traj.q[1:], traj.qd[1:], traj.qdd[1:], np.full(n, d.ctrl[0]))
        if settle > 0:
            peak = max(peak, self.hold(settle))
        return peak

    def hold(self, duration) -> float:
        """Stand still ``duration`` s at the joint targets, jaws as commanded; the peak tared ‖F‖ (N)."""
        n = _steps(duration, self.model.opt.timestep)
        return self.step(*self._still(n), np.full(n, self.data.ctrl[0]))

    def step_jaws(self, jaw) -> float:
        """Stand still one step per jaw force of ``jaw`` (n,) N; the peak tared ‖F‖ (N)."""
        return self.step(*self._still(len(jaw)), jaw)

    def _still(self, n):
        q = np.repeat(self.cmd[None], n, 0)
        z = np.zeros_like(q)
        return q, z, z

    def step(self, q, qd, qdd, jaw) -> float:
        """Step along the commanded joint trajectory (n, 6) x 3 with jaw forces (n,); the CB3 reads
        the joint torques every control cycle; return the peak tared ‖F‖ (N) of the estimates."""
        mj, m, d, physics = self._mj, self.model, self.data, self.physics
        n = len(q)
        # every step's controls (jaws, then the servos), set with one assignment per step
        C = np.empty((n, m.nu))
        C[:, 0] = jaw
        C[:, 1] = jaw
        C[:, 2:8] = self.servo_ctrl(q, qd)
        C[:, 8:] = d.ctrl[8:]
        every = self.every
        # the steps whose torques the CB3 reads: those ending a control cycle
        picks = np.flatnonzero((self._tick + 1 + np.arange(n)) % every == 0)
        taus, qs = [], []
        trace = self.joint_trace is not None
        per_step = trace or physics.penetration_trace is not None
        if trace:
            qt = np.empty((n, 6))
        sadr, qadr, dadr, kv = self.sadr, self.qadr, self.dadr, self.kv
        ctrl, step = d.ctrl, mj.mj_step
        k = 0
        for p in [*picks.tolist(), None]:
            stop = n if p is None else p
            # the steps up to the next reading
            if per_step:
                for k in range(k, stop):
                    ctrl[:] = C[k]
                    step(m, d)
                    if physics.penetration_trace is not None:
                        physics.trace_penetration()
                    if trace:
                        qt[k] = d.qpos[qadr]
                k = stop
            elif stop > k and (C[k:stop] == C[k]).all():  # held controls: MuJoCo steps them in one call
                ctrl[:] = C[k]
                step(m, d, stop - k)
                k = stop
            else:
                for k in range(k, stop):
                    ctrl[:] = C[k]
                    step(m, d)
                k = stop
            if p is None:
                break
            # the reading's step
            ctrl[:] = C[p]
            q0, v0 = d.qpos[qadr], d.qvel[dadr]
            step(m, d)
            if physics.penetration_trace is not None:
                physics.trace_penetration()
            if trace:
                qt[p] = d.qpos[qadr]
            # The joint torque the servo transmits over the step. implicitfast integrates the
            # servo's velocity term implicitly: the step applies kv·Δv less than the sensor's
            # explicit value (kv·h·q̈: 3 N m at the shoulder at 5 rad/s², 6 N at the flange).
            taus.append(d.sensordata[sadr] - kv * (d.qvel[dadr] - v0))
            qs.append(q0)
            k = p + 1
        self._tick += n
        physics.check_state()
        if trace:
            self.joint_trace.append((d.time - (n - 1 - np.arange(n)) * m.opt.timestep, qt))
        if not len(picks):
            self._last_raw = self._last_force[None] + self._tare
            return float(np.linalg.norm(self._last_force))
        qs, taus = np.array(qs), np.array(taus)
        F = self.estimate_forces(qs, taus, self.expected_torques(q[picks], qd[picks], qdd[picks]))
        if not np.isfinite(F).all():
            raise SetupFault("nan_state")
        if self.options.force_noise:
            F = F + self._force_bias + self.rng.normal(0.0, self.force_sigma, F.shape)
        self._last_raw = F
        fw = F - self._tare
        self._last_force = fw[-1]
        mag = np.linalg.norm(fw, axis=1)
        if self.trace is not None:
            t = d.time - (n - 1 - picks) * m.opt.timestep
            self.trace.extend(zip(t.tolist(), mag.tolist()))
        return float(mag.max())
