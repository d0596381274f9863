"""Small synthetic inputs for the evaluation tests: a fake dataset and an analytic p."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from taskpose.se3 import phi
from taskpose.tasks import Task
from taskpose.dataset.types import GtInstance, Target


class AnalyticP:
    """An asymmetric analytic success function: p(θ) = exp(−½ Σ ((θ − c) / s)²), 0 outside the limits."""

    c = np.array([0.001, -0.0005, 0.0005, 0.01, -0.005, 0.01])
    s = np.array([0.003, 0.002, 0.002, 0.04, 0.03, 0.05])

    def __init__(self, limits=None):
        self.limits = limits

    def predict_proba(self, theta):
        theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        p = np.exp(-0.5 * (((theta - self.c) / self.s) ** 2).sum(axis=1))
        if self.limits is not None:
            inside = ((theta >= self.limits[:, 0]) & (theta <= self.limits[:, 1])).all(axis=1)
            p = np.where(inside, p, 0.0)
        return p


# The real records of the dataset, not copies: the fakes differ only in where data comes from.
FakeTarget = Target
FakeGt = GtInstance


@dataclass(frozen=True)
class FakeCamera:
    K: np.ndarray
    depth_scale: float = 1.0
    width: int = 640
    height: int = 480


@dataclass(frozen=True)
class FakeCloud:
    points: np.ndarray


LIMITS = np.array([[-0.009, 0.009], [-0.006, 0.006], [-0.005, 0.006], [-0.2, 0.2], [-0.15, 0.15], [-0.2, 0.2]])
G1 = phi([0.01, -0.02, 0.03, 0.2, -0.1, 0.3])  # a canonical grasp that is not the model frame


def make_task(name="task1", obj_id=1, T_model_grasp=G1, symmetries=None):
    return Task(name=name, part=f"part_{obj_id}", obj_id=obj_id, gripper="test_gripper",
                T_model_grasp=np.asarray(T_model_grasp, float), limits=LIMITS, tau_t=0.001, tau_r=0.02,
                f_max={"grasp": 100.0, "carry": 50.0, "install": 100.0},
                symmetries=np.zeros((0, 4, 4)) if symmetries is None else np.asarray(symmetries, float))


def random_pose(rng, distance=0.6):
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = [rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), distance + rng.uniform(-0.1, 0.1)]
    return T


class FakeDataset:
    """The part of the BopDataset interface that evaluation uses.

    Images 0..n-1 of scene 1; image k has object 1 once (and object 2 twice
    when ``multi``); settings cycle single, multi, occ.
    """

    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])

    def __init__(self, n_images=12, seed=0, with_obj2=True):
        rng = np.random.default_rng(seed)
        self.root = "fake"
        self.obj_ids = [1, 2] if with_obj2 else [1]
        self._gt, self._targets = {}, []
        settings = ("single", "multi", "occ")
        for k in range(n_images):
            setting = settings[k % 3]
            gts = [FakeGt(1, random_pose(rng))]
            self._targets.append(FakeTarget(1, k, 1, 1, "task1", setting))
            if with_obj2 and setting != "single":
                gts += [FakeGt(2, random_pose(rng)), FakeGt(2, random_pose(rng))]
                self._targets.append(FakeTarget(1, k, 2, 2, "task2", setting))
            self._gt[(1, k)] = gts
        box = rng.uniform(-1, 1, size=(400, 3)) * [0.04, 0.03, 0.01]
        self._clouds = {1: box, 2: rng.uniform(-1, 1, size=(400, 3)) * [0.05, 0.05, 0.02]}
        self._tasks = {"task1": make_task("task1", 1), "task2": make_task("task2", 2, np.eye(4))}

    def targets(self):
        return list(self._targets)

    def gt(self, scene_id, im_id):
        return list(self._gt.get((scene_id, im_id), []))

    def camera(self, scene_id, im_id):
        return FakeCamera(self.K)

    def model_cloud(self, obj_id):
        return FakeCloud(self._clouds[obj_id])

    def model_mesh(self, obj_id):
        return None

    def model_info(self, obj_id):
        return {"diameter": 0.1}

    def tasks(self):
        return dict(self._tasks)

    def task_model(self, name, which="default"):
        raise FileNotFoundError(f"no model file for {name} in the fake dataset")


def models():
    return {"task1": AnalyticP(LIMITS), "task2": AnalyticP(LIMITS)}


def bop_row(scene_id, im_id, obj_id, score, T, time_s=0.5):
    R = " ".join(f"{v:.9f}" for v in T[:3, :3].ravel())
    t = " ".join(f"{v:.6f}" for v in T[:3, 3] * 1000.0)
    return f"{scene_id},{im_id},{obj_id},{score},{R},{t},{time_s}"
