"""What every dataset reader returns, and the interface they all follow (``Dataset``).

``load_dataset`` (:mod:`taskpose.dataset`) opens a folder with one of the readers:
:class:`~taskpose.dataset.bop.BopDataset` (any BOP dataset, taskpose's own included) or
:class:`~taskpose.dataset.authors.AuthorsDataset` (the layout the paper's authors
released). Both follow :class:`Dataset`; estimation, scoring and execution use
nothing else of them. Everything is in metres.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from ..cloud import PointCloud
from .camera import Camera

__all__ = ["SETTINGS", "Target", "GtInstance", "Dataset", "memoised"]

#: The image settings of the paper's dataset: the target alone, among the other parts, occluded.
SETTINGS = ("single", "multi", "occ")


@dataclass(frozen=True)
class Target:
    """One object instance to estimate in one image (a row of BOP's test_targets)."""

    scene_id: int
    im_id: int
    obj_id: int
    inst_count: int = 1
    task: str | None = None
    setting: str | None = None


@dataclass(frozen=True)
class GtInstance:
    """Ground truth of one object in one image.

    Attributes
    ----------
    obj_id : int
    T_sensor_model : (4, 4) float64, metres
    visib_fract : float in [0, 1] or None (when the dataset has no scene_gt_info)
    """

    obj_id: int
    T_sensor_model: np.ndarray
    visib_fract: float | None = None


@runtime_checkable
class Dataset(Protocol):
    """A dataset as the benchmark reads it (metres throughout).

    Attributes
    ----------
    root : Path, the dataset folder
    split : str, the folder (or name) of the test images
    obj_ids : list of int, the objects with a model
    scene_ids : list of int
    """

    root: Path
    split: str
    obj_ids: list
    scene_ids: list

    def targets(self) -> list[Target]:
        """The targets, in file order."""

    def image_ids(self, scene_id: int) -> list[int]:
        """The images of a scene, in increasing order."""

    def camera(self, scene_id: int, im_id: int) -> Camera:
        """Intrinsics and resolution of one image."""

    def depth(self, scene_id: int, im_id: int) -> np.ndarray:
        """(H, W) float64 metres, 0 where there is no measurement."""

    def rgb(self, scene_id: int, im_id: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB."""

    def gt(self, scene_id: int, im_id: int) -> list[GtInstance]:
        """Ground truth of every annotated object in an image."""

    def gt_info(self, scene_id: int, im_id: int) -> list[dict]:
        """BOP's scene_gt_info entries of an image (bbox_obj, px_count_visib, ...), or []."""

    def T_sensor_grasp(self, scene_id: int, im_id: int) -> np.ndarray | None:
        """(4, 4) metres: the canonical grasp of the image's target in the sensor frame, or None."""

    def mask_visib(self, scene_id: int, im_id: int, gt_index: int) -> np.ndarray:
        """(H, W) bool: where instance ``gt_index`` of ``gt`` is visible (InputError when there are no masks)."""

    def scene_cloud(self, scene_id: int, im_id: int, mask=None) -> PointCloud:
        """The image as a point cloud (metres, sensor frame), optionally inside ``mask``."""

    def model_cloud(self, obj_id: int) -> PointCloud:
        """The object model as a point cloud (metres, model frame)."""

    def model_mesh(self, obj_id: int):
        """The model as a trimesh.Trimesh in metres, or None when the model is a point cloud."""

    def model_info(self, obj_id: int) -> dict:
        """diameter (m), min (3,), size (3,), symmetries_discrete (S, 4, 4), symmetries_continuous."""

    def tasks(self) -> dict:
        """The dataset's tasks by name (``taskpose.tasks.Task``); empty for a plain BOP dataset."""

    def task_model(self, task_name: str, which: str = "default") -> Path:
        """Path of a task's fitted success model (.npz)."""


def memoised(method):
    """Cache a method's results on its instance (``functools.lru_cache`` on a method would
    keep every dataset object, and its models, alive for the life of the process)."""
    name = method.__name__

    @functools.wraps(method)
    def cached(self, *args):
        memo = self.__dict__.setdefault("_memo", {})
        key = (name, *args)
        if key not in memo:
            memo[key] = method(self, *args)
        return memo[key]

    return cached
