"""Tests of the MuJoCo cells (taskpose.sim): a few simulated attempts per task.

The cells run with their rendered camera and ArUco detection where the marker
matters (canonical grasps, marker noise, task 4's verdict); the failure-reason
checks use the exact marker pose (``render=False``) to stay fast. The cells vary
per attempt (friction, grip force, start pose, repeatability): the expected
outcomes below hold for any draw. Longer statistics live in
``benchmarks/bench_sampling.py`` and the slow tests.
"""
import numpy as np
import pytest

import taskpose.sim  # noqa: F401  (chooses MUJOCO_GL=egl before mujoco is imported)

mujoco = pytest.importorskip("mujoco")

from taskpose import se3  # noqa: E402
from taskpose.parts import part_spec  # noqa: E402
from taskpose.parts.fixtures import block_spec  # noqa: E402
from taskpose.sampling.procedure import attempt, run_attempt, teach_marker_grasp  # noqa: E402
from taskpose.setups import Setup  # noqa: E402
from taskpose.sim import make_setup  # noqa: E402
from taskpose.tasks import load_task  # noqa: E402

TASKS = ("task1", "task2", "task3", "task4")


def _cell(name, **options):
    cell = make_setup(load_task(name), **options)
    T_marker_grasp = teach_marker_grasp(cell, np.random.default_rng(0))
    return cell, T_marker_grasp


@pytest.mark.parametrize("name", TASKS)
def test_canonical_grasp_succeeds_with_marker(name):
    cell, T_mg = _cell(name)
    assert isinstance(cell, Setup)
    for seed in (1, 2):
        a = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(seed))
        assert (a.status, a.y) == ("valid", 1), a.reason
        for stage, f in a.forces.items():
            assert 0 <= f <= cell.task.f_max[stage]
        if cell.task.criterion == "install_pose":
            assert a.err_t <= 0.5e-3 and a.err_r <= np.deg2rad(0.5)


# (task, axis, value in m or deg, expected reason): grossly displaced grasps fail for the right reason
GROSS = [
    ("task1", 2, -1.5e-3, "force_over_limit:grasp"),     # finger tips crash onto the flange
    ("task1", 1, 1.5e-3, "force_over_limit:install"),    # spigot lands beside its bore
    ("task1", 2, 6.0e-3, "force_over_limit:install"),    # flange pushed onto the block before release
    ("task2", 0, 9.0e-3, "force_over_limit:grasp"),      # finger lands on the boss (beyond the stroke)
    ("task3", 5, 6.0, "pose_off"),                       # the cap rests on the pin beside its hole
    ("task4", 2, 20e-3, "dropped"),                      # pads above the plate: nothing grasped
]


@pytest.mark.parametrize("name, axis, value, reason", GROSS)
def test_gross_displacement_fails_for_the_right_reason(name, axis, value, reason):
    cell, T_mg = _cell(name, render=False)
    theta = np.zeros(6)
    theta[axis] = value if axis < 3 else np.deg2rad(value)
    a = run_attempt(cell, T_mg, theta, np.random.default_rng(3))
    assert a.status == "valid" and a.y == 0
    assert a.reason == reason


def test_task4_off_centre_drop_misses_the_container():
    cell, T_mg = _cell("task4", render=False)
    theta = np.array([0.0, 0.0, 0.0, 0.0, 0.0, np.deg2rad(14.0)])
    a = run_attempt(cell, T_mg, theta, np.random.default_rng(3))
    assert a.y == 0


def test_nan_state_is_a_fault_and_the_next_attempt_runs():
    cell, T_mg = _cell("task1", render=False)
    arm = cell.controller
    step = arm.step

    def exploding(q, jaw):
        cell.data.qvel[0] = np.nan  # what a blown-up integration leaves
        return step(q, jaw)

    arm.step = exploding
    a = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(4))
    assert a.status == "invalid" and a.reason == "fault:nan_state"
    arm.step = step
    b = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(4))
    assert (b.status, b.y) == ("valid", 1)


def test_transform_chain_closes_without_noise():
    """FK . hand-eye . marker . taught offset = the true canonical grasp, to 1e-9, for any start pose."""
    cell, T_mg = _cell("task2", render=False)
    for seed in (5, 6, 7):
        cell.reset(np.random.default_rng(seed))
        T_world_grasp = cell.forward_kinematics() @ cell.hand_eye @ cell.detect_marker() @ T_mg
        truth = cell.part_pose() @ cell.task.T_model_grasp
        assert np.abs(T_world_grasp - truth).max() < 1e-9
    # the installed pose of a part placed exactly at the goal is the goal
    cell.physics.set_part_pose(cell.T_world_target @ cell.install_goal)
    cell.physics.forward()
    assert np.abs(cell.installed_pose() - cell.install_goal).max() < 1e-9


