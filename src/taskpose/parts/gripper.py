"""A Schunk PGN-100-like parallel gripper with rubber-padded custom fingers per part.

The paper's cell (Sec. 4.2) used a pneumatic Schunk PGN-100 configured for a
grip force of about 600 N, with custom 3-D printed fingers plated with rubber.
Here: a housing, two jaws with 10 mm stroke each (PGN-plus 100: 10 mm per jaw),
synchronised (the wedge-hook drive moves both jaws together), and one finger
design per part.

Frames: the gripper's *effector* frame is on the flange where the gripper
mounts to the arm, with the axes of the grasp frame (x = closing axis, z up,
away from the fingers); the TCP (the canonical grasp point between the pads)
is at ``(0, 0, -tcp_offset)`` in it. All lengths are metres.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .catalog import FlangedPart, part_spec
from .collision import ConvexPiece
from .shapes import convex_prism

__all__ = ["GripperSpec", "FingerSpec", "PGN100", "finger_spec", "housing_pieces", "finger_pieces"]


@dataclass(frozen=True)
class GripperSpec:
    """Housing (3,) extent, jaw stroke per jaw, grip force (N, sum of both jaws) and closing speed (m/s)."""

    housing: tuple = (0.100, 0.062, 0.070)
    stroke: float = 0.010
    grip_force: float = 600.0
    closing_speed: float = 0.04
    mass: float = 1.3


PGN100 = GripperSpec()


@dataclass(frozen=True)
class FingerSpec:
    """One part's custom finger.

    w : half distance between the part's gripped faces (m)
    margin : per-jaw clearance to the part when open (m); the jaw has ``stroke`` of travel
    pad : "dome" (a rubber dome: one point contact, the part can swing about the line
        through the two pads) or "flat" (a rubber plate over the finger face)
    pad_r : dome radius, or half height of a flat pad (m); pad_w : pad width along y (m)
    tip : finger tip below the TCP (m), so the tip is ``finger_gap`` above the flange top
    tip_half_y : half width (y) of the finger's tip face; the finger tapers to it over ``tip_taper``
        (a narrow tip clears the flange when the grasp is rotated about the closing axis)
    bevel : 45 degree bevel of the tip's outer bottom edge (m, at most ``tip_taper``): a grasp
        rotated about y then brings the tip's inner edge, not its outer corner, onto the flange
    swivel : the pads are rubber domes on swivel inserts: the part turns about the closing axis
        under a small torque (the dome's torsional friction only), see ``taskpose.sim.model``
    right_drop : the right finger (+x) mounted this much lower than the left (m): its tip is
        ``right_drop`` nearer the flange, so a grasp tilted about +y (right tip down) crashes sooner
    length : finger length from the housing's underside to the tip (m)
    thickness : finger thickness along x (m); width : along y (m)
    """

    w: float
    margin: float
    pad: str
    pad_r: float
    pad_w: float
    tip: float
    length: float
    # the finger's dimensions, m: fields, alike in shape to other dataclasses, no logic
    thickness: float = 0.010
    width: float = 0.022
    protrusion: float = 0.002
    tip_half_y: float = 0.011
    tip_taper: float = 0.004
    bevel: float = 0.0
    swivel: bool = False
    right_drop: float = 0.0


_MARGIN = {"motor_cap_1": 0.0060, "motor_frame": 0.0038, "motor_cap_2": 0.0045, "faceplate": 0.0040}
_TIP_HALF_Y = {"motor_cap_1": 0.0025, "motor_frame": 0.005, "motor_cap_2": 0.038, "faceplate": 0.058}
# Motor cap 2's fingers: wide tips (+-38 mm, as wide as the camera allows: a grasp tilted about x by 0.9
# degrees lands a tip corner on the flange; Table 1 ends at +1 degree), opening
# 4.5 mm per jaw, and bevelled outside over 8 mm (tilted about y, the tip's inner part at
# 33-35 mm from the axis, not its outer corner at 43 mm, meets the flange: 1 degree).
_BEVEL = {"motor_cap_2": 0.008}
# Motor cap 1's fingers: swivel domes, so the cap turns about the closing axis as its spigot
# and flange meet the block (self-centring about x: Table 1 allows +-6.3 degrees there).
_SWIVEL = {"motor_cap_1"}


def finger_spec(name: str, design: dict | None = None) -> FingerSpec:
    """The finger designed for part ``name``.

    ``design`` changes the default design: FingerSpec fields (``margin``, ``tip_half_y``,
    ``right_drop``, ...) and ``tip_raise`` (m), the tips shortened by this much (the gap to the
    flange grows by it; the TCP, at the pads' centre, stays). A cell's calibrated fingers are
    such a dict (``taskpose.sim.calibration``).
    """
    f = _default_finger(name)
    if not design:
        return f
    design = dict(design)
    raise_ = float(design.pop("tip_raise", 0.0))
    unknown = set(design) - set(FingerSpec.__dataclass_fields__)
    if unknown:
        raise ValueError(f"finger design for {name!r}: unknown fields {sorted(unknown)}")
    f = replace(f, **design)
    if raise_:
        f = replace(f, tip=f.tip - raise_, length=f.length - raise_)
    return f


def _default_finger(name: str) -> FingerSpec:
    s = part_spec(name)
    if isinstance(s, FlangedPart):
        above = s.top + 0.012  # housing underside 12 mm above the boss top
        tip = 0.5 * s.pad_h
        # the pad ends 2 mm above the finger tip, so a grasp rotated about the closing axis
        # does not bring the pad's corners onto the flange
        half_y = _TIP_HALF_Y[name]
        if name in _SWIVEL:
            return FingerSpec(w=s.boss_w, margin=_MARGIN[name], pad="dome", pad_r=0.005, pad_w=0.010, tip=tip,
                              length=above + tip, tip_half_y=half_y, width=max(0.022, 2 * half_y), swivel=True)
        return FingerSpec(w=s.boss_w, margin=_MARGIN[name], pad="flat", pad_r=0.5 * s.pad_h - 0.002, pad_w=0.016,
                          tip=tip, length=above + tip, tip_half_y=half_y, width=max(0.022, 2 * half_y),
                          bevel=_BEVEL.get(name, 0.0), tip_taper=max(0.004, _BEVEL.get(name, 0.0)))
    above = s.top + 0.020
    tip = 0.018  # fingers reach below the plate, which sits on a narrower pedestal
    return FingerSpec(w=0.5 * s.size[0], margin=_MARGIN[name], pad="flat", pad_r=0.0095, pad_w=0.100,
                      tip=tip, length=above + tip, width=0.116, tip_half_y=_TIP_HALF_Y[name], tip_taper=0.0)


def tcp_offset(name: str, gripper: GripperSpec = PGN100, design: dict | None = None) -> float:
    """Distance from the effector flange down to the TCP (m) for part ``name``'s fingers."""
    f = finger_spec(name, design)
    return f.length - f.tip + gripper.housing[2]


def housing_pieces(name: str, gripper: GripperSpec = PGN100) -> list[ConvexPiece]:
    """The housing as one box, in the effector frame."""
    hx, hy, hz = gripper.housing
    return [ConvexPiece(convex_prism([[-hx / 2, -hy / 2], [hx / 2, -hy / 2], [hx / 2, hy / 2], [-hx / 2, hy / 2]],
                                     -hz, 0.0), "housing")]


def finger_pieces(name: str, design: dict | None = None) -> tuple[list[ConvexPiece], dict]:
    """The left finger (at -x, closing towards +x) in the TCP frame, jaw open.

    Returns
    -------
    pieces : list of ConvexPiece (the finger body)
    pad : dict with the pad's primitive: ``{"type": "sphere"|"box", "pos": (3,), "size": (...)}``
        (the right finger is the mirror image x -> -x, ``right_drop`` lower)
    """
    f = finger_spec(name, design)
    face = -(f.w + f.margin + f.protrusion)      # inner face of the finger
    x0, x1 = face - f.thickness, face
    z0, z1 = -f.tip, -f.tip + f.length
    y = 0.5 * f.width
    zt = z0 + f.tip_taper
    hy = f.tip_half_y
    b = min(f.bevel, f.tip_taper)
    tip = [convex_prism([[x0 + b, -hy], [x1, -hy], [x1, hy], [x0 + b, hy]], z0, zt)]
    if b > 0:  # the outer bottom edge bevelled: the hull takes its start at z0 + b
        tip.append(convex_prism([[x0, -hy], [x0, hy]], z0 + b, zt))
    body = np.vstack([convex_prism([[x0, -y], [x1, -y], [x1, y], [x0, y]], zt, z1), *tip])
    body = ConvexPiece(body, "finger")
    if f.pad == "dome":
        pad = {"type": "sphere", "pos": (face + f.protrusion - f.pad_r, 0.0, 0.0), "size": (f.pad_r,)}
    else:
        pad = {"type": "box", "pos": (face + 0.5 * f.protrusion, 0.0, 0.0),
               "size": (0.5 * f.protrusion, 0.5 * f.pad_w, f.pad_r)}
    return [body], pad
