"""The benchmark dataset generator (paper Sec. 4, RGB-D dataset), in BOP format.

For each part: the exact mesh and the fused point-cloud model; one scene
folder per (part, setting), ``images_per_setting`` images each, rendered
with the stereo noise model; ground truth of every part in every image, the
target's canonical grasp in the sensor frame, visibility masks and visible
fractions; the task files with their fitted success models.

The parts' geometry is one version of :mod:`taskpose.parts.catalog`
(``parts_version``, default :data:`~taskpose.parts.catalog.DEFAULT_PART_VERSION`):
the meshes, the fused models, the rendered scenes (stable poses included) and the
symmetries of ``models_info.json`` (found on that version's mesh) all come from
it, and ``dataset_info.json`` records it (``parts_version``, also in ``config``).
Readers that need the part geometry take it from there (:func:`dataset_parts_version`).

Reproducible and resumable: image j of (part, setting) draws from its own
seed ``item_seed(seed, index)`` with a fixed index per (part, setting, j),
so the same seed gives the same images whatever the worker count, and a
smaller build is a prefix of a larger one. Every image's files are written
atomically and its annotations appended durably to ``.build/records.jsonl``;
an interrupted build resumes from there. The scene JSON files, the targets
and ``dataset_info.json`` are written last: a folder with
``dataset_info.json`` is complete.
"""
from __future__ import annotations

import functools
import json
import shutil
import time
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .. import __version__
from ..parts.catalog import DEFAULT_PART_VERSION
from ..errors import InputError
from ..files import append_durably, atomic_write, sha256_file
from ..inputs import decode_text, parse_json, read_json, read_npz
from ..parallel import item_rng, make_executor, progress_bar
from .bop import TARGETS_FILE, pose_to_bop, write_camera_json, write_models, write_scene, write_targets
from .camera import D415_848x480
from .images import write_depth_png, write_image, write_mask
from .noise import StereoNoise, apply_noise
from .render import Renderer
from .types import SETTINGS, Target

__all__ = ["BuildConfig", "build_dataset", "scene_id_of", "INFO_FILE", "dataset_parts_version"]

INFO_FILE = "dataset_info.json"
_IMAGE_INDEX_STRIDE = 100_000  # seed index = (part * 3 + setting) * stride + image: prefixes stay the same
_MODEL_INDEX_BASE = 10_000_000


@dataclass(frozen=True)
class BuildConfig:
    """What determines the dataset's content (stored in dataset_info.json).

    Attributes
    ----------
    images_per_setting : images per (part, setting); the paper has 50
    seed : run seed
    parts : part names (``taskpose.parts``)
    settings : subset of ("single", "multi", "occ")
    depth_scale : mm per unit of the depth PNGs
    model_views : views fused into each point-cloud model
    model_voxel : m, voxel of the fused models
    rgb_ext : ".jpg" or ".png"
    noise : StereoNoise parameters as a dict
    parts_version : the parts' geometry version (``taskpose.parts.catalog``, 1 or 2)
    """

    images_per_setting: int = 50
    seed: int = 0
    parts: tuple = ("motor_cap_1", "motor_frame", "motor_cap_2", "faceplate")
    settings: tuple = SETTINGS
    depth_scale: float = 0.1
    model_views: int = 48
    model_voxel: float = 1e-3
    rgb_ext: str = ".jpg"
    noise: dict = field(default_factory=lambda: asdict(StereoNoise()))
    parts_version: int = DEFAULT_PART_VERSION

    def content_key(self) -> dict:
        """The fields that must match to resume (images_per_setting may grow)."""
        d = asdict(self)
        d.pop("images_per_setting")
        d["parts"], d["settings"] = list(self.parts), list(self.settings)
        return d


def _with_version(config: dict) -> dict:
    """A recorded configuration with ``parts_version`` (a build made before versions existed: 1)."""
    return {**config, "parts_version": config.get("parts_version", 1)} if isinstance(config, dict) else config


