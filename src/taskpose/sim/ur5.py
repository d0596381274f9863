"""The paper's arm, a Universal Robots UR5 (CB3), from its published parameters.

Kinematics, the standard analytic inverse kinematics, the geometric Jacobian,
the paper's joint-torque wrench estimate, smooth joint trajectories within
the speed limits, and the arm as an MJCF fragment (bodies at the DH frames,
hinge joints, position servos, joint torque sensors, a ``tool0`` flange site)
for the cells to mount the gripper on. This module is standalone: it does not
know the cells (:mod:`taskpose.sim.model` builds those).

What comes from Universal Robots, and what is approximated
-----------------------------------------------------------
From UR (sources in the comments at :data:`UR5_PARAMETERS`):

- the standard DH table of the UR5 (CB3, "serie 3"), its link masses and
  centres of mass in the DH link frames;
- joint ranges (±360°), joint speed limit (180°/s, every joint), the joint
  torque limits of the size-3 and size-1 joints (150 and 28 N·m);
- pose repeatability (±0.1 mm, UR5 CB3) and the accuracy figures of the
  wrench UR computes from the joint torques (see ``force_accuracy``: the
  CB3 figure is not from a datasheet, and is marked so).

Approximated here (no published value):

- link inertia tensors: each link a solid cylinder of its mass and a length
  and radius read off the arm's geometry (UR publishes none for the UR5; it
  says the UR3e/UR5e inertias are negligible), about the published centre of
  mass;
- collision shapes: a few capsules per link around the joint housings and
  tubes, sized from the DH offsets, not from UR's meshes;
- reflected rotor inertia (``armature``) and viscous joint friction;
- the position servo: a PD law per joint with UR's model-based gravity
  feed-forward (MuJoCo's ``actuatorgravcomp``), its gains from a closed-loop
  natural frequency (:func:`servo_gains`), not UR's (unpublished) controller.

Frames: ``base`` is DH frame 0 (z up along joint 1, origin on the mounting
face, d1 below the shoulder axis; frames of other conventions, such as the
ROS description's ``base_link``, may differ from it by a turn about z).
``tool0`` (the flange) is DH frame 6: z out of the flange. Joint angles are
UR's: ``q = 0`` is the DH zero (arm stretched along −x of the base,
horizontal).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from types import MappingProxyType

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError

__all__ = [
    "UR5_PARAMETERS", "ArmDescription", "UR5", "ArmMjcf", "JointTrajectory", "UnreachablePoseError",
    "link_transforms", "forward_kinematics", "jacobian", "inverse_kinematics", "servo_gains", "servo_target",
    "arm_mjcf", "external_wrench", "minimum_duration", "joint_trajectory",
    "UR_MOVEJ_DEFAULT_SPEED", "UR_MOVEJ_DEFAULT_ACCELERATION", "double_s_duration", "double_s_trajectory",
]

_N = 6
_JOINT_NAMES = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")


def _cylinder_inertia(mass, length, radius, axis):
    """(3, 3) inertia about the centre of a solid cylinder whose axis is ``axis`` (0, 1, 2)."""
    along = 0.5 * mass * radius ** 2
    across = mass * (3.0 * radius ** 2 + length ** 2) / 12.0
    I = np.full(3, across)
    I[axis] = along
    return np.diag(I)


# --- Universal Robots' published figures --------------------------------------------------------
#
# DH table, masses and centres of mass: Universal Robots, "DH Parameters for calculations of
#   kinematics and dynamics" (universal-robots.com/articles/ur/application-installation/
#   dh-parameters-for-calculations-of-kinematics-and-dynamics/), row UR5. The same DH table is the
#   UR5/CB3 user manual's Table "Denavit-Hartenberg parameters for the UR5 serie 3" (appendix "Robot
#   DH Parameter"): d1 0.089159, a2 -0.42500, a3 -0.39225, d4 0.10915, d5 0.09465, d6 0.08230,
#   alpha (pi/2, 0, 0, pi/2, -pi/2, 0), theta offsets 0.
#   Masses (kg) 3.7, 8.393, 2.33, 1.219, 1.219, 0.1879 and the centres of mass below, in the DH link
#   frame i, are the UR5 row as Universal Robots' own ROS description carries it
#   (UniversalRobots/Universal_Robots_ROS2_Description, config/ur5/physical_parameters.yaml, which
#   cites the page above and converts the same numbers to its URDF link frames). The forearm is
#   2.33 kg there and in P. Corke's RTB model of the UR5 (which cites the same page); the older
#   ros-industrial ur_description (and MuJoCo Menagerie's UR5e, which copies its inertials) has
#   2.275 kg. We use UR's 2.33.
# Joint ranges, speed: UR5 (CB3) technical specifications: "Joint ranges: ±360° for all joints;
#   speed: all joints 180°/s; repeatability ±0.1 mm". Quoted from the brief of issue 15 and common
#   knowledge of the datasheet; the stored pages searched did not hold the datasheet itself.
# Torque limits: Universal Robots, "Max. joint torques" (universal-robots.com/articles/ur/
#   robot-care-maintenance/max-joint-torques/), as MuJoCo Menagerie's UR5e cites it: size-3 joints
#   (base, shoulder, elbow) 150 N·m, size-1 joints (wrists) 28 N·m. The ROS description's UR5
#   joint limits carry the same efforts.
# Wrench accuracy, CB3 (the paper's robot): the CB3 has no flange sensor; it estimates the TCP
#   wrench from the joint currents, with an offset the user must zero himself (UR forum,
#   forum.universal-robots.com/t/some-doubts-about-urscript-get-tcp-foce/4481). The paper's Sec. 3.2
#   sentence ("The external wrench is computed based on the error between the joint torques
#   required to stay on the programmed trajectory and the expected joint torques") reads as the
#   URScript manual's get_tcp_force entry (from memory; not confirmed from a stored copy). UR
#   publishes no accuracy for it in a datasheet. Figures found: "Force: +/- 10 N, Torque: +/- 5 Nm" (precision of the internal force
#   sensor, answer on UR's forum, forum.universal-robots.com/t/internal-force-sensor-properties/229;
#   not an official datasheet, NOT CONFIRMED by a UR document), and the CB3 safety system's "TCP
#   force" trueness of 25 N (UR5/CB3 user manual, "Limiting Safety-related Functions" table), a
#   worst-case bound, not a 1-sigma figure. We carry ±10 N / ±5 N·m.
# Wrench accuracy, e-Series (for comparison; the UR5e has a flange F/T sensor): UR5e technical
#   specifications, "Force/torque sensor, force x-y-z: range 50 N, precision 3.5 N, accuracy 4.0 N;
#   torque x-y-z: range 10 N·m, precision 0.2 N·m, accuracy 0.3 N·m", repeatability ±0.03 mm.
#   Quoted from the brief and memory of the datasheet; NOT CONFIRMED from a stored copy.

_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
_MASSES = (3.7, 8.393, 2.33, 1.219, 1.219, 0.1879)
_COMS = (
    (0.0, -0.02561, 0.00193),
    (0.2125, 0.0, 0.11336),
    (0.15, 0.0, 0.0265),
    (0.0, -0.0018, 0.01634),
    (0.0, 0.0018, 0.01634),
    (0.0, 0.0, -0.001159),
)
# Approximated (no published inertia for the UR5): a solid cylinder per link about its centre of
# mass, axis along the link's long direction in its DH frame: (axis, length m, radius m).
# Link 1 (shoulder): the vertical housing (y1 = base z), 0.15 m tall, radius 0.06 (size-3 joint).
# Links 2 and 3: the tubes along x_i, |a2| and |a3| long, radii 0.06 and 0.045.
# Links 4 and 5 (wrist 1, 2): the housing along z_i, d5 and d6 long, radius 0.045 (size-1 joint).
# Link 6 (wrist 3): the tool flange, a disc 0.02 m thick of the ISO 9409-1-50 flange's 63 mm diameter.
_CYLINDERS = ((1, 0.15, 0.06), (0, 0.425, 0.06), (0, 0.39225, 0.045),
              (2, 0.09465, 0.045), (2, 0.0823, 0.045), (2, 0.02, 0.0315))
_INERTIAS = tuple(_cylinder_inertia(m, L, r, ax) for m, (ax, L, r) in zip(_MASSES, _CYLINDERS))

# URScript manual, movej(q, a=1.4, v=1.05): the default joint acceleration (rad/s²) and speed
# (rad/s) of a UR program's joint move; a reference for plausible accelerations.
UR_MOVEJ_DEFAULT_SPEED = 1.05
UR_MOVEJ_DEFAULT_ACCELERATION = 1.4

UR5_PARAMETERS = MappingProxyType({
    "name": "UR5 (CB3)",
    "joint_names": _JOINT_NAMES,
    # columns: theta offset (rad), a (m), d (m), alpha (rad): UR's column order
    "dh": tuple((0.0, a, d, al) for a, d, al in zip(_A, _D, _ALPHA)),
    "masses": _MASSES,
    "coms": _COMS,
    "inertias": tuple(tuple(map(tuple, I)) for I in _INERTIAS),
    "position_limits": tuple((-2 * math.pi, 2 * math.pi) for _ in range(_N)),
    "velocity_limits": tuple(math.radians(180.0) for _ in range(_N)),
    "torque_limits": (150.0, 150.0, 150.0, 28.0, 28.0, 28.0),
    # Approximated: reflected rotor inertia (kg m²), as MuJoCo Menagerie's UR5e ("not carefully
    # tuned" there); viscous friction of the strain-wave gears (N m s/rad), a few per cent of the
    # servo's damping so the servo, not friction, sets the response.
    "armature": (0.1,) * _N,
    "damping": (2.0, 2.0, 2.0, 0.5, 0.5, 0.5),
    "repeatability": 0.1e-3,  # m, ± (UR5 CB3 datasheet; UR5e: 0.03e-3)
    "force_accuracy": 10.0,  # N, ± (UR forum figure for the CB3's estimate, not confirmed)
    "torque_accuracy": 5.0,  # N m, ± (same source)
})


class UnreachablePoseError(InputError):
    """A flange pose that the arm cannot reach (outside its workspace or its joint limits)."""


def _array(value, shape, name):
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"not an array of numbers ({exc})", field=name) from None
    if a.shape != shape:
        raise InputError(f"expected shape {shape}, got {a.shape}", field=name)
    bad = ~np.isfinite(a)
    if bad.any():
        where = np.argwhere(bad)[0]
        raise InputError(f"non-finite value {a[tuple(where)]!r} at index {tuple(int(i) for i in where)}",
                         field=name)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, kw_only=True, eq=False)
class ArmDescription:
    """A six-joint arm described by its standard DH table and link dynamics (SI units).

    Validated on construction: a missing or inconsistent parameter raises
    :class:`taskpose.errors.InputError` naming it (``field``).

    Parameters
    ----------
    name : str
    joint_names : tuple of 6 str
    dh : (6, 4) float, rows per joint: (theta offset rad, a m, d m, alpha rad), standard DH
        (frame i from frame i-1: Rz(theta_i + offset) Tz(d) Tx(a) Rx(alpha))
    masses : (6,) float, kg, > 0
    coms : (6, 3) float, m, centre of mass of link i in DH frame i
    inertias : (6, 3, 3) float, kg m², about the centre of mass, DH frame i axes;
        symmetric positive definite, satisfying the triangle inequality
    position_limits : (6, 2) float, rad, (lower, upper), lower < upper
    velocity_limits : (6,) float, rad/s, > 0
    torque_limits : (6,) float, N m, > 0
    armature : (6,) float, kg m², >= 0 (reflected rotor inertia)
    damping : (6,) float, N m s/rad, >= 0 (viscous joint friction)
    repeatability : float, m, >= 0 (± pose repeatability)
    force_accuracy, torque_accuracy : float, N and N m, >= 0 (± accuracy of the wrench estimate)

    >>> UR5.dh.shape, float(UR5.masses[1])
    ((6, 4), 8.393)
    """

    name: str = None
    joint_names: tuple = None
    dh: np.ndarray = None
    masses: np.ndarray = None
    coms: np.ndarray = None
    inertias: np.ndarray = None
    position_limits: np.ndarray = None
    velocity_limits: np.ndarray = None
    torque_limits: np.ndarray = None
    armature: np.ndarray = None
    damping: np.ndarray = None
    repeatability: float = None
    force_accuracy: float = None
    torque_accuracy: float = None

    def __post_init__(self):
        for f in fields(self):
            if getattr(self, f.name) is None:
                raise InputError("missing parameter", field=f.name)
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if not isinstance(self.name, str) or not self.name:
            raise InputError("expected a non-empty string", field="name")
        names = tuple(self.joint_names) if not isinstance(self.joint_names, str) else ()
        if len(names) != _N or not all(isinstance(n, str) and n for n in names) or len(set(names)) != _N:
            raise InputError(f"expected {_N} distinct non-empty names, got {self.joint_names!r}",
                             field="joint_names")
        set_("joint_names", names)
        set_("dh", _array(self.dh, (_N, 4), "dh"))
        masses = _array(self.masses, (_N,), "masses")
        if (masses <= 0).any():
            i = int(np.argmax(masses <= 0))
            raise InputError(f"link {i + 1} ({names[i]}): mass {masses[i]!r} kg is not > 0", field="masses")
        set_("masses", masses)
        set_("coms", _array(self.coms, (_N, 3), "coms"))
        inertias = _array(self.inertias, (_N, 3, 3), "inertias")
        for i, I in enumerate(inertias):
            if not np.allclose(I, I.T, rtol=0, atol=1e-12 * max(1.0, np.abs(I).max())):
                raise InputError(f"link {i + 1} ({names[i]}): inertia is not symmetric", field="inertias")
            ev = np.linalg.eigvalsh(I)
            if ev[0] <= 0 or ev[2] > ev[0] + ev[1] + 1e-12:
                raise InputError(f"link {i + 1} ({names[i]}): principal moments {ev} are not positive or "
                                 "break the triangle inequality", field="inertias")
        set_("inertias", inertias)
        limits = self.position_limits
        try:
            rows = list(limits)
        except TypeError:
            raise InputError("expected (lower, upper) per joint", field="position_limits") from None
        if len(rows) != _N:
            raise InputError(f"expected limits for {_N} joints, got {len(rows)}", field="position_limits")
        for i, row in enumerate(rows):
            if row is None or np.size(row) != 2 or any(v is None for v in np.ravel(np.asarray(row, object))):
                raise InputError(f"joint {i + 1} ({names[i]}) has no (lower, upper) limits: {row!r}",
                                 field="position_limits")
        limits = _array(rows, (_N, 2), "position_limits")
        if (limits[:, 0] >= limits[:, 1]).any():
            i = int(np.argmax(limits[:, 0] >= limits[:, 1]))
            raise InputError(f"joint {i + 1} ({names[i]}): lower limit {limits[i, 0]!r} >= upper {limits[i, 1]!r}",
                             field="position_limits")
        set_("position_limits", limits)
        for key, strict in (("velocity_limits", True), ("torque_limits", True),
                            ("armature", False), ("damping", False)):
            a = _array(getattr(self, key), (_N,), key)
            bad = (a <= 0) if strict else (a < 0)
            if bad.any():
                i = int(np.argmax(bad))
                raise InputError(f"joint {i + 1} ({names[i]}): {a[i]!r} is not {'>' if strict else '>='} 0",
                                 field=key)
            set_(key, a)
        for key in ("repeatability", "force_accuracy", "torque_accuracy"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(v) or v < 0:
                raise InputError(f"expected a finite number >= 0, got {v!r}", field=key)
            set_(key, float(v))

    @property
    def n_joints(self) -> int:
        return _N


UR5 = ArmDescription(**UR5_PARAMETERS)


def _q(q, name="q"):
    return _array(q, (_N,), name)


def _dh_matrix(theta, a, d, alpha):
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def link_transforms(q, arm: ArmDescription = UR5):
    """The DH link frames in the base frame.

    Parameters
    ----------
    q : (6,) float, rad
    arm : ArmDescription

    Returns
    -------
    T_base_link : (7, 4, 4) float; [0] is the identity (frame 0), [i] frame i, [6] the flange
    """
    q = _q(q)
    out = np.empty((_N + 1, 4, 4))
    out[0] = np.eye(4)
    for i, (off, a, d, alpha) in enumerate(arm.dh):
        out[i + 1] = out[i] @ _dh_matrix(q[i] + off, a, d, alpha)
    return out


def forward_kinematics(q, arm: ArmDescription = UR5):
    """``T_base_flange`` (4, 4): the flange (tool0, DH frame 6) in the base frame, by the DH product."""
    return link_transforms(q, arm)[-1]


def jacobian(q, arm: ArmDescription = UR5):
    """The geometric Jacobian of the flange in the base frame.

    Returns
    -------
    J : (6, 6) float; rows (v_x, v_y, v_z, w_x, w_y, w_z): the linear velocity of the
        flange origin (m/s) and the angular velocity (rad/s), both in base
        coordinates, per unit joint rate; columns per joint.
    """
    T = link_transforms(q, arm)
    p = T[-1, :3, 3]
    J = np.empty((6, _N))
    for i in range(_N):
        z, o = T[i, :3, 2], T[i, :3, 3]
        J[:3, i] = np.cross(z, p - o)
        J[3:, i] = z
    return J


def _rot_log(R):
    """Rotation vector of R (3,), accurate near 0 and π."""
    return Rotation.from_matrix(R).as_rotvec()


def _pose_error(T_target, T):
    """(6,) error twist (base frame) taking T to T_target: translation, rotation vector."""
    e = np.empty(6)
    e[:3] = T_target[:3, 3] - T[:3, 3]
    e[3:] = _rot_log(T_target[:3, :3] @ T[:3, :3].T)
    return e


def _check_ur_geometry(arm):
    _, a, d, alpha = arm.dh.T
    ok = (abs(a[0]) < 1e-12 and abs(a[3]) < 1e-12 and abs(a[4]) < 1e-12 and abs(a[5]) < 1e-12
          and abs(d[1]) < 1e-12 and abs(d[2]) < 1e-12
          and np.allclose(alpha, [math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0], atol=1e-12)
          and abs(a[1]) > 0 and abs(a[2]) > 0 and d[5] != 0)
    if not ok:
        raise InputError("the closed-form inverse kinematics needs the UR geometry (a1 = a4 = a5 = a6 = 0, "
                         "d2 = d3 = 0, alpha = (π/2, 0, 0, π/2, −π/2, 0))", field="dh")


def _analytic_ik(T, arm, theta6_free):
    """Closed-form UR inverse kinematics (Hawkins, "Analytic inverse kinematics for the Universal
    Robots UR-5/UR-10 arms", 2013), re-derived for the standard DH table: up to 8 raw solutions in
    DH angles (offsets removed by the caller). Singular wrists (sin θ5 ≈ 0) take θ6 = theta6_free."""
    _, a, d, _ = arm.dh.T
    a2, a3, d1, d4, d5, d6 = a[1], a[2], d[0], d[3], d[4], d[5]
    R, p = T[:3, :3], T[:3, 3]
    p5 = p - d6 * R[:, 2]
    r = math.hypot(p5[0], p5[1])
    if r < abs(d4) - 1e-12:
        raise UnreachablePoseError(
            f"the wrist centre is {r:.4f} m from joint 1's axis, inside the {abs(d4):.4f} m shoulder offset",
            field="T_base_flange")
    psi = math.atan2(p5[1], p5[0])
    s = max(-1.0, min(1.0, d4 / r))
    sols, reasons = [], []
    for th1 in (psi + math.asin(s), psi + math.pi - math.asin(s)):
        z1 = np.array([math.sin(th1), -math.cos(th1), 0.0])
        c5 = float(R[:, 2] @ z1)
        if abs(c5) > 1 + 1e-9:
            reasons.append("wrist")
            continue
        c5 = max(-1.0, min(1.0, c5))
        for th5 in (math.acos(c5), -math.acos(c5)):
            s5 = math.sin(th5)
            if abs(s5) < 1e-10:
                th6 = theta6_free
            else:
                th6 = math.atan2(-(R[:, 1] @ z1) / s5, (R[:, 0] @ z1) / s5)
            A1 = _dh_matrix(th1, 0.0, d1, math.pi / 2)
            A5 = _dh_matrix(th5, 0.0, d5, -math.pi / 2)
            A6 = _dh_matrix(th6, 0.0, d6, 0.0)
            T14 = np.linalg.solve(A1, T) @ np.linalg.inv(A5 @ A6)
            x, y = T14[0, 3], T14[1, 3]  # frame 3's origin in frame 1 (the z offset is d4)
            c3 = (x * x + y * y - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            if abs(c3) > 1 + 1e-9:
                reasons.append("reach")
                continue
            c3 = max(-1.0, min(1.0, c3))
            for th3 in (math.acos(c3), -math.acos(c3)):
                th2 = math.atan2(y, x) - math.atan2(a3 * math.sin(th3), a2 + a3 * math.cos(th3))
                th4 = math.atan2(T14[1, 0], T14[0, 0]) - th2 - th3
                sols.append(np.array([th1, th2, th3, th4, th5, th6]))
    if not sols:
        reach = abs(a2) + abs(a3)
        raise UnreachablePoseError(
            f"no solution: the wrist is beyond the arm's reach ({reach:.4f} m from the shoulder) or the tool "
            f"axis cannot be reached ({', '.join(sorted(set(reasons)))})", field="T_base_flange")
    return sols


def _wrap(x):
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def _refine(q, T_target, arm, tol=1e-10, max_iter=20, damping=1e-9):
    """Damped least-squares (Levenberg-Marquardt) steps on the pose error, to ``tol``."""
    q = q.copy()
    for _ in range(max_iter):
        e = _pose_error(T_target, forward_kinematics(q, arm))
        if np.abs(e).max() < tol * 1e-2:
            break
        J = jacobian(q, arm)
        q = q + J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), e)
    return q, float(np.abs(_pose_error(T_target, forward_kinematics(q, arm))).max())


def inverse_kinematics(T_base_flange, arm: ArmDescription = UR5, q_near=None, *, tol=1e-10):
    """Joint angles putting the flange at ``T_base_flange``.

    The closed form for the UR geometry (up to 8 solutions: shoulder left/right,
    wrist up/down, elbow up/down), each refined by damped least squares until
    the pose error (m and rad, per component) is below ``tol``, and kept within
    the joint limits.

    Parameters
    ----------
    T_base_flange : (4, 4) float, the flange (tool0) pose in the base frame
    arm : ArmDescription with the UR geometry
    q_near : (6,) float or None, rad
    tol : float, pose error bound of the returned solutions

    Returns
    -------
    q : (k, 6) float with k <= 8, every solution with angles in (−π, π] when that
        range is within the limits, or, with ``q_near``, (6,): the solution nearest
        to it, each joint moved by the multiple of 2π (within the limits) closest to ``q_near``.

    Raises
    ------
    UnreachablePoseError
        If the pose is outside the workspace (or no solution fits the limits).
    """
    T = _array(T_base_flange, (4, 4), "T_base_flange")
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9) or np.linalg.det(T[:3, :3]) < 0 \
            or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError("not a rigid transform", field="T_base_flange")
    _check_ur_geometry(arm)
    if q_near is not None:
        q_near = _q(q_near, name="q_near")
    offsets = arm.dh[:, 0]
    lo, hi = arm.position_limits.T
    free6 = float(q_near[5] + offsets[5]) if q_near is not None else 0.0

    def within_limits(q):
        if q_near is not None:
            # the 2π copy of each joint nearest q_near, within the limits
            k = np.round((q_near - q) / (2 * np.pi))
            q = q + 2 * np.pi * k
            q = np.where(q > hi, q - 2 * np.pi, q)
            q = np.where(q < lo, q + 2 * np.pi, q)
        else:
            q = np.where(q > hi, q - 2 * np.pi, np.where(q < lo, q + 2 * np.pi, q))
        return None if ((q < lo - 1e-12) | (q > hi + 1e-12)).any() else q

    raw = [_wrap(r - offsets) for r in _analytic_ik(T, arm, free6)]
    if q_near is not None:
        # refine only the nearest closed-form solution that passes (the refinement moves a
        # solution by ~1e-10 rad, far less than the distance between the 8): 8 times less work
        near = [within_limits(q) for q in raw]
        order = sorted((k for k, q in enumerate(near) if q is not None),
                       key=lambda k: np.linalg.norm(near[k] - q_near))
        raw = [raw[k] for k in order] + [q for k, q in enumerate(raw) if near[k] is None]
    sols = []
    for q0 in raw:
        q, err = _refine(q0, T, arm)
        if err > tol:
            continue
        q = within_limits(_wrap(q))
        if q is None:
            continue
        if q_near is not None:
            return q
        if not any(np.allclose(q, s, atol=1e-9) for s in sols):
            sols.append(q)
    if not sols:
        raise UnreachablePoseError("no solution within the joint limits and the IK tolerance",
                                   field="T_base_flange")
    return np.array(sols)


def _axis_inertias(q, arm, payload_mass, payload_com):
    """Inertia about each joint's axis of everything beyond it (kg m²), at ``q``, plus armature."""
    T = link_transforms(q, arm)
    coms = [T[j + 1, :3, :3] @ arm.coms[j] + T[j + 1, :3, 3] for j in range(_N)]
    Is = [T[j + 1, :3, :3] @ arm.inertias[j] @ T[j + 1, :3, :3].T for j in range(_N)]
    bodies = list(zip(arm.masses, coms, Is))
    if payload_mass > 0:
        c = T[-1, :3, :3] @ np.asarray(payload_com, float) + T[-1, :3, 3]
        bodies.append((payload_mass, c, np.zeros((3, 3))))
    out = np.empty(_N)
    for i in range(_N):
        z, o = T[i, :3, 2], T[i, :3, 3]
        total = arm.armature[i]
        for k, (m, c, I) in enumerate(bodies):
            if k < i:
                continue
            r = c - o
            r_perp = r - (r @ z) * z
            total += m * (r_perp @ r_perp) + z @ I @ z
        out[i] = total
    return out


def servo_gains(arm: ArmDescription = UR5, *, natural_frequency_hz=(10.0, 10.0, 10.0, 20.0, 20.0, 20.0),
                damping_ratio=1.0, q_ref=None,
                payload_mass=1.5, payload_com=(0.0, 0.0, 0.08)):
    """Stiffness and damping of a PD joint position servo.

    Each joint is a second-order system ``I ẍ + kv ẋ + kp x = 0`` about its
    reference, with ``I`` the inertia about its axis of everything beyond it
    (links, payload, armature) at ``q_ref`` (default: stretched horizontally,
    q = (0, 0, 0, −π/2, 0, 0): the largest inertia on joints 1-2), and
    ``kp = I ω²``, ``kv = 2 ζ I ω`` for ``ω = 2π natural_frequency_hz``.

    Why 10 Hz (base, shoulder, elbow) and 20 Hz (wrists): UR does not publish
    its servo gains, so this is a choice, documented. A position loop on
    strain-wave gears closes below the first gear resonance, sqrt(k_gear / I):
    with catalogue stiffnesses of that gear class (order 5e4 N m/rad for the
    size-3 joints, 5e3 for the size-1; Harmonic Drive CSF tables, not UR
    figures) about 15 Hz at the stretched shoulder and 30 Hz at the wrist. The
    resulting stiffnesses (about 2e4 N m/rad at the shoulder, 2e3 at the
    wrist) stay below those of the gears, as a servo's must. A real UR servo
    also integrates its error (zero static error); this PD law with exact
    gravity feed-forward has none under gravity but yields ``Δτ / kp`` under
    contact. The default payload (1.5 kg, 8 cm beyond the flange) stands for
    a gripper of the PGN-100's class.

    Parameters
    ----------
    natural_frequency_hz : float or (6,) float, Hz
    damping_ratio : float, ζ
    q_ref : (6,) rad or None
    payload_mass : kg; payload_com : (3,) m in the flange frame

    Returns
    -------
    kp : (6,) float, N m/rad; kv : (6,) float, N m s/rad
    """
    if q_ref is None:
        q_ref = np.array([0.0, 0.0, 0.0, -math.pi / 2, 0.0, 0.0])
    try:
        w = 2 * math.pi * np.broadcast_to(np.asarray(natural_frequency_hz, dtype=float), (_N,))
    except (TypeError, ValueError):
        raise InputError(f"expected a frequency or {_N}, got {natural_frequency_hz!r}",
                         field="natural_frequency_hz") from None
    if not (np.isfinite(w).all() and (w > 0).all()):
        raise InputError(f"expected positive frequencies, got {natural_frequency_hz!r}", field="natural_frequency_hz")
    if not (math.isfinite(damping_ratio) and damping_ratio > 0):
        raise InputError(f"expected a positive ratio, got {damping_ratio!r}", field="damping_ratio")
    inertia = _axis_inertias(_q(q_ref, name="q_ref"), arm, float(payload_mass), payload_com)
    return inertia * w * w, 2.0 * damping_ratio * inertia * w


def servo_target(q_ref, qd_ref, kp, kv):
    """The position actuators' ``ctrl`` that tracks ``q_ref`` with velocity feed-forward.

    MuJoCo's position servo exerts ``kp (ctrl − q) − kv q̇``; with
    ``ctrl = q_ref + (kv / kp) q̇_ref`` that is the tracking law
    ``kp (q_ref − q) + kv (q̇_ref − q̇)``: without it the servo lags a moving
    reference by about ``(kv / kp) q̇_ref`` (0.03 rad at 1 rad/s for 10 Hz).

    Parameters
    ----------
    q_ref : (..., 6) rad; qd_ref : (..., 6) rad/s; kp, kv : (6,) the actuators' gains

    Returns
    -------
    ctrl : (..., 6) rad
    """
    q_ref, qd_ref = np.asarray(q_ref, float), np.asarray(qd_ref, float)
    return q_ref + (np.asarray(kv, float) / np.asarray(kp, float)) * qd_ref


# --- MJCF ----------------------------------------------------------------------------------------

# Collision capsules per link, in DH frame i (m): (from xyz, to xyz, radius). Approximations around
# the joint housings and tubes, sized from the DH offsets (the upper arm runs 0.136 m off the base
# axis along z1..z3, the forearm 0.017 m; UR's ROS description gives those offsets).
_CAPSULES = (
    # link 1: shoulder housing about joint 2's axis (z1)
    (((0, 0, -0.05), (0, 0, 0.08), 0.06),),
    # link 2: upper-arm tube, shoulder (x = 0.425) to elbow (x = 0)
    (((0.425, 0, 0.136), (0, 0, 0.136), 0.055),),
    # link 3: elbow housing about z3 at the elbow, forearm tube to the wrist 1 housing
    (((0.39225, 0, 0.02), (0.39225, 0, 0.10), 0.05), ((0.39225, 0, 0.017), (0.0, 0, 0.017), 0.04)),
    # link 4: wrist 1 housing along joint 4's axis (y4 = z3), up to joint 5's axis
    (((0, -0.07, 0), (0, 0.0, 0), 0.045),),
    # link 5: wrist 2 housing along joint 5's axis (−y5), up to joint 6
    (((0, 0.08, 0), (0, 0.0, 0), 0.045),),
    # link 6: the flange disc, behind the flange face (z6 <= 0)
    (((0, 0, -0.02), (0, 0, -0.005), 0.0315),),
)
_BASE_CYLINDER = (0.075, 0.04)  # radius, half height of the base housing (m), above the mounting face


@dataclass(frozen=True)
class ArmMjcf:
    """The arm as MJCF fragments, to paste into a ``<mujoco>`` model.

    body : the ``<body>`` tree, to go in ``<worldbody>`` (or any body); the flange
        body ``{prefix}wrist_3_link`` holds the site ``{prefix}tool0`` where the gripper mounts
        (its bodies go inside the flange body)
    actuator : position servos, one per joint, to go in ``<actuator>``
    sensor : ``jointactuatorfrc`` per joint (the measured joint torque, servo + gravity
        feed-forward), to go in ``<sensor>``
    contact : ``<exclude>`` of the self-contact the arm's housings make by construction
        (base and shoulder), to go in ``<contact>``
    joint_names, actuator_names, sensor_names, body_names : tuples of the names used
    site_name : the flange site
    """

    body: str
    actuator: str
    sensor: str
    contact: str
    joint_names: tuple
    actuator_names: tuple
    sensor_names: tuple
    body_names: tuple
    site_name: str


def _f(x):
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _quat(R):
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def arm_mjcf(arm: ArmDescription = UR5, name_prefix="ur5_", *, base_pos=(0.0, 0.0, 0.0),
             base_quat=(1.0, 0.0, 0.0, 0.0), kp=None, kv=None, rgba="0.7 0.74 0.78 1"):
    """The arm as MJCF fragments (:class:`ArmMjcf`).

    Bodies sit at the DH link frames: body i's frame is DH frame i at ``q = 0``,
    its hinge on joint i's axis (DH z_{i-1}, through the origin of frame i-1),
    so MuJoCo's body poses equal :func:`link_transforms` for every ``q``. Each
    link has its mass, centre of mass and inertia (``<inertial>``, so geoms add
    none), a few collision capsules (group 3) and the same shapes as visual geoms
    (group 0, no contact). Joints carry the position limits, armature, viscous
    damping and ``actuatorfrcrange`` (the torque limits, which bound servo and
    gravity feed-forward together). Every body has ``gravcomp="1"`` and every
    joint ``actuatorgravcomp="true"``: the servo adds the model's gravity torque
    as UR's controller does, and the torque sensors read it as part of the
    joint torque.

    Parameters
    ----------
    arm : ArmDescription
    name_prefix : str, prepended to every name (bodies, joints, actuators, sensors, site)
    base_pos : (3,) m; base_quat : (4,) (w, x, y, z): the base in its parent body
    kp, kv : (6,) servo gains (N m/rad, N m s/rad); default :func:`servo_gains` (arm)
    rgba : str, colour of the visual geoms
    """
    if not isinstance(name_prefix, str):
        raise InputError("expected a string", field="name_prefix")
    default_kp, default_kv = servo_gains(arm)
    kp = default_kp if kp is None else _array(kp, (_N,), "kp")
    kv = default_kv if kv is None else _array(kv, (_N,), "kv")
    if (kp <= 0).any():
        raise InputError(f"servo stiffness must be > 0, got {kp}", field="kp")
    if (kv < 0).any():
        raise InputError(f"servo damping must be >= 0, got {kv}", field="kv")
    base_pos = _array(base_pos, (3,), "base_pos")
    base_quat = _array(base_quat, (4,), "base_quat")
    P = name_prefix
    jn = tuple(f"{P}{n}_joint" for n in arm.joint_names)
    bn = (f"{P}base",) + tuple(f"{P}{n}_link" for n in ("shoulder", "upper_arm", "forearm",
                                                         "wrist_1", "wrist_2", "wrist_3"))
    an = tuple(f"{P}{n}" for n in arm.joint_names)
    sn = tuple(f"{P}{n}_torque" for n in arm.joint_names)
    site = f"{P}tool0"

    def geoms(i, indent):
        out = []
        for k, (a, b, r) in enumerate(_CAPSULES[i]):
            ft = _f(np.r_[a, b])
            out.append(f'{indent}<geom name="{P}link{i + 1}_c{k}" type="capsule" fromto="{ft}" size="{r!r}" '
                       f'group="3"/>')
            out.append(f'{indent}<geom type="capsule" fromto="{ft}" size="{r!r}" group="0" contype="0" '
                       f'conaffinity="0" mass="0" rgba="{rgba}"/>')
        return out

    lines = [f'<body name="{bn[0]}" pos="{_f(base_pos)}" quat="{_f(base_quat)}">']
    r, h = _BASE_CYLINDER
    lines.append(f'  <geom name="{P}base_c0" type="cylinder" pos="0 0 {h!r}" size="{r!r} {h!r}" group="3"/>')
    lines.append(f'  <geom type="cylinder" pos="0 0 {h!r}" size="{r!r} {h!r}" group="0" contype="0" '
                 f'conaffinity="0" mass="0" rgba="{rgba}"/>')
    depth = 1
    for i, (off, a, d, alpha) in enumerate(arm.dh):
        ind = "  " * depth
        A = _dh_matrix(off, a, d, alpha)  # frame i in frame i-1 at q = 0
        R, t = A[:3, :3], A[:3, 3]
        joint_pos = -R.T @ t  # origin of frame i-1 in frame i
        joint_axis = R.T @ np.array([0.0, 0.0, 1.0])
        lo, hi = (float(v) for v in arm.position_limits[i])
        tl = float(arm.torque_limits[i])
        # MuJoCo measures the hinge angle from the body's q = 0 pose: qpos = q_i exactly when the
        # DH offset is folded into the body's quat (done above through A at theta = offset).
        lines.append(f'{ind}<body name="{bn[i + 1]}" pos="{_f(t)}" quat="{_f(_quat(R))}" gravcomp="1">')
        ind2 = ind + "  "
        I = arm.inertias[i]
        lines.append(f'{ind2}<inertial pos="{_f(arm.coms[i])}" mass="{float(arm.masses[i])!r}" '
                     f'fullinertia="{_f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>')
        lines.append(f'{ind2}<joint name="{jn[i]}" type="hinge" pos="{_f(joint_pos)}" axis="{_f(joint_axis)}" '
                     f'range="{lo!r} {hi!r}" limited="true" armature="{float(arm.armature[i])!r}" '
                     f'damping="{float(arm.damping[i])!r}" actuatorfrcrange="{-tl!r} {tl!r}" '
                     f'actuatorfrclimited="true" actuatorgravcomp="true"/>')
        lines.extend(geoms(i, ind2))
        if i == _N - 1:
            lines.append(f'{ind2}<site name="{site}" pos="0 0 0" quat="1 0 0 0" size="0.005"/>')
        depth += 1
    for depth in range(depth - 1, -1, -1):
        lines.append("  " * depth + "</body>")
    body = "\n".join(lines)
    actuator = "\n".join(
        f'<position name="{an[i]}" joint="{jn[i]}" kp="{float(kp[i])!r}" kv="{float(kv[i])!r}" '
        f'ctrlrange="{float(arm.position_limits[i, 0])!r} {float(arm.position_limits[i, 1])!r}" ctrllimited="true"/>'
        for i in range(_N))
    sensor = "\n".join(f'<jointactuatorfrc name="{sn[i]}" joint="{jn[i]}"/>' for i in range(_N))
    # The shoulder housing sits on the base housing by construction. MuJoCo's parent-child filter
    # does not cover it (the base is welded to the world); every other pair may collide (a folded
    # arm does hit itself) and is free at the usual poses (stretched, home, the carry poses).
    excl = [(bn[0], bn[1])]
    contact = "\n".join(f'<exclude body1="{a}" body2="{b}"/>' for a, b in excl)
    return ArmMjcf(body=body, actuator=actuator, sensor=sensor, contact=contact, joint_names=jn,
                   actuator_names=an, sensor_names=sn, body_names=bn, site_name=site)


# --- the paper's wrench --------------------------------------------------------------------------

def external_wrench(jacobian, tau_measured, tau_expected, *, rcond=1e-10):
    """The external wrench from joint torques (paper Sec. 3.2; URScript ``get_tcp_force``).

    The paper: "The external wrench is computed based on the error between the
    joint torques required to stay on the programmed trajectory and the
    expected joint torques". With ``τ_measured`` the torques the joints exert
    and ``τ_expected`` those the model predicts for the motion without contact,
    ``Δτ = τ_measured − τ_expected = Jᵀ F``; ``F = (Jᵀ)⁺ Δτ`` by least squares.
    ``F`` is the wrench the arm exerts on its environment at the flange origin
    (a push ``P`` on the flange reads ``−P``); ‖F‖ is the paper's force.

    Parameters
    ----------
    jacobian : (6, n) float, geometric Jacobian of the flange in the base frame (:func:`jacobian`)
    tau_measured, tau_expected : (n,) float, N m
    rcond : float, relative cut-off of small singular values (near a singularity
        the unobservable wrench components are reported as 0)

    Returns
    -------
    wrench : (6,) float, (fx, fy, fz) N and (mx, my, mz) N m about the flange origin, base frame
    """
    J = np.asarray(jacobian, dtype=np.float64)
    if J.ndim != 2 or J.shape[0] != 6:
        raise InputError(f"expected a (6, n) Jacobian, got shape {J.shape}", field="jacobian")
    n = J.shape[1]
    tm = _array(tau_measured, (n,), "tau_measured")
    te = _array(tau_expected, (n,), "tau_expected")
    if not np.isfinite(J).all():
        raise InputError("non-finite value", field="jacobian")
    F, *_ = np.linalg.lstsq(J.T, tm - te, rcond=rcond)
    return F


# --- trajectories --------------------------------------------------------------------------------

# Quintic blend s(u) = 10u³ − 15u⁴ + 6u⁵: zero velocity and acceleration at both ends; peak
# ds/du = 15/8 at u = 1/2, peak |d²s/du²| = 10/√3 at u = 1/2 ∓ √3/6.
_PEAK_VEL = 15.0 / 8.0
_PEAK_ACC = 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class JointTrajectory:
    """A sampled joint trajectory.

    t : (n,) s; q : (n, 6) rad; qd : (n, 6) rad/s; qdd : (n, 6) rad/s²
    peak_velocity : (6,) rad/s, peak_acceleration : (6,) rad/s², the analytic peaks per joint
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    peak_velocity: np.ndarray
    peak_acceleration: np.ndarray


def minimum_duration(q0, q1, arm: ArmDescription = UR5, *, max_acceleration=None):
    """Shortest duration (s) of the quintic move q0 → q1 within the speed limits
    (and ``max_acceleration``, rad/s², scalar or (6,), if given)."""
    dq = np.abs(_q(q1, name="q1") - _q(q0, name="q0"))
    T = float(np.max(_PEAK_VEL * dq / arm.velocity_limits))
    if max_acceleration is not None:
        amax = np.broadcast_to(np.asarray(max_acceleration, float), (_N,))
        if not (np.isfinite(amax).all() and (amax > 0).all()):
            raise InputError(f"expected positive accelerations, got {max_acceleration!r}", field="max_acceleration")
        T = max(T, float(np.max(np.sqrt(_PEAK_ACC * dq / amax))))
    return T


def joint_trajectory(q0, q1, duration, dt, arm: ArmDescription = UR5, *, max_acceleration=None):
    """A quintic (minimum-jerk shape) joint move from ``q0`` to ``q1``, at rest at both ends.

    Parameters
    ----------
    q0, q1 : (6,) rad, within the position limits
    duration : s, > 0; refused (InputError, field ``duration``) if a joint's peak speed
        (15/8 Δq / duration) would exceed its limit, or, with ``max_acceleration``,
        a peak acceleration (10/√3 Δq / duration²) would exceed it
    dt : s, sample step (> 0); the last sample is at ``duration`` exactly
    arm : ArmDescription
    max_acceleration : None, or rad/s² (scalar or (6,)); e.g. UR_MOVEJ_DEFAULT_ACCELERATION

    Returns
    -------
    JointTrajectory
    """
    q0, q1 = _q(q0, name="q0"), _q(q1, name="q1")
    lo, hi = arm.position_limits.T
    for name, q in (("q0", q0), ("q1", q1)):
        if ((q < lo) | (q > hi)).any():
            i = int(np.argmax((q < lo) | (q > hi)))
            raise InputError(f"joint {i + 1} ({arm.joint_names[i]}) at {q[i]!r} rad is outside its limits "
                             f"[{lo[i]!r}, {hi[i]!r}]", field=name)
    for name, v in (("duration", duration), ("dt", dt)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                or not math.isfinite(v) or v <= 0:
            raise InputError(f"expected a positive number of seconds, got {v!r}", field=name)
    duration, dt = float(duration), float(dt)
    dq = q1 - q0
    vpeak = _PEAK_VEL * np.abs(dq) / duration
    apeak = _PEAK_ACC * np.abs(dq) / duration ** 2
    over = vpeak > arm.velocity_limits * (1 + 1e-12)
    if over.any():
        i = int(np.argmax(vpeak / arm.velocity_limits))
        raise InputError(
            f"{duration!r} s is too short: joint {i + 1} ({arm.joint_names[i]}) would peak at {vpeak[i]:.4g} rad/s, "
            f"over its {arm.velocity_limits[i]:.4g} rad/s limit; at least "
            f"{minimum_duration(q0, q1, arm, max_acceleration=max_acceleration):.4g} s", field="duration")
    if max_acceleration is not None:
        amax = np.broadcast_to(np.asarray(max_acceleration, float), (_N,))
        if not (np.isfinite(amax).all() and (amax > 0).all()):
            raise InputError(f"expected positive accelerations, got {max_acceleration!r}", field="max_acceleration")
        if (apeak > amax * (1 + 1e-12)).any():
            i = int(np.argmax(apeak / amax))
            raise InputError(
                f"{duration!r} s is too short: joint {i + 1} ({arm.joint_names[i]}) would accelerate at "
                f"{apeak[i]:.4g} rad/s², over {amax[i]:.4g}; at least "
                f"{minimum_duration(q0, q1, arm, max_acceleration=amax):.4g} s", field="duration")
    n = max(1, int(math.ceil(duration / dt - 1e-9)))
    t = np.minimum(np.arange(n + 1) * dt, duration)
    u = t / duration
    s = u ** 3 * (10 - 15 * u + 6 * u * u)
    ds = 30 * u * u * (1 - u) ** 2 / duration
    dds = 60 * u * (1 - u) * (1 - 2 * u) / duration ** 2
    return JointTrajectory(t=t, q=q0 + s[:, None] * dq, qd=ds[:, None] * dq, qdd=dds[:, None] * dq,
                           peak_velocity=vpeak, peak_acceleration=apeak)


# Double-S (jerk-limited trapezoid) profile: jerk ±j while the acceleration ramps, ±a held, a
# cruise at v when the move is long enough (L. Biagiotti, C. Melchiorri, "Trajectory Planning for
# Automatic Machines and Robots", Springer 2008, Sec. 3.4, the case of zero end speeds and
# accelerations). The ramps keep the servo's tracking within the acceleration cap; the fastest
# smooth profile within (v, a, j).

def _double_s_times(D, v, a, j):
    """(Tj, Ta, Tv, peak acceleration): jerk phase, acceleration phase (= deceleration phase) and
    cruise durations (s) of the double-S move over ``D`` > 0 within ``v``, ``a``, ``j``."""
    Tj = a / j
    if v * j < a * a:  # the speed cap is met before the acceleration cap
        Tj = math.sqrt(v / j)
        Ta = 2.0 * Tj
    else:
        Ta = Tj + v / a
    Tv = D / v - Ta
    if Tv >= 0.0:
        return Tj, Ta, Tv, j * Tj
    if D >= 2.0 * a ** 3 / j ** 2:  # no cruise, the acceleration cap reached
        Tj = a / j
        return Tj, 0.5 * Tj + math.sqrt(0.25 * Tj * Tj + D / a), 0.0, a
    Tj = (0.5 * D / j) ** (1.0 / 3.0)  # neither cap reached: jerk phases only
    return Tj, 2.0 * Tj, 0.0, j * Tj


def _double_s_sample(t, Tj, Ta, Tv, A, j):
    """Position, speed, acceleration of the unit-jerk-scaled double-S at times ``t`` (n,)."""
    T = 2.0 * Ta + Tv
    vp = A * (Ta - Tj)

    def start(u):  # the first half of the acceleration phase, u in [0, Ta / 2]
        u = np.asarray(u, dtype=np.float64)
        ramp = u < Tj
        w = np.where(ramp, 0.0, u - Tj)
        s = np.where(ramp, j * u ** 3 / 6.0, j * Tj ** 3 / 6.0 + 0.5 * j * Tj ** 2 * w + 0.5 * A * w * w)
        sd = np.where(ramp, 0.5 * j * u * u, 0.5 * j * Tj ** 2 + A * w)
        sdd = np.where(ramp, j * u, A)
        return s, sd, sdd

    def accel(t):  # the acceleration phase, t in [0, Ta]: point-symmetric about Ta / 2
        first = t <= 0.5 * Ta
        u = np.where(first, t, Ta - t)
        s1, v1, a1 = start(u)
        s = np.where(first, s1, 0.5 * vp * Ta - vp * u + s1)
        return s, np.where(first, v1, vp - v1), a1

    t = np.asarray(t, dtype=np.float64)
    s, sd, sdd = np.empty_like(t), np.empty_like(t), np.empty_like(t)
    a_ph, cruise, d_ph = t <= Ta, (t > Ta) & (t < Ta + Tv), t >= Ta + Tv
    s[a_ph], sd[a_ph], sdd[a_ph] = accel(t[a_ph])
    s[cruise], sd[cruise], sdd[cruise] = 0.5 * vp * Ta + vp * (t[cruise] - Ta), vp, 0.0
    sm, vm, am = accel(T - t[d_ph])
    s_end = vp * Ta + vp * Tv
    s[d_ph], sd[d_ph], sdd[d_ph] = s_end - sm, vm, -am
    return s, sd, sdd


def double_s_duration(q0, q1, *, speed, acceleration, jerk):
    """Duration (s) of the double-S joint move q0 → q1 whose leading joint (the largest |Δq|) meets
    the caps ``speed`` rad/s, ``acceleration`` rad/s², ``jerk`` rad/s³ (scalars, > 0); 0 for no move."""
    D = float(np.max(np.abs(_q(q1, name="q1") - _q(q0, name="q0"))))
    if D == 0.0:
        return 0.0
    Tj, Ta, Tv, _ = _double_s_times(D, float(speed), float(acceleration), float(jerk))
    return 2.0 * Ta + Tv


def double_s_trajectory(q0, q1, dt, *, speed, acceleration, jerk, duration=None):
    """A jerk-limited trapezoidal (double-S) joint move from ``q0`` to ``q1``, at rest at both ends.

    All joints move on one profile scaled by their Δq (a straight line in joint space, as ``movej``),
    so the leading joint meets the caps; a ``duration`` longer than the shortest stretches the
    profile in time (speeds scale by T0/T, accelerations by (T0/T)², jerks by (T0/T)³).

    Parameters
    ----------
    q0, q1 : (6,) rad
    dt : s, sample step (> 0); the last sample is at the duration exactly
    speed, acceleration, jerk : rad/s, rad/s², rad/s³, the caps (scalars, > 0)
    duration : None (the shortest) or s, at least the shortest (refused otherwise: InputError)

    Returns
    -------
    JointTrajectory (peak_velocity, peak_acceleration: (6,) analytic peaks per joint)
    """
    q0, q1 = _q(q0, name="q0"), _q(q1, name="q1")
    for name, x in (("dt", dt), ("speed", speed), ("acceleration", acceleration), ("jerk", jerk)):
        if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)) \
                or not math.isfinite(x) or x <= 0:
            raise InputError(f"expected a positive number, got {x!r}", field=name)
    dq = q1 - q0
    D = float(np.max(np.abs(dq)))
    T0 = double_s_duration(q0, q1, speed=speed, acceleration=acceleration, jerk=jerk)
    T = T0 if duration is None else float(duration)
    if not math.isfinite(T) or T < T0 * (1 - 1e-9) or T <= 0:
        if D == 0.0 and duration is None:
            T = float(dt)
        else:
            raise InputError(f"{duration!r} s is shorter than the shortest double-S move, {T0:.6g} s",
                             field="duration")
    n = max(1, int(math.ceil(T / dt - 1e-9)))
    t = np.minimum(np.arange(n + 1) * float(dt), T)
    if D == 0.0:
        z = np.zeros((n + 1, 6))
        return JointTrajectory(t=t, q=np.repeat(q0[None], n + 1, 0), qd=z, qdd=z.copy(),
                               peak_velocity=np.zeros(6), peak_acceleration=np.zeros(6))
    Tj, Ta, Tv, A = _double_s_times(1.0, speed / D, acceleration / D, jerk / D)  # unit distance
    k = T0 / T  # time stretch
    s, sd, sdd = _double_s_sample(t * k, Tj, Ta, Tv, A, jerk / D)
    s[-1] = 1.0  # exactly at q1
    sd, sdd = sd * k, sdd * k * k
    vp, ap = A * (Ta - Tj) * k, A * k * k
    return JointTrajectory(t=t, q=q0 + s[:, None] * dq, qd=sd[:, None] * dq, qdd=sdd[:, None] * dq,
                           peak_velocity=vp * np.abs(dq), peak_acceleration=ap * np.abs(dq))
