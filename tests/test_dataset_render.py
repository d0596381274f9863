"""Rendering and the sensor model against analytic scenes: planes, boxes, a known occluder."""
import numpy as np
import pytest
import trimesh

from taskpose.dataset.camera import D415_848x480, depth_to_points
from taskpose.dataset.noise import StereoNoise, apply_noise, axial_sigma
from taskpose.dataset.render import Renderer, SceneObject, scaled_camera
from taskpose.dataset.scenes import look_at, visible_fraction

CAM = D415_848x480(depth_scale=0.1)
DOWN = look_at([0, 0, 1.0], [0, 0, 0])  # 1 m above the origin, looking straight down


def _plate(size, z, color=(128, 128, 128)):
    mesh = trimesh.creation.box((size[0], size[1], 0.002))
    T = np.eye(4)
    T[2, 3] = z - 0.001  # top face at height z
    return SceneObject(mesh, T, np.array(color, np.uint8), 1, "plate")


def _camera_at(height):
    return look_at([0, 0, height], [0, 0, 0])


def test_plane_depth_is_exact_without_noise():
    r = Renderer([_plate((3, 3), 0.0)])
    for h in (0.3, 0.55, 0.8):
        out = r.render(CAM, _camera_at(h), color=False)
        assert (out.label == 0).all()
        np.testing.assert_allclose(out.depth, h, atol=2e-6)  # z-depth, not ray length
        np.testing.assert_allclose(out.cos_incidence[240, 424], 1.0, atol=1e-3)


def test_tilted_plane_depth_matches_the_ray_plane_intersection():
    # A plane through (0, 0, 0) tilted 30 degrees about the world x axis; camera 0.6 m above.
    R = trimesh.transformations.rotation_matrix(np.radians(30), [1, 0, 0])
    plate = _plate((3, 3), 0.0)
    plate.T_world_model = R @ plate.T_world_model
    T_ws = _camera_at(0.6)
    out = Renderer([plate]).render(CAM, T_ws, color=False)
    n_w = R[:3, 2]
    # Pixel ray d (sensor z = 1) from c hits the plane n.x = 0 at c + t d, t = -n.c / n.d; depth = t.
    v, u = np.mgrid[0:CAM.height, 0:CAM.width]
    d_s = np.stack([(u - CAM.K[0, 2]) / CAM.K[0, 0], (v - CAM.K[1, 2]) / CAM.K[1, 1], np.ones(u.shape)], -1)
    d_w = d_s @ T_ws[:3, :3].T
    t = -(n_w @ T_ws[:3, 3]) / (d_w @ n_w)
    np.testing.assert_allclose(out.depth, t, rtol=2e-5)
    np.testing.assert_allclose(out.cos_incidence[240, 424], np.cos(np.radians(30)), atol=2e-3)


def test_box_top_and_table_depths():
    table = _plate((3, 3), 0.0)
    box = trimesh.creation.box((0.1, 0.06, 0.04))
    T = np.eye(4)
    T[2, 3] = 0.02
    r = Renderer([table, SceneObject(box, T, np.array([200, 0, 0], np.uint8), 2, "box")])
    out = r.render(CAM, _camera_at(0.5), color=True)
    pts, idx = depth_to_points(out.depth, CAM.K)
    on_box = out.label[idx[:, 0], idx[:, 1]] == 1
    np.testing.assert_allclose(pts[on_box, 2], 0.46, atol=2e-6)
    np.testing.assert_allclose(pts[~on_box, 2], 0.5, atol=2e-6)
    # The box's silhouette from above is its 0.1 x 0.06 m top face, 0.46 m away.
    expected_px = (0.1 * CAM.K[0, 0] / 0.46) * (0.06 * CAM.K[1, 1] / 0.46)
    assert on_box.sum() == pytest.approx(expected_px, rel=0.03)
    # Colour: the red box is red, the grey table grey.
    assert out.rgb[240, 424, 0] > 2 * out.rgb[240, 424, 1]
    assert abs(int(out.rgb[20, 20, 0]) - int(out.rgb[20, 20, 2])) < 15


@pytest.mark.parametrize("h", [0.4, 0.7])
def test_noise_on_a_plane_matches_the_stereo_model(h):
    r = Renderer([_plate((3, 3), 0.0)])
    T = _camera_at(h)
    out = r.render(CAM, T, color=False)
    noise = StereoNoise()
    noisy = apply_noise(out.depth, out.cos_incidence, CAM, rng=0, noise=noise)
    valid = noisy > 0
    assert 0.95 < valid.mean() < 1.0  # a flat plane head-on: only the random dropouts
    err = noisy[valid] - h
    sigma = axial_sigma(h, CAM.K[0, 0], noise)
    quant = 1e-4 / np.sqrt(12)  # the 0.1 mm depth unit's rounding
    assert abs(err.mean()) < 0.1 * sigma
    assert err.std() == pytest.approx(np.hypot(sigma, quant), rel=0.15)
    # Stored values are whole depth units.
    np.testing.assert_allclose(noisy[valid] / 1e-4, np.round(noisy[valid] / 1e-4), atol=1e-6)