def dataset_parts_version(root) -> int | None:
    """The parts version a taskpose dataset (a folder or a loaded dataset) was built with (``dataset_info.json``).

    A dataset built before versions existed records none: version 1. None when the
    folder has no ``dataset_info.json`` (another BOP dataset, or an unfinished build).
    InputError when the recorded value is not a known version.
    """
    from ..parts.catalog import PART_VERSIONS

    path = Path(root if isinstance(root, (str, Path)) else root.root) / INFO_FILE  # a folder or a loaded dataset
    if not path.is_file():
        return None
    info = _read_state(path, "dataset info")
    config = info.get("config", {})
    if not isinstance(config, dict):
        raise InputError("expected an object", path=path, field="config")
    version = info.get("parts_version", config.get("parts_version", 1))
    if isinstance(version, bool) or version not in PART_VERSIONS:
        raise InputError(f"unknown parts version {version!r}; known versions: "
                         f"{', '.join(map(str, PART_VERSIONS))}", path=path, field="parts_version")
    return int(version)


def scene_id_of(part_index: int, setting_index: int) -> int:
    """BOP scene id of (part, setting): 1..12 for four parts and three settings."""
    return part_index * len(SETTINGS) + setting_index + 1


# ---------------------------------------------------------------------------------------------
# workers (module level: picklable)

@functools.lru_cache(maxsize=None)
def _part_specs(parts: tuple, version: int = 1):
    from ..parts import OBJ_IDS, part_color, part_mesh
    from .scenes import PartSpec, stable_poses

    specs = []
    for name in parts:
        mesh = part_mesh(name, version)
        poses, probs = stable_poses(mesh)
        specs.append(PartSpec(name, int(OBJ_IDS[name]), mesh, np.asarray(part_color(name), dtype=np.uint8),
                              poses, probs))
    return specs


@functools.lru_cache(maxsize=None)
def _tasks_by_part() -> dict:
    from ..tasks import builtin_task_names, load_task

    out = {}
    for name in builtin_task_names():
        task = load_task(name)
        out.setdefault(task.part, task)
    return out


def _bbox(mask):
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return [-1, -1, -1, -1]
    return [int(cols.min()), int(rows.min()), int(cols.max() - cols.min() + 1), int(rows.max() - rows.min() + 1)]


