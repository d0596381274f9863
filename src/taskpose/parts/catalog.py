"""The four parts of the paper's tasks, built procedurally (one source of geometry).

Model frame convention (every part)
-----------------------------------
The model frame IS the canonical grasp frame of the part's task, so the
built-in tasks have ``T_model_grasp = identity``:

- origin: the grasp point, midway between the two finger pads at the centre
  of the pad contact patches;
- x: the gripper's closing axis (the pads touch the part's faces x = +-w);
- z: the installation axis, pointing up, away from the surface the part rests
  on (the gripper approaches along -z; the part is installed by moving along -z);
- y = z x x.

Motor cap 1 (task 1), motor frame (task 2) and motor cap 2 (task 3) are cast
and machined parts of the kind the paper's tasks install on a motor block: a
flange with two reamed locating holes on the x axis (they go over the locating
pins of the block), bolt holes, a central bore, and a boss (housing) with two
machined wrench flats at x = +-w that the rubber pads grip. The faceplate
(task 4) follows the Cranfield assembly benchmark's faceplate layout (Collins,
Palmer and Rathmill, 1985): a rectangular plate with the shaft bearing hole,
the lever pivot hole, two round-peg holes and four square-peg holes.

Versions
--------
``version=1`` (the geometry of the slides cell and of the data shipped before the UR5
cells) is the parts as above: apart from the
locating holes (the clearance twin at -x is 1 mm wider than the reamed hole at
+x) they are symmetric under a half turn about z, and motor cap 2 nearly so under
any turn about z, which no depth image of a D415-class sensor tells apart.

``version=2`` (:data:`DEFAULT_PART_VERSION`: the geometry of the UR5 cells, the dataset
and the shipped task models) adds to motor cap 1, the motor
frame and motor cap 2 the one-sided features that their real counterparts
carry, each at least 5 mm in every direction and 12-25 mm high, so that a depth
sensor sees which way round the part is (:data:`FEATURES_V2`, :func:`feature_mesh`;
the faceplate stays the Cranfield faceplate). Everything the cells' mechanics depend on is
version 1's: the flange with its underside, the spigot, the locating and bolt
holes, the boss with the faces the pads grip, the pads' height. The features
but the fixing lugs stand on the flange's top face (never under it), at least 2 mm below the boss
top (so the marker on it and the gripper housing 12 mm above it are unaffected), off the
holes (bolt heads keep 2 mm), and out of the space the fingers and pads sweep
on the approach from above, while closing and opening, and over the tasks'
whole grasp sampling range (``tests/test_parts_v2.py`` checks it with the
finger geometry of :mod:`taskpose.parts.gripper`). The *fixing lugs* lie in the
flange's plane, flush with its top face and 3 mm thinner than the flange, and reach
12-13 mm beyond its outline with an M5 clearance hole, as the cast lugs real end
shields and frames are bolted by: the features on the top face are hidden when a
part lies upside down, and the lugs are what then tells its half turn apart. They
touch neither the start stand's rails nor the block (below 13 degrees of tilt). What each imitates:

- motor cap 1, the drive-end shield (bearing end cap) of a small cast IEC motor:
  on the +y side a *regreasing boss* cast onto the bearing housing (a web 12 mm
  wide from the housing out to y = 37 mm, 18 mm high above the flange, carrying a
  DIN 71412-style grease nipple: a hexagon 10 mm across corners and a ball head,
  24 mm in all) between two cast *stiffening ribs* (5 mm thick, 12 mm high,
  radially from r = 18 to 40 mm at 35 degrees either side of +y; the ribs of real
  end shields, here on the grease side only); on the -y side, off centre at
  x = -13 mm, the *grease relief (outlet) boss* of the same bearing (diameter
  18 mm, 14 mm high, a hexagonal plug on top, 18 mm in all): real end shields have
  the grease inlet and outlet on opposite sides of the bearing; two *fixing lugs*
  (20 x 14 mm, 12 mm beyond the flange) at x = 8-28 mm on either side. The two sides
  nearly balance about the closing axis x: the centre of mass moves 0.34 mm in y
  (about 1 mN m of gravity torque against the swivel domes' 50 mN m).
- motor frame, the stator frame end of a cast-iron IEC motor: on the +y side a
  *terminal box* (44 x 23 mm, 22 mm high) with its lid (48 x 27 x 3 mm,
  overhanging by 2 mm), as bolted to a frame's terminal-box pad; an M25-style
  *cable gland* in the box's +x wall (a hexagon 19 mm across corners, a 15 mm dome
  nut and the 8 mm cable stub, 23 mm out of the wall along +x, its axis 11 mm above
  the flange); on the -y side, off centre at x = -15 mm, a cast *lifting lug*
  (12 mm wide, 8 mm thick, 22 mm high, a 6 mm eye along y); on the -y side too, at
  x = -45 to -25 mm, a *fixing lug* 12 mm beyond the flange. Version 1's
  stiffening ribs stay (the +y one inside the terminal box).
- motor cap 2, the non-drive end shield of a servo motor (round, anodised): on the
  +y side the *connector housing* of the power and feedback connectors, as on
  servo motors' rear end shields (a block 28 x 24 mm, 16 mm high, with the round
  connector sockets of 13 and 11 mm diameter on top, 22 and 20 mm in all); on the
  -y side, off centre at x = -8 mm, a *condensate drain / breather plug boss* at
  the shield's lowest point as mounted (IEC 60034-5 drain holes; diameter 14 mm,
  10 mm high, a hexagonal plug on top, 14 mm in all); a *fixing lug* on the rim at
  -y (x = -12 to 8 mm, 12 mm beyond the rim). No turn about the axis is
  left (version 1's bolt circle made the cap nearly round for the estimators:
  30 and 60 degree confusions), and no half turn.

Version 2 is heavier (cap 1 +12 %, frame +13 %, cap 2 +9 %; the features are
solid) and its centre of mass moves towards +y (frame 3.0 mm, cap 2 1.1 mm), held
by the flat pads' friction; the cells' inertias follow from :func:`part_mesh`.

All dimensions are metres; :func:`export_ply` writes millimetres (BOP units).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
import trimesh

from ..errors import InputError
from ..files import atomic_write
from .shapes import SEGMENTS, box, chamfered_cylinder, cylinder, to_trimesh

__all__ = ["PART_NAMES", "FlangedPart", "PlatePart", "Primitive", "Feature", "part_spec", "part_mesh",
           "part_color", "part_mass", "export_ply", "OBJ_IDS", "DEFAULT_PART_VERSION", "PART_VERSIONS",
           "FEATURES_V2", "feature_mesh"]

PART_NAMES = ("motor_cap_1", "motor_frame", "motor_cap_2", "faceplate")
OBJ_IDS = {"motor_cap_1": 1, "motor_frame": 2, "motor_cap_2": 3, "faceplate": 4}

_COLORS = {
    "motor_cap_1": (64, 92, 140),    # painted blue-grey casting
    "motor_frame": (118, 120, 124),  # grey cast iron
    "motor_cap_2": (52, 54, 58),     # black anodised aluminium
    "faceplate": (200, 170, 110),    # natural beech (the Cranfield kit is wooden)
}

_DENSITY = {"motor_cap_1": 2700.0, "motor_frame": 2700.0, "motor_cap_2": 2700.0, "faceplate": 700.0}

#: The parts version the UR5 cells, the dataset and the task models use (module docstring, Versions).
DEFAULT_PART_VERSION = 2
#: The versions :func:`part_spec` and :func:`part_mesh` know.
PART_VERSIONS = (1, 2)


@dataclass(frozen=True)
class Primitive:
    """A box or a cylinder of a feature, model frame, metres.

    kind : "box" or "cylinder"
    center : (3,) float, the centre of the box or of the cylinder's axis segment
    size : box: (3,) extents; cylinder: (radius, length)
    axis : cylinder axis, "x", "y" or "z"; for a box, its turn about z in degrees ("z": none)
    segments : facets of a cylinder (6: a hexagonal prism, a nut or a plug; its corners on the radius)
    """

    kind: str
    center: tuple
    size: tuple
    axis: str = "z"
    segments: int = 0


@dataclass(frozen=True)
class Feature:
    """A one-sided feature of a version-2 part: the union of ``add`` minus the union of ``cut``.

    ``cut`` removes material of the feature only (a lug's eye), never of the part.
    ``imitates`` names the real feature it is modelled on. ``in_flange``: the feature lies in the
    flange's plane (a fixing lug), flush with its top face and beyond its outline, so that it is
    seen from below too; its underside stays above the flange's seating face. Every other feature
    stands on the flange's top face.
    """

    name: str
    imitates: str
    add: tuple
    cut: tuple = ()
    in_flange: bool = False


@dataclass(frozen=True)
class FlangedPart:
    """A flange with two locating holes and a boss with wrench flats (tasks 1-3).

    Lengths in metres, in the model (= canonical grasp) frame.

    Attributes
    ----------
    name : str
    flange : "rect" or "disc"
    flange_size : (2,) float, x and y extent of a rectangular flange, or (diameter, diameter)
    flange_t : float, flange thickness
    corner_r : float, corner radius of a rectangular flange
    boss_r : float, boss radius; boss_w : float, half distance between the faces the pads touch
        (x = +-boss_w); a round boss (boss_w = boss_r) has no wrench flats
    boss_h : float, boss height above the flange top
    pad_h : float, pad contact height centred on z = 0
    finger_gap : float, clearance between finger tip and flange top at the canonical grasp
    pin_x : float, the anti-rotation hole at (+pin_x, 0) (a clearance hole mirrors it at -pin_x)
    hole_r : float, anti-rotation hole radius; hole_chamfer : float, 45 degree entry chamfer
    bolt_holes : tuple of (x, y, r)
    bore_r : float, central bore radius (blind from below: the marker sits on the boss top)
    spigot_r, spigot_len, spigot_chamfer : float, the locating spigot (register) under the flange,
        which enters the bore of the motor block
    features : tuple of :class:`Feature`, the one-sided features of version 2 (empty in version 1)
    """

    name: str
    flange: str
    flange_size: tuple
    flange_t: float
    corner_r: float
    boss_r: float
    boss_w: float
    boss_h: float
    pad_h: float
    finger_gap: float
    pin_x: float
    hole_r: float
    hole_chamfer: float
    bolt_holes: tuple = field(default_factory=tuple)
    bore_r: float = 0.0
    ribs: bool = False
    spigot_r: float = 0.0
    spigot_len: float = 0.0
    spigot_chamfer: float = 0.0
    features: tuple = ()

    @property
    def flange_top(self) -> float:
        """z of the flange top (m): the pads end ``finger_gap`` above it."""
        return -(0.5 * self.pad_h + self.finger_gap)

    @property
    def bottom(self) -> float:
        """z of the flange underside, the face that seats on the fixture (m)."""
        return self.flange_top - self.flange_t

    @property
    def lowest(self) -> float:
        """z of the lowest point of the part, the spigot's end (m)."""
        return self.bottom - self.spigot_len

    @property
    def top(self) -> float:
        """z of the boss top, where the marker is (m)."""
        return self.flange_top + self.boss_h


@dataclass(frozen=True)
class PlatePart:
    """A flat plate gripped on its two long edges x = +-size[0]/2 (the faceplate, task 4)."""

    name: str
    size: tuple  # (x, y, z) m
    holes: tuple  # (x, y, r) round through holes
    square_holes: tuple  # (x, y, half side)

    @property
    def bottom(self) -> float:
        return -0.5 * self.size[2]

    @property
    def lowest(self) -> float:
        return -0.5 * self.size[2]

    @property
    def top(self) -> float:
        return 0.5 * self.size[2]


_SPECS = {
    "motor_cap_1": FlangedPart(
        name="motor_cap_1", flange="rect", flange_size=(0.110, 0.080), flange_t=0.008, corner_r=0.010,
        boss_r=0.022, boss_w=0.022, boss_h=0.026, pad_h=0.012, finger_gap=0.0002,
        pin_x=0.042, hole_r=0.00415, hole_chamfer=0.0005,
        bolt_holes=tuple((sx * 0.042, sy * 0.028, 0.0033) for sx in (-1, 1) for sy in (-1, 1)),
        bore_r=0.012, spigot_r=0.020, spigot_len=0.006, spigot_chamfer=0.0002),
    "motor_frame": FlangedPart(
        name="motor_frame", flange="rect", flange_size=(0.150, 0.104), flange_t=0.012, corner_r=0.008,
        boss_r=0.030, boss_w=0.030, boss_h=0.034, pad_h=0.016, finger_gap=0.0007,
        pin_x=0.060, hole_r=0.0053, hole_chamfer=0.0012,
        bolt_holes=tuple((sx * 0.060, sy * 0.038, 0.0045) for sx in (-1, 1) for sy in (-1, 1)),
        bore_r=0.022, ribs=True, spigot_r=0.030, spigot_len=0.005, spigot_chamfer=0.0002),
    "motor_cap_2": FlangedPart(
        name="motor_cap_2", flange="disc", flange_size=(0.120, 0.120), flange_t=0.010, corner_r=0.0,
        boss_r=0.025, boss_w=0.025, boss_h=0.028, pad_h=0.014, finger_gap=0.0006,
        pin_x=0.036, hole_r=0.0042, hole_chamfer=0.0020,
        bolt_holes=tuple((0.050 * np.cos(a), 0.050 * np.sin(a), 0.0033)
                         for a in np.deg2rad([45, 135, 225, 315, 90, 270])),
        bore_r=0.014, spigot_r=0.024, spigot_len=0.006, spigot_chamfer=0.0005),
    "faceplate": PlatePart(
        name="faceplate", size=(0.100, 0.150, 0.010),
        holes=((0.0, 0.035, 0.0080), (0.0, -0.045, 0.0050), (0.030, 0.000, 0.0050), (-0.030, 0.000, 0.0050)),
        square_holes=tuple((sx * 0.035, sy * 0.060, 0.0050) for sx in (-1, 1) for sy in (-1, 1))),
}




def _box(x0, x1, y0, y1, z0, z1) -> Primitive:
    return Primitive("box", (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1)), (x1 - x0, y1 - y0, z1 - z0))


