"""Correspondences between scene and model keypoints, the input of every estimator."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Correspondences"]


@dataclass(frozen=True)
class Correspondences:
    """Matched keypoint pairs.

    Attributes
    ----------
    scene : (M,) int64, index into the scene keypoints
    model : (M,) int64, index into the model keypoints
    distance : (M,) float64, descriptor distance to the nearest model descriptor (L2)
    ratio : (M,) float64, nearest over second-nearest distance (lower is more distinctive)
    """

    scene: np.ndarray
    model: np.ndarray
    distance: np.ndarray
    ratio: np.ndarray

    def __post_init__(self):
        arrays = {}
        for name, dtype in (("scene", np.int64), ("model", np.int64), ("distance", np.float64),
                            ("ratio", np.float64)):
            arr = np.asarray(getattr(self, name), dtype=dtype).reshape(-1)
            arrays[name] = arr
            object.__setattr__(self, name, arr)
        sizes = {k: len(v) for k, v in arrays.items()}
        if len(set(sizes.values())) != 1:
            raise ValueError(f"Correspondences: arrays differ in length: {sizes}")

    def __len__(self) -> int:
        return len(self.scene)

    def select(self, index) -> "Correspondences":
        """The subset at ``index`` (boolean mask or integer indices)."""
        return Correspondences(self.scene[index], self.model[index], self.distance[index], self.ratio[index])

    def sorted_by_distance(self) -> "Correspondences":
        """Best (smallest descriptor distance) first; stable, so ties keep their order."""
        return self.select(np.argsort(self.distance, kind="stable"))