def render_image(job: dict) -> dict:
    """Generate, render and write one test image; return its annotations (the BOP entries).

    ``job`` holds: root, part_index, setting, scene_id, im_id, seed_index, config (BuildConfig as dict).
    """
    from .scenes import generate_scene

    cfg = job["config"]
    parts = tuple(cfg["parts"])
    specs = _part_specs(parts, cfg.get("parts_version", 1))
    target = specs[job["part_index"]]
    others = [s for k, s in enumerate(specs) if k != job["part_index"]]
    camera = D415_848x480(cfg["depth_scale"])
    rng = item_rng(cfg["seed"], job["seed_index"])
    scene = generate_scene(rng, target, others, job["setting"], camera)
    renderer = Renderer(scene.objects)
    T_ws = scene.T_world_sensor
    view = renderer.render(camera, T_ws, rng=rng)
    depth = apply_noise(view.depth, view.cos_incidence, camera, rng, StereoNoise(**cfg["noise"]))
    root = Path(job["root"])
    sdir = root / "test" / f"{job['scene_id']:06d}"
    im = job["im_id"]
    # Image files are renamed into place without fsync; the record of the image is appended
    # durably afterwards, and a resumed build re-renders any image whose files are missing.
    write_image(sdir / "rgb" / f"{im:06d}{cfg['rgb_ext']}", view.rgb, durable=False)
    write_depth_png(sdir / "depth" / f"{im:06d}.png", depth, cfg["depth_scale"], durable=False)
    # Annotated objects: the target first, then the other parts; distractors and the table are not.
    order = [scene.target_index] + [k for k, o in enumerate(scene.objects) if o.obj_id and k != scene.target_index]
    T_sw = np.linalg.inv(T_ws)
    gts, infos = [], []
    for g, k in enumerate(order):
        obj = scene.objects[k]
        T_sm = T_sw @ obj.T_world_model
        full, px_all, bbox_obj = renderer.silhouette(k, camera, T_ws)
        visib = view.label == k
        px_visib = int(visib.sum())
        write_mask(sdir / "mask" / f"{im:06d}_{g:06d}.png", full)
        write_mask(sdir / "mask_visib" / f"{im:06d}_{g:06d}.png", visib)
        gts.append({**pose_to_bop(T_sm), "obj_id": int(obj.obj_id)})
        infos.append({"bbox_obj": list(bbox_obj), "bbox_visib": _bbox(visib), "px_count_all": int(px_all),
                      "px_count_valid": int((visib & (depth > 0)).sum()), "px_count_visib": px_visib,
                      "visib_fract": float(px_visib / px_all) if px_all else 0.0})
    task = _tasks_by_part().get(target.name)
    T_sg = T_sw @ scene.objects[scene.target_index].T_world_model @ (
        task.T_model_grasp if task is not None else np.eye(4))
    grasp = pose_to_bop(T_sg)
    return {
        "scene_id": job["scene_id"], "im_id": im,
        # BOP's optional cam_R_w2c / cam_t_w2c: the world (table) frame in the camera, mm.
        "camera": {"cam_K": [float(v) for v in camera.K.reshape(-1)], "depth_scale": float(cfg["depth_scale"]),
                   "cam_R_w2c": pose_to_bop(T_sw)["cam_R_m2c"], "cam_t_w2c": pose_to_bop(T_sw)["cam_t_m2c"]},
        "gt": gts, "gt_info": infos,
        "grasp": [{"obj_id": int(target.obj_id), "task": task.name if task else None,
                   "cam_R_g2c": grasp["cam_R_m2c"], "cam_t_g2c": grasp["cam_t_m2c"]}],
        "target": {"obj_id": int(target.obj_id), "task": task.name if task else None, "setting": job["setting"]},
        "scene": {"n_objects": len(scene.objects) - 1, "names": [o.name for o in scene.objects[1:]],
                  "distance": float(scene.params["distance"]),
                  "elevation_deg": float(np.degrees(scene.params["elevation"]))},
    }


def reconstruct_part(job: dict) -> dict:
    """Fuse the point-cloud model of one part (worker function)."""
    from .models import discrete_symmetries, reconstruct_model

    cfg = job["config"]
    spec = _part_specs(tuple(cfg["parts"]), cfg.get("parts_version", 1))[job["part_index"]]
    cloud = reconstruct_model(spec.mesh, spec.color, rng=item_rng(cfg["seed"], job["seed_index"]),
                              n_views=cfg["model_views"], voxel=cfg["model_voxel"],
                              camera=D415_848x480(cfg["depth_scale"]), noise=StereoNoise(**cfg["noise"]))
    return {"obj_id": spec.obj_id, "cloud": cloud, "symmetries": discrete_symmetries(spec.mesh).tolist()}


def _work(job: dict):
    return {"model": reconstruct_part, "task": fit_task_job, "image": render_image}[job["kind"]](job)


# ---------------------------------------------------------------------------------------------
# task models

def default_task_models_dir() -> Path:
    """The task models shipped with the package (``taskpose/data/models``)."""
    return Path(str(resources.files("taskpose") / "data" / "models"))