def test_axial_noise_grows_with_the_square_of_depth():
    n = StereoNoise()
    assert axial_sigma(0.8, 665.5, n) / axial_sigma(0.4, 665.5, n) == pytest.approx(4.0)
    # A D415 at 848x480 and 0.5 m: about half a millimetre RMS.
    assert 0.3e-3 < axial_sigma(0.5, 665.5, n) < 0.8e-3


def test_holes_at_depth_edges_grazing_angles_and_in_the_stereo_shadow():
    table = _plate((3, 3), 0.0)
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    T = np.eye(4)
    T[2, 3] = 0.05
    r = Renderer([table, SceneObject(box, T, np.array([200, 0, 0], np.uint8), 2, "box")])
    T_ws = _camera_at(0.5)
    out = r.render(CAM, T_ws, color=False)
    quiet = StereoNoise(subpixel=0.0, dropout=0.0, edge_width_px=0, shadow=False, grazing_start_deg=89.0,
                        grazing_end_deg=89.9)
    clean = apply_noise(out.depth, out.cos_incidence, CAM, rng=0, noise=quiet)
    box_px = out.label == 1
    # Edges: the box outline is lost, the inside of its top face is not.
    ring = box_px & ~np.roll(box_px, 1, 0) | box_px & ~np.roll(box_px, -1, 0)
    assert (clean[ring] == 0).all()
    assert (clean[box_px & ~ring] > 0).mean() > 0.97
    # Stereo shadow: the right imager (+x) cannot see a strip of table just left of the box.
    shadow = apply_noise(out.depth, out.cos_incidence, CAM, rng=0,
                         noise=StereoNoise(subpixel=0.0, dropout=0.0, edge_width_px=0))
    left = shadow[240, :424]
    cols = np.nonzero(box_px[240])[0]
    strip = left[cols.min() - 8:cols.min() - 1]
    assert (strip == 0).all()
    right = shadow[240, cols.max() + 3:cols.max() + 10]
    assert (right > 0).all()
    # Expected shadow width on the table: baseline * (0.5 - 0.4) / 0.4 metres at 0.5 m (similar triangles).
    width_px = 0.055 * 0.1 / 0.4 * CAM.K[0, 0] / 0.5
    first = cols.min() - 1
    holes = 0
    while first - holes >= 0 and left[first - holes] == 0:
        holes += 1
    assert holes == pytest.approx(width_px, abs=3)
    # Grazing: on a plane tilted 80 degrees, pixels seen at 79-81 degrees of incidence keep depth with
    # probability 1 - (80 - 72) / (86 - 72).
    steep = _plate((3, 3), 0.0)
    steep.T_world_model = trimesh.transformations.rotation_matrix(np.radians(80), [1, 0, 0]) @ steep.T_world_model
    g = Renderer([steep]).render(CAM, look_at([0, 0, 0.5], [0, 0, 0]), color=False)
    n = StereoNoise(shadow=False, dropout=0.0)
    gn = apply_noise(g.depth, g.cos_incidence, CAM, rng=0, noise=n)
    angle = np.degrees(np.arccos(g.cos_incidence))
    band = (g.depth > 0) & (np.abs(angle - 80) < 1) & ~_edge_zone(g.depth)
    assert band.sum() > 1000
    expected = 1 - (80 - n.grazing_start_deg) / (n.grazing_end_deg - n.grazing_start_deg)
    assert (gn[band] > 0).mean() == pytest.approx(expected, abs=0.05)


def _edge_zone(depth):
    from scipy.ndimage import binary_dilation

    return binary_dilation(depth == 0, iterations=4)


