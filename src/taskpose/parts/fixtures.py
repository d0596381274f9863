"""Fixtures of the cells: the motor block each part installs on, the start stand, Task 4's container.

Every fixture is a list of convex pieces (:class:`~taskpose.parts.collision.ConvexPiece`,
metres, in the fixture's own frame) that MuJoCo collides exactly, and a
watertight mesh for rendering (:func:`fixture_mesh`).

Frames: the motor block's frame (the installation *target*) has its origin
on the block's top face at the centre of the bore, z up, x towards the
anti-rotation pin; a perfectly installed part has ``T_target_model`` =
translation (0, 0, -bottom) (its flange underside on the top face, spigot in the
bore, hole over the pin). The start stand's frame has its origin on the top
faces of its two rails, centred between them; the container's frame has its
origin on the inside floor, at the centre.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .catalog import FlangedPart, part_spec
from .collision import ConvexPiece, cylinder_points, rect_minus_tiles
from .shapes import convex_prism, square_hole_tile

__all__ = ["BlockSpec", "block_spec", "motor_block", "start_stand", "container", "ContainerSpec",
           "CONTAINER", "fixture_mesh", "installed_offset"]


@dataclass(frozen=True)
class BlockSpec:
    """The motor block's locating features for one part (metres).

    bore_clearance : radial clearance between the part's spigot and the block's bore
    bore_chamfer : 45 degree chamfer at the bore's mouth
    pin_r : anti-rotation pin radius; the part's hole is ``hole_r``, so the radial clearance is
        ``hole_r - pin_r``
    pin_height : pin protrusion above the top face; pin_chamfer : chamfer of its tip
    size : (3,) block extent; the top face is at z = 0
    """

    bore_clearance: float
    bore_chamfer: float
    pin_r: float
    pin_height: float
    pin_chamfer: float
    size: tuple = (0.16, 0.12, 0.06)


_BLOCKS = {
    # radial clearances 0.05-0.25 mm (diametral 0.1-0.5 mm), chamfered
    "motor_cap_1": BlockSpec(bore_clearance=0.0001, bore_chamfer=0.0005, pin_r=0.0040, pin_height=0.0060,
                             pin_chamfer=0.0001),
    # motor frame: a sharp dowel, so the hole's chamfer captures a yaw of about 1.35 degrees
    # (a 0.2 mm pin chamfer took it to the Table 1 limit, 1.5 degrees)
    "motor_frame": BlockSpec(bore_clearance=0.00025, bore_chamfer=0.0018, pin_r=0.0050, pin_height=0.0050,
                             pin_chamfer=0.0, size=(0.20, 0.14, 0.06)),
    # motor cap 2: the spigot (0.25 mm radial clearance) leads, the pin (3 mm, shorter than the
    # 6 mm spigot) enters the hole only once the spigot has centred the cap, so its 2 mm entry
    # chamfer turns the cap about the spigot without wedging it (a pin as tall as the spigot
    # tilted the cap and jammed the spigot in its bore); a dowel in a slip fit (0.05 mm radial)
    # with a sharp edge: the hole's chamfer captures a yaw of about 3.5 degrees (Table 1: 4).
    "motor_cap_2": BlockSpec(bore_clearance=0.00025, bore_chamfer=0.0025, pin_r=0.00415, pin_height=0.0030,
                             pin_chamfer=0.0),
}


def block_spec(name: str) -> BlockSpec:
    """The :class:`BlockSpec` of the block ``name`` (a part of tasks 1-3) installs on."""
    part_spec(name)
    return _BLOCKS[name]


def installed_offset(name: str) -> np.ndarray:
    """``T_target_model`` (4, 4) of the part perfectly installed on its block (or container floor)."""
    s = part_spec(name)
    T = np.eye(4)
    T[2, 3] = -s.bottom
    return T


def motor_block(name: str) -> list[ConvexPiece]:
    """Convex pieces of the motor block of part ``name``: top slab with the exact chamfered bore, pin."""
    s: FlangedPart = part_spec(name)
    b = block_spec(name)
    sx, sy, sz = b.size
    r_bore = s.spigot_r + b.bore_clearance
    depth = s.spigot_len + 0.002
    half = r_bore + b.bore_chamfer + 0.006
    pieces = [ConvexPiece(v, "bore") for v in
              square_hole_tile((0.0, 0.0), half, r_bore, -depth, 0.0, chamfer=b.bore_chamfer, chamfer_side="top",
                               n=32)]
    pieces += [ConvexPiece(v, "block") for v in rect_minus_tiles(sx, sy, [(0.0, 0.0, half)], -depth, 0.0)]
    pieces.append(ConvexPiece(convex_prism([[-sx / 2, -sy / 2], [sx / 2, -sy / 2], [sx / 2, sy / 2],
                                            [-sx / 2, sy / 2]], -sz, -depth), "block"))
    pieces.append(ConvexPiece(cylinder_points(b.pin_r, -0.002, b.pin_height, (s.pin_x, 0.0),
                                              chamfer_top=b.pin_chamfer), "pin"))
    return pieces


def start_stand(name: str) -> list[ConvexPiece]:
    """Two rails the part rests on by its flange (spigot hanging between them), free to slide along x.

    The parallel jaws centre the part along their closing axis x by pushing it
    along the rails, as on the real cell's start fixture.
    """
    s = part_spec(name)
    if isinstance(s, FlangedPart):
        gap = s.spigot_r + 0.003
        outer = 0.5 * s.flange_size[1] - 0.004
        if s.flange == "disc":
            outer = 0.5 * s.flange_size[0] / np.sqrt(2.0) - 0.002
        length = s.flange_size[0] + 0.03  # the jaws may push the part +-10 mm along the rails
        height = s.spigot_len + 0.02
    else:  # the plate sits on a pedestal narrower than it, so the fingers reach below its edges
        gap, outer = 0.0, 0.5 * s.size[1] - 0.01
        length = s.size[0] - 0.03
        height = 0.03
    pieces = []
    if gap > 0:
        for sign in (-1, 1):
            y0, y1 = sorted((sign * gap, sign * outer))
            pieces.append(ConvexPiece(convex_prism([[-length / 2, y0], [length / 2, y0], [length / 2, y1],
                                                    [-length / 2, y1]], -height, 0.0), "rail"))
    else:
        pieces.append(ConvexPiece(convex_prism([[-length / 2, -outer], [length / 2, -outer], [length / 2, outer],
                                                [-length / 2, outer]], -height, 0.0), "pedestal"))
        # four posts beyond the plate's ends, where the long jaws come down if the grasp is far
        # off centre along the edge
        sx, sy, sz = s.size
        for cx in (-1, 1):
            for cy in (-1, 1):
                x0, x1 = sorted((cx * 0.052, cx * 0.072))
                y0, y1 = sorted((cy * (0.5 * sy + 0.002), cy * (0.5 * sy + 0.015)))
                pieces.append(ConvexPiece(convex_prism([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], -height, sz),
                                          "pedestal"))
    return pieces


@dataclass(frozen=True)
class ContainerSpec:
    """Task 4's open box (metres): inside extent, wall thickness, wall height above the floor."""

    inner: tuple = (0.131, 0.178)
    wall: float = 0.006
    height: float = 0.06
    floor: float = 0.006


CONTAINER = ContainerSpec()


def container(spec: ContainerSpec = CONTAINER) -> list[ConvexPiece]:
    """Convex pieces of the container: floor and four walls, origin on the inside floor centre."""
    ix, iy = spec.inner
    w, h, f = spec.wall, spec.height, spec.floor
    ox, oy = ix / 2 + w, iy / 2 + w

    def slab(x0, x1, y0, y1, z0, z1):
        return convex_prism([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], z0, z1)

    return [ConvexPiece(slab(-ox, ox, -oy, oy, -f, 0.0), "floor"),
            ConvexPiece(slab(-ox, -ix / 2, -oy, oy, 0.0, h), "wall"),
            ConvexPiece(slab(ix / 2, ox, -oy, oy, 0.0, h), "wall"),
            ConvexPiece(slab(-ix / 2, ix / 2, -oy, -iy / 2, 0.0, h), "wall"),
            ConvexPiece(slab(-ix / 2, ix / 2, iy / 2, oy, 0.0, h), "wall")]


def fixture_mesh(pieces) -> trimesh.Trimesh:
    """A render mesh of convex pieces: the concatenation of their hulls (each watertight)."""
    return trimesh.util.concatenate([trimesh.convex.convex_hull(p.vertices) for p in pieces])