def install_task_models(out, tasks, source_dir=None, seed: int = 0) -> dict:
    """Copy each task's fitted models (and its samples, provenance, validation figure) into
    ``out/tasks`` and write the task files pointing to them (the paper's model, ``<task>.npz``),
    and ``tasks/task_models.json``, the index of every model (``dataset.task_models``).

    A task with no model in ``source_dir`` gets a provisional one fitted on the
    synthetic success function, marked ``provisional`` in its metadata.

    Returns
    -------
    {task name: {"model": file name or None, "provisional": bool, "source": str, "sha256": str|None}}
    """
    from ..tasks import save_task
    import dataclasses

    out = Path(out)
    folder = out / "tasks"
    folder.mkdir(parents=True, exist_ok=True)
    source_dir = Path(source_dir) if source_dir is not None else default_task_models_dir()
    report = {}
    for task in tasks:
        src = source_dir / f"{task.name}.npz"
        entry = {"model": None, "provisional": False, "source": None, "sha256": None}
        dst = folder / f"{task.name}.npz"
        if src.is_file():
            for p in sorted(source_dir.glob(f"{task.name}[._]*")):
                if p.is_file():
                    shutil.copy2(p, folder / p.name)
            entry.update(model=src.name, source=str(src.name), sha256=sha256_file(src),
                         provisional=_model_is_provisional(src))
        elif dst.is_file() or fit_provisional_model(task, dst, seed=seed):
            entry.update(model=dst.name, provisional=_model_is_provisional(dst),
                         source="synthetic success function", sha256=sha256_file(dst))
        notes = task.notes
        if entry["provisional"]:
            notes = (notes + " " if notes else "") + "PROVISIONAL task model (synthetic success function, " \
                "not simulated samples)."
        save_task(dataclasses.replace(task, model=entry["model"], notes=notes, path=None), folder / f"{task.name}.json")
        with atomic_write(folder / f"{task.name}_provenance.json") as fh:
            json.dump(entry, fh, indent=2)
        report[task.name] = entry
    from .task_models import write_index  # which file of each task is the paper's model, which the default

    write_index(folder, [t.name for t in tasks])
    return report


def _model_is_provisional(path) -> bool:
    """Whether a task model's metadata says ``provisional``: only its ``metadata`` member is read (bounded).

    A model without metadata is not provisional; an unreadable one is an InputError naming it.
    """
    try:
        meta = read_npz(path, {"metadata": ("U", ())}, what="task model", others="skip")["metadata"]
    except InputError as exc:
        if exc.field == "metadata" and exc.reason.startswith("missing"):
            return False
        raise
    doc = parse_json(str(meta), path)
    if not isinstance(doc, dict):
        raise InputError("metadata must be a JSON object", path=path, field="metadata")
    return doc.get("provisional", False) is True


def fit_provisional_model(task, path, seed: int = 0, n_samples: int = 3300) -> bool:
    """Fit a task model on the synthetic success function (``taskpose.success.synthetic``), marked
    ``provisional`` in its metadata, with its samples (``<task>_samples.csv``) and validation figure
    (``<task>_validation.png``, model vs the true function along each axis) beside it.

    3,300 samples: the paper's count of valid samples per task. Returns False (and writes
    nothing) when the success-model package is not available.
    """
    try:
        from ..samples import write_samples
        from ..success import SuccessModel
        from ..success.synthetic import SyntheticSuccess, plot_slices, sample_synthetic
    except ImportError:
        return False
    path = Path(path)
    samples = sample_synthetic(task, n_samples, rng=seed)
    write_samples(path.with_name(f"{task.name}_samples.csv"), samples)
    model = SuccessModel(limits=task.limits).fit(samples.theta, samples.y, provenance={
        "provisional": True, "setup": "synthetic success function (taskpose.success.synthetic)",
        "task": task.name, "task_sha256": task.sha256, "seed": seed,
        "sample_file": f"{task.name}_samples.csv"})
    model.save(path)
    try:
        plot_slices(model, path.with_name(f"{task.name}_validation.png"), truth=SyntheticSuccess(task.limits))
    except Exception:  # the figure is a courtesy; the model is what matters
        pass
    return True