def test_marker_noise_below_a_fifth_of_task1_limits():
    """Rendered and detected marker pose against the true one (Task 1: +-1 mm, +-0.5 deg)."""
    cell = make_setup(load_task("task1"))
    errs = []
    for seed in range(6):
        cell.reset(np.random.default_rng(seed))
        T = cell.detect_marker()
        truth = se3.invert(cell.forward_kinematics() @ cell.hand_eye) @ cell.part_pose() @ cell.T_model_marker
        E = se3.invert(truth) @ T
        errs.append((np.linalg.norm(E[:3, 3]), se3.rotation_error(T[:3, :3], truth[:3, :3])))
    errs = np.array(errs)
    # the spread (what the taught offset cannot absorb) and the absolute error
    assert errs[:, 0].max() < 0.2e-3
    assert np.degrees(errs[:, 1]).max() < 0.1


def test_holes_collide_at_their_clearance():
    """The part displaced sideways on its block: no pin contact within the clearance, contact beyond."""
    cell, _ = _cell("task1", render=False)
    m, d = cell.model, cell.data
    s, b = part_spec("motor_cap_1"), block_spec("motor_cap_1")
    clearance = s.hole_r - b.pin_r
    pin = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("target").id
           and (m.geom_contype[g] & 2)]
    part = set(cell.physics.part_geoms)

    def touches(dy):
        T = cell.T_world_target @ cell.install_goal
        T[:3, 3] += [0.0, dy, 0.0005]  # just above the seat, pin in the hole
        cell.physics.set_part_pose(T)
        cell.physics.forward()
        return any((c.geom1 in pin and c.geom2 in part) or (c.geom2 in pin and c.geom1 in part)
                   for c in d.contact[:d.ncon])

    # within the clearance the pin stands free in its hole; beyond it, it touches the hole's wall
    assert not touches(0.5 * min(clearance, b.bore_clearance))
    assert touches(clearance + 0.05e-3)


def test_same_seed_same_attempt_and_the_cell_varies_between_attempts():
    """Per-attempt variation comes from the attempt's own stream: same (seed, index), same attempt."""
    cell, T_mg = _cell("task3", render=False)
    theta = np.array([0.002, -0.002, 0.001, 0.0, 0.005, 0.03])
    a = attempt(cell, T_mg, seed=9, index=4, theta=theta)
    friction_a = cell.physics.pad_friction()
    b = attempt(cell, T_mg, seed=9, index=5, theta=theta)
    friction_b = cell.physics.pad_friction()
    again = attempt(cell, T_mg, seed=9, index=4, theta=theta)
    assert (again.y, again.reason, again.diag, again.forces) == (a.y, a.reason, a.diag, a.forces)
    np.testing.assert_array_equal(cell.physics.pad_friction(), friction_a)
    # another attempt, another cell: the pads' friction within 1.0 +- 15 %, and not the same
    assert not np.array_equal(friction_a, friction_b)
    assert np.all(np.abs(np.r_[friction_a, friction_b] - 1.0) <= 0.15 + 1e-12)
    assert a.forces != b.forces


def test_without_variation_the_cell_is_deterministic():
    cell, T_mg = _cell("task1", render=False, variation=False)
    a, b = (run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(s)) for s in (1, 2))
    assert a.forces == b.forces and a.y == b.y == 1
    np.testing.assert_array_equal(cell.model.geom_friction, cell.physics.nominal_friction)


def test_task4_is_judged_from_the_marker_not_the_true_pose():
    """Algorithm 1's SuccessfulInstall uses the camera: a marker read 30 mm off fails the attempt,
    though the plate truly lies in the container (the log's diag says so)."""
    cell, T_mg = _cell("task4")
    a = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(1))
    assert (a.y, a.diag) == (1, "true_inside=1")
    detect = cell.observe_marker
    calls = []

    def off_at_the_end():
        T = detect()
        calls.append(1)
        if len(calls) == 2 and T is not None:  # the second reading: the plate in the container
            T = T.copy()
            T[0, 3] += 0.03
        return T

    cell.observe_marker = off_at_the_end
    b = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(1))
    assert len(calls) == 2
    assert (b.y, b.reason, b.diag) == (0, "not_in_container", "true_inside=1")