def _zcyl(x, y, r, z0, z1, segments=0) -> Primitive:
    return Primitive("cylinder", (x, y, 0.5 * (z0 + z1)), (r, z1 - z0), "z", segments)


def _rib(angle_deg, r0, r1, thickness, z0, z1) -> Primitive:
    """A straight rib radially from r0 to r1 (m) at ``angle_deg`` from +x (a box turned about z)."""
    a = np.deg2rad(angle_deg)
    r = 0.5 * (r0 + r1)
    return Primitive("box", (r * np.cos(a), r * np.sin(a), 0.5 * (z0 + z1)), (r1 - r0, thickness, z1 - z0),
                     axis=f"{angle_deg:g}")


# Features start 0.1 mm inside the flange's top face (a sound union), never lower.
_SINK = 1e-4


# A fixing lug is this much thinner than its flange, flush with the top face: reaching 12-13 mm
# beyond the flange's edge, it stays above the plane of that edge up to a tilt of 13 degrees (Table
# 1's largest, rx and ry at once, is 6.3), so the flange meets the block first and the lugs change
# no contact of the installation.
_LUG_RELIEF = 0.003


def _fixing_lug(s: FlangedPart, name, imitates, x0, x1, y0, y1, hole_xy) -> Feature:
    """A fixing lug in the flange's plane: a box from (x0, y0) to (x1, y1), from the flange's top face
    down to ``_LUG_RELIEF`` above its underside, with an M5 clearance hole (5.5 mm) at ``hole_xy``
    beyond the outline."""
    r = 0.00275
    return Feature(name, imitates,
                   add=(_box(x0, x1, y0, y1, s.bottom + _LUG_RELIEF, s.flange_top),),
                   cut=(_zcyl(hole_xy[0], hole_xy[1], r, s.bottom - 1e-3, s.flange_top + 1e-3),),
                   in_flange=True)


