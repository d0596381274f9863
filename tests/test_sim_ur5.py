"""Tests of the UR5 arm (taskpose.sim.ur5) against independent truth.

Forward kinematics against a product of elementary rotations and translations
written here; inverse kinematics by round trip; the Jacobian against finite
differences; the MJCF fragment against MuJoCo's own kinematics and dynamics
(flange pose, gravity torques by hand, a known push read back through the
joint torques); bad descriptions against their errors.
"""
import math

import numpy as np
import pytest

import taskpose.sim  # noqa: F401  (chooses MUJOCO_GL=egl before mujoco is imported)
from taskpose.errors import InputError
from taskpose.sim import ur5

mujoco = pytest.importorskip("mujoco")

G = 9.81
HOME = np.array([0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0])


# --- independent references ---------------------------------------------------------------------

def _rot(axis, angle):
    c, s = math.cos(angle), math.sin(angle)
    T = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def _trans(axis, dist):
    T = np.eye(4)
    T["xyz".index(axis), 3] = dist
    return T


# UR5 (CB3) DH values as printed in the UR5/CB3 manual, typed here again (not read from the module)
_D = (0.089159, 0, 0, 0.10915, 0.09465, 0.0823)
_A = (0, -0.425, -0.39225, 0, 0, 0)
_ALPHA = (math.pi / 2, 0, 0, math.pi / 2, -math.pi / 2, 0)


def _fk_brute(q, upto=6):
    """Frame ``upto`` by the elementary product Rz(θ) Tz(d) Tx(a) Rx(α), link by link."""
    T = np.eye(4)
    for i in range(upto):
        T = T @ _rot("z", q[i]) @ _trans("z", _D[i]) @ _trans("x", _A[i]) @ _rot("x", _ALPHA[i])
    return T


def _world_xml(frag, gravity=True, extra=""):
    g = "" if gravity else ' gravity="0 0 0"'
    return f"""<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"{g}/>
  <worldbody>
{frag.body}
  </worldbody>
  <contact>{frag.contact}</contact>
  <actuator>{frag.actuator}</actuator>
  <sensor>{frag.sensor}{extra}</sensor>
</mujoco>"""


@pytest.fixture(scope="module")
def frag():
    return ur5.arm_mjcf()


@pytest.fixture(scope="module")
def model(frag):
    return mujoco.MjModel.from_xml_string(_world_xml(frag))


def _random_q(rng, n):
    return rng.uniform(-math.pi, math.pi, size=(n, 6))


# --- published values ---------------------------------------------------------------------------

def test_parameters_are_the_published_ur5():
    arm = ur5.UR5
    np.testing.assert_allclose(arm.dh[:, 2], _D)
    np.testing.assert_allclose(arm.dh[:, 1], _A)
    np.testing.assert_allclose(arm.dh[:, 3], _ALPHA)
    np.testing.assert_allclose(arm.dh[:, 0], 0)
    np.testing.assert_allclose(arm.masses, [3.7, 8.393, 2.33, 1.219, 1.219, 0.1879])
    np.testing.assert_allclose(arm.coms[1], [0.2125, 0, 0.11336])
    np.testing.assert_allclose(arm.position_limits, [[-2 * math.pi, 2 * math.pi]] * 6)
    np.testing.assert_allclose(arm.velocity_limits, math.pi)  # 180°/s
    np.testing.assert_allclose(arm.torque_limits, [150, 150, 150, 28, 28, 28])
    assert arm.repeatability == pytest.approx(1e-4)
    assert ur5.UR5_PARAMETERS["force_accuracy"] == arm.force_accuracy


# --- kinematics ---------------------------------------------------------------------------------

def test_forward_kinematics_matches_elementary_product():
    rng = np.random.default_rng(1)
    for q in _random_q(rng, 50):
        np.testing.assert_allclose(ur5.forward_kinematics(q), _fk_brute(q), atol=1e-12)
        frames = ur5.link_transforms(q)
        for i in range(7):
            np.testing.assert_allclose(frames[i], _fk_brute(q, i), atol=1e-12)


