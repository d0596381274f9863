"""Model fusion and model symmetries."""
import numpy as np
import pytest
import trimesh

from taskpose.dataset.models import discrete_symmetries, fibonacci_directions, reconstruct_model, voxel_merge
from taskpose.dataset.noise import StereoNoise


def _distance(mesh, points):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(np.asarray(points, np.float32))).numpy()


def test_fused_model_of_a_box_lies_on_it_with_outward_normals():
    box = trimesh.creation.box((0.08, 0.05, 0.03))
    cloud = reconstruct_model(box, np.array([200, 100, 50], np.uint8), rng=0, n_views=16, voxel=1e-3)
    assert cloud.frame == "model"
    d = _distance(box, cloud.points)
    assert np.median(d) < 0.5e-3 and np.percentile(d, 99) < 2e-3
    # Every face is seen: points cover each of the six faces.
    for axis in range(3):
        for sign in (-1, 1):
            near = np.abs(cloud.points[:, axis] - sign * box.extents[axis] / 2) < 1e-3
            assert near.sum() > 50
            # Normals there point out of the box.
            assert np.median(cloud.normals[near, axis] * sign) > 0.9
    # About one point per voxel column on a face (two where the noisy face straddles a voxel boundary,
    # as here: the top face z = 15 mm lies on one).
    top = cloud.points[np.abs(cloud.points[:, 2] - 0.015) < 1e-3]
    columns = 0.08 * 0.05 / 1e-6
    assert columns <= len(top) <= 2.2 * columns
    assert (cloud.colors.astype(int)[:, 0] > cloud.colors.astype(int)[:, 2]).mean() > 0.95


def test_voxel_merge_means():
    p = np.array([[0.0001, 0, 0], [0.0003, 0, 0], [0.0021, 0, 0]])
    c = np.array([[0, 0, 0], [100, 100, 100], [7, 7, 7]], np.uint8)
    m, mc, _ = voxel_merge(p, c, voxel=1e-3)
    order = np.argsort(m[:, 0])
    np.testing.assert_allclose(m[order, 0], [0.0002, 0.0021])
    np.testing.assert_array_equal(mc[order, 0], [50, 7])


def test_fibonacci_directions_are_unit_and_balanced():
    d = fibonacci_directions(200)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.abs(d.mean(0)).max() < 0.02


def test_symmetries_of_boxes_and_a_cube():
    assert len(discrete_symmetries(trimesh.creation.box((0.1, 0.06, 0.04)))) == 3  # three half turns
    assert len(discrete_symmetries(trimesh.creation.box((0.05, 0.05, 0.05)))) == 23  # the cube's rotation group
    # A box with an off-centre notch has none.
    notched = trimesh.creation.box((0.1, 0.06, 0.04)).difference(
        trimesh.creation.box((0.01, 0.01, 0.05), transform=trimesh.transformations.translation_matrix((0.03, 0.01, 0))))
    assert len(discrete_symmetries(notched)) == 0


def test_symmetries_about_an_off_centre_axis():
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.05, sections=6)  # a hexagonal prism
    cyl.apply_translation((0.1, -0.2, 0.3))
    S = discrete_symmetries(cyl)
    # Rotations of 60, 120, ..., 300 degrees about its axis and half turns about 6 perpendicular axes.
    assert len(S) == 11
    for T in S:
        np.testing.assert_allclose(T[:3, :3] @ [0.1, -0.2, 0.3] + T[:3, 3], [0.1, -0.2, 0.3], atol=1e-9)
