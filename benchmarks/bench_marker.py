"""Marker pose noise and detection time: edge-fitted corners against OpenCV's subpixel corners.

Baseline (same run): ``cv2.aruco`` CORNER_REFINE_SUBPIX corners + IPPE_SQUARE.
Prints, per camera setting, the RMS / max pose errors of both and their ratios,
and the detection time ratio. Task 1's tightest limits are +-1 mm, +-0.5 deg;
the marker noise should stay below a fifth of them (0.2 mm, 0.1 deg).
"""
from __future__ import annotations

import time

import numpy as np

from taskpose import se3
from taskpose.setups import marker as M

FACING = np.diag([1.0, -1.0, -1.0, 1.0])


def errors(spec, K, w, h, depth, refine, frames, views=40, seed=0):
    rng = np.random.default_rng(seed)
    et, er, secs = [], [], 0.0
    for _ in range(views):
        T = se3.phi(np.r_[rng.uniform(-0.01, 0.01, 2), depth, rng.uniform(-0.2, 0.2, 3)]) @ FACING
        imgs = [M.render_marker_view(spec, K, T, w, h, noise_sigma=2.0, rng=rng) for _ in range(frames)]
        t0 = time.perf_counter()
        poses = []
        for img in imgs:
            c = M.detect_marker_corners(img, spec, refine=refine)
            if c is not None:
                poses.append(M.estimate_marker_pose(c, K, spec.size))
        secs += time.perf_counter() - t0
        Te = M.average_poses(poses)
        et.append(se3.translation_error(Te, T))
        er.append(se3.rotation_error(Te, T))
    et, er = np.array(et) * 1e3, np.rad2deg(np.array(er))
    return np.sqrt(np.mean(et**2)), et.max(), np.sqrt(np.mean(er**2)), er.max(), secs / views


def main():
    settings = [("4 cm, 0.35 m, 640x480, 1 frame", 0.04, 0.35, 640, 480, 1),
                ("4 cm, 0.35 m, 640x480, 4 frames", 0.04, 0.35, 640, 480, 4),
                ("5 cm, 0.30 m, 1280x960, 1 frame", 0.05, 0.30, 1280, 960, 1)]
    print(f"{'setting':34s} {'method':8s} {'t_rms mm':>9s} {'t_max':>7s} {'r_rms deg':>9s} {'r_max':>7s} {'ms/view':>8s}")
    for name, size, depth, w, h, frames in settings:
        spec = M.MarkerSpec(size=size)
        K = M.camera_matrix(w, h, 45.0)
        base = errors(spec, K, w, h, depth, False, frames)
        ours = errors(spec, K, w, h, depth, True, frames)
        for label, r in (("subpix", base), ("edges", ours)):
            print(f"{name:34s} {label:8s} {r[0]:9.3f} {r[1]:7.3f} {r[2]:9.3f} {r[3]:7.3f} {1e3 * r[4]:8.1f}")
        print(f"{'':34s} {'ratio':8s} {ours[0] / base[0]:9.2f} {ours[1] / base[1]:7.2f} {ours[2] / base[2]:9.2f} "
              f"{ours[3] / base[3]:7.2f} {ours[4] / base[4]:8.2f}")


if __name__ == "__main__":
    main()
