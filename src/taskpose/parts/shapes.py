"""Solid-modelling helpers: manifold3d CSG primitives and their conversion to trimesh.

All lengths are metres. Every solid is a ``manifold3d.Manifold`` (watertight by
construction); :func:`to_trimesh` turns it into a ``trimesh.Trimesh``.
"""
from __future__ import annotations

import numpy as np
import trimesh
from manifold3d import Manifold, Mesh

__all__ = ["SEGMENTS", "box", "cylinder", "chamfered_cylinder", "to_trimesh", "from_trimesh",
           "convex_prism", "square_hole_tile"]

#: Facets per full circle of curved surfaces (about 1.2 mm chords at 50 mm radius).
SEGMENTS = 128


def box(size, center=(0.0, 0.0, 0.0)) -> Manifold:
    """Axis-aligned box of ``size`` (3,) m centred at ``center`` (3,) m."""
    return Manifold.cube(tuple(float(s) for s in size), True).translate(tuple(float(c) for c in center))


def cylinder(radius, z0, z1, center=(0.0, 0.0), segments=SEGMENTS) -> Manifold:
    """Cylinder along z from ``z0`` to ``z1`` (m) with axis at ``center`` (x, y)."""
    h = float(z1 - z0)
    return Manifold.cylinder(h, float(radius), float(radius), segments).translate(
        (float(center[0]), float(center[1]), float(z0)))


def chamfered_cylinder(radius, z0, z1, chamfer, center=(0.0, 0.0), top=True, segments=SEGMENTS) -> Manifold:
    """Cylinder whose top (or bottom) edge is bevelled at 45 degrees by ``chamfer`` m."""
    h = float(z1 - z0)
    c = min(float(chamfer), 0.5 * h, 0.95 * float(radius))
    body = Manifold.cylinder(h - c, float(radius), float(radius), segments)
    tip = Manifold.cylinder(c, float(radius), float(radius) - c, segments).translate((0.0, 0.0, h - c))
    solid = body + tip
    if not top:
        solid = solid.mirror((0.0, 0.0, 1.0)).translate((0.0, 0.0, h))
    return solid.translate((float(center[0]), float(center[1]), float(z0)))


def to_trimesh(solid: Manifold) -> trimesh.Trimesh:
    """Convert a Manifold to a watertight ``trimesh.Trimesh`` (float64 vertices)."""
    mesh = solid.to_mesh()
    verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    out = trimesh.Trimesh(vertices=verts, faces=faces, process=True)
    trimesh.repair.fix_normals(out)
    return out


def from_trimesh(mesh: trimesh.Trimesh) -> Manifold:
    """Convert a watertight trimesh to a Manifold (for further CSG)."""
    return Manifold(Mesh(vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
                         tri_verts=np.asarray(mesh.faces, dtype=np.uint32)))


def convex_prism(polygon, z0, z1) -> np.ndarray:
    """Vertices (2N, 3) of a prism over a convex 2-D ``polygon`` (N, 2) between ``z0`` and ``z1``."""
    p = np.asarray(polygon, dtype=np.float64)
    lo = np.column_stack([p, np.full(len(p), z0)])
    hi = np.column_stack([p, np.full(len(p), z1)])
    return np.vstack([lo, hi])


def _ray_to_square(direction, half):
    """Point where the ray from the origin along ``direction`` (2,) leaves the square [-half, half]^2."""
    d = np.asarray(direction, dtype=np.float64)
    s = half / np.max(np.abs(d))
    return d * s


def square_hole_tile(center, half, radius, z0, z1, chamfer=0.0, chamfer_side="bottom", n=16):
    """Exact convex pieces of a square tile with a round hole (for MuJoCo collision).

    MuJoCo collides a mesh as its convex hull, so a plate with a hole is given as
    ``n`` convex wedges around the hole (DESIGN.md, simulation notes). The hole is
    the regular ``n``-gon whose faces are tangent to the circle of ``radius`` (so a
    pin of radius r sees at least ``radius - r`` clearance), optionally with a 45
    degree entry chamfer of ``chamfer`` m on the ``chamfer_side`` face.

    Parameters
    ----------
    center : (2,) float, hole axis (x, y), metres
    half : float, half side of the square tile, metres (must exceed the hole)
    radius : float, hole radius (apothem of the n-gon), metres
    z0, z1 : float, bottom and top of the tile, metres
    chamfer : float, metres
    n : int, number of wedges

    Returns
    -------
    list of (M, 3) float arrays, vertices of each convex piece (metres)
    """
    cx, cy = float(center[0]), float(center[1])
    rv = radius / np.cos(np.pi / n)
    angles = 2 * np.pi * (np.arange(n) + 0.5) / n
    corners = np.array([[half, half], [-half, half], [-half, -half], [half, -half]])
    corner_ang = np.mod(np.arctan2(corners[:, 1], corners[:, 0]), 2 * np.pi)
    zc = z0 + chamfer if chamfer_side == "bottom" else z1 - chamfer
    zface = z0 if chamfer_side == "bottom" else z1
    pieces = []
    for k in range(n):
        a0, a1 = angles[k], angles[(k + 1) % n] + (2 * np.pi if k == n - 1 else 0.0)
        d0, d1 = np.array([np.cos(a0), np.sin(a0)]), np.array([np.cos(a1), np.sin(a1)])
        outer = [_ray_to_square(d0, half)]
        for ca, c in zip(corner_ang, corners):
            for shift in (0.0, 2 * np.pi):
                if a0 < ca + shift < a1:
                    outer.append(c)
        outer.append(_ray_to_square(d1, half))
        inner = [rv * d0, rv * d1]
        poly_out = np.array(outer)
        ring_top = np.array(inner)
        verts = [convex_prism(poly_out, z0, z1)]
        if chamfer > 0:
            grow = (radius + chamfer) / radius
            other = z1 if chamfer_side == "bottom" else z0
            verts.append(np.column_stack([ring_top, np.full(2, other)]))
            verts.append(np.column_stack([ring_top, np.full(2, zc)]))
            verts.append(np.column_stack([ring_top * grow, np.full(2, zface)]))
        else:
            verts.append(convex_prism(ring_top, z0, z1))
        v = np.vstack(verts)
        v[:, 0] += cx
        v[:, 1] += cy
        pieces.append(v)
    return pieces
