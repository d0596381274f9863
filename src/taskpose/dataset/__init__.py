"""taskpose.dataset: the benchmark dataset in BOP format, and readers of any BOP dataset.

``load_dataset(root)`` opens any BOP dataset (LM, T-LESS, YCB-V, taskpose's own)
or the layout in which the paper's authors released theirs; everything it
returns is in metres. ``build_dataset`` (``taskpose dataset build``) generates
taskpose's benchmark: fused point-cloud models, ray-cast RGB-D scenes with a
stereo noise model, ground truth, task files and their success models.
"""
from .bop import BopDataset, GtInstance, Target, load_dataset
from .camera import Camera, depth_to_points

__all__ = ["load_dataset", "BopDataset", "Target", "Camera", "GtInstance", "depth_to_points", "build_dataset"]


def build_dataset(*args, **kwargs):
    """See :func:`taskpose.dataset.build.build_dataset` (imported lazily: it needs the parts)."""
    from .build import build_dataset as _build

    return _build(*args, **kwargs)