def test_forward_kinematics_at_zero_is_the_stretched_arm():
    # q = 0: arm along -x, flange at x = a2 + a3, y = -(d4 + d6), z = d1 - d5, z6 along -y
    T = ur5.forward_kinematics(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [-0.81725, -0.19145, -0.005491], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, -1, 0], atol=1e-12)


def test_inverse_kinematics_round_trip():
    rng = np.random.default_rng(2)
    for q in _random_q(rng, 200):
        T = ur5.forward_kinematics(q)
        sols = ur5.inverse_kinematics(T)
        assert 1 <= len(sols) <= 8
        for s in sols:
            np.testing.assert_allclose(ur5.forward_kinematics(s), T, atol=1e-9)
        # the generating configuration is among them, and q_near picks it out
        assert np.min(np.abs(ur5._wrap(sols - q)).max(axis=1)) < 1e-8
        np.testing.assert_allclose(ur5.inverse_kinematics(T, q_near=q), q, atol=1e-8)


def test_inverse_kinematics_eight_solutions_in_general_position():
    T = ur5.forward_kinematics([0.3, -1.2, 1.4, -1.6, -1.2, 0.5])
    sols = ur5.inverse_kinematics(T)
    assert len(sols) == 8
    assert len({tuple(np.round(s, 6)) for s in sols}) == 8


def test_inverse_kinematics_q_near_follows_2pi_copies():
    q = np.array([0.3, -1.2, 1.4, -1.6, -1.2, 0.5]) + 2 * math.pi * np.array([-1, 0, 0, 1, 0, -1])
    assert (np.abs(q) <= 2 * math.pi).all()
    out = ur5.inverse_kinematics(ur5.forward_kinematics(q), q_near=q)
    np.testing.assert_allclose(out, q, atol=1e-8)
    # a q_near outside the ±2π limits still gets a solution within them
    far = q + 2 * math.pi * np.array([-1, 0, 0, 1, 0, -1])
    out = ur5.inverse_kinematics(ur5.forward_kinematics(q), q_near=far)
    assert (np.abs(out) <= 2 * math.pi).all()
    np.testing.assert_allclose(ur5.forward_kinematics(out), ur5.forward_kinematics(q), atol=1e-9)


def test_inverse_kinematics_singular_wrist():
    q = np.array([0.2, -1.0, 1.2, -0.5, 0.0, 0.7])  # θ5 = 0: θ4 and θ6 about one axis
    T = ur5.forward_kinematics(q)
    out = ur5.inverse_kinematics(T, q_near=q)
    np.testing.assert_allclose(ur5.forward_kinematics(out), T, atol=1e-9)


@pytest.mark.parametrize("p", [(1.2, 0.0, 0.3), (0.0, 0.0, 1.3), (0.01, 0.02, 0.1)])
def test_inverse_kinematics_unreachable(p):
    T = np.eye(4)
    T[:3, 3] = p
    with pytest.raises(ur5.UnreachablePoseError, match="T_base_flange"):
        ur5.inverse_kinematics(T)


def test_inverse_kinematics_refuses_non_rigid():
    T = ur5.forward_kinematics(HOME)
    T[:3, :3] *= 1.1
    with pytest.raises(InputError, match="rigid"):
        ur5.inverse_kinematics(T)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    h = 1e-6
    for q in _random_q(rng, 20):
        J = ur5.jacobian(q)
        T0 = ur5.forward_kinematics(q)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            Tp, Tm = ur5.forward_kinematics(q + dq), ur5.forward_kinematics(q - dq)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T  # skew(ω)
            w = np.array([dR[2, 1], dR[0, 2], dR[1, 0]])
            np.testing.assert_allclose(J[:3, i], v, atol=1e-8)
            np.testing.assert_allclose(J[3:, i], w, atol=1e-8)