def _features_v2(name: str) -> tuple:
    """The one-sided features of ``name``'s version 2 (module docstring), from version 1's flange top."""
    s = _SPECS[name]
    if not isinstance(s, FlangedPart):
        return ()  # the faceplate stays the Cranfield faceplate
    ft = s.flange_top
    b = ft - _SINK
    if name == "motor_cap_1":
        return (
            Feature("grease_nipple_boss",
                    "regreasing boss cast on the bearing housing of a drive-end shield, with a DIN 71412 "
                    "grease nipple (hexagon and ball head)",
                    add=(_box(-0.006, 0.006, 0.018, 0.031, b, ft + 0.018),
                         _zcyl(0.0, 0.031, 0.006, b, ft + 0.018),
                         _zcyl(0.0, 0.031, 0.0050, ft + 0.0179, ft + 0.022, segments=6),
                         _zcyl(0.0, 0.031, 0.0025, ft + 0.0219, ft + 0.024))),
            Feature("stiffening_ribs",
                    "cast stiffening ribs from the bearing housing to the flange, on the grease side only",
                    add=tuple(_rib(a, 0.018, 0.040, 0.005, b, ft + 0.012) for a in (55.0, 125.0))),
            Feature("grease_relief_boss",
                    "grease outlet (relief plug) boss of the same bearing, on the opposite side",
                    add=(_zcyl(-0.013, -0.029, 0.009, b, ft + 0.014),
                         _zcyl(-0.013, -0.029, 0.0060, ft + 0.0139, ft + 0.018, segments=6))),
            # one lug on each side at +x: the pair balances about the swivel axis x, and no turn
            # maps it onto itself (a half turn about z puts it at -x)
            *(_fixing_lug(s, f"fixing_lug_{side}", "cast fixing lug of a flange-mounted end shield, with "
                          "its bolt hole", 0.008, 0.028, *sorted((sy * 0.038, sy * 0.052)), (0.018, sy * 0.046))
              for side, sy in (("plus_y", 1.0), ("minus_y", -1.0))),
        )
    if name == "motor_frame":
        zc = ft + 0.011  # the gland's axis, mid height of the terminal box
        return (
            Feature("terminal_box",
                    "terminal box bolted to the terminal-box pad of a cast-iron IEC motor frame, with its lid",
                    add=(_box(-0.022, 0.022, 0.025, 0.048, b, ft + 0.022),
                         _box(-0.024, 0.024, 0.023, 0.050, ft + 0.0219, ft + 0.025))),
            Feature("cable_gland",
                    "M25 cable gland in the terminal box's side wall: hexagon body, dome nut, cable",
                    add=(Primitive("cylinder", (0.0255, 0.0365, zc), (0.0095, 0.0075), "x", 6),
                         Primitive("cylinder", (0.0325, 0.0365, zc), (0.0075, 0.0071), "x"),
                         Primitive("cylinder", (0.0405, 0.0365, zc), (0.0040, 0.0091), "x"))),
            Feature("lifting_lug",
                    "cast lifting lug (eye) on one side of the frame",
                    add=(_box(-0.021, -0.009, -0.046, -0.038, b, ft + 0.016),
                         Primitive("cylinder", (-0.015, -0.042, ft + 0.016), (0.006, 0.008), "y")),
                    cut=(Primitive("cylinder", (-0.015, -0.042, ft + 0.016), (0.003, 0.010), "y"),)),
            _fixing_lug(s, "fixing_lug", "cast fixing foot lug of a frame, with its bolt hole, on the side "
                        "opposite the terminal box", -0.045, -0.025, -0.064, -0.050, (-0.035, -0.0585)),
        )
    if name == "motor_cap_2":
        return (
            Feature("connector_housing",
                    "housing of the power and feedback connectors on the non-drive end shield of a servo motor",
                    add=(_box(-0.014, 0.014, 0.020, 0.044, b, ft + 0.016),
                         _zcyl(-0.0065, 0.035, 0.0065, ft + 0.0159, ft + 0.022),
                         _zcyl(0.0070, 0.035, 0.0055, ft + 0.0159, ft + 0.020))),
            Feature("drain_plug_boss",
                    "condensate drain / breather plug boss at the end shield's lowest point (IEC 60034-5)",
                    add=(_zcyl(-0.008, -0.036, 0.007, b, ft + 0.010),
                         _zcyl(-0.008, -0.036, 0.0050, ft + 0.0099, ft + 0.014, segments=6))),
            _fixing_lug(s, "fixing_lug", "fixing lug on the rim of the end shield, with its bolt hole",
                        -0.012, 0.008, -0.072, -0.057, (-0.002, -0.0655)),
        )
    return ()


