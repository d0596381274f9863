"""Scene placement: stable resting poses, non-overlapping parts on the table, wrist-camera poses."""
import numpy as np
import pytest
import trimesh

from taskpose.dataset.camera import D415_848x480
from taskpose.dataset.scenes import (OCC_RANGE, PartSpec, generate_scene, look_at, stable_poses,
                                     visible_fraction)
from taskpose.parts import OBJ_IDS, PART_NAMES, part_color, part_mesh

CAM = D415_848x480()


def test_stable_poses_of_a_box_match_monte_carlo_solid_angles():
    ext = np.array([0.1, 0.06, 0.04])
    box = trimesh.creation.box(ext)
    poses, probs = stable_poses(box, min_prob=0.0)
    assert len(poses) == 6 and probs.sum() == pytest.approx(1.0)
    # Independent truth: the fraction of directions from the centre that leave through each face.
    rng = np.random.default_rng(0)
    d = rng.normal(size=(400_000, 3))
    axis = np.argmax(np.abs(d) / ext, axis=1)  # the face a ray from the centre exits through
    mc = np.bincount(axis, minlength=3) / len(d)
    for T, p in zip(poses, probs):
        down = np.argmax(np.abs(T[2, :3]))  # the model axis that now points vertically
        assert p == pytest.approx(mc[down] / 2, abs=0.005)
    # Largest faces first; each pose rests on z = 0 with its centre of mass above the origin.
    for T in poses:
        v = trimesh.transform_points(box.vertices, T)
        assert v[:, 2].min() == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(T[:2, 3], 0, atol=1e-12)
    assert np.argmax(np.abs(poses[0][2, :3])) == 2  # on its 0.1 x 0.06 face


def test_stable_poses_of_a_cube_are_equally_likely():
    poses, probs = stable_poses(trimesh.creation.box((0.05, 0.05, 0.05)), min_prob=0.0)
    np.testing.assert_allclose(probs, 1 / 6, atol=1e-9)


def test_a_tall_cylinder_does_not_rest_on_an_unstable_facet():
    # A cone stands on its base but never on its apex; lying on its side is stable too.
    cone = trimesh.creation.cone(radius=0.02, height=0.08, sections=48)
    poses, probs = stable_poses(cone, min_prob=0.0)
    com = cone.center_mass
    for T in poses:
        c = T[:3, :3] @ com + T[:3, 3]
        assert c[2] > 0  # the centre of mass is above the table
    ups = [T[2, :3] @ [0, 0, 1] for T in poses]
    assert max(ups) == pytest.approx(1.0)  # standing on the base: model +z up


@pytest.fixture(scope="module")
def specs():
    out = []
    for name in PART_NAMES:
        m = part_mesh(name)
        P, p = stable_poses(m)
        out.append(PartSpec(name, OBJ_IDS[name], m, part_color(name), P, p))
    return out


def _world_vertices(obj):
    return trimesh.transform_points(obj.mesh.vertices, obj.T_world_model)


@pytest.mark.parametrize("setting", ["single", "multi", "occ"])
def test_generated_scenes_are_physically_plausible(specs, setting):
    rng = np.random.default_rng(11)
    for k in range(2):
        target = specs[k]
        scene = generate_scene(rng, target, [s for s in specs if s is not target], setting, CAM)
        objs = scene.objects
        assert objs[0].name == "table" and objs[scene.target_index].name == target.name
        # Every object rests on the table top (z = 0) and no two footprints overlap.
        footprints = []
        for obj in objs[1:]:
            v = _world_vertices(obj)
            assert v[:, 2].min() == pytest.approx(0.0, abs=1e-9)
            c = 0.5 * (v[:, :2].min(0) + v[:, :2].max(0))
            footprints.append((c, np.linalg.norm(v[:, :2] - c, axis=1).max()))
        for i in range(len(footprints)):
            for j in range(i):
                assert np.linalg.norm(footprints[i][0] - footprints[j][0]) >= footprints[i][1] + footprints[j][1]
        # One instance of each part: the target's part appears once.
        assert sum(o.obj_id == target.obj_id for o in objs) == 1
        # The camera: 0.3-0.8 m from the point it looks at, looking down, the target in view.
        T = scene.T_world_sensor
        assert 0.3 <= scene.params["distance"] <= 0.8
        assert T[2, 2] < -0.4  # optical axis (sensor z) points downwards
        v = _world_vertices(objs[scene.target_index])
        p = (v - T[:3, 3]) @ T[:3, :3]
        uv = p[:, :2] / p[:, 2:] * np.diag(CAM.K)[:2] + CAM.K[:2, 2]
        assert (uv >= 0).all() and (uv[:, 0] < CAM.width).all() and (uv[:, 1] < CAM.height).all()
        vf = visible_fraction(objs, scene.target_index, CAM, T, scale=0.5)
        if setting == "single":
            assert vf == pytest.approx(1.0, abs=0.02)
            assert len(objs) == 2
        elif setting == "multi":
            assert vf >= 0.8 and len(objs) >= 4
        else:
            assert OCC_RANGE[0] - 0.05 <= vf <= OCC_RANGE[1] + 0.05


def test_look_at_points_the_optical_axis_at_the_target():
    T = look_at([0.3, -0.2, 0.5], [0.0, 0.1, 0.0], roll=0.3)
    z = T[:3, 2]
    d = np.array([0.0, 0.1, 0.0]) - T[:3, 3]
    np.testing.assert_allclose(z, d / np.linalg.norm(d), atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