# --- the MJCF -----------------------------------------------------------------------------------

def test_mjcf_compiles_with_names_limits_and_masses(frag, model):
    assert model.nq == model.nv == model.nu == 6
    for name in frag.joint_names + frag.actuator_names + frag.sensor_names + frag.body_names:
        assert name.startswith("ur5_")
    for i, name in enumerate(frag.joint_names):
        j = model.joint(name)
        np.testing.assert_allclose(j.range, ur5.UR5.position_limits[i])
        np.testing.assert_allclose(model.jnt_actfrcrange[j.id], [-ur5.UR5.torque_limits[i], ur5.UR5.torque_limits[i]])
        np.testing.assert_allclose(model.actuator(frag.actuator_names[i]).ctrlrange, ur5.UR5.position_limits[i])
    masses = [model.body(b).mass[0] for b in frag.body_names[1:]]
    np.testing.assert_allclose(masses, ur5.UR5.masses)
    assert model.site(frag.site_name).id >= 0
    other = ur5.arm_mjcf(name_prefix="left_")
    assert "left_tool0" == other.site_name and "ur5_" not in other.body


def test_mjcf_flange_matches_forward_kinematics(frag, model):
    data = mujoco.MjData(model)
    site = model.site(frag.site_name).id
    rng = np.random.default_rng(4)
    for q in rng.uniform(-2 * math.pi, 2 * math.pi, size=(50, 6)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        T = ur5.forward_kinematics(q)
        np.testing.assert_allclose(data.site_xpos[site], T[:3, 3], atol=1e-9)
        np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3), T[:3, :3], atol=1e-9)
        # every link body at its DH frame, so the published COMs land where they should
        for i, b in enumerate(frag.body_names[1:]):
            np.testing.assert_allclose(data.xpos[model.body(b).id], _fk_brute(q, i + 1)[:3, 3], atol=1e-9)


def test_mjcf_base_pose_moves_the_arm():
    frag = ur5.arm_mjcf(base_pos=(0.1, -0.2, 0.75), base_quat=(0, 0, 0, 1))  # 180° about z
    model = mujoco.MjModel.from_xml_string(_world_xml(frag))
    data = mujoco.MjData(model)
    data.qpos[:] = HOME
    mujoco.mj_kinematics(model, data)
    T_world_base = _rot("z", math.pi)
    T_world_base[:3, 3] = (0.1, -0.2, 0.75)
    T = T_world_base @ ur5.forward_kinematics(HOME)
    np.testing.assert_allclose(data.site_xpos[model.site(frag.site_name).id], T[:3, 3], atol=1e-9)


def test_mjcf_no_self_contact_at_usual_poses(model):
    data = mujoco.MjData(model)
    for q in (np.zeros(6), HOME, [0.4, -1.2, 1.6, -1.97, -1.57, 0.3]):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        assert data.ncon == 0, q


def _stretched_torque_by_hand(q, joint):
    """Holding torque about ``joint`` (index into q): Σ m g x, x the COM's lever arm, for a
    horizontal joint axis along ±y; COMs placed by the brute-force FK."""
    frames = [_fk_brute(q, i + 1) for i in range(6)]
    axis_T = _fk_brute(q, joint)
    axis, origin = axis_T[:3, 2], axis_T[:3, 3]
    tau = 0.0
    for k in range(joint, 6):
        c = frames[k][:3, :3] @ ur5.UR5.coms[k] + frames[k][:3, 3]
        gravity_torque = axis @ np.cross(c - origin, [0, 0, -ur5.UR5.masses[k] * G])
        tau -= gravity_torque
    return tau


