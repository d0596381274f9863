"""taskpose.dataset: the benchmark dataset in BOP format, and readers of any BOP dataset.

``load_dataset(root)`` opens any BOP dataset (LM, T-LESS, YCB-V, taskpose's own)
or the layout in which the paper's authors released theirs; everything it
returns is in metres and follows ``Dataset`` (:mod:`~taskpose.dataset.types`).
``build_dataset`` (``taskpose dataset build``) generates taskpose's benchmark:
fused point-cloud models, ray-cast RGB-D scenes with a stereo noise model,
ground truth, task files and their success models.

Modules: ``types`` (Target, GtInstance, the Dataset protocol), ``bop`` (BOP's
files, read and written), ``authors`` (the authors' layout, read), ``images``
(image, depth and mask files), ``ply``/``pcd`` (model and cloud files),
``build`` (the generator) and its parts.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from .authors import AuthorsDataset, is_authors_layout
from .bop import BopDataset
from .camera import Camera, depth_to_points
from .types import Dataset, GtInstance, Target

__all__ = ["load_dataset", "Dataset", "BopDataset", "AuthorsDataset", "Target", "Camera", "GtInstance",
           "depth_to_points", "build_dataset"]


def load_dataset(root, split: str | None = None) -> Dataset:
    """Open a dataset: any BOP dataset, or the layout the paper's authors released.

    Parameters
    ----------
    root : folder. BOP when it has ``models/`` or a ``test*`` folder; the authors' layout
        when its sub-folders hold ``scenes/`` and ``gt/``.
    split : BOP split folder (default: ``test`` or the first ``test*``).

    Returns
    -------
    BopDataset or AuthorsDataset (both a ``Dataset``)
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError("dataset folder not found", path=root)
    if (root / "models").is_dir() or any(root.glob("test*")):
        return BopDataset(root, split)
    if is_authors_layout(root):
        return AuthorsDataset(root)
    raise InputError("neither a BOP dataset (models/models_info.json) nor the authors' layout "
                     "(<object>/scenes, <object>/gt)", path=root)


def build_dataset(*args, **kwargs):
    """See :func:`taskpose.dataset.build.build_dataset` (imported lazily: it needs the parts)."""
    from .build import build_dataset as _build

    return _build(*args, **kwargs)
