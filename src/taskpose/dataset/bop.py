"""BOP-format datasets: read any (LM, T-LESS, YCB-V, ...) and write taskpose's.

Every BOP file is read and written here, each reader beside its writer (as
bop_toolkit's ``inout.py`` pairs each load with its save): ``BopDataset`` reads
a dataset; ``write_models``, ``write_scene``, ``write_targets`` (``read_targets``)
and ``write_camera_json`` write one. The files' versions are BOP's (the ``bop19``
of the targets file); taskpose adds optional fields only, so any BOP reader reads
taskpose's dataset.

The layout (Hodan et al., BOP, https://github.com/thodan/bop_toolkit,
docs/bop_datasets_format.md)::

    ROOT/models/obj_NNNNNN.ply          mm, optional normals and colours
    ROOT/models/models_info.json        diameter, min_x.., size_x.., symmetries_*  (mm)
    ROOT/camera*.json                   width, height (optional)
    ROOT/<split>/SSSSSS/rgb|gray/IIIIII.png|jpg
    ROOT/<split>/SSSSSS/depth/IIIIII.png   uint16, depth_scale mm per unit
    ROOT/<split>/SSSSSS/mask_visib/IIIIII_GGGGGG.png
    ROOT/<split>/SSSSSS/scene_camera.json  cam_K, depth_scale
    ROOT/<split>/SSSSSS/scene_gt.json      cam_R_m2c, cam_t_m2c (mm), obj_id
    ROOT/<split>/SSSSSS/scene_gt_info.json visib_fract, bbox_obj, bbox_visib, px_count_*
    ROOT/test_targets_bop19.json        scene_id, im_id, obj_id, inst_count

taskpose adds, all optional for reading: ``task`` and ``setting`` fields in
the targets file, ``scene_grasp.json`` (the target's canonical grasp in the
sensor frame, ``cam_R_g2c``, ``cam_t_g2c`` in mm), ``models_reconstructed/``
(the fused point-cloud models) and ``tasks/`` (task files and their fitted
success models).

Everything returned is in metres; millimetres exist only in the files.

Every file is checked when the dataset is opened: each JSON field's type and
value (``InputError`` naming file and field), task names (safe file names)
and the task files' ``model`` paths (inside the dataset). Images are checked
against the camera's resolution (``camera*.json``, else the first depth
image's) from their header, before they are decoded.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..cloud import PointCloud, diameter
from ..errors import InputError
from ..files import atomic_write
from ..inputs import MAX_IMAGE_PIXELS, check_name, confined, json_int, json_number, json_numbers, read_json
from .camera import Camera, depth_to_points
from .images import check_image_size, read_depth_png, read_image, read_mask
from .ply import read_ply, write_ply
from .types import SETTINGS, GtInstance, Target, memoised

__all__ = ["BopDataset", "write_json", "TARGETS_FILE", "pose_to_bop", "pose_from_bop",
           "target_from_json", "read_targets", "write_targets", "models_info_entry", "write_models",
           "write_scene", "write_camera_json"]

TARGETS_FILE = "test_targets_bop19.json"
_MIN_DIAMETER_MM = 1.0  # no pickable part is smaller than a millimetre: smaller means metres were written


# ---------------------------------------------------------------------------------------------
# JSON files and their fields

def write_json(path, doc) -> None:
    """Write JSON atomically, one key per line at the top level (BOP's files are read by people too)."""
    with atomic_write(path) as fh:
        if isinstance(doc, dict):
            items = [f"  {json.dumps(str(k))}: {json.dumps(v, separators=(', ', ': '))}" for k, v in doc.items()]
            fh.write("{\n" + ",\n".join(items) + "\n}\n")
        elif isinstance(doc, list):
            fh.write("[\n" + ",\n".join("  " + json.dumps(v, separators=(", ", ": ")) for v in doc) + "\n]\n")
        else:
            json.dump(doc, fh)


def pose_to_bop(T) -> dict:
    """A (4, 4) metres pose as BOP's ``cam_R_m2c`` (row-major 9) and ``cam_t_m2c`` (mm)."""
    T = np.asarray(T, dtype=np.float64)
    return {"cam_R_m2c": [float(v) for v in T[:3, :3].reshape(-1)],
            "cam_t_m2c": [float(v) for v in T[:3, 3] * 1e3]}


def pose_from_bop(R, t_mm, source, field) -> np.ndarray:
    """The (4, 4) metres pose of BOP's rotation (9 values) and translation (3 values, mm)."""
    try:
        R = np.asarray(R, dtype=np.float64).reshape(3, 3)
        t = np.asarray(t_mm, dtype=np.float64).reshape(3) * 1e-3
    except (TypeError, ValueError):
        raise InputError("expected 9 rotation and 3 translation values", path=source, field=field) from None
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0:
        raise InputError("rotation is not orthonormal", path=source, field=field)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _int_keys(doc, path) -> dict:
    if not isinstance(doc, dict):
        raise InputError("expected a JSON object keyed by id", path=path)
    for k in doc:
        if not (k.isascii() and k.isdigit()):
            raise InputError(f"keys must be non-negative integer ids, got {k!r}", path=path, field=k)
    return {int(k): v for k, v in doc.items()}


def _pose_fields(doc, R_key: str, t_key: str, path, where: str) -> None:
    """Check that ``doc`` holds a 9-number rotation and a 3-number translation (mm)."""
    for key, n in ((R_key, 9), (t_key, 3)):
        if key not in doc:
            raise InputError("missing field", path=path, field=f"{where}.{key}")
        json_numbers(doc[key], n, path, f"{where}.{key}")


def _list_of_dicts(value, path, where: str) -> list:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise InputError("expected a list of objects", path=path, field=where)
    return value


def target_from_json(row, path, k: int) -> Target:
    """A row of a targets file, each field type-checked; the task (a file name in outputs) a safe name."""
    if not isinstance(row, dict):
        raise InputError("expected an object with scene_id, im_id, obj_id", path=path, row=k)
    for key in ("scene_id", "im_id", "obj_id"):
        if key not in row:
            raise InputError("missing field", path=path, row=k, field=key)
    ids = [json_int(row[key], path, f"[{k}].{key}") for key in ("scene_id", "im_id", "obj_id")]
    count = json_int(row.get("inst_count", 1), path, f"[{k}].inst_count", minimum=1)
    task = row.get("task")
    if task is not None:
        check_name(task, path=path, field=f"[{k}].task", what="task name")
    setting = row.get("setting")
    if setting is not None and not isinstance(setting, str):
        raise InputError("expected a string", path=path, row=k, field="setting")
    return Target(*ids, count, task, setting)


def target_to_json(t: Target) -> dict:
    """A targets-file row of ``t`` (BOP's keys in BOP's order, then taskpose's ``setting`` and ``task``)."""
    return {"im_id": int(t.im_id), "inst_count": int(t.inst_count), "obj_id": int(t.obj_id),
            "scene_id": int(t.scene_id), "setting": t.setting, "task": t.task}


def read_targets(path, obj_ids=None, images=None) -> list[Target]:
    """The rows of a targets file (BOP's ``test_targets_bop19.json``, taskpose's ``task`` and ``setting``
    optional), each field checked (``target_from_json``).

    Parameters
    ----------
    path : the JSON file (a list of objects)
    obj_ids : the dataset's object ids, or None; a target of another object is refused
    images : set of (scene_id, im_id) of the dataset, or None; a target of another image is refused

    Raises
    ------
    InputError : naming the file, the row and the field
    """
    rows = read_json(path, "targets file")
    if not isinstance(rows, list):
        raise InputError("expected a list of targets", path=path)
    out = []
    for k, row in enumerate(rows):
        t = target_from_json(row, path, k)
        if obj_ids is not None and t.obj_id not in obj_ids:
            raise InputError(f"unknown obj_id {t.obj_id}", path=path, row=k, field="obj_id")
        if images is not None and (t.scene_id, t.im_id) not in images:
            raise InputError(f"no image {t.im_id} in scene {t.scene_id}", path=path, row=k)
        if t.setting is not None and t.setting not in SETTINGS:
            raise InputError(f"unknown setting {t.setting!r}; expected one of {list(SETTINGS)}", path=path,
                             row=k, field="setting")
        out.append(t)
    return out


def write_targets(path, targets) -> None:
    """Write a targets file (``read_targets`` reads it back), atomically."""
    write_json(path, [target_to_json(t) for t in targets])


# ---------------------------------------------------------------------------------------------
# reader


class BopDataset:
    """A BOP dataset on disk (see the module docstring); values in metres.

    Parameters
    ----------
    root : path of the dataset folder
    split : folder of the test images; default ``test``, else the first ``test*`` folder
        (``test_primesense`` in T-LESS), else ``val`` or ``train``.

    All scene files are loaded and checked at construction, so malformed
    input fails at once with the file named; images are read on demand.
    """

    def __init__(self, root, split: str | None = None):
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputError("dataset folder not found", path=self.root)
        self.split = split or self._find_split()
        self._models_dir = self.root / "models"
        info_path = self._models_dir / "models_info.json"
        self._models_info = self._read_models_info(info_path)
        self.obj_ids = sorted(self._models_info)
        self._wh = self._read_camera_json()
        split_dir = self.root / self.split
        if not split_dir.is_dir():
            raise InputError(f"split folder {self.split!r} not found", path=split_dir)
        self.scene_ids = sorted(int(p.name) for p in split_dir.iterdir()
                                if p.is_dir() and p.name.isascii() and p.name.isdigit())
        if not self.scene_ids:
            raise InputError("no scene folders (six-digit names) found", path=split_dir)
        self._cams: dict[int, dict] = {}
        self._gts: dict[int, dict] = {}
        self._infos: dict[int, dict] = {}
        self._grasps: dict[int, dict] = {}
        for sid in self.scene_ids:
            self._load_scene(sid)
        self._targets = self._read_targets()

    # -- loading ----------------------------------------------------------------------------

    def _find_split(self) -> str:
        if (self.root / "test").is_dir():
            return "test"
        for p in sorted(self.root.iterdir()) if self.root.is_dir() else []:
            if p.is_dir() and p.name.startswith("test"):
                return p.name
        for name in ("val", "train"):
            if (self.root / name).is_dir():
                return name
        raise InputError("no test, val or train folder of scenes", path=self.root)

    def _read_models_info(self, path) -> dict[int, dict]:
        info = _int_keys(read_json(path, "models_info.json"), path)
        for obj_id, doc in info.items():
            if not isinstance(doc, dict) or "diameter" not in doc:
                raise InputError("missing field", path=path, field=f"{obj_id}.diameter")
            d = json_number(doc["diameter"], path, f"{obj_id}.diameter")
            if not d >= _MIN_DIAMETER_MM:
                raise InputError(f"diameter {d} mm is implausibly small: BOP models are in millimetres "
                                 "(were metres written?)", path=path, field=f"{obj_id}.diameter")
            for key in [f"{w}_{a}" for w in ("min", "size") for a in "xyz"]:
                if key in doc:
                    json_number(doc[key], path, f"{obj_id}.{key}")
            syms = doc.get("symmetries_discrete", [])
            if not isinstance(syms, list):
                raise InputError("expected a list of 16-number matrices", path=path,
                                 field=f"{obj_id}.symmetries_discrete")
            for k, S in enumerate(syms):
                json_numbers(S, 16, path, f"{obj_id}.symmetries_discrete[{k}]")
            for k, c in enumerate(_list_of_dicts(doc.get("symmetries_continuous", []), path,
                                                 f"{obj_id}.symmetries_continuous")):
                for key in ("axis", "offset"):
                    json_numbers(c.get(key), 3, path, f"{obj_id}.symmetries_continuous[{k}].{key}")
        return info

    def _read_camera_json(self):
        for p in sorted(self.root.glob("camera*.json")):
            doc = read_json(p, "camera file")
            if isinstance(doc, dict) and "width" in doc and "height" in doc:
                w, h = json_int(doc["width"], p, "width", minimum=1), json_int(doc["height"], p, "height", minimum=1)
                if w * h > MAX_IMAGE_PIXELS:
                    raise InputError(f"{w} x {h} pixels is over the cap of {MAX_IMAGE_PIXELS} pixels", path=p)
                return w, h
        return None

    def _scene_dir(self, scene_id: int) -> Path:
        return self.root / self.split / f"{int(scene_id):06d}"

    def _load_scene(self, sid: int) -> None:
        d = self._scene_dir(sid)
        cam_path, gt_path = d / "scene_camera.json", d / "scene_gt.json"
        cams = _int_keys(read_json(cam_path, "scene_camera.json"), cam_path)
        for im_id, doc in cams.items():
            if not isinstance(doc, dict) or "cam_K" not in doc:
                raise InputError("missing field", path=cam_path, field=f"{im_id}.cam_K")
            K = json_numbers(doc["cam_K"], 9, cam_path, f"{im_id}.cam_K")
            if not (K[0] > 0 and K[4] > 0):
                raise InputError("focal lengths fx, fy (cam_K[0], cam_K[4]) must be positive", path=cam_path,
                                 field=f"{im_id}.cam_K")
            if "depth_scale" in doc:
                json_number(doc["depth_scale"], cam_path, f"{im_id}.depth_scale", positive=True)
        gts = _int_keys(read_json(gt_path, "scene_gt.json"), gt_path)
        t_norms = []
        for im_id, insts in gts.items():
            if not isinstance(insts, list):
                raise InputError("expected a list of instances", path=gt_path, field=str(im_id))
            for k, g in enumerate(insts):
                if not isinstance(g, dict):
                    raise InputError("expected an object", path=gt_path, field=f"{im_id}[{k}]")
                if "obj_id" not in g:
                    raise InputError("missing field", path=gt_path, field=f"{im_id}[{k}].obj_id")
                _pose_fields(g, "cam_R_m2c", "cam_t_m2c", gt_path, f"{im_id}[{k}]")
                if json_int(g["obj_id"], gt_path, f"{im_id}[{k}].obj_id") not in self._models_info:
                    raise InputError(f"unknown obj_id {g['obj_id']}; models_info.json has {self.obj_ids}",
                                     path=gt_path, field=f"{im_id}[{k}].obj_id")
                t_norms.append(float(np.linalg.norm(g["cam_t_m2c"])))
        if t_norms and np.median(t_norms) < 10.0:
            raise InputError(f"objects are a median {np.median(t_norms):.3g} mm from the camera: cam_t_m2c must "
                             "be millimetres (were metres written?)", path=gt_path, field="cam_t_m2c")
        info_path = d / "scene_gt_info.json"
        infos = _int_keys(read_json(info_path, "scene_gt_info.json"), info_path) if info_path.exists() else {}
        for im_id, entries in infos.items():
            for k, e in enumerate(_list_of_dicts(entries, info_path, str(im_id))):
                if e.get("visib_fract") is not None:
                    json_number(e["visib_fract"], info_path, f"{im_id}[{k}].visib_fract")
        grasp_path = d / "scene_grasp.json"
        grasps = _int_keys(read_json(grasp_path, "scene_grasp.json"), grasp_path) if grasp_path.exists() else {}
        for im_id, entries in grasps.items():
            for k, e in enumerate(_list_of_dicts(entries, grasp_path, str(im_id))):
                _pose_fields(e, "cam_R_g2c", "cam_t_g2c", grasp_path, f"{im_id}[{k}]")
        self._cams[sid], self._gts[sid], self._infos[sid], self._grasps[sid] = cams, gts, infos, grasps

    def _read_targets(self) -> list[Target]:
        path = None
        for name in (TARGETS_FILE, f"{self.split}_targets_bop19.json", "test_targets_bop24.json"):
            if (self.root / name).is_file():
                path = self.root / name
                break
        if path is None:  # every annotated instance is a target
            out = []
            for sid in self.scene_ids:
                for im_id in sorted(self._gts[sid]):
                    counts: dict[int, int] = {}
                    for g in self._gts[sid][im_id]:
                        counts[int(g["obj_id"])] = counts.get(int(g["obj_id"]), 0) + 1
                    out += [Target(sid, im_id, o, c) for o, c in sorted(counts.items())]
            return out
        return read_targets(path, self._models_info, {(s, i) for s, cams in self._cams.items() for i in cams})

    # -- images -------------------------------------------------------------------------------

    def targets(self) -> list[Target]:
        """The targets, in file order."""
        return list(self._targets)

    def image_ids(self, scene_id: int) -> list[int]:
        return sorted(self._cams[int(scene_id)])

    def _cam_doc(self, scene_id, im_id) -> dict:
        try:
            return self._cams[int(scene_id)][int(im_id)]
        except KeyError:
            raise InputError(f"no image {im_id} in scene {scene_id}", path=self._scene_dir(scene_id)) from None

    def camera(self, scene_id: int, im_id: int) -> Camera:
        """Intrinsics of one image (BOP's cam_K, depth_scale)."""
        doc = self._cam_doc(scene_id, im_id)
        if self._wh is not None:
            w, h = self._wh
        else:
            w, h = self._image_shape(int(scene_id))
        return Camera(K=np.asarray(doc["cam_K"], dtype=np.float64).reshape(3, 3),
                      depth_scale=float(doc.get("depth_scale", 1.0)), width=w, height=h)

    @memoised
    def _image_shape(self, scene_id: int):
        """(width, height) of the scene's first depth image (else RGB image), from its header."""
        im_id = self.image_ids(scene_id)[0]
        path = self._depth_path(scene_id, im_id)
        return check_image_size(path if path.is_file() else self._rgb_path(scene_id, im_id))

    def _depth_path(self, scene_id, im_id) -> Path:
        return self._scene_dir(scene_id) / "depth" / f"{int(im_id):06d}.png"

    def _rgb_path(self, scene_id, im_id) -> Path:
        d = self._scene_dir(scene_id)
        for sub in ("rgb", "gray"):
            for ext in (".png", ".jpg", ".tif"):
                p = d / sub / f"{int(im_id):06d}{ext}"
                if p.is_file():
                    return p
        raise InputError(f"no rgb or gray image for image {im_id}", path=d)

    def depth(self, scene_id: int, im_id: int) -> np.ndarray:
        """(H, W) float64 metres, 0 where there is no measurement."""
        cam = self.camera(scene_id, im_id)
        return read_depth_png(self._depth_path(scene_id, im_id), cam.depth_scale, (cam.width, cam.height))

    def rgb(self, scene_id: int, im_id: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB (gray images are repeated over three channels)."""
        return read_image(self._rgb_path(scene_id, im_id))

    def gt(self, scene_id: int, im_id: int) -> list[GtInstance]:
        """Ground truth of every annotated object in an image, in scene_gt.json order."""
        sid, iid = int(scene_id), int(im_id)
        path = self._scene_dir(sid) / "scene_gt.json"
        insts = self._gts[sid].get(iid)
        if insts is None:
            raise InputError(f"no ground truth for image {iid}", path=path)
        infos = self._infos[sid].get(iid, [])
        out = []
        for k, g in enumerate(insts):
            T = pose_from_bop(g["cam_R_m2c"], g["cam_t_m2c"], path, f"{iid}[{k}]")
            vf = infos[k].get("visib_fract") if k < len(infos) else None
            out.append(GtInstance(int(g["obj_id"]), T, None if vf is None else float(vf)))
        return out

    def gt_info(self, scene_id: int, im_id: int) -> list[dict]:
        """The raw scene_gt_info.json entries of an image (bbox_obj, px_count_visib, ...), or []."""
        return list(self._infos[int(scene_id)].get(int(im_id), []))

    def T_sensor_grasp(self, scene_id: int, im_id: int) -> np.ndarray | None:
        """(4, 4) metres: the canonical grasp of the image's target in the sensor frame (taskpose's
        scene_grasp.json), or None when the dataset has none."""
        docs = self._grasps[int(scene_id)].get(int(im_id))
        if not docs:
            return None
        path = self._scene_dir(scene_id) / "scene_grasp.json"
        return pose_from_bop(docs[0]["cam_R_g2c"], docs[0]["cam_t_g2c"], path, str(im_id))

    def mask_visib(self, scene_id: int, im_id: int, gt_index: int) -> np.ndarray:
        """(H, W) bool: where instance ``gt_index`` of scene_gt.json is visible."""
        p = self._scene_dir(scene_id) / "mask_visib" / f"{int(im_id):06d}_{int(gt_index):06d}.png"
        if not p.is_file():
            raise InputError("visibility mask not found", path=p)
        cam = self.camera(scene_id, im_id)
        return read_mask(p, (cam.width, cam.height))

    def scene_cloud(self, scene_id: int, im_id: int, mask=None) -> PointCloud:
        """The image as a coloured point cloud (metres, sensor frame), optionally inside ``mask``."""
        depth = self.depth(scene_id, im_id)
        cam = self.camera(scene_id, im_id)
        pts, idx = depth_to_points(depth, cam.K, mask)
        try:
            rgb = self.rgb(scene_id, im_id)
            colors = rgb[idx[:, 0], idx[:, 1]] if rgb.shape[:2] == depth.shape else None
        except InputError:
            colors = None
        return PointCloud(pts, None, colors, "sensor")

    # -- models ------------------------------------------------------------------------------

    def model_info(self, obj_id: int) -> dict:
        """models_info.json of one object in metres: diameter, min (3,), size (3,),
        symmetries_discrete (S, 4, 4), symmetries_continuous [{axis, offset}]."""
        doc = self._info_doc(obj_id)
        out = {"diameter": float(doc["diameter"]) * 1e-3}
        if all(f"min_{a}" in doc for a in "xyz"):
            out["min"] = np.array([doc[f"min_{a}"] for a in "xyz"], dtype=np.float64) * 1e-3
        if all(f"size_{a}" in doc for a in "xyz"):
            out["size"] = np.array([doc[f"size_{a}"] for a in "xyz"], dtype=np.float64) * 1e-3
        sym = np.asarray(doc.get("symmetries_discrete", []), dtype=np.float64).reshape(-1, 4, 4).copy()
        sym[:, :3, 3] *= 1e-3
        out["symmetries_discrete"] = sym
        out["symmetries_continuous"] = [{"axis": np.asarray(s["axis"], dtype=np.float64),
                                         "offset": np.asarray(s["offset"], dtype=np.float64) * 1e-3}
                                        for s in doc.get("symmetries_continuous", [])]
        return out

    def _info_doc(self, obj_id) -> dict:
        try:
            return self._models_info[int(obj_id)]
        except KeyError:
            raise InputError(f"unknown obj_id {obj_id}; the dataset has {self.obj_ids}",
                             path=self._models_dir / "models_info.json") from None

    @memoised
    def _ply(self, obj_id: int):
        path = self._models_dir / f"obj_{int(obj_id):06d}.ply"
        ply = read_ply(path)
        diam_mm = float(self._info_doc(obj_id)["diameter"])
        extent = float(np.linalg.norm(ply.vertices.max(0) - ply.vertices.min(0)))
        ratio = extent / diam_mm
        if not 0.2 < ratio < 5.0:  # a bounding-box diagonal is within [1/sqrt(3)... 1] of the diameter, roughly
            raise InputError(f"model extent {extent:.4g} does not match the diameter {diam_mm:.4g} mm of "
                             f"models_info.json (ratio {ratio:.3g}; mm/m mix-up?)", path=path)
        return ply

    def model_mesh(self, obj_id: int):
        """The model as a trimesh.Trimesh in metres (vertex colours when the PLY has them), or None
        when the model file is a point cloud."""
        import trimesh

        ply = self._ply(int(obj_id))
        if ply.faces is None:
            return None
        mesh = trimesh.Trimesh(ply.vertices * 1e-3, ply.faces, process=False)
        if ply.colors is not None:
            mesh.visual.vertex_colors = np.concatenate([ply.colors, np.full((len(ply.colors), 1), 255, np.uint8)], 1)
        return mesh

    @memoised
    def model_cloud(self, obj_id: int) -> PointCloud:
        """The object model as a point cloud (metres, model frame).

        The fused reconstruction (``models_reconstructed/``) when the dataset has
        one; else the PLY's points when it is a cloud; else points sampled evenly
        on the mesh surface (about one per mm², seed 0) with face normals and
        vertex colours.
        """
        rec = self.root / "models_reconstructed" / f"obj_{int(obj_id):06d}.ply"
        if rec.is_file():
            ply = read_ply(rec)
            return PointCloud(ply.vertices * 1e-3, ply.normals, ply.colors, "model")
        ply = self._ply(int(obj_id))
        if ply.faces is None:
            return PointCloud(ply.vertices * 1e-3, ply.normals, ply.colors, "model")
        from .surface import sample_mesh_cloud

        return sample_mesh_cloud(ply.vertices * 1e-3, ply.faces, ply.colors, spacing=1e-3, seed=0)

    # -- tasks --------------------------------------------------------------------------------

    def tasks(self) -> dict:
        """The task files of ``tasks/`` by name (empty for a plain BOP dataset)."""
        from ..tasks import load_task

        folder = self.root / "tasks"
        if not folder.is_dir():
            return {}
        out = {}
        for p in sorted(folder.glob("*.json")):
            if p.name.endswith(".meta.json") or p.name.endswith("_provenance.json") or p.name == "task_models.json":
                continue
            task = load_task(p)
            if task.model is not None:  # read later (and hashed into results): it must be the dataset's own
                confined(task.model, p.parent, self.root, path=p, field="model")
            out[task.name] = task
        return out

    def task_model(self, task_name: str, which: str = "default") -> Path:
        """Path of a task's fitted success model (.npz).

        ``which``: ``default`` (the dataset's default), ``paper`` (the paper's Nadaraya-Watson)
        or an estimator's name (``nw``, ``boundary``), looked up in ``tasks/task_models.json``
        (:mod:`taskpose.dataset.task_models`); a dataset without that index has the paper's
        model only (the file its task file names), which is also its default.
        """
        from .task_models import index_file

        tasks = self.tasks()
        if task_name not in tasks:
            raise InputError(f"unknown task {task_name!r}; the dataset has {sorted(tasks)}", path=self.root / "tasks")
        path = index_file(self.root / "tasks", self.root, task_name, which)
        if path is None:
            path = tasks[task_name].model_path()
        if path is None or not path.is_file():
            raise InputError(f"task {task_name} has no fitted model file ({path})", path=tasks[task_name].path)
        return path

    def __repr__(self) -> str:
        return f"BopDataset({str(self.root)!r}, split={self.split!r}, objects={self.obj_ids}, " \
               f"scenes={len(self.scene_ids)}, targets={len(self._targets)})"


# ---------------------------------------------------------------------------------------------
# writer

def models_info_entry(vertices_m, symmetries_discrete=()) -> dict:
    """models_info.json of one model: diameter (largest vertex distance), min and size, in mm."""
    v = np.asarray(vertices_m, dtype=np.float64) * 1e3
    lo, hi = v.min(0), v.max(0)
    doc = {"diameter": diameter(v)}
    doc.update({f"min_{a}": float(lo[k]) for k, a in enumerate("xyz")})
    doc.update({f"size_{a}": float(hi[k] - lo[k]) for k, a in enumerate("xyz")})
    syms = []
    for S in symmetries_discrete:
        S = np.array(S, dtype=np.float64)
        S[:3, 3] *= 1e3
        syms.append([float(x) for x in S.reshape(-1)])
    if syms:
        doc["symmetries_discrete"] = syms
    return doc


def write_models(root, meshes: dict, clouds: dict | None = None, symmetries: dict | None = None) -> None:
    """Write ``models/`` (meshes, mm, with vertex colours), ``models_info.json`` and, when given,
    ``models_reconstructed/`` (point clouds, mm, normals and colours).

    Parameters
    ----------
    meshes : {obj_id: trimesh.Trimesh in metres (vertex colours used when present)}
    clouds : {obj_id: PointCloud in metres, model frame} or None
    symmetries : {obj_id: (S, 4, 4) metres} discrete model symmetries, or None
    """
    root = Path(root)
    info = {}
    for obj_id, mesh in sorted(meshes.items()):
        colors = None
        vc = getattr(mesh.visual, "vertex_colors", None)
        if vc is not None and len(vc) == len(mesh.vertices):
            colors = np.asarray(vc)[:, :3]
        write_ply(root / "models" / f"obj_{obj_id:06d}.ply", np.asarray(mesh.vertices) * 1e3,
                  np.asarray(mesh.vertex_normals), colors, np.asarray(mesh.faces))
        info[str(obj_id)] = models_info_entry(mesh.vertices, (symmetries or {}).get(obj_id, ()))
    if meshes:
        write_json(root / "models" / "models_info.json", info)
    for obj_id, cloud in sorted((clouds or {}).items()):
        write_ply(root / "models_reconstructed" / f"obj_{obj_id:06d}.ply", cloud.points * 1e3, cloud.normals,
                  cloud.colors)


def write_scene(scene_dir, cameras: dict, gts: dict, gt_infos: dict, grasps: dict | None = None) -> None:
    """Write one scene's annotations: ``scene_camera.json``, ``scene_gt.json``, ``scene_gt_info.json``
    and, when given, taskpose's ``scene_grasp.json`` (``BopDataset`` reads them back).

    Parameters
    ----------
    scene_dir : the scene folder (``<split>/SSSSSS``)
    cameras : {im_id: {"cam_K": 9 numbers, "depth_scale": mm per unit, ...}}
    gts : {im_id: [{"cam_R_m2c": 9, "cam_t_m2c": 3 (mm), "obj_id": int}, ...]} (``pose_to_bop``)
    gt_infos : {im_id: [{"bbox_obj", "bbox_visib", "px_count_*", "visib_fract"}, ...]}
    grasps : {im_id: [{"obj_id", "task", "cam_R_g2c", "cam_t_g2c" (mm)}]} or None
    """
    scene_dir = Path(scene_dir)
    write_json(scene_dir / "scene_camera.json", cameras)
    write_json(scene_dir / "scene_gt.json", gts)
    write_json(scene_dir / "scene_gt_info.json", gt_infos)
    if grasps is not None:
        write_json(scene_dir / "scene_grasp.json", grasps)


def write_camera_json(root, camera: Camera) -> None:
    """Write ``camera.json`` (BOP's dataset-wide camera: fx, fy, cx, cy, depth_scale, width, height)."""
    K = camera.K
    write_json(Path(root) / "camera.json", {"cx": float(K[0, 2]), "cy": float(K[1, 2]),
                                            "depth_scale": camera.depth_scale, "fx": float(K[0, 0]),
                                            "fy": float(K[1, 1]), "height": camera.height, "width": camera.width})