#: The version-2 features of each part (name -> tuple of :class:`Feature`); the faceplate has none.
FEATURES_V2 = {name: _features_v2(name) for name in PART_NAMES}

#: Version 2's lead-ins, besides its features: motor cap 1's anti-rotation hole has a 0.1 mm
#: edge break (0.5 mm: its yaw limit, Table 1's 0.5 degrees, was captured to beyond 1 degree),
#: the motor frame's a 1.0 mm chamfer (1.2).
_LEAD_INS_V2 = {"motor_cap_1": {"hole_chamfer": 0.0001}, "motor_frame": {"hole_chamfer": 0.0010}}

_SPECS_V2 = {name: (replace(s, features=FEATURES_V2[name], **_LEAD_INS_V2.get(name, {}))
                    if isinstance(s, FlangedPart) else s)
             for name, s in _SPECS.items()}


def _check_name(name: str) -> str:
    if name not in _SPECS:
        raise InputError(f"unknown part {name!r}; known parts: {', '.join(PART_NAMES)}", field="part")
    return name


def _check_version(version) -> int:
    if isinstance(version, bool) or version not in PART_VERSIONS:
        raise InputError(f"unknown parts version {version!r}; known versions: "
                         f"{', '.join(map(str, PART_VERSIONS))}", field="version")
    return int(version)