def test_gravity_torques_stretched_horizontal(model):
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0  # stretched along -x, joint 2 and 3 axes along -y
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    bias = data.qfrc_bias.copy()
    # by hand: shoulder axis z1 = (0, -1, 0), so τ2 = Σ_{links 2..6} m g (x_com - x_shoulder)
    frames = [_fk_brute(np.zeros(6), i + 1) for i in range(6)]
    x_sh = frames[0][0, 3]
    hand2 = sum(ur5.UR5.masses[k] * G * ((frames[k][:3, :3] @ ur5.UR5.coms[k])[0] + frames[k][0, 3] - x_sh)
                for k in range(1, 6))
    assert bias[1] == pytest.approx(hand2, rel=1e-9)
    assert hand2 < -40  # ~ -55 N m: the arm's weight far out along -x, within the 150 N m joint
    assert bias[2] == pytest.approx(_stretched_torque_by_hand(np.zeros(6), 2), rel=1e-9)
    assert bias[0] == pytest.approx(0.0, abs=1e-9)  # vertical axis: gravity does no work
    # the servo's feed-forward carries exactly this torque
    np.testing.assert_allclose(data.qfrc_gravcomp, bias, atol=1e-9)


def test_holds_position_under_gravity(frag, model):
    data = mujoco.MjData(model)
    q0 = np.array([0.4, -1.2, 1.6, -1.97, -1.57, 0.3])
    data.qpos[:] = q0
    data.ctrl[:] = q0
    for _ in range(500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos, q0, atol=1e-9)
    sens = np.array([data.sensor(n).data[0] for n in frag.sensor_names])
    np.testing.assert_allclose(sens, data.qfrc_bias, atol=1e-6)


def test_known_push_recovered_by_external_wrench(frag, model):
    data = mujoco.MjData(model)
    q0 = np.array([0.4, -1.2, 1.6, -1.97, -1.57, 0.3])
    data.qpos[:] = q0
    data.ctrl[:] = q0
    for _ in range(200):
        mujoco.mj_step(model, data)
    flange = model.body(frag.body_names[-1]).id
    site = model.site(frag.site_name).id
    push = np.array([12.0, -8.0, 20.0])
    for _ in range(1500):  # the servo settles under the push (about 0.2 s)
        # a force through the flange origin: xfrc_applied acts at the body's COM, so add its moment
        data.xfrc_applied[flange, :3] = push
        data.xfrc_applied[flange, 3:] = np.cross(data.site_xpos[site] - data.xipos[flange], push)
        mujoco.mj_step(model, data)
    assert np.abs(data.qvel).max() < 1e-6
    q = data.qpos.copy()
    assert 1e-6 < np.abs(q - q0).max() < 5e-3  # the servo yields a little, as a real one does
    tau_measured = np.array([data.sensor(n).data[0] for n in frag.sensor_names])
    # expected torques: the model's, standing still at the measured q, without the push
    ref = mujoco.MjData(model)
    ref.qpos[:] = q
    mujoco.mj_inverse(model, ref)
    tau_expected = ref.qfrc_inverse.copy()
    F = ur5.external_wrench(ur5.jacobian(q), tau_measured, tau_expected)
    np.testing.assert_allclose(F[:3], -push, atol=0.02)  # the arm pushes back: F = -push
    np.testing.assert_allclose(F[3:], 0.0, atol=0.005)
    # and the Jacobian is MuJoCo's at the flange
    jp, jr = np.zeros((3, 6)), np.zeros((3, 6))
    mujoco.mj_jacSite(model, data, jp, jr, site)
    np.testing.assert_allclose(np.vstack([jp, jr]), ur5.jacobian(q), atol=1e-9)


