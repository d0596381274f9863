"""Write the PCL reference fixtures of tests/test_features_pcl.py.

Builds three small clouds (a sampled box with a hole, a noisy sphere cap, a
smooth random surface), runs the ``pcl_shot`` program on them and stores
clouds and PCL's outputs in ``tests/fixtures/pcl_shot/<name>.npz``.

    python tools/pcl_shot/make_fixtures.py BUILD_DIR/pcl_shot
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh

OUT = Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "pcl_shot"


def _colors(p: np.ndarray) -> np.ndarray:
    # A smooth colour field, so colour distances vary across a support.
    c = 127.5 + 127.5 * np.stack([np.sin(p[:, 0] * 150), np.cos(p[:, 1] * 110), np.sin((p[:, 2] + p[:, 0]) * 90)], 1)
    return np.clip(np.round(c), 0, 255).astype(np.uint8)


def box_with_hole(rng):
    box = trimesh.creation.box((0.06, 0.04, 0.02))
    hole = trimesh.creation.cylinder(radius=0.008, height=0.03, sections=64)
    mesh = box.difference(hole)
    pts, faces = trimesh.sample.sample_surface(mesh, 4000, seed=int(rng.integers(1 << 31)))
    return pts, mesh.face_normals[faces], 0.015


def sphere_cap(rng):
    n = 3000
    u = rng.uniform(np.cos(np.radians(60)), 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    dirs = np.stack([np.sqrt(1 - u ** 2) * np.cos(phi), np.sqrt(1 - u ** 2) * np.sin(phi), u], 1)
    pts = 0.03 * dirs + rng.normal(0, 0.0002, (n, 3))
    return pts, dirs, 0.01


def smooth_surface(rng):
    n = 4000
    xy = rng.uniform(-0.03, 0.03, (n, 2))
    a, b, c = rng.uniform(60, 140, 3)
    z = 0.004 * np.sin(a * xy[:, 0]) * np.cos(b * xy[:, 1]) + 0.002 * np.sin(c * (xy[:, 0] + xy[:, 1]))
    dzdx = 0.004 * a * np.cos(a * xy[:, 0]) * np.cos(b * xy[:, 1]) + 0.002 * c * np.cos(c * (xy[:, 0] + xy[:, 1]))
    dzdy = -0.004 * b * np.sin(a * xy[:, 0]) * np.sin(b * xy[:, 1]) + 0.002 * c * np.cos(c * (xy[:, 0] + xy[:, 1]))
    nrm = np.stack([-dzdx, -dzdy, np.ones(n)], 1)
    pts = np.c_[xy, z]
    # Two outliers: one alone, one with three neighbours: both must give NaN rows.
    pts = np.r_[pts, [[0.2, 0.2, 0.2]], [[0.1, 0.1, 0.1]] + rng.normal(0, 0.001, (4, 3))]
    nrm = np.r_[nrm, np.tile([0.0, 0.0, 1.0], (5, 1))]
    return pts, nrm, 0.012


def main(binary: str) -> None:
    rng = np.random.default_rng(20100905)
    OUT.mkdir(parents=True, exist_ok=True)
    for name, make in (("box_with_hole", box_with_hole), ("sphere_cap", sphere_cap),
                       ("smooth_surface", smooth_surface)):
        pts, nrm, radius = make(rng)
        pts = pts.astype(np.float32)
        nrm = (nrm / np.linalg.norm(nrm, axis=1, keepdims=True)).astype(np.float32)
        col = _colors(pts.astype(np.float64))
        keys = np.sort(rng.choice(len(pts) - 5 if name == "smooth_surface" else len(pts), 60, replace=False))
        if name == "smooth_surface":
            keys = np.r_[keys, len(pts) - 5, len(pts) - 4]
        with tempfile.TemporaryDirectory() as tmp:
            inp = Path(tmp) / "in.txt"
            with open(inp, "w") as fh:
                fh.write(f"{len(pts)} {len(keys)} {radius!r}\n")
                for p, q, c in zip(pts, nrm, col):
                    fh.write("%.9g %.9g %.9g %.9g %.9g %.9g %d %d %d\n" % (*p, *q, *c))
                fh.write("\n".join(str(int(k)) for k in keys) + "\n")
            subprocess.run([binary, str(inp), str(Path(tmp) / "out")], check=True,
                           stderr=subprocess.DEVNULL)
            lrf = np.loadtxt(Path(tmp) / "out.lrf.txt", ndmin=2).astype(np.float32)
            desc = np.loadtxt(Path(tmp) / "out.shot.txt", ndmin=2).astype(np.float32)
            cdesc = np.loadtxt(Path(tmp) / "out.cshot.txt", ndmin=2).astype(np.float32)
        np.savez_compressed(OUT / f"{name}.npz", points=pts, normals=nrm, colors=col, keypoints=keys,
                            radius=np.float64(radius), lrf=lrf.reshape(-1, 3, 3), shot=desc, cshot=cdesc)
        print(name, len(pts), "points", len(keys), "keypoints", (OUT / f"{name}.npz").stat().st_size, "bytes")


if __name__ == "__main__":
    main(sys.argv[1])