def test_install_pose_tasks_log_the_true_errors():
    cell, T_mg = _cell("task2")
    a = run_attempt(cell, T_mg, np.zeros(6), np.random.default_rng(2))
    true = dict(item.split("=") for item in a.diag.split(";"))
    assert float(true["true_err_t"]) < 0.5e-3 and float(true["true_err_r"]) < np.deg2rad(0.5)
    # the marker's measurement and the truth agree to the marker's noise
    assert abs(float(true["true_err_t"]) - a.err_t) < 0.3e-3


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_canonical_always_succeeds_and_every_single_axis_limit_fails(name):
    """The paper's tuning (Sec. 4): 100/100 at the canonical grasp, success below 5 % at each
    single-axis limit of Table 1 (here 0 of 5 at each of the 12, with the cell's variation)."""
    cell, T_mg = _cell(name)
    rng = np.random.default_rng(11)
    for _ in range(100):
        a = run_attempt(cell, T_mg, np.zeros(6), rng)
        assert (a.status, a.y) == ("valid", 1), a.reason
    for k in range(6):
        for side in (0, 1):
            theta = np.zeros(6)
            theta[k] = cell.task.limits[k, side]
            for _ in range(5):
                a = run_attempt(cell, T_mg, theta, rng)
                assert a.status == "valid" and a.y == 0, (k, side)


def test_physics_accessors_set_and_read_back_the_model():
    """The named accessors against the model they wrap: a part pose written is the pose read
    (after mj_forward); friction and the tips' contacts switched and scaled come back exactly."""
    cell, _ = _cell("task2", render=False)
    p = cell.physics
    rng = np.random.default_rng(8)
    T = se3.phi(np.r_[rng.uniform(-0.1, 0.1, 3) + cell.T_world_target[:3, 3], rng.uniform(-1, 1, 3)])
    p.set_part_pose(T)
    p.forward()
    np.testing.assert_allclose(p.part_pose(), T, atol=1e-12)
    # friction: pads and part scaled, the rest untouched, and restored (the last reset scaled it)
    p.reset_friction()
    np.testing.assert_array_equal(cell.model.geom_friction, p.nominal_friction)
    p.scale_friction(1.1, 0.9)
    f = cell.model.geom_friction[:, 0]
    np.testing.assert_allclose(p.pad_friction(), 1.1 * p.nominal_friction[p.pad_geoms, 0], rtol=1e-15)
    np.testing.assert_allclose(f[p.part_geoms], 0.9 * p.nominal_friction[p.part_geoms, 0], rtol=1e-15)
    others = np.setdiff1d(np.arange(cell.model.ngeom), np.r_[p.pad_geoms, p.part_geoms])
    np.testing.assert_array_equal(f[others], p.nominal_friction[others, 0])
    p.reset_friction()
    np.testing.assert_array_equal(cell.model.geom_friction, p.nominal_friction)
    # the tips' contacts: off for the flange's tips only (the boss's stay), then as compiled
    from taskpose.sim.model import GRIP

    compiled = cell.model.geom_conaffinity.copy()
    p.set_tip_contacts(False)
    roles = [p.geom_roles[g] for g in p.tip_geoms]
    off = (cell.model.geom_conaffinity[p.tip_geoms] & GRIP) == 0
    assert off.any() and all(o != (r == "part:boss") for o, r in zip(off, roles))
    p.set_tip_contacts(True)
    np.testing.assert_array_equal(cell.model.geom_conaffinity, compiled)


def test_task_logic_verdicts_on_known_poses():
    """Task 4's container check at its walls (1 mm tolerance) and the installed pose's diagnosis
    of a known offset."""
    from taskpose.parts.fixtures import CONTAINER
    from taskpose.sim.task_logic import InstalledByMarker, PlateInContainer

    size = part_spec("faceplate").size
    logic = PlateInContainer(np.eye(4), size)
    ix = CONTAINER.inner[0]
    T = np.eye(4)
    T[2, 3] = size[2] / 2
    assert logic.in_container(T)
    T[0, 3] = (ix - size[0]) / 2 + 0.9e-3  # a corner 0.9 mm into the wall: within the tolerance
    assert logic.in_container(T)
    T[0, 3] += 0.2e-3
    assert not logic.in_container(T)
    assert logic.diagnosis(T, np.zeros(6)) == "true_inside=0"
    T[0, 3] = 0.0
    assert logic.diagnosis(T, np.r_[0.03, 0, 0, 0, 0, 0]) == "true_inside=0"  # not at rest
    assert logic.diagnosis(T, np.zeros(6)) == "true_inside=1"
    goal = np.eye(4)
    goal[2, 3] = 0.01
    install = InstalledByMarker(np.eye(4), goal)
    E = se3.phi([0.003, 0.004, 0.0, 0.0, 0.0, 0.02])
    assert install.diagnosis(goal @ E) == "true_err_t=0.005;true_err_r=0.02"
    np.testing.assert_allclose(install.installed_pose(goal @ E), goal @ E)
