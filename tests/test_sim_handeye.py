"""Hand-eye calibration (taskpose.sim.handeye) and the UR5 cell's camera chain, fits and parts.

Truth: exact synthetic motions (AX = XB built from a known X), boards warped to a known pose,
the simulator's own camera transform and contact geometry.
"""
import math

import cv2
import numpy as np
import pytest

from taskpose import se3
from taskpose.errors import InputError
from taskpose.setups.marker import camera_matrix
from taskpose.sampling.procedure import MarkerNotSeen, teach_marker_grasp
from taskpose.sim import handeye
from taskpose.tasks import load_task

mujoco = pytest.importorskip("mujoco")


def _random_pose(rng, t=0.3, r=0.6):
    return se3.phi(np.r_[rng.uniform(-t, t, 3), rng.uniform(-r, r, 3)])


def _motions(X, n, rng, noise=0.0):
    """Effector poses and the board's pose seen from each, for a board fixed in the world."""
    T_world_board = _random_pose(rng)
    A, B = [], []
    for _ in range(n):
        T_we = _random_pose(rng)
        T_sb = se3.invert(T_we @ X) @ T_world_board
        if noise:
            T_sb = T_sb @ se3.phi(np.r_[rng.normal(0, noise, 3), rng.normal(0, noise * 10, 3)])
        A.append(T_we)
        B.append(T_sb)
    return A, B


def test_park_recovers_a_known_transform_exactly_and_within_its_error_under_noise():
    rng = np.random.default_rng(0)
    X = _random_pose(rng, 0.1, 1.0)
    A, B = _motions(X, 10, rng)
    cal = handeye.solve_hand_eye(A, B)
    assert cal.views == 10
    np.testing.assert_allclose(cal.T_effector_sensor, X, atol=1e-9)
    assert cal.residual_t < 1e-9 and cal.error_t < 1e-9
    ratios = []
    for seed in range(8):  # with noise: the true error against the jackknife's reported error
        rng = np.random.default_rng(100 + seed)
        A, B = _motions(X, 15, rng, noise=1e-4)
        cal = handeye.solve_hand_eye(A, B)
        et, er = cal.error_to(X)
        ratios.append(max(et / cal.error_t, er / cal.error_r))
    assert max(ratios) < 3.5 and np.median(ratios) < 2.0, ratios


def test_too_few_views_or_one_rotation_axis_is_refused():
    rng = np.random.default_rng(1)
    X = _random_pose(rng)
    A, B = _motions(X, 2, rng)
    with pytest.raises(InputError, match="at least 3") as e:
        handeye.solve_hand_eye(A, B, source="cell")
    assert e.value.field == "views" and "cell" in str(e.value)
    # rotations about one axis only: the translation along it is not observed
    T_world_board = _random_pose(rng)
    A = [se3.phi([0.1 * k, 0.02 * k, 0.3, 0, 0, 0.3 * k]) for k in range(5)]
    B = [se3.invert(a @ X) @ T_world_board for a in A]
    with pytest.raises(InputError, match="one axis"):
        handeye.solve_hand_eye(A, B)


@pytest.mark.parametrize("turn", [0.0, math.pi, 0.4])
def test_board_detected_at_its_pose_and_in_its_orientation(turn):
    """A board image warped to a known pose (turned half-way round too): the pose comes back,
    not its half turn (the 10 x 7 squares tell the ends apart)."""
    board = handeye.Chessboard()
    px = 40
    tex = handeye.chessboard_image(board, px)
    W, H = 1280, 720
    K = camera_matrix(W, H, 42.5)
    # the board facing the camera (its z towards it), tilted, turned about its normal
    T = se3.phi([0.01, -0.005, 0.30, 0.15, -0.1, 0.0]) @ se3.phi([0, 0, 0, math.pi, 0, 0]) \
        @ se3.phi([0, 0, 0, 0, 0, turn])
    # texture pixel (u, v) -> board plane (x right, y up, origin at the centre), as a cell maps it
    w, h = board.size
    m = board.square / px
    S = np.array([[m, 0, -w / 2 + m / 2], [0, -m, h / 2 - m / 2], [0, 0, 1.0]])
    Hm = K @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ S
    img = cv2.warpPerspective(tex, Hm, (W, H), flags=cv2.INTER_AREA, borderValue=128)
    T_est = handeye.detect_board(img, board, K)
    assert T_est is not None
    assert se3.translation_error(T_est, T) < 1e-4
    assert se3.rotation_error(T_est, T) < math.radians(0.05)


