"""Per-image time of every estimator on dataset-like scenes, with and without ICP.

Scenes: each of the four parts on a table beside a second part (640 x 480,
whole image, 0.5 mm depth noise), ray-cast from above. Model clouds are
fused from views of the upper hemisphere, like the dataset's reconstructions.
The SHOT feature stage of the scene and its matching to the model are
computed once per image and shared by the six correspondence methods (they
use the same stage parameters, so the same model features); that time,
measured in the same run, is the baseline of the ratios. PPF and FPFH
run on the scene itself (their own features included in their time); C2F
prepares the raw scene itself (``estimate_raw``: it verifies against the raw
depth), its own preparation in its time. Every
scene is first prepared as ``run_estimation`` does (``--scene-prep table``:
the table plane and far range removed, 1 mm voxels; its time is printed and
counted in every method's time); ``--scene-prep none`` gives the raw cloud.
The six correspondence methods run with their default hypothesis
verification; ``--no-verify`` turns it off (the methods as their sources
describe them).

Usage: python benchmarks/bench_estimators.py [--images-per-part N] [--methods a,b] [--scene-prep table|none]
       [--no-verify]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from taskpose.runtime import configure_process  # noqa: E402

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from estimator_synth import adi, fused_model_cloud, random_pose, render_scene  # noqa: E402
from taskpose.estimators import get_estimator  # noqa: E402
from taskpose.estimators.refine import icp_refine  # noqa: E402
from taskpose.estimators.scene import SCENE_PREPS, prepare_scene  # noqa: E402
from taskpose.estimators.stage import match_features  # noqa: E402
from taskpose.parts import PART_NAMES, part_mesh  # noqa: E402

METHODS = ["ransac", "nnsr", "hg", "st", "gc", "si", "ppf", "fpfh", "c2f"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images-per-part", type=int, default=2)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--scene-prep", default="table", choices=SCENE_PREPS)
    ap.add_argument("--no-verify", action="store_true", help="the correspondence methods without verification")
    args = ap.parse_args(argv)
    methods = args.methods.split(",")
    times = {m: [] for m in methods}
    times_icp = {m: [] for m in methods}
    ok = {m: 0 for m in methods}
    feature_times, prep_times, n_images = [], [], 0
    for k, name in enumerate(PART_NAMES):
        mesh = part_mesh(name)
        other = part_mesh(PART_NAMES[(k + 1) % len(PART_NAMES)])
        model = fused_model_cloud(mesh)
        diam = float(np.linalg.norm(mesh.extents))
        ests = {m: get_estimator(m, **({"verify": False} if args.no_verify and m not in ("ppf", "fpfh") else {})
                                 ).fit(model, diameter=diam) for m in methods}
        for i in range(args.images_per_part):
            rng = np.random.default_rng(1000 * k + i)
            T = random_pose(rng, upright=True)
            T_other = T.copy()
            T_other[0, 3] += 0.16
            scene, _ = render_scene(mesh, T, rng, table=True, distractor=other, T_distractor=T_other, crop=False)
            raw = scene
            t0 = time.perf_counter()
            scene = prepare_scene(scene, args.scene_prep).cloud
            t_prep = time.perf_counter() - t0
            prep_times.append(t_prep)
            shared = None
            n_images += 1
            for m, est in ests.items():
                if hasattr(est, "describe_scene"):
                    if shared is None:
                        t0 = time.perf_counter()
                        shared = est.describe_scene(scene)
                        corr = match_features(shared, est.model_features_)
                        feature_times.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    r = est.estimate_features(shared, corr)
                elif hasattr(est, "estimate_raw"):  # prepares the scene itself: its own preparation is timed
                    t0 = time.perf_counter() + t_prep  # (so the shared one is not counted twice)
                    r = est.estimate_raw(raw, args.scene_prep)
                else:
                    t0 = time.perf_counter()
                    r = est.estimate(scene)
                dt = time.perf_counter() - t0 + t_prep
                times[m].append(dt)
                if r.ok:
                    t1 = time.perf_counter()
                    T_ref, _, _ = icp_refine(r.T_sensor_model, model, scene, voxel=diam / 100)
                    times_icp[m].append(dt + time.perf_counter() - t1)
                    ok[m] += adi(T_ref, T, model.points[::5]) < 0.1 * diam
                else:
                    times_icp[m].append(dt)
            print(f"  {name} image {i}: {len(scene)} points, {len(shared) if shared is not None else 0} keypoints",
                  file=sys.stderr)
    base = float(np.median(feature_times)) if feature_times else float("nan")
    print(f"\nverification of the correspondence methods: {'off' if args.no_verify else 'on'}")
    print(f"scene preparation ({args.scene_prep}): median {np.median(prep_times):.3f} s/image, in every time below")
    print(f"scene features + matching (SHOT, shared by ransac..si): median {base:.3f} s/image over {n_images} images\n")
    print(f"{'method':8s} {'median s':>9s} {'x features':>10s} {'+ICP s':>8s} {'x features':>10s} "
          f"{'ADI<10% (after ICP)':>20s}")
    for m in methods:
        a, b = float(np.median(times[m])), float(np.median(times_icp[m]))
        print(f"{m:8s} {a:9.3f} {a / base:10.2f} {b:8.3f} {b / base:10.2f} {ok[m]:>14d}/{n_images}")
    print("\ngoal: median < 1.2 s per image per method (features cached per image); "
          "ratios are to the feature stage measured in this run.")


if __name__ == "__main__":
    main()
