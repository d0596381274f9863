"""The point-cloud feature stage: downsampling, normals, keypoints, SHOT, matching."""
from .correspondences import Correspondences
from .matching import match, nearest_two
from .normals import estimate_normals
from .pipeline import (Features, default_support_radius, describe_cloud, keypoint_voxel_for, load_features,
                       save_features)
from .neighbors import radius_neighbors
from .shot import CSHOT_DIM, SHOT_DIM, cshot, shot, shot_lrf
from .voxel import uniform_keypoints, voxel_downsample

__all__ = ["Correspondences", "voxel_downsample", "uniform_keypoints", "estimate_normals", "shot", "cshot",
           "shot_lrf", "radius_neighbors", "SHOT_DIM", "CSHOT_DIM", "match", "nearest_two", "Features",
           "describe_cloud", "default_support_radius", "keypoint_voxel_for", "save_features", "load_features"]
