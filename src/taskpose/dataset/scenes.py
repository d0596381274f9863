"""Test scenes: parts resting on a table, clutter, occluders, and arm-mounted camera poses.

Placement is physically plausible without a simulation: every object rests
on one of its stable faces (a face of the convex hull under which the centre
of mass projects, chosen with the probability of the solid angle it subtends
from the centre of mass, the quasi-static landing estimate of Wiegley et al.,
"Computing a statistical distribution of stable poses", ICRA 1996), turned
about the vertical by a random angle, and no two footprints overlap.

The world frame has z up and the table top at z = 0. The camera is a D415 on
the robot's wrist: 0.3-0.8 m from the part, looking down at it from varied
azimuths and elevations, with a little roll.

Settings (paper Sec. 4, RGB-D dataset): ``single`` (the target alone),
``multi`` (other parts and distractors around it, the target at least 85 %
visible) and ``occ`` (objects between the camera and the target hiding part
of it; the visible fraction is searched to lie in 30-80 %).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .render import Renderer, SceneObject, scaled_camera

__all__ = ["stable_poses", "PartSpec", "look_at", "sample_camera_pose", "generate_scene", "GeneratedScene",
           "table_object", "distractor_object", "visible_fraction", "OCC_RANGE", "MULTI_MIN_VISIB"]

OCC_RANGE = (0.3, 0.8)
MULTI_MIN_VISIB = 0.85
DISTANCE_RANGE = (0.3, 0.8)


@dataclass(frozen=True)
class PartSpec:
    """A part that can be placed in a scene.

    Attributes
    ----------
    name : str
    obj_id : int (BOP id)
    mesh : trimesh.Trimesh, metres, model frame
    color : (3,) uint8
    poses : (P, 4, 4) stable resting transforms (model -> table frame, lowest point at z = 0)
    probs : (P,) probabilities of the resting poses
    """

    name: str
    obj_id: int
    mesh: object
    color: np.ndarray
    poses: np.ndarray
    probs: np.ndarray


def _solid_angle(a, b, c):
    # Van Oosterom & Strackee (1983): solid angle of triangle (a, b, c) seen from the origin.
    la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
    num = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb \
        + np.einsum("ij,ij->i", b, c) * la
    return 2.0 * np.arctan2(num, den)


def _rotation_to(a, b):
    """Rotation matrix taking unit vector a onto unit vector b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-12:  # opposite: a half turn about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def stable_poses(mesh, min_prob: float = 0.05, angle_tol_deg: float = 1.0):
    """Stable resting poses of a rigid body on a horizontal plane.

    A facet of the convex hull is stable when the centre of mass projects
    inside it; its probability is the solid angle it subtends from the centre
    of mass (Wiegley et al. 1996), renormalised over the stable facets whose
    probability is at least ``min_prob``. The threshold drops precarious
    poses such as a thin plate balanced on its edge (2.6 % for the faceplate),
    which a part dropped on a table hardly ever ends in.

    Parameters
    ----------
    mesh : trimesh.Trimesh (watertight, metres)

    Returns
    -------
    poses : (P, 4, 4) float, model -> table frame: the facet down, lowest point at z = 0,
        the centre of mass above the origin
    probs : (P,) float, summing to 1, most likely first
    """
    from scipy.spatial import ConvexHull

    v = np.asarray(mesh.vertices, dtype=np.float64)
    com = np.asarray(mesh.center_mass if mesh.is_watertight else mesh.centroid, dtype=np.float64)
    hull = ConvexHull(v)
    normals, offsets = hull.equations[:, :3], hull.equations[:, 3]
    tri = v[hull.simplices] - com
    omega = _solid_angle(tri[:, 0], tri[:, 1], tri[:, 2])
    # Group coplanar hull triangles into facets.
    cos_tol = np.cos(np.radians(angle_tol_deg))
    groups: list[list[int]] = []
    for k in np.argsort(-omega):
        for g in groups:
            j = g[0]
            if normals[k] @ normals[j] > cos_tol and abs(offsets[k] - offsets[j]) < 1e-4:
                g.append(k)
                break
        else:
            groups.append([k])
    poses, probs = [], []
    for g in groups:
        n = normals[g[0]]
        # Stable when the projection of the centre of mass lies inside a triangle of the facet.
        p = com - (com @ n + offsets[g[0]]) * n
        inside = False
        for k in g:
            a, b, c = v[hull.simplices[k]]
            w = np.linalg.lstsq(np.stack([b - a, c - a], 1), p - a, rcond=None)[0]
            if w.min() >= -1e-9 and w.sum() <= 1 + 1e-9:
                inside = True
                break
        if not inside:
            continue
        R = _rotation_to(n, np.array([0.0, 0.0, -1.0]))
        T = np.eye(4)
        T[:3, :3] = R
        rv = v @ R.T
        c = R @ com
        T[:3, 3] = [-c[0], -c[1], -rv[:, 2].min()]
        poses.append(T)
        probs.append(omega[g].sum())
    probs = np.asarray(probs)
    order = np.argsort(-probs)
    poses, probs = np.asarray(poses)[order], probs[order] / probs.sum()
    keep = probs >= min(min_prob, probs.max())
    return poses[keep], probs[keep] / probs[keep].sum()


