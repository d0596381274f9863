"""Tests of taskpose.parts: watertight meshes in metres, the model-frame convention, PLY in mm."""
import numpy as np
import pytest
import trimesh

from taskpose.errors import InputError
from taskpose.parts import PART_NAMES, export_ply, part_color, part_mass, part_mesh, part_spec


@pytest.mark.parametrize("name", PART_NAMES)
def test_mesh_watertight_metres(name):
    m = part_mesh(name)
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0
    extent = m.extents
    # the paper's parts: tens of millimetres up to about 150 mm
    assert 0.005 <= extent.min() and extent.max() <= 0.16


@pytest.mark.parametrize("name", PART_NAMES)
def test_grasp_frame_between_pads(name):
    """Origin between the pad faces: the part spans x = +-w symmetrically at z = 0."""
    m = part_mesh(name)
    s = part_spec(name)
    w = s.boss_w if hasattr(s, "boss_w") else 0.5 * s.size[0]
    # a ray along +x from outside at z = 0 hits the pad face at x = -w
    locs, _, _ = m.ray.intersects_location([[-0.2, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
    assert np.isclose(locs[:, 0].min(), -w, atol=1e-6)
    assert np.isclose(locs[:, 0].max(), w, atol=1e-6)
    # the part lies below the grasp point's finger tips and rests on z = bottom
    assert np.isclose(m.bounds[0, 2], s.lowest, atol=1e-9)


def test_locating_hole_radius():
    """A ray across a locating hole at mid flange height measures its diameter."""
    s = part_spec("motor_cap_1")
    m = part_mesh("motor_cap_1")
    z = s.bottom + 0.5 * s.flange_t
    x0 = s.pin_x
    locs, _, _ = m.ray.intersects_location([[x0, 0.0, z]], [[0.0, 1.0, 0.0]])
    d = np.sort(locs[:, 1])[0]  # first wall above the hole centre
    assert abs(d - s.hole_r) < 0.02e-3  # 128-gon chords: < 20 um


def test_color_and_mass():
    for name in PART_NAMES:
        c = part_color(name)
        assert c.shape == (3,) and c.dtype == np.uint8
        assert 0.02 < part_mass(name) < 2.0
    with pytest.raises(InputError):
        part_mesh("no_such_part")


def test_export_ply_millimetres(tmp_path):
    p = tmp_path / "obj.ply"
    export_ply("faceplate", p)
    m = trimesh.load(p)
    assert np.allclose(m.extents, part_mesh("faceplate").extents * 1000.0, atol=1e-3)