@pytest.fixture(scope="module")
def ur5_task1():
    from taskpose.sim.cell import CellOptions, MujocoCell

    return MujocoCell(load_task("task1"), CellOptions(arm="ur5"))


def test_cell_calibration_recovers_the_simulators_transform_within_its_error(ur5_task1):
    cell = ur5_task1
    cal = cell.calibration
    assert cal is not None and cal.views == cell.options.calibration_views
    np.testing.assert_array_equal(cell.hand_eye, cal.T_effector_sensor)  # the chain uses it
    assert not np.array_equal(cell.hand_eye, cell.hand_eye_true)
    et, er = cal.error_to(cell.hand_eye_true)
    assert et <= 3 * cal.error_t and er <= 3 * cal.error_r, (et, cal.error_t, er, cal.error_r)
    assert et < 0.5e-3 and er < math.radians(0.1)  # and it is a useful calibration
    from taskpose.sim.cell import CellOptions, MujocoCell

    again = MujocoCell(load_task("task1"), CellOptions(arm="ur5")).calibration
    np.testing.assert_array_equal(again.T_effector_sensor, cal.T_effector_sensor)  # deterministic


def test_cell_uses_the_d415_colour_stream(ur5_task1):
    cell = ur5_task1
    assert cell.layout.image == (1280, 720)
    assert cell.K[1, 1] == pytest.approx(360 / math.tan(math.radians(42.5 / 2)))
    hfov = math.degrees(2 * math.atan(640 / cell.K[0, 0]))
    assert hfov == pytest.approx(69.4, abs=0.5)  # the datasheet's horizontal field of view
    cell.reset(np.random.default_rng(0))
    frames = cell.sensor_frames(2)
    assert frames[0].shape == (720, 1280) and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[1])  # independent noise per frame


def test_a_board_out_of_view_is_a_clear_error(ur5_task1):
    cell = ur5_task1
    bid = cell.model.body("chessboard").id
    pos = cell.model.body_pos[bid].copy()
    try:
        cell.model.body_pos[bid] = (-2.0, -2.0, 0.0)
        with pytest.raises(InputError, match="board was not found in views") as e:
            cell.calibrate_hand_eye(5, 0)
        assert e.value.field == "views"
    finally:
        cell.model.body_pos[bid] = pos


def test_a_camera_that_cannot_see_the_marker_stops_before_any_attempt(ur5_task1):
    cell = ur5_task1
    cams = [cell.model.camera(n).id for n in ("wrist_cam", "wrist_roi")]  # the D415 and its marker window
    quat = cell.model.cam_quat[cams].copy()
    try:
        cell.model.cam_quat[cams] = (0.0, 1.0, 0.0, 0.0)  # the camera turned to look up
        with pytest.raises(MarkerNotSeen, match="not seen at the observation waypoint"):
            teach_marker_grasp(cell, np.random.default_rng(0))
    finally:
        cell.model.cam_quat[cams] = quat


def test_the_marker_window_is_a_crop_of_the_d415_image(ur5_task1):
    """The marker is detected in a centred window (MARKER_ROI_UR5) rendered by a second camera of
    the same focal length: its pixels are the full image's, and the pose found in it is the pose
    found in the full image (no noise, so the only difference is the rasteriser's)."""
    from taskpose.setups.marker import detect_marker_pose
    from taskpose.sim.model import MARKER_ROI_UR5

    cell = ur5_task1
    cell.reset(np.random.default_rng(3))
    full, win = cell.render("full"), cell.render("marker")
    r = MARKER_ROI_UR5
    x0, y0 = (1280 - r) // 2, (720 - r) // 2
    assert win.shape == (r, r, 3)
    crop = full[y0:y0 + r, x0:x0 + r].astype(int)
    diff = np.abs(crop - win.astype(int))
    assert diff.mean() < 0.05 and np.mean(diff > 8) < 1e-4, (diff.mean(), np.mean(diff > 8))  # 1 px off: 1.45
    np.testing.assert_allclose(cell.K_marker[:2, 2], cell.K[:2, 2] - (x0, y0), atol=1e-9)
    np.testing.assert_allclose(cell.K_marker[0, 0], cell.K[0, 0], rtol=1e-9)
    T_full = detect_marker_pose([cv2.cvtColor(full, cv2.COLOR_RGB2GRAY)], cell.K, cell.marker)
    T_win = detect_marker_pose([cv2.cvtColor(win, cv2.COLOR_RGB2GRAY)], cell.K_marker, cell.marker)
    assert T_full is not None and T_win is not None
    assert np.linalg.norm(T_full[:3, 3] - T_win[:3, 3]) < 1e-6
    assert se3.rotation_error(T_full[:3, :3], T_win[:3, :3]) < math.radians(0.002)


