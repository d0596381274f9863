"""Ray-cast rendering of a scene: depth, object labels, masks, a simple shaded colour image.

Open3D's ``RaycastingScene`` (Embree BVH on the CPU) intersects one ray per
pixel with the scene's triangles. Rays go through pixel centres at integer
(u, v), with direction ``((u - cx)/fx, (v - cy)/fy, 1)`` in the sensor frame,
so the hit distance along that unnormalised direction *is* the depth z
(BOP's depth convention) and ``camera.depth_to_points`` inverts it exactly.

Colour is a Lambertian shading of each object's albedo under a ceiling light
and a head light at the camera, plus sensor noise: enough for colour-aware
methods and for people to read the images, not photorealism.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera

__all__ = ["SceneObject", "Render", "Renderer", "scaled_camera", "pixel_rays", "shade"]


@dataclass
class SceneObject:
    """One rigid object of a scene.

    Attributes
    ----------
    mesh : trimesh.Trimesh, metres, model frame
    T_world_model : (4, 4) float
    color : (3,) uint8 albedo
    obj_id : int, the BOP object id (0 for distractors and the table: not annotated)
    name : str
    """

    mesh: object
    T_world_model: np.ndarray
    color: np.ndarray
    obj_id: int = 0
    name: str = ""
    extra: dict = field(default_factory=dict)


@dataclass
class Render:
    """A rendered view (noise-free).

    Attributes
    ----------
    depth : (H, W) float64 z in metres, 0 where a ray hits nothing
    label : (H, W) int32, index of the object seen at each pixel, -1 for none
    normals : (H, W, 3) float32, unit surface normals in the sensor frame, facing the camera
    cos_incidence : (H, W) float32, cosine between the viewing ray and the normal (1 = head on)
    rgb : (H, W, 3) uint8 or None
    """

    depth: np.ndarray
    label: np.ndarray
    normals: np.ndarray
    cos_incidence: np.ndarray
    rgb: np.ndarray | None = None


def scaled_camera(camera: Camera, scale: float) -> Camera:
    """The same camera at ``scale`` times the resolution (for cheap previews)."""
    K = camera.K.copy()
    K[:2] *= scale
    # Pixel centres stay at integer coordinates: u' + 0.5 = s (u + 0.5).
    K[0, 2] += 0.5 * scale - 0.5
    K[1, 2] += 0.5 * scale - 0.5
    return Camera(K, camera.depth_scale, max(1, int(round(camera.width * scale))),
                  max(1, int(round(camera.height * scale))))


def pixel_rays(camera: Camera, T_world_sensor, window=None):
    """World-frame rays through pixel centres.

    Parameters
    ----------
    camera : Camera
    T_world_sensor : (4, 4) float
    window : (u0, v0, u1, v1) pixel box (end exclusive, may extend beyond the image) or None

    Returns
    -------
    rays : (h, w, 6) float32, origin and direction (direction has sensor-frame z = 1)
    """
    if window is None:
        window = (0, 0, camera.width, camera.height)
    d = _sensor_directions(tuple(camera.K.reshape(-1)), tuple(int(x) for x in window))
    T = np.asarray(T_world_sensor, dtype=np.float64)
    rays = np.empty(d.shape[:2] + (6,), dtype=np.float32)
    rays[..., :3] = T[:3, 3]
    rays[..., 3:] = d @ T[:3, :3].T.astype(np.float32)
    return rays


@functools.lru_cache(maxsize=8)
def _sensor_directions(K: tuple, window: tuple) -> np.ndarray:
    # Every image of a dataset shares one camera: its ray directions are computed once.
    K = np.asarray(K).reshape(3, 3)
    u0, v0, u1, v1 = window
    u, v = np.meshgrid(np.arange(u0, u1, dtype=np.float64), np.arange(v0, v1, dtype=np.float64))
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    d = d.astype(np.float32)
    d.setflags(write=False)
    return d


class Renderer:
    """Ray caster over a fixed set of posed objects.

    Parameters
    ----------
    objects : list of SceneObject
    """

    def __init__(self, objects):
        import open3d as o3d

        self._o3d = o3d
        self.objects = list(objects)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._geom_to_obj: dict[int, int] = {}
        self._world_meshes = []
        self._alone: dict[int, object] = {}  # one-object scenes for silhouettes, built on demand
        for k, obj in enumerate(self.objects):
            T = np.asarray(obj.T_world_model, dtype=np.float64)
            v = np.asarray(obj.mesh.vertices, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]
            f = np.asarray(obj.mesh.faces, dtype=np.uint32)
            self._world_meshes.append((v.astype(np.float32), f))
            gid = self._scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f))
            self._geom_to_obj[int(gid)] = k
        n = max(self._geom_to_obj) + 1 if self._geom_to_obj else 1
        self._lut = np.full(n + 1, -1, dtype=np.int32)
        for gid, k in self._geom_to_obj.items():
            self._lut[gid] = k

    def _cast(self, scene, rays):
        ans = scene.cast_rays(self._o3d.core.Tensor(np.ascontiguousarray(rays)))
        return ans["t_hit"].numpy(), ans["geometry_ids"].numpy(), ans["primitive_normals"].numpy()

    def render(self, camera: Camera, T_world_sensor, *, color: bool = True, light_dir=(0.3, -0.2, 1.0),
               rng=None) -> Render:
        """Depth, labels, normals (and colour) of the whole scene from one camera pose."""
        T = np.asarray(T_world_sensor, dtype=np.float64)
        rays = pixel_rays(camera, T)
        t, gid, n_world = self._cast(self._scene, rays)
        hit = np.isfinite(t)
        depth = np.where(hit, t, 0.0).astype(np.float64)
        gid = np.where(hit, gid, len(self._lut) - 1).astype(np.int64)
        label = self._lut[np.minimum(gid, len(self._lut) - 1)]
        label[~hit] = -1
        R_sw = T[:3, :3].T
        n_s = n_world @ R_sw.T.astype(np.float32)  # normals in the sensor frame
        d = _sensor_directions(tuple(camera.K.reshape(-1)), (0, 0, camera.width, camera.height))
        cos = -(n_s * d).sum(-1) / np.sqrt((d * d).sum(-1))
        flip = cos < 0  # thin or open geometry seen from behind: use the face towards the camera
        n_s[flip] *= -1
        cos = np.abs(cos)
        n_s[~hit] = 0
        cos[~hit] = 0
        out = Render(depth, label, n_s.astype(np.float32), cos.astype(np.float32))
        if color:
            light_w = np.asarray(light_dir, dtype=np.float64) / np.linalg.norm(light_dir)
            light_s = R_sw @ light_w
            albedo = np.array([o.color for o in self.objects] + [(0, 0, 0)], dtype=np.float64)
            d_world = _sensor_directions(tuple(camera.K.reshape(-1)), (0, 0, camera.width, camera.height)) \
                @ T[:3, :3].T.astype(np.float32)
            lit = ~self._in_shadow(T[:3, 3], d_world, t, n_s @ R_sw.astype(np.float32), hit, light_w)
            out.rgb = shade(albedo[np.where(label >= 0, label, -1)], n_s, cos, light_s, hit, rng, lit=lit)
        return out

    def _in_shadow(self, origin, d_world, t, normals_world, hit, light_w):
        """(H, W) bool: hit points from which the directional light is blocked (cast shadows)."""
        tt = np.where(hit, t, 0.0).astype(np.float32)
        p = d_world * tt[..., None]
        p += normals_world * np.float32(2e-4)  # leave the surface, or it shadows itself
        p += origin.astype(np.float32)
        shadow_rays = np.concatenate([p, np.broadcast_to(light_w.astype(np.float32), p.shape)], axis=-1)
        blocked = self._scene.test_occlusions(self._o3d.core.Tensor(shadow_rays)).numpy()
        return blocked.astype(bool) & hit

    def silhouette(self, index: int, camera: Camera, T_world_sensor):
        """The full (unoccluded) silhouette of object ``index``, including outside the image.

        Returns
        -------
        mask : (H, W) bool inside the image
        px_count_all : int, pixels of the silhouette including those beyond the image border
        bbox : (x, y, w, h) of the silhouette in pixel coordinates (may extend beyond the image)
        """
        o3d = self._o3d
        T = np.asarray(T_world_sensor, dtype=np.float64)
        H, W = camera.height, camera.width
        mask = np.zeros((H, W), dtype=bool)
        window = self.window(index, camera, T, margin=1, clip=2 * max(H, W))
        if window is None:
            return mask, 0, (0, 0, 0, 0)
        u0, v0, u1, v1 = window
        if index not in self._alone:
            v, f = self._world_meshes[index]
            self._alone[index] = o3d.t.geometry.RaycastingScene()
            self._alone[index].add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f))
        rays = pixel_rays(camera, T, (u0, v0, u1, v1))
        t, _, _ = self._cast(self._alone[index], rays)
        sil = np.isfinite(t)
        count = int(sil.sum())
        if count == 0:
            return mask, 0, (0, 0, 0, 0)
        rows, cols = np.nonzero(sil)
        bbox = (int(cols.min() + u0), int(rows.min() + v0), int(cols.max() - cols.min() + 1),
                int(rows.max() - rows.min() + 1))
        # Paste the part of the window that lies in the image.
        iu0, iv0, iu1, iv1 = max(u0, 0), max(v0, 0), min(u1, W), min(v1, H)
        if iu1 > iu0 and iv1 > iv0:
            mask[iv0:iv1, iu0:iu1] = sil[iv0 - v0:iv1 - v0, iu0 - u0:iu1 - u0]
        return mask, count, bbox

    def window(self, index: int, camera: Camera, T_world_sensor, margin: int = 1, clip: int | None = None):
        """Pixel box (u0, v0, u1, v1), end exclusive, around the projection of object ``index``;
        clipped to the image unless ``clip`` (pixels beyond the border) is given; None when the
        object is behind the camera or out of the image."""
        v, _ = self._world_meshes[index]
        T = np.asarray(T_world_sensor, dtype=np.float64)
        p = (v.astype(np.float64) - T[:3, 3]) @ T[:3, :3]
        front = p[:, 2] > 1e-6
        if not front.any():
            return None
        uv = (p[front, :2] / p[front, 2:]) * np.diag(camera.K)[:2] + camera.K[:2, 2]
        lo = np.floor(uv.min(0)).astype(int) - margin
        hi = np.ceil(uv.max(0)).astype(int) + margin + 1
        if clip is None:
            lo = np.maximum(lo, 0)
            hi = np.minimum(hi, [camera.width, camera.height])
        else:
            lo = np.clip(lo, -clip, clip)
            hi = np.clip(hi, -clip, clip)
        if (hi <= lo).any():
            return None
        return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])

    def occluded(self, origins, targets) -> np.ndarray:
        """(N,) bool: whether the segment from each origin to its target point hits the scene
        before reaching the target (within 1 mm of it counts as reaching it)."""
        o = np.asarray(origins, dtype=np.float32).reshape(-1, 3)
        tgt = np.asarray(targets, dtype=np.float32).reshape(-1, 3)
        d = tgt - o
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        rays = np.concatenate([o, d / np.maximum(dist, 1e-9)], axis=1)
        ans = self._scene.cast_rays(self._o3d.core.Tensor(np.ascontiguousarray(rays)))
        t = ans["t_hit"].numpy()
        return t < dist[:, 0] - 1e-3


def shade(albedo, normals, cos_view, light_sensor, hit, rng=None, ambient=0.3, image_noise=2.5, lit=None):
    """Lambertian shading under a directional light and a head light, with pixel noise.

    Parameters
    ----------
    albedo : (H, W, 3) float 0..255
    normals : (H, W, 3) sensor-frame unit normals facing the camera
    cos_view : (H, W) cosine between the view ray and the normal (the head light's Lambert term)
    light_sensor : (3,) unit direction towards the light, sensor frame
    hit : (H, W) bool
    rng : numpy Generator, int or None (noise)
    lit : (H, W) bool or None, where the directional light reaches (False: in a cast shadow)

    Returns
    -------
    (H, W, 3) uint8 RGB; black where nothing is hit
    """
    rng = np.random.default_rng(rng)
    lam = np.clip(normals @ np.asarray(light_sensor, dtype=np.float32), 0, None)
    if lit is not None:
        lam = lam * lit
    intensity = ambient + 0.45 * lam + 0.35 * cos_view
    img = albedo.astype(np.float32) * intensity[..., None]
    img[~hit] = 12.0  # the far background of the room
    if image_noise:
        img += image_noise * rng.standard_normal(size=img.shape, dtype=np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)