def fit_task_job(job: dict) -> dict:
    """Worker: a provisional task model into the dataset's tasks folder."""
    from ..tasks import load_task

    ok = fit_provisional_model(load_task(job["task"]), job["path"], seed=job["seed"])
    return {"task": job["task"], "fitted": ok}


# ---------------------------------------------------------------------------------------------
# the build

def _image_files_present(out: Path, rec: dict, rgb_ext: str) -> bool:
    sdir = out / "test" / f"{rec['scene_id']:06d}"
    im = rec["im_id"]
    files = [sdir / "rgb" / f"{im:06d}{rgb_ext}", sdir / "depth" / f"{im:06d}.png"]
    files += [sdir / sub / f"{im:06d}_{g:06d}.png" for g in range(len(rec["gt"])) for sub in ("mask", "mask_visib")]
    return all(f.is_file() and f.stat().st_size > 0 for f in files)


def _read_records(log: Path) -> dict:
    """The image records of the build log (``.build/records.jsonl``), by (scene_id, im_id).

    A line that is not JSON is a torn line (a kill in the middle of an append, possibly continued
    by the next run's first append): skipped, its image is rendered again. A JSON line that is not
    a record (an object with integer ``scene_id`` and ``im_id`` and a list ``gt``) is an InputError
    naming the line.
    """
    done = {}
    if not log.is_file():
        return done
    data = log.read_bytes()
    end = data.rfind(b"\n") + 1  # after the last newline: a torn line, never read
    for row, line in enumerate(decode_text(data[:end], log).splitlines(), 1):
        try:
            rec = parse_json(line, log)
        except InputError:
            continue  # a torn line from a crash
        if not (isinstance(rec, dict) and all(isinstance(rec.get(k), int) and not isinstance(rec.get(k), bool)
                                              for k in ("scene_id", "im_id")) and isinstance(rec.get("gt"), list)):
            raise InputError("not an image record (expected scene_id, im_id and gt)", path=log, row=row)
        done[(rec["scene_id"], rec["im_id"])] = rec
    return done


def _read_state(path: Path, what: str) -> dict:
    """A JSON object the build wrote (its config, its dataset_info.json); InputError when it is not one."""
    doc = read_json(path, what)
    if not isinstance(doc, dict):
        raise InputError(f"expected a JSON object ({what})", path=path)
    return doc


def _read_symmetries(path: Path) -> np.ndarray:
    """(n, 4, 4) float: the symmetries the model fusion found, as ``build_dataset`` wrote them."""
    doc = read_json(path, "symmetries")
    try:
        arr = np.asarray(doc, dtype=np.float64)
    except (ValueError, TypeError):
        raise InputError("expected a list of 4x4 matrices of numbers", path=path) from None
    if arr.size % 16 or not np.isfinite(arr).all():
        raise InputError(f"expected a list of 4x4 matrices of finite numbers, got shape {arr.shape}", path=path)
    return arr.reshape(-1, 4, 4)