@pytest.mark.parametrize("name", ["task1", "task2", "task3"])
def test_fits_are_stiff_under_a_quasi_static_push(name):
    """The part seated on its block, pushed across the fit by a ramped 20 N (and 30 N down, as the
    gripper holds it), then held: under the load the spigot in its bore and the flange's hole on
    its pin overlap by at most a tenth of the fit's radial clearance.

    What this does not bound: when a body crosses a clearance or lands (the part dropped 3-4 mm
    onto its seat), it overlaps by about v * dt for a step or two before its contact exists."""
    from taskpose.parts import part_spec
    from taskpose.parts.fixtures import block_spec
    from taskpose.sim.cell import CellOptions, MujocoCell

    cell = MujocoCell(load_task(name), CellOptions(arm="ur5", render=False, variation=False))
    part = cell.part
    clearance = {("part:spigot", "target:bore"): block_spec(part).bore_clearance,
                 ("part:flange_hole", "target:pin"): part_spec(part).hole_r - block_spec(part).pin_r}
    m, d = cell.model, cell.data
    pid = m.body("part").id
    for axis in (0, 1):
        cell.reset(np.random.default_rng(0))
        T = cell.T_world_target @ cell.install_goal
        start = T.copy()
        start[2, 3] += 1e-4
        cell.physics.set_part_pose(start)
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        for k in range(1700):  # settle, ramp the push over 1 s, hold it 0.5 s
            s = min(1.0, max(0.0, (k - 200) / 1000))
            d.xfrc_applied[pid] = (20.0 * s * (axis == 0), 20.0 * s * (axis == 1), -30.0 * s, 0.0, 0.0, 0.0)
            mujoco.mj_step(m, d)
        loaded = {}
        for a, b, pen, f in cell.contacts():
            if (a, b) in clearance and f > 0:
                loaded[(a, b)] = max(pen, loaded.get((a, b), 0.0))
        d.xfrc_applied[pid] = 0.0
        moved = cell.part_pose()[:3, 3] - T[:3, 3]
        assert abs(moved[axis]) < 0.35e-3, moved  # held by the fit, not pushed off the block
        assert loaded, "the push did not reach the fit"
        for pair, pen in loaded.items():
            assert pen <= 0.1 * clearance[pair], (name, axis, pair, pen, clearance[pair])


def test_the_version_2_parts_collide_with_the_gripper():
    from taskpose.parts.collision import part_collision
    from taskpose.sim.cell import CellOptions, MujocoCell

    cell = MujocoCell(load_task("task2"), CellOptions(arm="ur5", render=False, parts_version=2))
    assert cell.version == "6-ur5-parts2"
    n_features = sum(p.role == "feature" for p in part_collision("motor_frame", 2))
    roles = cell.physics.geom_roles
    assert sum(r == "part:feature" for r in roles) == n_features > 0
    from taskpose.sim.model import GRIP

    gid = [g for g, r in enumerate(roles) if r == "part:feature"]
    assert (cell.model.geom_conaffinity[gid] & GRIP).all()
    # the version-2 part is heavier by its features
    from taskpose.parts import part_mass

    assert cell.model.body("part").mass[0] == pytest.approx(part_mass("motor_frame", 2))
    assert part_mass("motor_frame", 2) > part_mass("motor_frame", 1)
    with pytest.raises(ValueError, match="version-1 parts only"):
        MujocoCell(load_task("task2"), CellOptions(parts_version=2))
