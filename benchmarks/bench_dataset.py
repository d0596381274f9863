"""Dataset build speed: images per second, against the bare ray cast of one frame, same run.

Measures, on this machine and in this run:

1. baseline: Open3D's RaycastingScene casting one 848x480 frame of a typical
   multi-object scene (nothing else);
2. one test image through the whole pipeline in process (placement, render,
   noise, silhouettes, masks, files), as a multiple of the baseline;
3. the image throughput of the parallel build (``--workers``, default 2), and
   the time of one part's model fusion and one provisional task-model fit;
4. the projected time of the full 600-image dataset from those figures
   (goal: under 10 minutes with 2 workers).

Usage: python benchmarks/bench_dataset.py [--images 24] [--workers 2]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import asdict
from pathlib import Path


os.environ.setdefault("TASKPOSE_PROGRESS", "0")


def main(argv=None) -> int:
    from taskpose.runtime import configure_process

    configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=24, help="images rendered by the parallel run")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)

    from taskpose.dataset.build import BuildConfig, _part_specs, _work
    from taskpose.dataset.camera import D415_848x480
    from taskpose.dataset.render import Renderer, pixel_rays
    from taskpose.dataset.scenes import generate_scene
    from taskpose.parallel import item_rng, make_executor
    from taskpose.parts import PART_NAMES

    cfg = {**asdict(BuildConfig()), "parts": list(PART_NAMES), "settings": ["single", "multi", "occ"]}
    specs = _part_specs(tuple(PART_NAMES))
    cam = D415_848x480()
    scene = generate_scene(item_rng(1, 0), specs[0], specs[1:], "multi", cam)
    renderer = Renderer(scene.objects)
    import open3d as o3d

    rays = o3d.core.Tensor(pixel_rays(cam, scene.T_world_sensor))
    renderer._scene.cast_rays(rays)  # warm up the BVH
    reps = 10
    t = time.perf_counter()
    for _ in range(reps):
        renderer._scene.cast_rays(rays)
    t_cast = (time.perf_counter() - t) / reps

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)

        def job(k, setting, seed_index):
            return {"kind": "image", "root": str(root), "part_index": k % 4, "setting": setting,
                    "scene_id": k % 4 * 3 + 1, "im_id": seed_index, "seed_index": seed_index, "config": cfg}

        _work(job(0, "multi", 999))  # warm up imports and caches
        n_serial = 6
        t = time.perf_counter()
        for i in range(n_serial):
            _work(job(i, ("single", "multi", "occ")[i % 3], 1000 + i))
        t_image = (time.perf_counter() - t) / n_serial

        t = time.perf_counter()
        _work({"kind": "model", "part_index": 0, "seed_index": 5, "config": cfg})
        t_model = time.perf_counter() - t
        t = time.perf_counter()
        _work({"kind": "task", "task": "task1", "path": str(root / "task1.npz"), "seed": 0})
        t_task = time.perf_counter() - t

        jobs = [job(i, ("single", "multi", "occ")[i % 3], 2000 + i) for i in range(args.images)]
        with make_executor(args.workers) as ex:
            list(ex.map(_work, jobs[: args.workers], chunksize=1))  # start the workers
            t = time.perf_counter()
            list(ex.map(_work, jobs, chunksize=1))
            t_par = time.perf_counter() - t
    rate = args.images / t_par
    full = 600 / rate + (4 * t_model + 4 * t_task) / max(1, args.workers)
    demo = 60 / rate + (4 * t_model + 4 * t_task) / max(1, args.workers)
    print(f"baseline: bare ray cast of one 848x480 frame   {t_cast * 1e3:8.1f} ms")
    print(f"one test image, whole pipeline, in process     {t_image * 1e3:8.1f} ms  = {t_image / t_cast:5.1f} x baseline")
    print(f"model fusion of one part (48 views)            {t_model:8.2f} s   = {t_model / t_cast:5.0f} x baseline")
    print(f"provisional task model (3,300 samples)         {t_task:8.2f} s")
    print(f"parallel build, {args.workers} workers, {args.images} images        {rate:8.2f} images/s "
          f"(baseline frame rate / build rate = {1 / (rate * t_cast):.1f})")
    print(f"projected: 600-image dataset {full / 60:5.1f} min (goal < 10), demo (60 images) {demo:5.0f} s (goal < 60)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
