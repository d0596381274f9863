"""The UR5 cell's geometry calibrated to the paper's Table 1: fingers and release heights.

The paper's limits (Table 1) are where its real cell's tasks always failed.
Here each side of each axis fails by a mechanism of the cell's geometry (the
finger landing on the part, the tips crashing onto the flange, the part pressed
onto its block before the jaws open; ``taskpose.sim.program`` lists them), and
the values below place those mechanisms so that the task fails at or inside
each Table 1 limit: a calibration of the cell's geometry, named as such. Where
the physics does not allow it (9 of the 48 limits), the README's limit table says
which and why; inside the limits, where a side fails is what the physics gives
(the table reports it as a fraction of the limit).

Each entry says which side it sets. The slides cell keeps the default designs
(``taskpose.parts.gripper``) and ``program.RELEASE_HEIGHT``, so its earlier shipped data
stay reproducible.
"""
from __future__ import annotations

__all__ = ["FINGERS", "RELEASE_HEIGHT", "finger_design", "release_height"]

#: Per part, changes to the default finger design (``parts.gripper.finger_spec``'s ``design``).
FINGERS = {
    # tx-: the jaws open 4.2 mm per side (default 6): beyond it a dome lands on the boss
    # rx: tips 4.5 mm either side of the closing axis (2.5): their corners reach the flange
    # canonical: the tips 0.15 mm shorter (0.35 mm above the flange, not 0.2): the grasp's tilt
    # error (up to 0.27 degrees, 0.19 mm at the tips) no longer lands them on it
    "motor_cap_1": {"margin": 0.0042, "tip_half_y": 0.0045, "tip_raise": 0.00015},
    # tx-: 2.6 mm (3.8); rx: tips 14 mm either side (5); ry+: the right finger 0.45 mm lower
    "motor_frame": {"margin": 0.0026, "tip_half_y": 0.014, "right_drop": 0.00045},
    # ry+: the right finger 0.3 mm lower
    "motor_cap_2": {"right_drop": 0.0003},
    # tx-: 2.4 mm (4.0)
    "faceplate": {"margin": 0.0024},
}

#: Per part, the part's underside above its seat when the jaws open (m): the part is
#: pressed onto the block by tz > 0 beyond it (tz+).
RELEASE_HEIGHT = {"motor_cap_1": 0.0035, "motor_frame": 0.0024}


def finger_design(part: str, arm: str) -> dict | None:
    """The finger design of ``part`` in the cell of ``arm`` (None: the default design)."""
    return dict(FINGERS[part]) if arm == "ur5" else None


def release_height(part: str, arm: str) -> float | None:
    """The calibrated release height (m) of ``part`` in the cell of ``arm`` (None: the program's default)."""
    return RELEASE_HEIGHT.get(part) if arm == "ur5" else None