def part_spec(name: str, version: int = DEFAULT_PART_VERSION):
    """The dimensional specification (:class:`FlangedPart` or :class:`PlatePart`) of a part.

    Version 2 differs from version 1 in ``features`` (module docstring, Versions) and in the
    lead-ins of its hole or spigot (``_LEAD_INS_V2``).
    """
    _check_name(name)
    return (_SPECS if _check_version(version) == 1 else _SPECS_V2)[name]


def _rounded_rect(sx, sy, r, z0, z1):
    if r <= 0:
        return box((sx, sy, z1 - z0), (0, 0, 0.5 * (z0 + z1)))
    core = box((sx - 2 * r, sy, z1 - z0), (0, 0, 0.5 * (z0 + z1))) + box((sx, sy - 2 * r, z1 - z0),
                                                                          (0, 0, 0.5 * (z0 + z1)))
    for cx in (-1, 1):
        for cy in (-1, 1):
            core = core + cylinder(r, z0, z1, (cx * (0.5 * sx - r), cy * (0.5 * sy - r)))
    return core


def _flanged_solid(s: FlangedPart):
    ft, fb = s.flange_top, s.bottom
    if s.flange == "disc":
        solid = cylinder(0.5 * s.flange_size[0], fb, ft)
    else:
        solid = _rounded_rect(s.flange_size[0], s.flange_size[1], s.corner_r, fb, ft)
    boss = chamfered_cylinder(s.boss_r, ft - 1e-4, s.top, 0.0015)
    if s.spigot_len > 0:
        solid = solid + chamfered_cylinder(s.spigot_r, s.lowest, fb + 1e-4, s.spigot_chamfer, top=False)
    flats = box((2 * s.boss_w, 2 * s.boss_r + 0.002, s.boss_h + 0.002), (0, 0, ft + 0.5 * s.boss_h))
    solid = solid + (boss ^ flats)
    if s.ribs:  # stiffening ribs from boss to flange corners along y
        for sy in (-1, 1):
            y0 = sy * (s.boss_r - 0.002)
            y1 = sy * (0.5 * s.flange_size[1] - 0.006)
            rib = box((0.008, abs(y1 - y0), 0.012), (0, 0.5 * (y0 + y1), ft + 0.006))
            solid = solid + rib
    cut = None
    for sx in (-1, 1):  # anti-rotation hole (+x) and its clearance twin (-x), chamfered underneath
        r = s.hole_r if sx > 0 else s.hole_r + 0.001
        h = cylinder(r, fb - 1e-3, ft + 1e-3, (sx * s.pin_x, 0.0))
        c = s.hole_chamfer
        if c > 0:
            from manifold3d import Manifold

            cone = Manifold.cylinder(c + 1e-3, r + c + 1e-3, r, 128).translate(
                (sx * s.pin_x, 0.0, fb - 1e-3))
            h = h + cone
        cut = h if cut is None else cut + h
    for x, y, r in s.bolt_holes:
        cut = cut + cylinder(r, fb - 1e-3, ft + 1e-3, (x, y))
    if s.bore_r > 0:  # blind bore from below, 4 mm wall left under the marker
        cut = cut + cylinder(s.bore_r, s.lowest - 1e-3, s.top - 0.004)
    return solid - cut