def test_stereo_shadow_agrees_with_ray_casting_from_the_right_imager():
    """The row-wise ordering test against the truth: rays from each point to the right imager."""
    from taskpose.dataset.noise import stereo_shadow

    table = _plate((3, 3), 0.0)
    objs = [table]
    for k, (x, y, h) in enumerate([(0.0, 0.0, 0.1), (0.12, 0.05, 0.05), (-0.1, -0.06, 0.15)]):
        mesh = trimesh.creation.cylinder(radius=0.03, height=h, sections=40) if k % 2 else \
            trimesh.creation.box((0.06, 0.04, h))
        T = np.eye(4)
        T[:3, 3] = [x, y, h / 2]
        objs.append(SceneObject(mesh, T, np.array([200, 0, 0], np.uint8), 0, "obstacle"))
    T_ws = look_at([0.05, -0.3, 0.45], [0, 0, 0], roll=0.2)
    r = Renderer(objs)
    out = r.render(CAM, T_ws, color=False)
    fast = stereo_shadow(out.depth, CAM.K[0, 0] * 0.055)
    pts, idx = depth_to_points(out.depth, CAM.K)
    p_w = pts @ T_ws[:3, :3].T + T_ws[:3, 3]
    right = T_ws[:3, :3] @ [0.055, 0, 0] + T_ws[:3, 3]
    truth = np.zeros_like(fast)
    truth[idx[:, 0], idx[:, 1]] = r.occluded(np.broadcast_to(right, p_w.shape), p_w)
    assert truth.sum() > 2000
    iou = (fast & truth).sum() / (fast | truth).sum()
    assert iou > 0.9


def test_visible_fraction_of_a_known_occluder():
    """A square target facing the camera, half covered by a plate in front of it: 0.5 visible."""
    target = _plate((0.1, 0.1), 0.0, (0, 200, 0))
    T_ws = DOWN
    # The occluder at height 0.2 m covers x < 0 of the target as seen from the camera 1 m up:
    # its right edge at x = 0 projects onto the target's x = 0; it reaches far past the left edge.
    occ = _plate((0.2, 0.2), 0.2, (200, 0, 0))
    occ.T_world_model[0, 3] = -0.1
    objects = [occ, target]
    vf = visible_fraction(objects, 1, CAM, T_ws)
    assert vf == pytest.approx(0.5, abs=0.01)
    # Quarter resolution (the scene generator's preview) agrees to a few percent.
    assert visible_fraction(objects, 1, CAM, T_ws, scale=0.25) == pytest.approx(0.5, abs=0.03)
    # Silhouette of the target alone: 0.1 m square at 1 m.
    r = Renderer(objects)
    mask, count, bbox = r.silhouette(1, CAM, T_ws)
    assert count == pytest.approx((0.1 * CAM.K[0, 0]) ** 2, rel=0.03)
    assert mask.sum() == count
    assert bbox[2] == pytest.approx(0.1 * CAM.K[0, 0], abs=2)


def test_silhouette_counts_pixels_beyond_the_image():
    """An object cut by the image border keeps its full pixel count (BOP's visib_fract convention)."""
    target = _plate((0.1, 0.1), 0.0)
    T_ws = look_at([0.0, 0.0, 0.5], [0, 0, 0])
    target.T_world_model[0, 3] = 0.5 * CAM.width / CAM.K[0, 0] * 0.5  # centre on the right image border
    r = Renderer([target])
    mask, count, bbox = r.silhouette(0, CAM, T_ws)
    assert mask.sum() == pytest.approx(count / 2, rel=0.05)
    assert bbox[0] + bbox[2] > CAM.width


def test_scaled_camera_keeps_pixel_centres():
    half = scaled_camera(CAM, 0.5)
    assert (half.width, half.height) == (424, 240)
    # The optical centre stays where it was in continuous image coordinates.
    assert (half.K[0, 2] + 0.5) == pytest.approx((CAM.K[0, 2] + 0.5) / 2)


def test_cast_shadow_of_a_box_in_the_colour_image():
    """Light towards (1, 0, 1): a 0.1 m cube at the origin shadows the table over -0.15 < x < -0.05."""
    table = _plate((3, 3), 0.0)
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    T = np.eye(4)
    T[2, 3] = 0.05
    r = Renderer([table, SceneObject(box, T, np.array([128, 128, 128], np.uint8), 2, "box")])
    T_ws = _camera_at(0.6)
    out = r.render(CAM, T_ws, light_dir=(1.0, 0.0, 1.0), rng=0)

    def gray_at(x, y=0.0):
        p = np.linalg.inv(T_ws) @ [x, y, 0.0, 1.0]
        u, v = (CAM.K @ (p[:3] / p[2]))[:2].round().astype(int)
        return out.rgb[v - 2:v + 3, u - 2:u + 3].mean()

    shadowed, lit_left, lit_right = gray_at(-0.1), gray_at(-0.2), gray_at(0.0, 0.1)
    assert lit_left - shadowed == pytest.approx(0.45 * np.cos(np.pi / 4) * 128, abs=6)
    assert lit_right == pytest.approx(lit_left, abs=4)