def test_servo_tracks_a_trajectory_with_feed_forward(frag, model):
    kp, kv = ur5.servo_gains()
    q0 = np.array([0.4, -1.2, 1.6, -1.97, -1.57, 0.3])
    q1 = q0 + np.array([1.0, 0.4, -0.6, 0.3, 0.5, -0.8])
    T = ur5.minimum_duration(q0, q1, max_acceleration=ur5.UR_MOVEJ_DEFAULT_ACCELERATION)
    traj = ur5.joint_trajectory(q0, q1, T, model.opt.timestep, max_acceleration=ur5.UR_MOVEJ_DEFAULT_ACCELERATION)
    ctrl = ur5.servo_target(traj.q, traj.qd, kp, kv)
    errors = {}
    for name, c in (("plain", traj.q), ("feed-forward", ctrl)):
        data = mujoco.MjData(model)
        data.qpos[:] = q0
        err = 0.0
        for k in range(1, len(traj.t)):
            data.ctrl[:] = c[k]
            mujoco.mj_step(model, data)
            err = max(err, np.abs(data.qpos - traj.q[k]).max())
        errors[name] = err
        torque = np.array([data.sensor(n).data[0] for n in frag.sensor_names])
        assert (np.abs(torque) <= ur5.UR5.torque_limits).all()
    assert errors["feed-forward"] < 0.2 * errors["plain"]
    assert errors["feed-forward"] < 5e-3


def test_external_wrench_least_squares():
    q = np.array([0.4, -1.2, 1.6, -1.97, -1.57, 0.3])
    J = ur5.jacobian(q)
    F = np.array([3.0, -4.0, 5.0, 0.2, -0.1, 0.3])
    tau_e = np.array([1.0, -50.0, 20.0, 2.0, 0.5, 0.0])
    np.testing.assert_allclose(ur5.external_wrench(J, tau_e + J.T @ F, tau_e), F, atol=1e-9)
    with pytest.raises(InputError, match="tau_measured"):
        ur5.external_wrench(J, np.zeros(5), tau_e)
    with pytest.raises(InputError, match="jacobian"):
        ur5.external_wrench(J[:3], np.zeros(6), tau_e)


def test_servo_gains_from_natural_frequency():
    kp, kv = ur5.servo_gains(natural_frequency_hz=10.0, damping_ratio=1.0, payload_mass=0.0)
    w = 2 * math.pi * 10.0
    inertia = kp / w ** 2
    np.testing.assert_allclose(kv, 2 * inertia * w)
    # wrist 3 at the stretched pose: its own axial inertia plus armature, nothing else beyond it
    assert inertia[5] == pytest.approx(ur5.UR5.armature[5] + ur5.UR5.inertias[5][2, 2], rel=1e-9)
    # the shoulder carries more than the elbow, the elbow more than the wrists
    assert inertia[1] > inertia[2] > inertia[3]
    with pytest.raises(InputError, match="natural_frequency_hz"):
        ur5.servo_gains(natural_frequency_hz=0.0)


# --- trajectories -------------------------------------------------------------------------------

def test_joint_trajectory_is_smooth_and_within_limits():
    q0, q1 = HOME, HOME + np.array([0.8, -0.3, 0.5, 0.2, -1.0, 2.0])
    T = ur5.minimum_duration(q0, q1)
    assert T == pytest.approx(15 / 8 * 2.0 / math.pi)  # wrist 3 moves 2 rad at 180°/s
    traj = ur5.joint_trajectory(q0, q1, 1.2 * T, 0.001)
    np.testing.assert_allclose(traj.q[0], q0)
    np.testing.assert_allclose(traj.q[-1], q1, atol=1e-12)
    assert traj.t[-1] == pytest.approx(1.2 * T)
    np.testing.assert_allclose(traj.qd[[0, -1]], 0, atol=1e-9)
    np.testing.assert_allclose(traj.qdd[[0, -1]], 0, atol=1e-6)
    assert (np.abs(traj.qd) <= ur5.UR5.velocity_limits + 1e-12).all()
    # the derivatives are those of q (finite differences)
    np.testing.assert_allclose(np.gradient(traj.q, traj.t, axis=0)[1:-1], traj.qd[1:-1], atol=1e-5)
    np.testing.assert_allclose(np.abs(traj.qd).max(axis=0), traj.peak_velocity, rtol=1e-5)



