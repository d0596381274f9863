"""The layout in which the paper's authors released their dataset, behind the ``Dataset`` interface.

::

    ROOT/<object>/scenes/color/NNNN_color.jpg
    ROOT/<object>/scenes/depth/NNNN_depth.png     uint16, millimetres (RealSense default unit)
    ROOT/<object>/scenes/pcd/NNNN_cloud.pcd       the scene cloud (metres)
    ROOT/<object>/gt/NNNN_gt_full.txt             4x4 T_sensor_model, metres
    ROOT/<object>/model/model.pcd                 the fused model cloud, metres, coloured
    ROOT/<object>/sigmas/training_samples.txt     6 pose values and a label per row

Each object folder becomes one scene (scene ids 1, 2, ... in sorted folder
order) whose images are the NNNN numbers. Object folders named after a part
of ``taskpose.parts`` (``motor_cap_1``, ``Motor-Cap-1``, ``faceplate``, ...)
take its BOP id and task; others are numbered in order.

The release stores no intrinsics. When a scene cloud is organised (one point
per depth pixel) the intrinsics and the depth unit are fitted to it; otherwise
a D415 of the image's size with a 65-degree field of view is assumed
(``camera_source`` says which). The settings of the images are not in the
layout: an optional ``<object>/settings.txt`` with lines ``NNNN single|multi|occ``
supplies them, else they are None.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..cloud import PointCloud, diameter
from ..errors import InputError
from ..inputs import read_text
from .camera import Camera, depth_to_points
from .images import check_image_size, read_depth_png, read_image
from .pcd import read_pcd
from .types import SETTINGS, GtInstance, Target, memoised

__all__ = ["AuthorsDataset", "is_authors_layout", "read_matrix_txt", "fit_intrinsics"]

_NUM = re.compile(r"^(\d+)_")


def _object_dirs(root: Path):
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / "scenes").is_dir() and (p / "gt").is_dir())


def is_authors_layout(root) -> bool:
    """Whether ``root`` holds object folders with ``scenes/`` and ``gt/``."""
    root = Path(root)
    return root.is_dir() and bool(_object_dirs(root))


def read_matrix_txt(path) -> np.ndarray:
    """A 4x4 matrix from a text file (16 numbers, any whitespace or commas)."""
    path = Path(path)
    text = read_text(path, "ground-truth file")
    if len(text) > 4096:  # 16 printed numbers; refuse before splitting a large file
        raise InputError(f"{len(text)} characters: too long for a 4x4 matrix", path=path)
    try:
        vals = np.array(text.replace(",", " ").split(), dtype=np.float64)
    except ValueError:
        raise InputError("expected 16 numbers (a 4x4 matrix)", path=path) from None
    if not np.isfinite(vals).all():
        raise InputError("not finite", path=path)
    if vals.size != 16:
        raise InputError(f"expected 16 numbers (a 4x4 matrix), found {vals.size}", path=path)
    T = vals.reshape(4, 4)
    from ..se3 import is_rigid

    if not is_rigid(T, atol=1e-3):  # released matrices carry a few printed digits
        raise InputError("not a rigid 4x4 transform", path=path)
    if np.linalg.norm(T[:3, 3]) > 20.0:
        raise InputError(f"translation {np.linalg.norm(T[:3, 3]):.4g} is too far for metres (millimetres?)", path=path)
    return T


def fit_intrinsics(points, width: int, height: int):
    """Pinhole intrinsics of an organised cloud: least squares of u = fx x / z + cx, v = fy y / z + cy.

    Parameters
    ----------
    points : (height * width, 3) float, row-major pixel order, NaN or z <= 0 where empty

    Returns
    -------
    K : (3, 3) float, or None when too few points are valid
    """
    p = np.asarray(points, dtype=np.float64).reshape(height, width, 3)
    v, u = np.mgrid[0:height, 0:width]
    ok = np.isfinite(p).all(-1) & (p[..., 2] > 0)
    if ok.sum() < 100:
        return None
    a = p[..., 0][ok] / p[..., 2][ok]
    b = p[..., 1][ok] / p[..., 2][ok]
    fx, cx = np.linalg.lstsq(np.stack([a, np.ones_like(a)], 1), u[ok].astype(np.float64), rcond=None)[0]
    fy, cy = np.linalg.lstsq(np.stack([b, np.ones_like(b)], 1), v[ok].astype(np.float64), rcond=None)[0]
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def _canonical(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


class AuthorsDataset:
    """The authors' released layout (module docstring) as a ``types.Dataset`` (metres)."""

    def __init__(self, root):
        from ..parts import OBJ_IDS

        self.root = Path(root)
        dirs = _object_dirs(self.root) if self.root.is_dir() else []
        if not dirs:
            raise InputError("no object folders with scenes/ and gt/", path=self.root)
        known = {_canonical(k): k for k in OBJ_IDS}
        self._part = {}
        ids = {}
        for k, d in enumerate(dirs):
            part = known.get(_canonical(d.name))
            self._part[d.name] = part
            ids[d.name] = OBJ_IDS[part] if part is not None else None
        if any(v is None for v in ids.values()) or len(set(ids.values())) != len(ids):
            ids = {d.name: k + 1 for k, d in enumerate(dirs)}
        self._dirs = {ids[d.name]: d for d in dirs}
        self.obj_ids = sorted(self._dirs)
        self.scene_ids = list(self.obj_ids)  # one scene per object
        self.split = "scenes"
        self._images: dict[int, list[int]] = {}
        for oid, d in self._dirs.items():
            gt_ids = sorted(int(m.group(1)) for p in (d / "gt").glob("*_gt_full.txt") if (m := _NUM.match(p.name)))
            if not gt_ids:
                raise InputError("no NNNN_gt_full.txt files", path=d / "gt")
            for i in gt_ids:
                if not self._color_path(oid, i).is_file() and not self._depth_path(oid, i).is_file():
                    raise InputError(f"ground truth {i:04d} has no colour or depth image", path=d / "scenes")
            self._images[oid] = gt_ids
        self._settings = {oid: self._read_settings(d) for oid, d in self._dirs.items()}

    # -- paths ---------------------------------------------------------------------------------

    def _dir(self, obj_or_scene: int) -> Path:
        try:
            return self._dirs[int(obj_or_scene)]
        except KeyError:
            raise InputError(f"unknown scene/object {obj_or_scene}; the dataset has {self.obj_ids}",
                             path=self.root) from None

    def _color_path(self, sid, im):
        return self._dir(sid) / "scenes" / "color" / f"{int(im):04d}_color.jpg"

    def _depth_path(self, sid, im):
        return self._dir(sid) / "scenes" / "depth" / f"{int(im):04d}_depth.png"

    def _pcd_path(self, sid, im):
        return self._dir(sid) / "scenes" / "pcd" / f"{int(im):04d}_cloud.pcd"

    def _read_settings(self, d: Path) -> dict:
        path = d / "settings.txt"
        out = {}
        if path.is_file():
            for row, line in enumerate(read_text(path, "settings file").splitlines(), 1):
                words = line.split()
                if not words or words[0].startswith("#"):
                    continue
                if len(words) != 2 or not words[0].isdigit() or words[1] not in SETTINGS:
                    raise InputError(f"expected 'NNNN {'|'.join(SETTINGS)}'", path=path, row=row)
                out[int(words[0])] = words[1]
        return out

    # -- the Dataset interface ------------------------------------------------------------------

    def image_ids(self, scene_id: int) -> list[int]:
        return list(self._images[int(scene_id)])

    def targets(self) -> list[Target]:
        tasks = self._task_names()
        return [Target(oid, im, oid, 1, tasks.get(oid), self._settings[oid].get(im))
                for oid in self.obj_ids for im in self._images[oid]]

    @memoised
    def _camera_of_scene(self, scene_id: int):
        import cv2

        sid = int(scene_id)
        im = self._images[sid][0]
        depth_path = self._depth_path(sid, im)
        img = None
        if depth_path.is_file():
            check_image_size(depth_path)  # the pixel cap, before decoding
            img = cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
        if img is None:
            img = read_image(self._color_path(sid, im))
        h, w = img.shape[:2]
        pcd_path = self._pcd_path(sid, im)
        if pcd_path.is_file():
            pcd = read_pcd(pcd_path)
            if pcd.organized and pcd.width == w and pcd.height == h:
                K = fit_intrinsics(pcd.points, w, h)
                if K is not None:
                    scale = 1.0
                    if img.dtype == np.uint16 and img.ndim == 2:
                        z = pcd.points[:, 2].reshape(h, w)
                        ok = np.isfinite(z) & (z > 0) & (img > 0)
                        if ok.sum() > 100:  # mm per depth unit
                            scale = float(np.median(z[ok] * 1e3 / img[ok]))
                    return Camera(K, scale, w, h), "fitted to the organised scene cloud"
        f = (w / 2) / np.tan(np.radians(65.0) / 2)
        K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
        return Camera(K, 1.0, w, h), "assumed: D415, 65 deg horizontal field of view, depth in mm"

    def camera(self, scene_id: int, im_id: int) -> Camera:
        return self._camera_of_scene(int(scene_id))[0]

    def camera_source(self, scene_id: int) -> str:
        """How the intrinsics of a scene were obtained (fitted or assumed)."""
        return self._camera_of_scene(int(scene_id))[1]

    def depth(self, scene_id: int, im_id: int) -> np.ndarray:
        cam = self.camera(scene_id, im_id)
        return read_depth_png(self._depth_path(scene_id, im_id), cam.depth_scale, (cam.width, cam.height))

    def rgb(self, scene_id: int, im_id: int) -> np.ndarray:
        return read_image(self._color_path(scene_id, im_id))

    def gt(self, scene_id: int, im_id: int) -> list[GtInstance]:
        path = self._dir(scene_id) / "gt" / f"{int(im_id):04d}_gt_full.txt"
        return [GtInstance(int(scene_id), read_matrix_txt(path), None)]

    def gt_info(self, scene_id: int, im_id: int) -> list[dict]:
        return []

    def T_sensor_grasp(self, scene_id: int, im_id: int):
        """The released models are aligned with the canonical grasp: T_sensor_grasp = T_sensor_model
        composed with the task's T_model_grasp (identity for the built-in tasks)."""
        T = self.gt(scene_id, im_id)[0].T_sensor_model
        task = self.tasks().get(self._task_names().get(int(scene_id)))
        return T @ task.T_model_grasp if task is not None else T

    def mask_visib(self, scene_id: int, im_id: int, gt_index: int):
        raise InputError("the authors' layout has no visibility masks", path=self._dir(scene_id))

    def scene_cloud(self, scene_id: int, im_id: int, mask=None) -> PointCloud:
        """The released scene cloud (metres, sensor frame) when present and no mask is asked for,
        else the cloud from depth and intrinsics."""
        pcd_path = self._pcd_path(scene_id, im_id)
        if mask is None and pcd_path.is_file():
            pcd = read_pcd(pcd_path)
            ok = np.isfinite(pcd.points).all(1) & (pcd.points[:, 2] > 0)
            return PointCloud(pcd.points[ok], None if pcd.normals is None else pcd.normals[ok],
                              None if pcd.colors is None else pcd.colors[ok], "sensor")
        depth = self.depth(scene_id, im_id)
        pts, idx = depth_to_points(depth, self.camera(scene_id, im_id).K, mask)
        colors = None
        if self._color_path(scene_id, im_id).is_file():
            rgb = self.rgb(scene_id, im_id)
            if rgb.shape[:2] == depth.shape:
                colors = rgb[idx[:, 0], idx[:, 1]]
        return PointCloud(pts, None, colors, "sensor")

    @memoised
    def model_cloud(self, obj_id: int) -> PointCloud:
        pcd = read_pcd(self._dir(obj_id) / "model" / "model.pcd")
        ok = np.isfinite(pcd.points).all(1)
        return PointCloud(pcd.points[ok], None if pcd.normals is None else pcd.normals[ok],
                          None if pcd.colors is None else pcd.colors[ok], "model")

    def model_mesh(self, obj_id: int):
        return None

    def model_info(self, obj_id: int) -> dict:
        p = self.model_cloud(obj_id).points
        path = self._dir(obj_id) / "model" / "model.pcd"
        if len(p) < 4:
            raise InputError("model cloud has fewer than 4 points", path=path)
        diam = diameter(p)
        if diam > 10.0:
            raise InputError(f"model diameter {diam:.4g} is too large for metres (millimetres?)", path=path)
        return {"diameter": diam, "min": p.min(0), "size": p.max(0) - p.min(0),
                "symmetries_discrete": np.zeros((0, 4, 4)), "symmetries_continuous": []}

    def _task_names(self) -> dict:
        from ..tasks import builtin_task_names, load_task

        by_part = {}
        for name in builtin_task_names():
            t = load_task(name)
            by_part.setdefault(t.part, name)
        return {oid: by_part[self._part[d.name]] for oid, d in self._dirs.items()
                if self._part.get(d.name) in by_part}

    def tasks(self) -> dict:
        """The built-in tasks of the parts found, with ``model`` unset (see ``task_model``)."""
        import dataclasses

        from ..tasks import load_task

        out = {}
        for oid, name in self._task_names().items():
            out[name] = dataclasses.replace(load_task(name), obj_id=oid, model=None)
        return out

    def training_samples(self, obj_id: int):
        """The released sampling data of an object: theta (N, 6) m/rad, y (N,) int8."""
        from ..samples import read_samples

        s = read_samples(self._dir(obj_id) / "sigmas" / "training_samples.txt")
        return s.theta, s.y

    def task_model(self, task_name: str, which: str = "default") -> Path:
        """A success model fitted to the released training samples, cached beside them
        (``sigmas/taskpose_model.npz``; the boundary model's ``sigmas/taskpose_boundary.npz``)
        when the folder is writable, else in a temporary folder.

        ``which``: ``default`` (``taskpose.success.DEFAULT_ESTIMATOR``), ``paper`` (the paper's
        Nadaraya-Watson) or an estimator's name (``nw``, ``boundary``).
        """
        import tempfile

        from ..success.model import _inside_only
        from ..tasks import check_limits
        from ..success.task_models import ESTIMATORS, estimator_for_choice, model_file_name

        estimator = estimator_for_choice(which)
        names = {v: k for k, v in self._task_names().items()}
        if task_name not in names:
            raise InputError(f"unknown task {task_name!r}; the dataset has {sorted(names)}", path=self.root)
        oid = names[task_name]
        sigmas = self._dir(oid) / "sigmas"
        path = sigmas / ("taskpose_model.npz" if estimator == "nw" else f"taskpose_{estimator}.npz")
        if path.is_file():
            return path
        theta, y = self.training_samples(oid)
        task = self.tasks()[task_name]
        # the released samples were drawn by another program: any beyond the task's limits are dropped
        provenance = {"task": task_name, "setup": "authors' released training samples",
                      "sample_file": str((sigmas / "training_samples.txt").name)}
        if estimator == "nw":
            model = ESTIMATORS[estimator](limits=task.limits).fit(theta, y, drop_outside=True, provenance=provenance)
        else:
            theta, y, _ = _inside_only(theta, y, check_limits(task.limits), True, sigmas / "training_samples.txt")
            model = ESTIMATORS[estimator](limits=task.limits).fit(theta, y, provenance=provenance)
        try:
            model.save(path)
        except OSError:
            path = Path(tempfile.mkdtemp(prefix="taskpose-")) / model_file_name(task_name, estimator)
            model.save(path)
        return path

    def __repr__(self) -> str:
        return f"AuthorsDataset({str(self.root)!r}, objects={self.obj_ids})"
