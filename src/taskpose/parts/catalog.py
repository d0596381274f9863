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

All dimensions are metres; :func:`export_ply` writes millimetres (BOP units).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import trimesh

from ..errors import InputError
from ..files import atomic_write
from .shapes import box, chamfered_cylinder, cylinder, to_trimesh

__all__ = ["PART_NAMES", "FlangedPart", "PlatePart", "part_spec", "part_mesh", "part_color",
           "part_mass", "export_ply", "OBJ_IDS"]

PART_NAMES = ("motor_cap_1", "motor_frame", "motor_cap_2", "faceplate")
OBJ_IDS = {"motor_cap_1": 1, "motor_frame": 2, "motor_cap_2": 3, "faceplate": 4}

_COLORS = {
    "motor_cap_1": (64, 92, 140),    # painted blue-grey casting
    "motor_frame": (118, 120, 124),  # grey cast iron
    "motor_cap_2": (52, 54, 58),     # black anodised aluminium
    "faceplate": (200, 170, 110),    # natural beech (the Cranfield kit is wooden)
}

_DENSITY = {"motor_cap_1": 2700.0, "motor_frame": 2700.0, "motor_cap_2": 2700.0, "faceplate": 700.0}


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


def _check_name(name: str) -> str:
    if name not in _SPECS:
        raise InputError(f"unknown part {name!r}; known parts: {', '.join(PART_NAMES)}", field="part")
    return name


def part_spec(name: str):
    """The dimensional specification (:class:`FlangedPart` or :class:`PlatePart`) of a part."""
    return _SPECS[_check_name(name)]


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


@lru_cache(maxsize=None)
def _mesh(name: str) -> trimesh.Trimesh:
    s = _SPECS[name]
    solid = _flanged_solid(s) if isinstance(s, FlangedPart) else _plate_solid(s)
    return to_trimesh(solid)


def part_mesh(name: str) -> trimesh.Trimesh:
    """Watertight triangle mesh of a part, metres, in its model frame (module docstring).

    Parameters
    ----------
    name : str, one of :data:`PART_NAMES`

    Returns
    -------
    trimesh.Trimesh, a fresh copy (callers may modify it)
    """
    return _mesh(_check_name(name)).copy()


def part_color(name: str) -> np.ndarray:
    """A plausible industrial colour of the part, (3,) uint8 RGB."""
    return np.array(_COLORS[_check_name(name)], dtype=np.uint8)


def part_mass(name: str) -> float:
    """Mass of the part (kg) from its mesh volume and material density."""
    return float(_mesh(_check_name(name)).volume * _DENSITY[name])


def export_ply(name: str, path) -> None:
    """Write the part's mesh as binary PLY in millimetres (BOP model units), with vertex colours."""
    mesh = part_mesh(name)
    mesh.apply_scale(1000.0)
    rgba = np.append(part_color(name), 255).astype(np.uint8)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile(rgba, (len(mesh.vertices), 1)))
    blob = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=True)
    with atomic_write(path, "wb") as fh:
        fh.write(blob)