@pytest.mark.parametrize("D, case", [(3.0, "cruise"), (0.13, "acceleration"), (0.001, "jerk")])
def test_double_s_duration_and_peaks_are_the_analytic_ones(D, case):
    """The jerk-limited trapezoid against its closed forms: with a cruise T = D/v + v/a + a/j; with
    the acceleration cap reached but no cruise T = a/j + sqrt((a/j)² + 4D/a); for a short move
    (jerk phases only) T = 4 (D / 2j)^(1/3). Peaks at the caps, derivatives those of q."""
    v, a, j = math.pi, 5.0, 150.0
    dq = np.array([D, -0.5 * D, 0.25 * D, 0.0, 0.1 * D, 0.0])
    T = ur5.double_s_duration(HOME, HOME + dq, speed=v, acceleration=a, jerk=j)
    expected = {"cruise": D / v + v / a + a / j, "acceleration": a / j + math.sqrt((a / j) ** 2 + 4 * D / a),
                "jerk": 4 * (D / (2 * j)) ** (1 / 3)}[case]
    assert T == pytest.approx(expected, rel=1e-12)
    assert T >= max(D / v, 2 * math.sqrt(D / a))  # never faster than the bang-bang bound
    dt = 1e-4
    traj = ur5.double_s_trajectory(HOME, HOME + dq, dt, speed=v, acceleration=a, jerk=j)
    assert traj.t[-1] == pytest.approx(T, abs=1e-15 + dt)
    np.testing.assert_allclose(traj.q[[0, -1]], [HOME, HOME + dq], atol=1e-13)
    np.testing.assert_allclose(traj.qd[[0, -1]], 0, atol=1e-9)
    peak_a = {"cruise": a, "acceleration": a, "jerk": j * (D / (2 * j)) ** (1 / 3)}[case]
    assert np.abs(traj.qdd[:, 0]).max() == pytest.approx(peak_a, abs=j * dt)  # sampled
    assert traj.peak_acceleration[0] == pytest.approx(peak_a, rel=1e-9)
    assert np.abs(traj.qd[:, 0]).max() <= v * (1 + 1e-12)
    if case == "cruise":
        assert np.abs(traj.qd[:, 0]).max() == pytest.approx(v, rel=1e-12)
    # the other joints on the same profile, scaled by their share of the move
    np.testing.assert_allclose(traj.qdd[:, 1], -0.5 * traj.qdd[:, 0], atol=1e-12)
    # the derivatives are those of q; the jerk stays within its cap
    np.testing.assert_allclose(np.gradient(traj.q[:, 0], traj.t)[2:-2], traj.qd[2:-2, 0], atol=1e-6 * max(1.0, v))
    np.testing.assert_allclose(np.gradient(traj.qd[:, 0], traj.t)[2:-2], traj.qdd[2:-2, 0], atol=j * dt * 1.01)
    assert np.abs(np.diff(traj.qdd[:, 0])).max() <= j * dt * (1 + 1e-9)
    # stretched to twice the duration: speeds halve, accelerations quarter
    slow = ur5.double_s_trajectory(HOME, HOME + dq, dt, speed=v, acceleration=a, jerk=j, duration=2 * T)
    assert np.abs(slow.qdd[:, 0]).max() == pytest.approx(peak_a / 4, abs=j * dt / 8)
    with pytest.raises(InputError, match="duration"):
        ur5.double_s_trajectory(HOME, HOME + dq, dt, speed=v, acceleration=a, jerk=j, duration=0.9 * T)
    with pytest.raises(InputError, match="jerk"):
        ur5.double_s_trajectory(HOME, HOME + dq, dt, speed=v, acceleration=a, jerk=0.0)


