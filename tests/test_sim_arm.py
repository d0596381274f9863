"""Tests of the UR5 cells (``CellOptions(arm="ur5")``): the paper's arm in the four task cells.

The model (the UR5 of ``taskpose.sim.ur5`` with the gripper on its flange),
the program through inverse kinematics and quintic joint moves (speeds and
accelerations measured from the simulated joints), the paper's wrench from
the joint torques against MuJoCo's own contact forces on a known push, a hold
test, and the canonical grasp and gross displacements through Algorithm 1.
The default cell (``arm="slides"``) is tested, unchanged, in ``tests/test_sim.py``.
"""
import math

import numpy as np
import pytest

import taskpose.sim  # noqa: F401  (chooses MUJOCO_GL=egl before mujoco is imported)

mujoco = pytest.importorskip("mujoco")

from taskpose import se3  # noqa: E402
from taskpose.sampling.procedure import grasp_command, run_attempt, teach_marker_grasp  # noqa: E402
from taskpose.setups import Setup  # noqa: E402
from taskpose.sim import make_setup, ur5  # noqa: E402
from taskpose.sim.cell import CB3_CONTROL_RATE, UR5_JOINT_ACCELERATION, CellOptions  # noqa: E402
from taskpose.sim.model import ARMS, T_FLANGE_HAND, build_xml, cell_layout, ur5_base_pose, ur5_home  # noqa: E402
from taskpose.tasks import load_task  # noqa: E402

TASKS = ("task1", "task2", "task3", "task4")
PARTS = {"task1": "motor_cap_1", "task2": "motor_frame", "task3": "motor_cap_2", "task4": "faceplate"}


def _cell(name, **options):
    cell = make_setup(load_task(name), arm="ur5", **options)
    T_marker_grasp = teach_marker_grasp(cell, np.random.default_rng(0))
    return cell, T_marker_grasp


def _trans(z):
    T = np.eye(4)
    T[2, 3] = z
    return T


def _grasp(cell, T_mg, theta, seed=5):
    """Reset, DetectMarker and GraspObject at ``theta`` (the first stages of Algorithm 1)."""
    cell.reset(np.random.default_rng(seed))
    T_cmd = grasp_command(cell.forward_kinematics(), cell.hand_eye, cell.detect_marker(), T_mg, theta)
    return cell.grasp_object(T_cmd)


# --- the model ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", TASKS)
def test_ur5_cell_compiles_with_the_gripper_on_the_flange(name):
    cell = make_setup(load_task(name), arm="ur5", render=False)
    m, d = cell.model, cell.data
    assert isinstance(cell, Setup) and cell.version == "6-ur5-parts2"
    # the UR5's joints, no slides; the hand inside the flange body, carried by gravity compensation
    for n in ur5.UR5.joint_names:
        assert m.joint(f"ur5_{n}_joint").type == mujoco.mjtJoint.mjJNT_HINGE
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "arm_x") == -1
    hand = m.body("hand").id
    assert m.body_parentid[hand] == m.body("ur5_wrist_3_link").id
    for b in ("hand", "finger_l", "finger_r"):
        assert m.body_gravcomp[m.body(b).id] == 1.0
    assert m.nkey == 1 and m.key(0).name == "home"
    np.testing.assert_allclose(m.key("home").qpos[cell.arm.qadr], ur5_home(cell_layout(PARTS[name])))
    # at the home keyframe: the hand 0.3 m above the stand, tool down, nothing touching
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    assert d.ncon == 0
    T = cell.effector_pose()
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-7)  # the key's 9 digits
    np.testing.assert_allclose(T[:3, 3], np.add(cell.layout.stand, (0, 0, 0.30)), atol=1e-7)
    # the controller's forward kinematics (DH, from the joints) is MuJoCo's hand pose
    rng = np.random.default_rng(1)
    for _ in range(5):
        d.qpos[cell.arm.qadr] = ur5_home(cell.layout) + rng.uniform(-0.3, 0.3, 6)
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(cell.forward_kinematics(), cell.effector_pose(), atol=1e-9)
        np.testing.assert_allclose(cell.flange_pose() @ T_FLANGE_HAND, cell.effector_pose(), atol=1e-9)
    np.testing.assert_allclose(cell.arm.T_world_base, ur5_base_pose(cell.layout))
    # the told payload: the gripper's 1.8 kg, below the flange
    assert cell.arm.payload_mass == pytest.approx(m.body_subtreemass[hand])
    assert cell.arm.payload_com[2] > 0.0