def _plate_solid(s: PlatePart):
    sx, sy, sz = s.size
    solid = _rounded_rect(sx, sy, 0.005, -0.5 * sz, 0.5 * sz)
    for x, y, r in s.holes:
        solid = solid - cylinder(r, -sz, sz, (x, y))
    for x, y, h in s.square_holes:
        solid = solid - box((2 * h, 2 * h, 2 * sz), (x, y, 0.0))
    return solid


def _primitive_solid(p: Primitive):
    from manifold3d import Manifold

    if p.kind == "box":
        if p.axis in ("", "z"):
            return box(p.size, p.center)
        # a box turned about z by ``axis`` degrees (a radial rib)
        return box(p.size).rotate((0.0, 0.0, float(p.axis))).translate(tuple(float(c) for c in p.center))
    if p.kind != "cylinder":
        raise ValueError(f"unknown primitive kind {p.kind!r}")
    r, length = p.size
    solid = Manifold.cylinder(float(length), float(r), float(r), int(p.segments or SEGMENTS), True)
    if p.axis == "x":
        solid = solid.rotate((0.0, 90.0, 0.0))
    elif p.axis == "y":
        solid = solid.rotate((90.0, 0.0, 0.0))
    return solid.translate(tuple(float(c) for c in p.center))


def _feature_solid(f: Feature):
    solid = None
    for p in f.add:
        solid = _primitive_solid(p) if solid is None else solid + _primitive_solid(p)
    for p in f.cut:
        solid = solid - _primitive_solid(p)
    return solid