def test_joint_trajectory_refuses_too_fast():
    q0, q1 = HOME, HOME + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0])
    T = ur5.minimum_duration(q0, q1)
    with pytest.raises(InputError, match="duration") as e:
        ur5.joint_trajectory(q0, q1, 0.9 * T, 0.001)
    assert "wrist_3" in str(e.value)
    ur5.joint_trajectory(q0, q1, T, 0.001)  # exactly at the limit is allowed
    Ta = ur5.minimum_duration(q0, q1, max_acceleration=ur5.UR_MOVEJ_DEFAULT_ACCELERATION)
    assert Ta > T
    with pytest.raises(InputError, match="accelerate"):
        ur5.joint_trajectory(q0, q1, 0.95 * Ta, 0.001, max_acceleration=ur5.UR_MOVEJ_DEFAULT_ACCELERATION)
    with pytest.raises(InputError, match="q1"):
        ur5.joint_trajectory(q0, np.full(6, 7.0), 10.0, 0.001)
    with pytest.raises(InputError, match="dt"):
        ur5.joint_trajectory(q0, q1, 10.0, 0.0)


# --- bad descriptions ---------------------------------------------------------------------------

def _params(**changes):
    p = dict(ur5.UR5_PARAMETERS)
    p.update(changes)
    return p


def _limits_without(i):
    rows = [list(r) for r in ur5.UR5_PARAMETERS["position_limits"]]
    rows[i] = None
    return rows


@pytest.mark.parametrize("changes, field, text", [
    ({"masses": (3.7, 0.0, 2.33, 1.219, 1.219, 0.1879)}, "masses", "shoulder_lift"),
    ({"masses": (3.7, -1.0, 2.33, 1.219, 1.219, 0.1879)}, "masses", "not > 0"),
    ({"masses": (3.7, 8.393, 2.33)}, "masses", "shape"),
    ({"position_limits": _limits_without(2)}, "position_limits", "elbow"),
    ({"position_limits": [(1.0, -1.0)] + [(-6.0, 6.0)] * 5}, "position_limits", "lower"),
    ({"position_limits": [(-6.0, 6.0)] * 5}, "position_limits", "6 joints"),
    ({"dh": [(0.0, 0.0, 0.1, 0.0)] * 5}, "dh", "shape"),
    ({"dh": [(0.0, float("nan"), 0.1, 0.0)] * 6}, "dh", "non-finite"),
    ({"coms": [(0.0, 0.0, float("inf"))] * 6}, "coms", "non-finite"),
    ({"velocity_limits": (3.14,) * 5 + (0.0,)}, "velocity_limits", "wrist_3"),
    ({"torque_limits": (150.0,) * 6 + (28.0,)}, "torque_limits", "shape"),
    ({"inertias": [np.diag([1.0, 1.0, 3.0])] * 6}, "inertias", "triangle"),
    ({"armature": (-0.1,) * 6}, "armature", ">= 0"),
    ({"force_accuracy": float("nan")}, "force_accuracy", "finite"),
    ({"joint_names": ("a", "b", "c", "d", "e", "e")}, "joint_names", "distinct"),
])
def test_bad_description_names_the_parameter(changes, field, text):
    with pytest.raises(InputError, match=text) as e:
        ur5.ArmDescription(**_params(**changes))
    assert e.value.field == field


@pytest.mark.parametrize("missing", ["masses", "position_limits", "dh", "torque_limits", "repeatability"])
def test_missing_parameter(missing):
    p = _params()
    del p[missing]
    with pytest.raises(InputError, match="missing") as e:
        ur5.ArmDescription(**p)
    assert e.value.field == missing


def test_description_is_read_only():
    with pytest.raises(ValueError):
        ur5.UR5.masses[0] = 1.0
    with pytest.raises(Exception):
        ur5.UR5.name = "other"


def test_inverse_kinematics_needs_ur_geometry():
    dh = np.array(ur5.UR5_PARAMETERS["dh"])
    dh[1, 2] = 0.05  # an offset d2 the closed form does not handle
    arm = ur5.ArmDescription(**_params(dh=dh))
    with pytest.raises(InputError, match="UR geometry") as e:
        ur5.inverse_kinematics(ur5.forward_kinematics(HOME, arm), arm)
    assert e.value.field == "dh"