def build_dataset(out, *, images_per_setting: int = 50, seed: int = 0, workers: int | None = None,
                  task_models=None, parts=None, settings=SETTINGS, model_views: int = 48,
                  depth_scale: float = 0.1, noise: StereoNoise | None = None, executor=None,
                  progress: bool = True, log=print, parts_version: int | None = None) -> dict:
    """Generate the benchmark dataset in ``out`` (BOP layout; see the module docstring).

    Parameters
    ----------
    out : folder (created; resumed when it holds an interrupted build with the same configuration)
    images_per_setting : images per (part, setting)
    seed : run seed
    workers : worker processes (None: every core; 1: in process)
    task_models : folder of fitted task models ``<task>.npz`` (default: the package's)
    parts : part names (default: all four)
    settings : settings to generate
    model_views : views fused per point-cloud model
    depth_scale : mm per depth unit
    noise : StereoNoise of the test images and the model views (default: a D415)
    executor : an existing ``taskpose.parallel`` executor (overrides ``workers``)
    parts_version : the parts' geometry (``taskpose.parts.catalog``; None: its ``DEFAULT_PART_VERSION``)

    Returns
    -------
    dict : the content of ``dataset_info.json``
    """
    from ..parts import PART_NAMES
    from ..parts.catalog import _check_version

    t0 = time.time()
    out = Path(out)
    version = _check_version(DEFAULT_PART_VERSION if parts_version is None else parts_version)
    cfg = BuildConfig(images_per_setting=int(images_per_setting), seed=int(seed),
                      parts=tuple(parts or PART_NAMES), settings=tuple(settings), depth_scale=float(depth_scale),
                      model_views=int(model_views), noise=asdict(noise or StereoNoise()), parts_version=version)
    if images_per_setting < 1:
        raise InputError(f"images per setting must be >= 1, got {images_per_setting}")
    unknown = [p for p in cfg.parts if p not in PART_NAMES]
    if unknown:
        raise InputError(f"unknown parts {unknown}; parts are {list(PART_NAMES)}")
    bad = [s for s in cfg.settings if s not in SETTINGS]
    if bad:
        raise InputError(f"unknown settings {bad}; settings are {list(SETTINGS)}")
    info_path = out / INFO_FILE
    if info_path.is_file():
        info = _read_state(info_path, "dataset info")
        if _with_version(info.get("config")) == {**cfg.content_key(), "images_per_setting": cfg.images_per_setting}:
            log(f"dataset in {out} is complete; reusing it")
            return info
    state = out / ".build"
    state.mkdir(parents=True, exist_ok=True)
    cfg_path = state / "config.json"
    if cfg_path.is_file():
        old = _read_state(cfg_path, "build configuration")
        if _with_version(old) != cfg.content_key():
            raise InputError("the folder holds a build with another configuration (seed, parts, parts version, "
                             "...); "
                             "choose another --out or delete it", path=out)
    else:
        with atomic_write(cfg_path) as fh:
            json.dump(cfg.content_key(), fh, indent=2)
    if info_path.is_file():
        info_path.unlink()  # growing an existing build: it is incomplete until the end
    cfg_dict = {**asdict(cfg), "parts": list(cfg.parts), "settings": list(cfg.settings)}

    jobs = []  # the long jobs first (task models, then model fusion), so no worker idles at the end
    clouds_dir = out / "models_reconstructed"
    for k, name in enumerate(cfg.parts):
        oid = _part_specs(cfg.parts, cfg.parts_version)[k].obj_id
        if not ((clouds_dir / f"obj_{oid:06d}.ply").is_file() and (state / f"symmetries_{oid:06d}.json").is_file()):
            jobs.append({"kind": "model", "part_index": k, "seed_index": _MODEL_INDEX_BASE + k, "config": cfg_dict})
    tasks = [t for p, t in _tasks_by_part().items() if p in cfg.parts]
    source_dir = Path(task_models) if task_models is not None else default_task_models_dir()
    if task_models is not None and not source_dir.is_dir():
        raise InputError("task models folder not found", path=source_dir)
    for task in tasks:
        dst = out / "tasks" / f"{task.name}.npz"
        if not (source_dir / f"{task.name}.npz").is_file() and not dst.is_file():
            dst.parent.mkdir(parents=True, exist_ok=True)
            jobs.insert(0, {"kind": "task", "task": task.name, "path": str(dst), "seed": cfg.seed})
    log_path = state / "records.jsonl"
    done = _read_records(log_path)
    for k, name in enumerate(cfg.parts):
        for s, setting in enumerate(SETTINGS):
            if setting not in cfg.settings:
                continue
            sid = scene_id_of(k, s)
            for j in range(cfg.images_per_setting):
                if (sid, j) in done and _image_files_present(out, done[(sid, j)], cfg.rgb_ext):
                    continue
                done.pop((sid, j), None)
                jobs.append({"kind": "image", "root": str(out), "part_index": k, "setting": setting,
                             "scene_id": sid, "im_id": j, "config": cfg_dict,
                             "seed_index": (k * len(SETTINGS) + s) * _IMAGE_INDEX_STRIDE + j})
    n_images = len(cfg.parts) * len(cfg.settings) * cfg.images_per_setting
    specs = _part_specs(cfg.parts, cfg.parts_version)
    meshes = {s.obj_id: _colored(s.mesh, s.color) for s in specs}
    write_models(out, meshes)
    if jobs:
        ex = executor if executor is not None else make_executor(workers)
        try:
            bar = progress_bar(len(jobs), "dataset build", unit="item") if progress else None
            with open(log_path, "a") as fh:
                for _, result in ex.map(_work, jobs, chunksize=1, bar=bar):
                    if "cloud" in result:
                        write_models(out, {}, {result["obj_id"]: result["cloud"]})
                        with atomic_write(state / f"symmetries_{result['obj_id']:06d}.json") as sym_fh:
                            json.dump(result["symmetries"], sym_fh)
                    elif "task" in result:
                        pass  # written by the worker; installed below
                    else:
                        append_durably(fh, json.dumps(result) + "\n")
                        done[(result["scene_id"], result["im_id"])] = result
            if bar is not None:
                bar.close()
        finally:
            if executor is None:
                ex.close()
    # models_info.json again, now with the symmetries found beside the model fusion.
    symmetries = {}
    for s in specs:
        p = state / f"symmetries_{s.obj_id:06d}.json"
        if p.is_file():
            symmetries[s.obj_id] = _read_symmetries(p)
    write_models(out, meshes, symmetries=symmetries)
    task_report = install_task_models(out, tasks, source_dir, seed=cfg.seed)
    info = _write_annotations(out, cfg, done, task_report)
    info["build_seconds"] = round(time.time() - t0, 1)
    info["n_images"] = n_images
    with atomic_write(info_path) as fh:
        json.dump(info, fh, indent=2)
    return info