def _yaw(theta):
    c, s = np.cos(theta), np.sin(theta)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def look_at(eye, target, up=(0.0, 0.0, 1.0), roll: float = 0.0):
    """T_world_sensor of a camera at ``eye`` looking at ``target`` (z forward, y down in the image).

    ``roll`` (rad) turns the camera about its optical axis.
    """
    eye, target = np.asarray(eye, dtype=np.float64), np.asarray(target, dtype=np.float64)
    z = target - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-6:  # looking straight down
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    c, s = np.cos(roll), np.sin(roll)
    R = R @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, eye
    return T


def sample_camera_pose(rng, center, distance_range=DISTANCE_RANGE, elevation_deg=(35.0, 88.0),
                       roll_deg: float = 15.0, jitter: float = 0.02, azimuth=None):
    """A wrist-camera pose looking down at ``center`` (world, m).

    Returns
    -------
    T_world_sensor : (4, 4) float
    params : dict (distance m, azimuth rad, elevation rad, roll rad)
    """
    d = rng.uniform(*distance_range)
    az = rng.uniform(0, 2 * np.pi) if azimuth is None else azimuth
    el = np.radians(rng.uniform(*elevation_deg))
    roll = np.radians(rng.uniform(-roll_deg, roll_deg))
    target = np.asarray(center, dtype=np.float64) + np.r_[rng.uniform(-jitter, jitter, 2), 0.0]
    eye = target + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return look_at(eye, target, roll=roll), {"distance": d, "azimuth": az, "elevation": el, "roll": roll}


def table_object(rng, size=(1.2, 0.9), thickness=0.03):
    """The table: a slab with its top face at z = 0, a plain light colour."""
    import trimesh

    mesh = trimesh.creation.box((size[0], size[1], thickness))
    mesh.apply_translation((0, 0, -thickness / 2))
    shade = rng.uniform(150, 200)
    color = np.clip(np.array([shade, shade * 0.95, shade * 0.88]) + rng.normal(0, 5, 3), 0, 255).astype(np.uint8)
    return SceneObject(mesh, np.eye(4), color, 0, "table")


def distractor_object(rng, tall: bool = False):
    """A distractor (box or cylinder, random size and colour) in its resting frame, base at z = 0.

    ``tall`` ones (8-20 cm) serve as occluders.
    """
    import trimesh

    h = rng.uniform(0.08, 0.2) if tall else rng.uniform(0.02, 0.08)
    if rng.random() < 0.5:
        w = rng.uniform(0.03, 0.08, 2)
        mesh = trimesh.creation.box((w[0], w[1], h))
        kind = "box"
    else:
        mesh = trimesh.creation.cylinder(radius=rng.uniform(0.015, 0.04), height=h, sections=32)
        kind = "cylinder"
    mesh.apply_translation((0, 0, h / 2))
    color = rng.integers(30, 230, 3).astype(np.uint8)
    return SceneObject(mesh, np.eye(4), color, 0, f"distractor_{kind}")


