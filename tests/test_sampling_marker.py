import numpy as np
import pytest

from taskpose import se3
from taskpose.setups.marker import (MarkerSpec, average_poses, camera_matrix, detect_marker_corners,
                                      detect_marker_pose, marker_corners_3d, marker_image,
                                      render_marker_view, texture_side)

SPEC = MarkerSpec(marker_id=3, size=0.04)
K = camera_matrix(640, 480, 45.0)
FACING = np.diag([1.0, -1.0, -1.0, 1.0])  # marker z towards the camera


def _pose(rng, depth=0.3):
    theta = np.r_[rng.uniform(-0.04, 0.04, 2), depth + rng.uniform(-0.02, 0.02), rng.uniform(-0.4, 0.4, 3)]
    return se3.phi(theta) @ FACING


def test_marker_image_has_quiet_zone_and_size():
    img = marker_image(SPEC, pixels=120)
    assert img.dtype == np.uint8 and img.shape == (180, 180)
    assert (img[:30] == 255).all() and (img[:, -30:] == 255).all()
    assert (img[30:50, 30:50] == 0).all()  # the black border of the square
    assert texture_side(SPEC) == pytest.approx(0.06)


def test_rendered_corners_match_projection():
    T = FACING.copy()
    T[:3, 3] = [0.01, -0.005, 0.3]
    img = render_marker_view(SPEC, K, T, 640, 480)
    corners = detect_marker_corners(img, SPEC)
    P = marker_corners_3d(SPEC.size) @ T[:3, :3].T + T[:3, 3]
    p = P @ K.T
    np.testing.assert_allclose(corners, p[:, :2] / p[:, 2:], atol=0.1)  # pixels


def test_pose_accuracy_on_noisy_synthetic_views():
    rng = np.random.default_rng(1)
    errors_t, errors_r = [], []
    for i in range(20):
        T = _pose(rng)
        img = render_marker_view(SPEC, K, T, 640, 480, noise_sigma=2.0, rng=i)
        Te = detect_marker_pose(img, K, SPEC)
        assert Te is not None and se3.is_rigid(Te)
        errors_t.append(se3.translation_error(Te, T))
        errors_r.append(se3.rotation_error(Te, T))
    # 4 cm marker at 0.3 m, 640x480: well below a fifth of Task 1's +-1 mm / +-0.5 deg on average
    assert np.mean(errors_t) < 0.1e-3 and np.max(errors_t) < 0.5e-3
    assert np.mean(errors_r) < np.deg2rad(0.1) and np.max(errors_r) < np.deg2rad(0.5)


def test_averaging_frames_reduces_noise():
    T = FACING.copy()
    T[:3, 3] = [0.0, 0.0, 0.35]
    T = T @ se3.phi([0, 0, 0, 0.2, -0.1, 0.3])
    single, averaged = [], []
    for i in range(6):
        frames = [render_marker_view(SPEC, K, T, 640, 480, noise_sigma=6.0, rng=100 * i + j) for j in range(8)]
        single.append(se3.rotation_error(detect_marker_pose(frames[0], K, SPEC), T))
        averaged.append(se3.rotation_error(detect_marker_pose(frames, K, SPEC, min_frames=8), T))
    assert np.mean(averaged) < np.mean(single)


def test_marker_not_seen_and_wrong_id():
    blank = np.full((480, 640), 128, np.uint8)
    assert detect_marker_pose(blank, K, SPEC) is None
    T = FACING.copy()
    T[:3, 3] = [0.0, 0.0, 0.3]
    img = render_marker_view(SPEC, K, T, 640, 480)
    assert detect_marker_pose(img, K, MarkerSpec(marker_id=4, size=0.04)) is None
    assert detect_marker_pose(np.stack([img] * 3, axis=-1), K, SPEC) is not None  # RGB accepted


def test_average_poses_of_identical_is_identity_op():
    T = se3.phi([0.1, 0.2, 0.3, 0.4, -0.2, 0.1])
    np.testing.assert_allclose(average_poses([T, T, T]), T, atol=1e-12)