def test_default_cell_is_the_slides_arm():
    assert ARMS[0] == "slides" and CellOptions().arm == "slides"
    for part in PARTS.values():
        xml, _ = build_xml(part)
        assert xml == build_xml(part, arm="slides")[0]
        assert "ur5_" not in xml and 'name="arm_x"' in xml
    cell = make_setup(load_task("task1"), render=False)
    assert cell.arm is None and cell.version == "2"
    with pytest.raises(ValueError, match="arm"):
        CellOptions(arm="ur10")


def test_batched_jacobian_and_wrench_are_the_module_functions():
    cell = make_setup(load_task("task2"), arm="ur5", render=False)
    rng = np.random.default_rng(2)
    q = rng.uniform(-math.pi, math.pi, (10, 6))
    J = cell.arm.jacobians(q)
    tm, te = rng.normal(0, 5, (10, 6)), rng.normal(0, 5, (10, 6))
    F = cell.arm.estimate_forces(q, tm, te)
    R = cell.arm.T_world_base[:3, :3]
    for k in range(10):
        np.testing.assert_allclose(J[k], ur5.jacobian(q[k]), atol=1e-12)
        np.testing.assert_allclose(F[k], R @ ur5.external_wrench(ur5.jacobian(q[k]), tm[k], te[k])[:3], atol=1e-6)



def test_batched_steps_are_the_step_by_step_ones():
    """The controller steps held controls in one MuJoCo call between the CB3's readings; with a
    joint trace on it steps one at a time: the same states and readings, bit for bit."""
    runs = []
    for traced in (False, True):
        cell = make_setup(load_task("task1"), arm="ur5", render=False)
        cell.reset(np.random.default_rng(4))
        if traced:
            cell.joint_trace = []
        T = cell.effector_pose()
        peaks = [cell.controller.hold(0.043), cell.move_to(_trans(0.02) @ T, 0.1, settle=0.021),
                 cell.controller.step_jaws(np.linspace(-40.0, 300.0, 13)), cell.controller.hold(0.05)]
        runs.append((peaks, cell.data.qpos.copy(), cell.data.qvel.copy(), cell.controller._last_raw.copy()))
    (p0, q0, v0, f0), (p1, q1, v1, f1) = runs
    assert p0 == p1
    assert np.array_equal(q0, q1) and np.array_equal(v0, v1) and np.array_equal(f0, f1)


# --- the program ---------------------------------------------------------------------------------

@pytest.mark.parametrize("name", TASKS)
def test_canonical_grasp_succeeds(name):
    cell, T_mg = _cell(name)
    a = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(1))
    assert (a.status, a.y) == ("valid", 1), a.reason
    for stage, f in a.forces.items():
        assert 0 <= f <= cell.task.f_max[stage]
    if cell.task.criterion == "install_pose":
        assert a.err_t <= 0.5e-3 and a.err_r <= np.deg2rad(0.5)



@pytest.mark.parametrize("theta_axis, value, stage", [(2, -1.5e-3, "grasp"), (2, 6.0e-3, "install")])
def test_stop_at_force_limit_keeps_the_outcome_and_saves_the_rest_of_the_stage(theta_axis, value, stage):
    """Task 1 beyond its limits (tips crash onto the flange; the part, low in the hand, pressed
    onto its block): the program stopped at the force limit fails for the same reason, the failing
    stage's force over its limit, the stages before it the same, in less simulated time; a success
    is bit-identical."""
    theta = np.zeros(6)
    theta[theta_axis] = value
    runs = {}
    for stop in (False, True):
        cell, T_mg = _cell("task1", render=False, stop_at_force_limit=stop)
        assert (cell.program.stop_forces is not None) == stop
        fail = run_attempt(cell, T_mg, theta, np.random.default_rng(3))
        t_fail = cell.data.time
        ok = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(1))
        runs[stop] = (fail, t_fail, ok, cell.part_pose())
    (f0, t0, ok0, T0), (f1, t1, ok1, T1) = runs[False], runs[True]
    assert (f0.y, f0.reason) == (f1.y, f1.reason) == (0, f"force_over_limit:{stage}")
    assert f1.forces[stage] > load_task("task1").f_max[stage]
    if stage == "install":
        assert f1.forces["grasp"] == f0.forces["grasp"] and f1.forces["carry"] == f0.forces["carry"]
    assert t1 < t0 - 0.3
    assert (ok0.y, ok0.forces, ok0.err_t, ok0.err_r) == (ok1.y, ok1.forces, ok1.err_t, ok1.err_r) and ok1.y == 1
    assert np.array_equal(T0, T1)
    assert make_setup(load_task("task1"), render=False).program.stop_forces is None  # the slides: off