def _footprint(mesh, T):
    v = np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3]
    c = 0.5 * (v[:, :2].min(0) + v[:, :2].max(0))
    return c, float(np.linalg.norm(v[:, :2] - c, axis=1).max()), float(v[:, 2].max())


def _rest(rng, part: PartSpec):
    k = rng.choice(len(part.probs), p=part.probs)
    return _yaw(rng.uniform(0, 2 * np.pi)) @ part.poses[k]


class _Layout:
    """Non-overlapping circular footprints on the table."""

    def __init__(self, gap=0.005, half_size=(0.55, 0.4)):
        self.items: list[tuple[np.ndarray, float]] = []
        self.gap, self.half = gap, np.asarray(half_size)

    def free(self, c, r) -> bool:
        if np.any(np.abs(c) + r > self.half):
            return False
        return all(np.linalg.norm(c - c2) >= r + r2 + self.gap for c2, r2 in self.items)

    def add(self, c, r):
        self.items.append((np.asarray(c, dtype=np.float64), float(r)))


def _place(rng, obj: SceneObject, T_rest, layout: _Layout, around, r_min, r_max, tries=60, direction=None,
           spread=np.pi):
    """Put an object at a free spot at distance r_min..r_max from ``around``; returns it or None."""
    c0, r, _ = _footprint(obj.mesh, T_rest)
    for _ in range(tries):
        ang = rng.uniform(-spread, spread) + (0.0 if direction is None else direction)
        dist = rng.uniform(r_min + r, r_max + r)
        c = np.asarray(around) + dist * np.array([np.cos(ang), np.sin(ang)])
        if layout.free(c, r):
            layout.add(c, r)
            T = T_rest.copy()
            T[:2, 3] += c - c0
            obj.T_world_model = T
            return obj
    return None


def visible_fraction(objects, index, camera: Camera, T_world_sensor, scale: float = 1.0):
    """Visible fraction of object ``index``: its visible pixels over its unoccluded silhouette."""
    cam = scaled_camera(camera, scale) if scale != 1.0 else camera
    r = Renderer(objects)
    out = r.render(cam, T_world_sensor, color=False)
    _, count, _ = r.silhouette(index, cam, T_world_sensor)
    return float((out.label == index).sum()) / count if count else 0.0


def _in_view(obj: SceneObject, camera: Camera, T_world_sensor, margin: float = 0.03) -> bool:
    T = np.asarray(T_world_sensor)
    v = np.asarray(obj.mesh.vertices) @ obj.T_world_model[:3, :3].T + obj.T_world_model[:3, 3]
    p = (v - T[:3, 3]) @ T[:3, :3]
    if (p[:, 2] <= 0.05).any():
        return False
    uv = p[:, :2] / p[:, 2:] * np.diag(camera.K)[:2] + camera.K[:2, 2]
    mu, mv = margin * camera.width, margin * camera.height
    return bool((uv[:, 0] >= mu).all() and (uv[:, 0] < camera.width - mu).all()
                and (uv[:, 1] >= mv).all() and (uv[:, 1] < camera.height - mv).all())


@dataclass
class GeneratedScene:
    """A scene ready to render: objects (table first, target second) and the camera."""

    objects: list
    target_index: int
    T_world_sensor: np.ndarray
    setting: str
    params: dict


