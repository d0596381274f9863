"""The point-cloud feature stage: downsampling, normals, keypoints, SHOT, matching."""
from .correspondences import Correspondences

__all__ = ["Correspondences"]
