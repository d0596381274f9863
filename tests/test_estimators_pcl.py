"""GC and HG against PCL 1.13 (GeometricConsistencyGrouping, Hough3DGrouping) on fixed correspondence sets.

The fixtures were produced once by tools/pcl_grouping (a small C++ program
built against Debian's libpcl-dev); PCL is not needed to run these tests.
"""
from pathlib import Path

import numpy as np
import pytest

from taskpose.estimators.geometric_consistency import gc_clusters
from taskpose.estimators.hough import HoughSpace, hough_model_votes, hough_peaks, hough_scene_votes
from taskpose.estimators.kabsch import ransac_rigid

FIXTURES = Path(__file__).parent / "fixtures" / "pcl_grouping"
CASES = sorted(p.name.split("_")[0] for p in FIXTURES.glob("case*_input.txt"))


def read_input(case):
    lines = (FIXTURES / f"{case}_input.txt").read_text().split("\n")
    head = lines[0].split()
    n_model, n_scene, n_corr = (int(v) for v in head[:3])
    gc_size, gc_threshold, hough_bin, rel = float(head[3]), int(head[4]), float(head[5]), float(head[6])
    rows = np.array([[float(v) for v in ln.split()] for ln in lines[1:1 + n_model + n_scene]])
    model, scene = rows[:n_model], rows[n_model:]
    corr = np.array([[float(v) for v in ln.split()] for ln in lines[1 + n_model + n_scene:][:n_corr]])
    return dict(model_pts=model[:, :3], model_lrf=model[:, 3:].reshape(-1, 3, 3), scene_pts=scene[:, :3],
                scene_lrf=scene[:, 3:].reshape(-1, 3, 3), model_idx=corr[:, 0].astype(int),
                scene_idx=corr[:, 1].astype(int), distance=corr[:, 2], gc_size=gc_size,
                gc_threshold=gc_threshold, hough_bin=hough_bin, rel=rel)


def read_output(case):
    """{"gc": [(set of (model, scene)), T (4,4)], "hg": [...]} in PCL's order."""
    out, lines, i = {}, (FIXTURES / f"{case}_pcl.txt").read_text().split("\n"), 0
    for _ in range(2):
        name, n = lines[i].split()
        i += 1
        clusters = []
        for _ in range(int(n)):
            size = int(lines[i].split()[2])
            pairs = {tuple(int(v) for v in lines[i + 1 + k].split()) for k in range(size)}
            T = np.array([[float(v) for v in lines[i + 1 + size + r].split()] for r in range(4)])
            clusters.append((pairs, T))
            i += 1 + size + 4
        out[name] = clusters
    return out


def pairs_of(d, idx):
    return {(int(d["model_idx"][k]), int(d["scene_idx"][k])) for k in idx}


def ransac_filter(d, idx, threshold, seed=0):
    src = d["model_pts"][d["model_idx"][idx]]
    dst = d["scene_pts"][d["scene_idx"][idx]]
    res = ransac_rigid(src, dst, threshold, max_iterations=10000, rng=seed, confidence=0.999)
    if res.T is None:
        return idx, None  # PCL keeps the input when sample consensus fails
    return idx[res.inliers], res.T


def pose_gap(T_a, T_b, points):
    a = points @ T_a[:3, :3].T + T_a[:3, 3]
    b = points @ T_b[:3, :3].T + T_b[:3, 3]
    return float(np.linalg.norm(a - b, axis=1).mean())


def test_fixtures_present():
    assert CASES == ["case1", "case2", "case3"]


@pytest.mark.parametrize("case", CASES)
def test_gc_matches_pcl(case):
    d, ref = read_input(case), read_output(case)["gc"]
    order = np.argsort(d["distance"], kind="stable")
    src = d["model_pts"][d["model_idx"][order]]
    dst = d["scene_pts"][d["scene_idx"][order]]
    clusters = [order[c] for c in gc_clusters(src, dst, d["gc_size"], d["gc_threshold"])]
    assert len(clusters) == len(ref)
    for idx, (ref_pairs, ref_T) in zip(clusters, ref):
        kept, T = ransac_filter(d, idx, d["gc_size"])
        assert pairs_of(d, kept) == ref_pairs
        assert pose_gap(T, ref_T, d["model_pts"]) < 2e-3  # metres; PCL keeps a 3-point hypothesis


@pytest.mark.parametrize("case", CASES)
def test_hough_matches_pcl(case):
    d, ref = read_input(case), read_output(case)["hg"]
    model_votes, _ = hough_model_votes(d["model_pts"], d["model_lrf"])
    votes = hough_scene_votes(d["scene_pts"][d["scene_idx"]], d["scene_lrf"][d["scene_idx"]],
                              model_votes[d["model_idx"]])
    space = HoughSpace.vote(votes, d["hough_bin"], interpolate=True)
    peaks = hough_peaks(space, d["rel"])
    assert len(peaks) == len(ref)
    for (_, voters), (ref_pairs, ref_T) in zip(peaks, ref):
        kept, T = ransac_filter(d, np.asarray(voters), d["hough_bin"])
        assert pairs_of(d, kept) == ref_pairs
        if T is not None and len(kept) >= 10:
            assert pose_gap(T, ref_T, d["model_pts"]) < 2e-3


def test_hough_space_matches_dense_trilinear_reference():
    """The sparse accumulator equals a dense, loop-by-loop trilinear vote on bin centres."""
    rng = np.random.default_rng(0)
    votes = rng.uniform(0, 0.1, size=(300, 3))
    b = 0.013
    space = HoughSpace.vote(votes, b)
    lo = votes.min(0)
    counts = np.ceil((votes.max(0) - lo) / b).astype(int)
    dense = np.zeros(counts[::-1])  # z, y, x
    for v in votes:
        g = (v - lo) / b - 0.5          # position in bin-centre units
        base = np.floor(g).astype(int)
        f = g - base
        if np.any(np.floor((v - lo) / b) >= counts):
            continue                    # PCL drops a vote whose own bin is outside
        for corner in range(8):
            o = np.array([(corner >> a) & 1 for a in range(3)])
            cell = base + o
            if np.any(cell < 0) or np.any(cell >= counts):
                continue
            dense[cell[2], cell[1], cell[0]] += np.prod(np.where(o == 1, f, 1 - f))
    got = np.zeros_like(dense)
    x = space.index % counts[0]
    y = (space.index // counts[0]) % counts[1]
    z = space.index // (counts[0] * counts[1])
    got[z, y, x] = space.value
    np.testing.assert_allclose(got, dense, atol=1e-12)
