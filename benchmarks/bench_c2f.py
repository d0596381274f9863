"""c2f's time per image against an earlier version of it, in the same process, on a dataset's images.

Each image is estimated in turn by the baseline, c2f's ``coarse_to_fine.py`` as it was at the git
revision ``--baseline-rev`` (read with ``git show`` and imported as a module of its own, against
this version's other modules), and by this version (with ``--params``, default its defaults),
so that both see the same machine load. Printed per configuration: the median wall time per image
(``estimate_raw``, the scene preparation included), its median ratio to the baseline's, the CPU
time, ADD < 0.1 d, the share of half-turn confusions (ADD >= 0.1 d with the rotation within
15 degrees of a half turn of the truth about a model axis), and how many answers equal the
baseline's (poses within 1e-9).

Usage: python benchmarks/bench_c2f.py --dataset DIR [--targets JSON] [--setting single] [--every K]
       [--params JSON] [--baseline-rev REV] [--baseline-params JSON]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba), before it loads

from taskpose.dataset import load_dataset  # noqa: E402
from taskpose.estimators import get_estimator  # noqa: E402
from taskpose.estimators.verify import rotation_about  # noqa: E402

#: the last revision before the ring-pruned ICP search, the allocation-free normals and step 6
BASELINE_REV = "2d8cffd"


def baseline_module(rev: str):
    """``coarse_to_fine`` as it was at git revision ``rev``, imported from a temporary directory."""
    import importlib.util
    import re
    import subprocess
    import tempfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "-C", str(root), "show", f"{rev}:src/taskpose/estimators/coarse_to_fine.py"],
                         check=True, capture_output=True, text=True).stdout
    src = re.sub(r"from \.\.(\w)", r"from taskpose.\1", src)  # ..cloud -> taskpose.cloud
    src = re.sub(r"from \.(\w)", r"from taskpose.estimators.\1", src)  # .base -> taskpose.estimators.base
    path = Path(tempfile.mkdtemp(prefix="c2f_baseline_")) / "c2f_baseline.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("c2f_baseline", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rot_deg(A, B):
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1.0) / 2.0, -1.0, 1.0))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--targets", default=None, help="BOP targets JSON (default: the dataset's)")
    ap.add_argument("--setting", default="single")
    ap.add_argument("--every", type=int, default=1, help="every k-th target")
    ap.add_argument("--params", default="{}", help="JSON parameters of this version's configuration")
    ap.add_argument("--baseline-rev", default=BASELINE_REV)
    ap.add_argument("--baseline-params", default="{}")
    args = ap.parse_args(argv)
    old = baseline_module(args.baseline_rev)
    ds = load_dataset(args.dataset)
    targets = [t for t in ds.targets() if t.setting == args.setting]
    if args.targets:
        keep = {(x["scene_id"], x["im_id"], x["obj_id"]) for x in json.load(open(args.targets))}
        targets = [t for t in targets if (t.scene_id, t.im_id, t.obj_id) in keep]
    targets = targets[::max(1, args.every)]
    configs = {"baseline": (old.CoarseToFineEstimator, json.loads(args.baseline_params)),
               "current": (None, json.loads(args.params))}
    rows = {k: [] for k in configs}
    ests = {}
    for t in targets:
        o = t.obj_id
        info = ds.model_info(o)
        if o not in ests:
            model = ds.model_cloud(o)
            ests[o] = {k: (cls(**c) if cls is not None else get_estimator("c2f", **c)).fit(
                model, diameter=info["diameter"], symmetries=info["symmetries_discrete"])
                for k, (cls, c) in configs.items()}
            P = model.points[::10]
            centre = 0.5 * (P.min(axis=0) + P.max(axis=0))
            ests[o]["_points"] = (P, centre)
        P, centre = ests[o]["_points"]
        raw = ds.scene_cloud(t.scene_id, t.im_id)
        Tg = [g for g in ds.gt(t.scene_id, t.im_id) if g.obj_id == o][0].T_sensor_model
        syms = [np.eye(4), *info["symmetries_discrete"]]
        for k in configs:
            c0, w0 = time.process_time(), time.perf_counter()
            r = ests[o][k].estimate_raw(raw)
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            add, flip, T = np.inf, False, None
            if r.ok:
                T = r.T_sensor_model
                pe = P @ T[:3, :3].T + T[:3, 3]
                add = min(float(np.linalg.norm(pe - (P @ (Tg @ S)[:3, :3].T + (Tg @ S)[:3, 3]), axis=1).mean())
                          for S in syms) / float(info["diameter"])
                flip = add >= 0.1 and any(_rot_deg(T[:3, :3], (Tg @ rotation_about(a, np.pi, centre))[:3, :3]) < 15.0
                                          for a in np.eye(3))
            rows[k].append((wall, cpu, add, flip, T))
    base = np.array([x[0] for x in rows["baseline"]])
    print(f"{len(targets)} images of {args.dataset} ({args.setting})")
    print(f"{'config':10s} {'median s':>9s} {'x baseline':>10s} {'cpu s':>7s} {'ADD<0.1d':>9s} {'half turns':>10s} "
          f"{'same':>5s}")
    for k, r in rows.items():
        a = np.array([x[:4] for x in r], dtype=float)
        same = sum(1 for x, y in zip(r, rows["baseline"]) if x[4] is not None and y[4] is not None
                   and np.abs(x[4] - y[4]).max() < 1e-9)
        print(f"{k:10s} {np.median(a[:, 0]):9.3f} {np.median(a[:, 0] / base):10.3f} {np.median(a[:, 1]):7.3f} "
              f"{np.mean(a[:, 2] < 0.1):9.3f} {np.mean(a[:, 3]):10.3f} {same:5d}")
    print(f"baseline: coarse_to_fine.py at {args.baseline_rev} {args.baseline_params}; current: {args.params}")
    print("goal: median <= 1.2 s per image on a 2-core machine")


if __name__ == "__main__":
    main()
