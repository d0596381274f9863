"""Convex collision pieces of parts and fixtures, exact at holes and pins.

MuJoCo collides every mesh as its convex hull, so a part with a hole, or a
fixture with a bore, is given as a set of convex pieces (DESIGN.md,
simulation notes): exact wedges around each hole (``shapes.square_hole_tile``),
boxes for the rest, one convex solid per boss, spigot and pin. The pieces are
returned as vertex arrays (metres, in the frame of their body); MuJoCo takes
their hulls. Features that never touch anything in the cells (bolt holes, the
bore inside the boss) are left out.
"""
from __future__ import annotations

import numpy as np

from .catalog import DEFAULT_PART_VERSION, FlangedPart, PlatePart, part_spec
from .shapes import convex_prism, square_hole_tile

__all__ = ["ConvexPiece", "part_collision", "feature_pieces", "cylinder_points", "rect_minus_tiles"]


class ConvexPiece:
    """One convex collision solid: ``vertices`` (N, 3) m and a role name (``"pad_face"``, ...)."""

    __slots__ = ("vertices", "role")

    def __init__(self, vertices, role):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.role = role

    def __repr__(self):
        return f"ConvexPiece({self.role}, {len(self.vertices)} vertices)"


def cylinder_points(radius, z0, z1, center=(0.0, 0.0), chamfer_top=0.0, chamfer_bottom=0.0, n=48):
    """Vertices of a convex (chamfered) cylinder along z: polygon rings at the ends and chamfer starts.

    The ring polygon circumscribes the circle (faces tangent at ``radius``) when
    used for pins it is *inscribed* instead, so that a pin of nominal radius r
    never exceeds r: here the vertices lie on the circle (inscribed polygon).
    """
    a = 2 * np.pi * np.arange(n) / n
    ring = np.column_stack([np.cos(a), np.sin(a)])
    rings = []
    if chamfer_bottom > 0:
        rings += [(radius - chamfer_bottom, z0), (radius, z0 + chamfer_bottom)]
    else:
        rings += [(radius, z0)]
    if chamfer_top > 0:
        rings += [(radius, z1 - chamfer_top), (radius - chamfer_top, z1)]
    else:
        rings += [(radius, z1)]
    pts = [np.column_stack([ring * r + np.asarray(center), np.full(n, z)]) for r, z in rings]
    return np.vstack(pts)


def rect_minus_tiles(sx, sy, tiles, z0, z1):
    """Convex boxes covering the rectangle [-sx/2, sx/2] x [-sy/2, sy/2] minus square tiles.

    ``tiles`` : list of (cx, cy, half) squares on the x axis (cy = 0), disjoint.
    Returns a list of (8, 3) vertex arrays.
    """
    xs = sorted(tiles, key=lambda t: t[0])
    pieces = []
    x_edges = [-0.5 * sx]
    for cx, cy, h in xs:
        x_edges += [cx - h, cx + h]
    x_edges.append(0.5 * sx)
    # full-height strips between tiles
    for k in range(0, len(x_edges), 2):
        xa, xb = x_edges[k], x_edges[k + 1]
        if xb - xa > 1e-6:
            pieces.append(convex_prism([[xa, -0.5 * sy], [xb, -0.5 * sy], [xb, 0.5 * sy], [xa, 0.5 * sy]], z0, z1))
    # above and below each tile
    for cx, cy, h in xs:
        for ya, yb in ((cy + h, 0.5 * sy), (-0.5 * sy, cy - h)):
            if yb - ya > 1e-6:
                pieces.append(convex_prism([[cx - h, ya], [cx + h, ya], [cx + h, yb], [cx - h, yb]], z0, z1))
    return pieces


def _boss_points(s: FlangedPart, n=64):
    a = 2 * np.pi * np.arange(n) / n
    pts = np.column_stack([s.boss_r * np.cos(a), s.boss_r * np.sin(a)])
    pts[:, 0] = np.clip(pts[:, 0], -s.boss_w, s.boss_w)
    z0, z1 = s.flange_top, s.top
    return np.vstack([np.column_stack([pts, np.full(n, z0)]), np.column_stack([pts, np.full(n, z1)])])


def feature_pieces(name: str, version: int = DEFAULT_PART_VERSION) -> list[ConvexPiece]:
    """The version-2 features of a part as convex pieces (role ``"feature"``): each box or
    cylinder the feature adds is one piece; the material a feature cuts from itself (a lug's
    eye) is left solid, which only the fingers beyond the sampling range could tell."""
    from .catalog import _primitive_solid

    out = []
    for feature in part_spec(name, version).features if isinstance(part_spec(name, version), FlangedPart) else ():
        for p in feature.add:
            v = np.asarray(_primitive_solid(p).to_mesh().vert_properties, dtype=np.float64)[:, :3]
            out.append(ConvexPiece(v, "feature"))
    return out


def part_collision(name: str, version: int = DEFAULT_PART_VERSION) -> list[ConvexPiece]:
    """Convex collision pieces of a part in its model frame (metres).

    Flanged parts: the flange with its exact anti-rotation hole (wedges with the
    entry chamfer), the locating spigot under the flange (chamfered cylinder),
    the boss whose flats the pads grip, and in version 2 the features
    (:func:`feature_pieces`). The faceplate: one box (its holes meet nothing in task 4).
    """
    s = part_spec(name, version)
    if isinstance(s, PlatePart):
        sx, sy, sz = s.size
        return [ConvexPiece(convex_prism([[-sx / 2, -sy / 2], [sx / 2, -sy / 2], [sx / 2, sy / 2], [-sx / 2, sy / 2]],
                                         -sz / 2, sz / 2), "plate")]
    pieces = []
    fb, ft = s.bottom, s.flange_top
    sx, sy = s.flange_size
    if s.flange == "disc":  # the square inscribed in the disc carries the seat contact
        sx = sy = s.flange_size[0] / np.sqrt(2.0)
    half = min(0.5 * sy, s.hole_r + max(0.004, 2 * s.hole_chamfer), 0.5 * sx - s.pin_x)
    half = max(half, s.hole_r + s.hole_chamfer + 0.0015)
    for v in square_hole_tile((s.pin_x, 0.0), half, s.hole_r, fb, ft, chamfer=s.hole_chamfer, chamfer_side="bottom"):
        pieces.append(ConvexPiece(v, "flange_hole"))
    for v in rect_minus_tiles(sx, sy, [(s.pin_x, 0.0, half)], fb, ft):
        pieces.append(ConvexPiece(v, "flange"))
    pieces.append(ConvexPiece(_boss_points(s), "boss"))
    if s.spigot_len > 0:
        pieces.append(ConvexPiece(cylinder_points(s.spigot_r, fb - s.spigot_len, fb + 1e-4,
                                                  chamfer_bottom=s.spigot_chamfer), "spigot"))
    return pieces + feature_pieces(name, version)