# (task, axis, value in m or deg): far beyond Table 1's limit on one axis
GROSS = [
    ("task1", 2, -1.5e-3),   # finger tips crash onto the flange (limit -1 mm)
    ("task1", 1, 3.0e-3),    # spigot lands beside its bore (limit 1 mm)
    ("task2", 0, 9.0e-3),    # finger lands on the boss (limit 6 mm)
    ("task3", 5, 6.0),       # the cap rests on the pin beside its hole (limit 4 deg)
    ("task4", 2, 30e-3),     # pads above the plate: nothing grasped (limit 17 mm)
]


@pytest.mark.parametrize("name, axis, value", GROSS)
def test_gross_displacement_fails(name, axis, value):
    cell, T_mg = _cell(name, render=False)
    theta = np.zeros(6)
    theta[axis] = value if axis < 3 else np.deg2rad(value)
    limit = cell.task.limits[axis, int(theta[axis] > 0)]
    assert theta[axis] / limit > 1.2
    a = run_attempt(cell, T_mg, theta, np.random.default_rng(3))
    assert a.status == "valid" and a.y == 0, a.reason


@pytest.mark.parametrize("name", ["task1", "task4"])
def test_joint_speeds_and_accelerations_within_the_ur5_limits(name):
    """Measured from the simulated joints over a whole attempt, at the CB3's 8 ms cycle (what its
    encoders report): speed within 180 deg/s, acceleration within the program's cap (+5 % for the
    servo's tracking); at 1 ms, contact transients aside, the same."""
    cell, T_mg = _cell(name, render=False)
    cell.joint_trace = []
    a = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(1))
    assert a.y == 1
    q = np.concatenate([qs for _, qs in cell.joint_trace])
    t = np.concatenate([ts for ts, _ in cell.joint_trace])
    dt = cell.model.opt.timestep
    np.testing.assert_allclose(np.diff(t), dt, atol=1e-9)
    assert len(q) * dt > 3.0  # the whole program was traced
    every = int(round(1 / (CB3_CONTROL_RATE * dt)))
    h = every * dt
    v = np.diff(q[::every], axis=0) / h
    acc = np.diff(v, axis=0) / h
    assert (np.abs(v).max(axis=0) <= ur5.UR5.velocity_limits).all()
    assert np.abs(acc).max() <= 1.05 * UR5_JOINT_ACCELERATION
    assert np.abs(acc).max() > 0.8 * UR5_JOINT_ACCELERATION  # the program does use its cap
    v1 = np.diff(q, axis=0) / dt
    assert (np.abs(v1).max(axis=0) <= ur5.UR5.velocity_limits).all()
    assert np.percentile(np.abs(np.diff(v1, axis=0) / dt), 99.9) <= 1.05 * UR5_JOINT_ACCELERATION
    # and the joint torques stayed within UR's limits (the servos' force range clamps them)
    assert (np.abs(cell.joint_torques()) <= ur5.UR5.torque_limits).all()


def _block_force(cell):
    """MuJoCo's contact force of the block on the part and the gripper (3,) N, world frame."""
    m, d = cell.model, cell.data
    target = m.body("target").id
    held = {m.body(n).id for n in ("part", "hand", "finger_l", "finger_r")}
    F, f6 = np.zeros(3), np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if target in (b1, b2) and (b1 in held or b2 in held):
            mujoco.mj_contactForce(m, d, i, f6)
            f = c.frame.reshape(3, 3).T @ f6[:3]  # on geom2, along the contact frame's normal
            F += f if b2 in held else -f
    return F