def _colored(mesh, color):
    m = mesh.copy()
    m.visual.vertex_colors = np.tile(np.r_[np.asarray(color, dtype=np.uint8), 255], (len(m.vertices), 1))
    return m


def _write_annotations(out: Path, cfg: BuildConfig, done: dict, task_report: dict) -> dict:
    """scene_camera / scene_gt / scene_gt_info / scene_grasp per scene, the targets, the camera."""
    by_scene: dict[int, list] = {}
    for (sid, im), rec in done.items():
        if im < cfg.images_per_setting:
            by_scene.setdefault(sid, []).append(rec)
    targets = []
    visib: dict[str, list] = {s: [] for s in SETTINGS}
    for sid in sorted(by_scene):
        recs = sorted(by_scene[sid], key=lambda r: r["im_id"])
        write_scene(out / "test" / f"{sid:06d}", {r["im_id"]: r["camera"] for r in recs},
                    {r["im_id"]: r["gt"] for r in recs}, {r["im_id"]: r["gt_info"] for r in recs},
                    {r["im_id"]: r["grasp"] for r in recs})
        for r in recs:
            t = r["target"]
            targets.append(Target(sid, r["im_id"], t["obj_id"], 1, t["task"], t["setting"]))
            visib[t["setting"]].append(r["gt_info"][0]["visib_fract"])
    write_targets(out / TARGETS_FILE, targets)
    write_camera_json(out, D415_848x480(cfg.depth_scale))
    return {
        "format": "taskpose-bop", "taskpose_version": __version__, "parts_version": cfg.parts_version,
        "config": {**cfg.content_key(), "images_per_setting": cfg.images_per_setting},
        "sensor": "simulated Intel RealSense D415, 848x480 depth mode",
        "n_targets": len(targets),
        "visib_fract": {s: _summary(v) for s, v in visib.items() if v},
        "tasks": task_report,
        "provisional_task_models": sorted(k for k, v in task_report.items() if v["provisional"]),
    }


def _summary(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    return {"n": int(len(v)), "min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}
