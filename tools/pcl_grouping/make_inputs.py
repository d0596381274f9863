"""Write the fixed correspondence sets that pcl_grouping.cpp groups (run once; outputs are committed).

Each case file (text) holds:
  line 1: n_model n_scene n_corr gc_size gc_threshold hough_bin relative_threshold
  n_model lines: x y z  r00 r01 ... r22   (model keypoint, LRF rows = x, y, z axes)
  n_scene lines: x y z  r00 ... r22       (scene keypoint and LRF)
  n_corr lines:  model_index scene_index distance
Usage: python make_inputs.py OUT_DIR
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
from estimator_synth import correspondence_set  # noqa: E402


def combine(a, b):
    """Two instances of the object in one scene: scene keypoints and correspondences concatenated."""
    from types import SimpleNamespace

    from taskpose.features.correspondences import Correspondences

    n_scene_a = len(a.scene.keypoints)
    scene_pts = np.concatenate([a.scene.keypoints, b.scene.keypoints])
    scene_lrf = np.concatenate([a.scene.lrf, b.scene.lrf])
    corr = Correspondences(np.concatenate([a.corr.scene, b.corr.scene + n_scene_a]),
                           np.concatenate([a.corr.model, b.corr.model]),
                           np.concatenate([a.corr.distance, b.corr.distance + 1e-4]),
                           np.concatenate([a.corr.ratio, b.corr.ratio]))
    return SimpleNamespace(model=a.model, scene=SimpleNamespace(keypoints=scene_pts, lrf=scene_lrf), corr=corr)


def write_case(path, case, gc_size, gc_threshold, hough_bin, rel):
    m, s, c = case.model, case.scene, case.corr
    with open(path, "w") as fh:
        fh.write(f"{len(m.keypoints)} {len(s.keypoints)} {len(c)} {gc_size} {gc_threshold} {hough_bin} {rel}\n")
        for pts, lrf in ((m.keypoints, m.lrf), (s.keypoints, s.lrf)):
            for p, r in zip(pts, lrf):
                fh.write(" ".join(f"{v:.9g}" for v in np.concatenate([p, r.ravel()])) + "\n")
        for mi, si, d in zip(c.model, c.scene, c.distance):
            fh.write(f"{mi} {si} {d:.9g}\n")


def main(out):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(20260101)
    # distances are distinct, so PCL's (unstable) sort and ours agree
    one = correspondence_set(rng, n_inliers=40, n_outliers=60, size=0.1, noise=0.0005, lrf_noise=0.01)
    write_case(out / "case1_input.txt", one, 0.005, 5, 0.01, 0.5)
    a = correspondence_set(np.random.default_rng(7), n_inliers=30, n_outliers=30, noise=0.0003, lrf_noise=0.01)
    b = correspondence_set(np.random.default_rng(8), n_inliers=25, n_outliers=35, noise=0.0003, lrf_noise=0.01)
    write_case(out / "case2_input.txt", combine(a, _reproject(b, a)), 0.004, 5, 0.01, 0.3)
    none = correspondence_set(np.random.default_rng(9), n_inliers=0, n_outliers=80, noise=0.0005)
    write_case(out / "case3_input.txt", none, 0.005, 3, 0.02, 0.8)


def _reproject(b, a):
    """b's scene generated from a's model at b's pose (so both instances share one model)."""
    R, t = b.T[:3, :3], b.T[:3, 3]
    inl = b.inlier
    scene = b.scene.keypoints.copy()
    lrf = b.scene.lrf.copy()
    rng = np.random.default_rng(11)
    for i in np.flatnonzero(inl):
        si, mi = b.corr.scene[i], b.corr.model[i]
        scene[si] = a.model.keypoints[mi] @ R.T + t + rng.normal(scale=0.0003, size=3)
        lrf[si] = a.model.lrf[mi] @ R.T
    b.scene.keypoints, b.scene.lrf = scene, lrf
    return b


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tests/fixtures/pcl_grouping")
