"""Looking at a dataset: a summary (counts, settings, visible fractions, tasks) and GT overlays.

The overlay is the paper's Fig. object_models (bottom row): the object model
drawn on the test image at its ground-truth pose.
"""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from ..errors import InputError
from .camera import project

__all__ = ["summarize", "format_summary", "overlay_gt"]


def summarize(ds) -> dict:
    """Counts and statistics of a loaded dataset (``load_dataset``).

    Returns
    -------
    dict with: root, objects, scenes, images, targets, per_setting {setting: n}, per_object {obj_id: n},
    visib_fract {setting: {n, min, median, max}} (targets with a known visible fraction),
    tasks {name: {obj_id, model, provisional}}, parts_version (a taskpose build's; None for another dataset)
    """
    from .build import dataset_parts_version

    targets = ds.targets()
    per_setting = Counter(t.setting or "unknown" for t in targets)
    per_object = Counter(t.obj_id for t in targets)
    visib: dict[str, list] = {}
    for t in targets:
        for g in ds.gt(t.scene_id, t.im_id):
            if g.obj_id == t.obj_id and g.visib_fract is not None:
                visib.setdefault(t.setting or "unknown", []).append(g.visib_fract)
                break
    tasks = {}
    for name, task in ds.tasks().items():
        prov = Path(task.path).with_name(f"{name}_provenance.json") if task.path else None
        provisional = None
        if prov is not None and prov.is_file():
            provisional = bool(json.loads(prov.read_text()).get("provisional"))
        model = task.model_path()
        if model is not None and model.is_file():
            model = str(model.name)
        elif hasattr(ds, "training_samples"):  # the authors' layout: fitted when first asked for
            model = "fitted on demand from the released training samples"
        else:
            model = None
        tasks[name] = {"obj_id": task.obj_id, "part": task.part, "model": model, "provisional": provisional}
    n_images = sum(len(ds.image_ids(s)) for s in ds.scene_ids)
    return {
        "root": str(ds.root), "objects": list(ds.obj_ids), "scenes": len(ds.scene_ids), "images": n_images,
        "targets": len(targets), "per_setting": dict(per_setting),
        "per_object": {int(k): v for k, v in sorted(per_object.items())},
        "visib_fract": {s: {"n": len(v), "min": float(np.min(v)), "median": float(np.median(v)),
                            "max": float(np.max(v))} for s, v in visib.items()},
        "tasks": tasks, "parts_version": dataset_parts_version(ds.root),
    }


def format_summary(s: dict) -> str:
    """The summary as readable text."""
    lines = [f"dataset {s['root']}",
             f"  objects {s['objects']}, {s['scenes']} scenes, {s['images']} images, {s['targets']} targets"]
    if s.get("parts_version") is not None:
        lines.append(f"  parts version {s['parts_version']} (taskpose.parts.catalog)")
    lines.append("  targets per setting: " + ", ".join(f"{k} {v}" for k, v in s["per_setting"].items()))
    lines.append("  targets per object:  " + ", ".join(f"obj {k}: {v}" for k, v in s["per_object"].items()))
    for setting, v in s["visib_fract"].items():
        lines.append(f"  visible fraction ({setting}): median {v['median']:.2f}, range {v['min']:.2f}-{v['max']:.2f}"
                     f" over {v['n']}")
    if s["tasks"]:
        lines.append("  tasks:")
        for name, t in s["tasks"].items():
            flag = " PROVISIONAL (synthetic success function)" if t["provisional"] else ""
            lines.append(f"    {name}: {t['part']} (obj {t['obj_id']}), model {t['model'] or 'none'}{flag}")
    else:
        lines.append("  tasks: none (a plain BOP dataset)")
    return "\n".join(lines)


def overlay_gt(ds, scene_id: int, im_id: int, alpha: float = 0.55) -> np.ndarray:
    """The RGB image with every ground-truth model drawn at its pose.

    The mesh is ray-cast when the dataset has one (filled, with its outline);
    otherwise the model cloud's points are splatted.

    Returns
    -------
    (H, W, 3) uint8 RGB
    """
    import cv2

    from .render import Renderer, SceneObject

    rgb = ds.rgb(scene_id, im_id).copy()
    cam = ds.camera(scene_id, im_id)
    if cam.width != rgb.shape[1] or cam.height != rgb.shape[0]:
        cam = type(cam)(cam.K, cam.depth_scale, rgb.shape[1], rgb.shape[0])
    gts = ds.gt(scene_id, im_id)
    if not gts:
        raise InputError(f"image {im_id} of scene {scene_id} has no ground truth")
    palette = [(0, 255, 0), (255, 64, 255), (0, 200, 255), (255, 200, 0), (255, 80, 80)]
    meshes = [ds.model_mesh(g.obj_id) for g in gts]
    if all(m is not None for m in meshes):
        objects = [SceneObject(m, g.T_sensor_model, np.array(palette[k % len(palette)]), g.obj_id)
                   for k, (m, g) in enumerate(zip(meshes, gts))]
        view = Renderer(objects).render(cam, np.eye(4), rng=0)
        for k in range(len(gts)):
            mask = view.label == k
            col = np.asarray(palette[k % len(palette)], dtype=np.float64)
            shade = (0.4 + 0.6 * view.cos_incidence[mask])[:, None]
            rgb[mask] = np.clip((1 - alpha) * rgb[mask] + alpha * col * shade, 0, 255).astype(np.uint8)
            contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(rgb, contours, -1, palette[k % len(palette)], 1)
    else:
        for k, g in enumerate(gts):
            cloud = ds.model_cloud(g.obj_id).transformed(g.T_sensor_model, "sensor")
            uv = np.round(project(cloud.points, cam.K)).astype(int)
            ok = (cloud.points[:, 2] > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < rgb.shape[1]) & (uv[:, 1] >= 0) & \
                (uv[:, 1] < rgb.shape[0])
            rgb[uv[ok, 1], uv[ok, 0]] = palette[k % len(palette)]
    return rgb