def generate_scene(rng, target: PartSpec, others: list, setting: str, camera: Camera,
                   preview_scale: float = 0.25, max_tries: int = 40) -> GeneratedScene:
    """A random scene of one setting around ``target``.

    Parameters
    ----------
    rng : numpy Generator
    target : PartSpec of the part to estimate (one instance)
    others : list of PartSpec, the other parts (clutter and occluders in multi and occ)
    setting : "single", "multi" or "occ"
    camera : Camera
    preview_scale : resolution factor of the quick renders that check visibility

    Returns
    -------
    GeneratedScene; ``params["visib_fract_preview"]`` is the target's visible fraction in the preview
    """
    if setting not in ("single", "multi", "occ"):
        raise ValueError(f"unknown setting {setting!r}")
    best = None
    for attempt in range(max_tries):
        layout = _Layout()
        table = table_object(rng)
        T_t = _rest(rng, target)
        T_t[:2, 3] += rng.uniform(-0.05, 0.05, 2)
        tgt = SceneObject(target.mesh, T_t, target.color, target.obj_id, target.name)
        c_t, r_t, h_t = _footprint(target.mesh, T_t)
        layout.add(c_t, r_t)
        center = np.r_[c_t, 0.5 * h_t]
        elev = (25.0, 60.0) if setting == "occ" else (35.0, 88.0)
        T_ws, cam_params = sample_camera_pose(rng, center, elevation_deg=elev)
        objects = [table, tgt]
        if not _in_view(tgt, camera, T_ws):
            continue
        az = cam_params["azimuth"]
        if setting in ("multi", "occ"):
            # Clutter: other parts and low distractors all around, away from the line of sight in occ.
            n_parts = rng.integers(1, len(others) + 1) if others else 0
            picks = rng.choice(len(others), size=n_parts, replace=False) if n_parts else []
            clutter = [SceneObject(others[k].mesh, _rest(rng, others[k]), others[k].color, others[k].obj_id,
                                   others[k].name) for k in picks]
            clutter += [distractor_object(rng) for _ in range(rng.integers(2, 5))]
            for obj in clutter:
                spread, direction = (np.pi, None) if setting == "multi" else (0.6 * np.pi, az + np.pi)
                placed = _place(rng, obj, obj.T_world_model, layout, c_t, 0.01, 0.18, direction=direction,
                                spread=spread)
                if placed is not None:
                    objects.append(placed)
        if setting == "occ":
            objects, vf = _add_occluders(rng, objects, layout, c_t, r_t, az, others, camera, T_ws, preview_scale)
        else:
            vf = visible_fraction(objects, 1, camera, T_ws, preview_scale) if setting == "multi" else 1.0
        ok = (OCC_RANGE[0] <= vf <= OCC_RANGE[1]) if setting == "occ" else \
            (vf >= MULTI_MIN_VISIB if setting == "multi" else True)
        scene = GeneratedScene(objects, 1, T_ws, setting, {**cam_params, "visib_fract_preview": vf,
                                                            "attempts": attempt + 1})
        if ok:
            return scene
        target_vf = 0.55 if setting == "occ" else 1.0
        if best is None or abs(vf - target_vf) < abs(best.params["visib_fract_preview"] - target_vf):
            best = scene
    if best is None:
        raise RuntimeError(f"could not frame part {target.name} in {max_tries} tries")
    return best


def _add_occluders(rng, objects, layout, c_t, r_t, az, others, camera, T_ws, preview_scale, tries=14):
    """Place one or two occluders between the camera and the target, aiming at a visible
    fraction inside OCC_RANGE; returns the objects and the preview visible fraction."""
    to_cam = np.array([np.cos(az), np.sin(az)])
    side = np.array([-to_cam[1], to_cam[0]])
    best = (objects, visible_fraction(objects, 1, camera, T_ws, preview_scale))
    aim = rng.uniform(0.35, 0.75)
    for k in range(tries):
        if others and rng.random() < 0.3:
            p = others[rng.integers(len(others))]
            occ = SceneObject(p.mesh, _rest(rng, p), p.color, p.obj_id, p.name)
        else:
            occ = distractor_object(rng, tall=True)
        c0, r_o, _ = _footprint(occ.mesh, occ.T_world_model)
        lateral = rng.uniform(-1.0, 1.0) * (r_t + 0.5 * r_o)
        gap = rng.uniform(0.005, 0.05)
        c = c_t + to_cam * (r_t + r_o + gap) + side * lateral
        if any(o.name == occ.name and o.obj_id and o.obj_id == occ.obj_id for o in objects):
            continue  # one instance per part
        if not layout.free(c, r_o):
            continue
        T = occ.T_world_model.copy()
        T[:2, 3] += c - c0
        occ.T_world_model = T
        trial = objects + [occ]
        vf = visible_fraction(trial, 1, camera, T_ws, preview_scale)
        if OCC_RANGE[0] <= vf <= OCC_RANGE[1]:
            layout.add(c, r_o)
            return trial, vf
        if abs(vf - aim) < abs(best[1] - aim):
            best = (trial, vf)
    return best
