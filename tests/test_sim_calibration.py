"""The UR5 cell's calibrated geometry (taskpose.sim.calibration): what each value moves, and only there."""
import numpy as np
import pytest

from taskpose.parts import part_spec
from taskpose.parts.gripper import finger_pieces, finger_spec, tcp_offset
from taskpose.sim import calibration
from taskpose.sim.model import build_xml

PARTS = ("motor_cap_1", "motor_frame", "motor_cap_2", "faceplate")


@pytest.mark.parametrize("name", PARTS)
def test_slides_keep_the_default_design(name):
    assert calibration.finger_design(name, "slides") is None
    assert calibration.release_height(name, "slides") is None
    assert finger_spec(name, calibration.finger_design(name, "slides")) == finger_spec(name)


def test_tip_raise_widens_the_gap_and_keeps_the_tcp():
    f0 = finger_spec("motor_frame")
    f1 = finger_spec("motor_frame", {"tip_raise": 0.0004})
    assert f1.tip == pytest.approx(f0.tip - 0.0004)
    assert tcp_offset("motor_frame", design={"tip_raise": 0.0004}) == pytest.approx(tcp_offset("motor_frame"))
    # the lowest point of the finger body, in the TCP frame, is 0.4 mm higher
    z0 = min(p.vertices[:, 2].min() for p in finger_pieces("motor_frame")[0])
    z1 = min(p.vertices[:, 2].min() for p in finger_pieces("motor_frame", {"tip_raise": 0.0004})[0])
    assert z1 - z0 == pytest.approx(0.0004)


def test_margin_moves_the_finger_face():
    s = part_spec("motor_cap_1")
    for m in (0.003, 0.006):
        (body,), _ = finger_pieces("motor_cap_1", {"margin": m})
        inner = body.vertices[:, 0].max()  # the left finger's inner face, at -x
        assert inner == pytest.approx(-(s.boss_w + m + finger_spec("motor_cap_1").protrusion))


def test_unknown_design_field_is_refused():
    with pytest.raises(ValueError, match="unknown fields"):
        finger_spec("motor_cap_1", {"margn": 0.004})


def test_right_drop_lowers_only_the_right_finger():
    xml, _ = build_xml("motor_frame", arm="ur5", parts_version=2)
    L = tcp_offset("motor_frame", design=calibration.finger_design("motor_frame", "ur5"))
    drop = calibration.FINGERS["motor_frame"]["right_drop"]
    assert drop > 0
    assert f'<body name="finger_l" pos="0 0 {-L:.6g}"' in xml
    assert f'<body name="finger_r" pos="0 0 {-L - drop:.6g}"' in xml


def test_calibrated_values_are_in_range():
    for name, design in calibration.FINGERS.items():
        f = finger_spec(name, design)
        assert 0.0 < f.margin <= 0.010 and 0.0 <= f.right_drop < 0.001 and f.tip > 0.0
    for name, h in calibration.RELEASE_HEIGHT.items():
        s = part_spec(name, 2)
        assert 0.0 < h < s.spigot_len  # the spigot is in its bore's mouth when the jaws open
    assert np.isfinite(list(calibration.RELEASE_HEIGHT.values())).all()