@pytest.mark.parametrize("noise", [False, True])
def test_wrench_estimate_matches_the_contact_force_on_a_known_push(noise):
    """The part pressed down onto its block 0.5-2 mm below its seat (the servos yield, the block
    pushes back 30-160 N): the CB3 estimate from the joint torques against MuJoCo's contact forces.
    The estimate is the force the arm exerts, so it reads -N_block + m_part g (the part's weight is
    not in the told payload)."""
    # without noise the model's own error is measured: no per-attempt variation either (the arm's
    # random placement can leave the part sliding on its seat at the end of the settle)
    cell, T_mg = _cell("task2", render=False, force_noise=noise, variation=noise)
    _grasp(cell, T_mg, np.zeros(6))
    seated = cell.T_world_target @ cell.install_goal
    E = se3.invert(cell.T_effector_tcp)
    cell.move_to(_trans(0.05) @ seated @ E, 0.5)
    cell.move_to(_trans(0.004) @ seated @ E, 0.3)
    weight = np.array([0.0, 0.0, 9.81 * float(cell.model.body("part").mass[0])])
    sigma = cell.arm.force_sigma
    assert sigma == pytest.approx(ur5.UR5.force_accuracy / 3)
    for depth in (0.0005, 0.001, 0.002):
        cell.move_to(_trans(-depth) @ seated @ E, 0.3, settle=0.3)
        N = _block_force(cell)
        assert N[2] > 20.0  # a real push
        err = np.abs(cell.wrench() - (-N + weight))
        if noise:  # a sample's noise and the tare's (mean of 6 readings), per axis, at 4 sigma
            assert (err <= 4 * sigma * math.sqrt(1 + 1 / 6)).all(), err
        else:  # the model's own error: 1 % of the push
            assert (err <= 0.01 * np.linalg.norm(N) + 0.1).all(), err


def test_wrench_at_rest_is_tared_and_noise_has_the_stated_spread():
    cell, _ = _cell("task1", render=False, variation=False)
    readings = []
    for seed in range(4):
        cell.reset(np.random.default_rng(seed))
        T_obs = cell.forward_kinematics()
        for _ in range(25):  # one CB3 cycle at a time, standing still at the observation waypoint
            cell.move_to(T_obs, 1 / CB3_CONTROL_RATE)
            readings.append(cell.wrench())
    r = np.array(readings)
    sigma = ur5.UR5.force_accuracy / 3
    assert np.abs(r.mean(axis=0)).max() < 2.0  # the bias (up to +-10 N per axis) is tared away
    assert 0.7 * sigma < r.std(axis=0).mean() < 1.4 * sigma


def test_hold_a_part_grasped_off_is_carried_off():
    """Coulomb friction with noslip at the pads: grasped off about the closing axis (task 2, 1 deg) or
    the vertical (task 1, 2 deg), the part stays that far off in the hand through lift and carry,
    within the pads' compliance (0.1 deg). (Task 2's calibrated finger tips reach its flange from
    about 1.6 deg about the closing axis, so 2 deg there is no longer a clean grasp.)"""
    for name, axis, off in (("task2", 3, 1.0), ("task1", 5, 2.0)):
        cell, T_mg = _cell(name, render=False, variation=False)
        poses = {}
        for deg in (0.0, off):
            theta = np.zeros(6)
            theta[axis] = np.deg2rad(deg)
            out = _grasp(cell, T_mg, theta)
            assert not out.dropped
            after_grasp = se3.invert(cell.effector_pose()) @ cell.part_pose()
            above = _trans(0.05) @ cell.T_world_target @ cell.install_goal @ se3.invert(cell.T_effector_tcp)
            cell.move_to(above, 0.5, settle=0.1)
            after_carry = se3.invert(cell.effector_pose()) @ cell.part_pose()
            poses[deg] = (after_grasp, after_carry)

        def angle(A, B):
            return np.degrees(se3.rotation_error(A[:3, :3], B[:3, :3]))

        (g0, c0), (g2, c2) = poses[0.0], poses[off]
        assert angle(g2, g0) == pytest.approx(off, abs=0.1), name
        assert angle(c2, c0) == pytest.approx(off, abs=0.1), name
        assert angle(c2, g2) < 0.1 and np.linalg.norm(c2[:3, 3] - g2[:3, 3]) < 0.1e-3, name


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_canonical_grasp_succeeds_five_times(name):
    cell, T_mg = _cell(name)
    rng = np.random.default_rng(11)
    for _ in range(5):
        a = run_attempt(cell, T_mg, np.zeros(6), rng)
        assert (a.status, a.y) == ("valid", 1), a.reason