@lru_cache(maxsize=None)
def _mesh(name: str, version: int = 1) -> trimesh.Trimesh:
    s = _SPECS[name] if version == 1 else _SPECS_V2[name]
    solid = _flanged_solid(s) if isinstance(s, FlangedPart) else _plate_solid(s)
    for f in getattr(s, "features", ()):
        solid = solid + _feature_solid(f)
    return to_trimesh(solid)


def part_mesh(name: str, version: int = DEFAULT_PART_VERSION) -> trimesh.Trimesh:
    """Watertight triangle mesh of a part, metres, in its model frame (module docstring).

    Parameters
    ----------
    name : str, one of :data:`PART_NAMES`
    version : int, one of :data:`PART_VERSIONS` (module docstring, Versions)

    Returns
    -------
    trimesh.Trimesh, a fresh copy (callers may modify it)
    """
    return _mesh(_check_name(name), _check_version(version)).copy()


def feature_mesh(name: str, feature: str | None = None) -> trimesh.Trimesh | None:
    """The solid of one version-2 feature of ``name`` (or of all, ``feature=None``), metres, model frame.

    Returns None for a part without version-2 features (the faceplate).
    """
    feats = [f for f in FEATURES_V2[_check_name(name)] if feature is None or f.name == feature]
    if feature is not None and not feats:
        raise InputError(f"part {name!r} has no version-2 feature {feature!r}", field="feature")
    if not feats:
        return None
    solid = _feature_solid(feats[0])
    for f in feats[1:]:
        solid = solid + _feature_solid(f)
    return to_trimesh(solid)


def part_color(name: str) -> np.ndarray:
    """A plausible industrial colour of the part, (3,) uint8 RGB."""
    return np.array(_COLORS[_check_name(name)], dtype=np.uint8)


def part_mass(name: str, version: int = DEFAULT_PART_VERSION) -> float:
    """Mass of the part (kg) from its mesh volume and material density."""
    return float(_mesh(_check_name(name), _check_version(version)).volume * _DENSITY[name])


def export_ply(name: str, path, version: int = DEFAULT_PART_VERSION) -> None:
    """Write the part's mesh as binary PLY in millimetres (BOP model units), with vertex colours."""
    mesh = part_mesh(name, version)
    mesh.apply_scale(1000.0)
    rgba = np.append(part_color(name), 255).astype(np.uint8)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile(rgba, (len(mesh.vertices), 1)))
    blob = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=True)
    with atomic_write(path, "wb") as fh:
        fh.write(blob)
