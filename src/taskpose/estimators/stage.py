"""The shared front end of the correspondence methods: features of model and scene, matching.

The six methods of the paper (Sec. 2.2) differ only in how they group the
initial correspondences into a pose; they share the feature stage of the
paper's Sec. 4 (Methods): voxel-grid downsampling, normals, uniform
keypoints, SHOT descriptors with a support radius of 0.125 x the minimal
bounding-box diagonal of the model, and nearest-neighbour matching in L2.
``CorrespondenceEstimator`` runs that stage through ``taskpose.features``
and hands ``Features`` and ``Correspondences`` to the method's ``_group``,
so a method never depends on SHOT internals. ``estimate_features`` accepts
precomputed scene features (cached per image and shared between methods).

With ``verify=True`` (every method's default) the method's pose, the extra
hypotheses it offers (``extras["hypotheses"]``, best first) and their
compositions with the part's near-symmetry flips go through the shared
hypothesis verification of ``verify.verify_poses``; ``verify=False`` gives the
method as its source describes it. Verification runs in ``estimate`` and
``estimate_features`` (it needs the scene keypoints and normals), not in
``group``.
"""
from __future__ import annotations

import dataclasses
import inspect
import time
from collections.abc import Callable

import numpy as np

from ..cloud import PointCloud
from ..features.correspondences import Correspondences
from .base import EstimationError, Estimator, PoseEstimate

__all__ = ["CorrespondenceEstimator", "StageOptions", "describe", "match_features", "stage_defaults"]


@dataclasses.dataclass(frozen=True)
class StageOptions:
    """The options every correspondence method shares: the feature stage, the verification, the seed.

    Each method takes them by keyword beside its own parameters (``get_estimator("gc",
    gc_threshold=8, voxel=0.001)``) and keeps them in ``options``; they read as attributes
    of the estimator too (``est.voxel``).

    Attributes
    ----------
    seed : int or None, seed of the method's random choices (same seed, same result)
    verify : bool, the shared hypothesis verification against flips (``verify``); False = the method alone
    voxel, keypoint_voxel, support_radius : float or None, metres (None = scaled to the object,
        see ``stage_defaults``)
    max_correspondences : int or None, keep at most this many, best descriptor distance first
        (bounds the quadratic methods)
    describe_fn, match_fn : replacements for ``taskpose.features.describe_cloud`` / ``match``
    """

    seed: int | None = 0
    verify: bool = True
    voxel: float | None = None
    keypoint_voxel: float | None = None
    support_radius: float | None = None
    max_correspondences: int | None = 3000
    describe_fn: Callable | None = None
    match_fn: Callable | None = None


_STAGE_FIELDS = tuple(f.name for f in dataclasses.fields(StageOptions))


def stage_defaults(diameter: float, model_points: np.ndarray | None = None) -> dict:
    """Feature-stage parameters scaled to the object (metres).

    voxel = diameter / 100 (the paper: 0.5-1.0 mm for its parts), keypoint
    voxel = diameter / 30 (used when the describing function does not choose
    one; ``taskpose.features.describe_cloud`` picks it for about 2000 model
    keypoints, the paper's 1000-3000), support radius = 0.125 x minimal
    bounding-box diagonal of the model (the paper).
    """
    if model_points is not None:
        from ..features import default_support_radius
        radius = float(default_support_radius(model_points))
    else:
        radius = 0.125 * diameter
    return {"voxel": diameter / 100.0, "keypoint_voxel": diameter / 30.0, "support_radius": radius}


def describe(cloud: PointCloud, *, voxel: float, keypoint_voxel: float | None, support_radius: float,
             role: str, describe_fn=None):
    """``Features`` of a cloud through ``taskpose.features.describe_cloud`` (or ``describe_fn``).

    ``role`` is "model" (normals oriented outward) or "scene" (normals towards the
    sensor at the origin). Keyword arguments the describing function does not
    take are left out, so the stage can evolve without breaking the methods.
    """
    if describe_fn is None:
        from ..features import describe_cloud as describe_fn
    kwargs = {"voxel": voxel, "radius": support_radius, "role": role}
    if keypoint_voxel is not None:
        kwargs["keypoint_voxel"] = keypoint_voxel
    if role == "scene":
        kwargs["viewpoint"] = np.zeros(3)
    else:
        kwargs["outward"] = True
    try:
        params = inspect.signature(describe_fn).parameters
        if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
            kwargs = {k: v for k, v in kwargs.items() if k in params}
    except (TypeError, ValueError):  # builtins without a signature
        kwargs = {"voxel": voxel, "radius": support_radius}
    return describe_fn(cloud, **kwargs)


def match_features(scene_features, model_features, match_fn=None) -> Correspondences:
    """Nearest model descriptor for every scene descriptor (``taskpose.features.match``)."""
    if match_fn is None:
        from ..features import match as match_fn
    return match_fn(scene_features.descriptors, model_features.descriptors)


class CorrespondenceEstimator(Estimator):
    """Base of the methods that group descriptor correspondences (ransac, nnsr, hg, st, gc, si).

    Subclasses take their own parameters explicitly in a keyword-only ``__init__``, and the
    shared ones (``StageOptions``) as ``**stage`` handed to ``_init_stage``; they implement
    ``_group(src, dst, corr, model_features, scene_features, rng)`` returning
    ``(T_sensor_model, score, extras)``; ``src`` are the model keypoints (M, 3) and ``dst``
    the scene keypoints (M, 3) of the M correspondences ``corr``. ``get_params`` lists both.
    """

    #: The method's defaults of the shared options (``_init_stage``).
    default_options = StageOptions()

    min_correspondences = 3
    #: verification: keypoints explained within this many keypoint voxels (independent
    #: samplings of the same surface lie within about one voxel)
    verify_distance_factor = 1.0
    #: verification: at most this many of a method's hypotheses are scored (with their flips)
    verify_max_hypotheses = 5

    def _init_stage(self, stage: dict) -> None:
        """Keep the shared options given by keyword over the method's defaults (TypeError on an unknown name)."""
        self.options = dataclasses.replace(self.default_options, **stage)

    def get_params(self) -> dict:
        """The method's own constructor arguments, then the shared options (``StageOptions``)."""
        return {**super().get_params(), **{k: getattr(self.options, k) for k in _STAGE_FIELDS}}

    def _stage(self) -> dict:
        d = stage_defaults(self.diameter_, self._model_points)
        for key in ("voxel", "keypoint_voxel", "support_radius"):
            value = getattr(self, key, None)
            if value is not None:
                d[key] = float(value)
        return d

    def _fit(self, model: PointCloud) -> None:
        self._model_points = model.points
        self.stage_ = self._stage()
        kw = dict(self.stage_)
        if getattr(self, "keypoint_voxel", None) is None:
            kw["keypoint_voxel"] = None  # the feature stage picks it for ~2000 model keypoints (the paper)
        self.model_features_ = describe(model, role="model", describe_fn=getattr(self, "describe_fn", None), **kw)
        chosen = getattr(self.model_features_, "keypoint_voxel", None)
        if kw["keypoint_voxel"] is None and chosen is not None and np.isfinite(chosen) and chosen > 0:
            self.stage_["keypoint_voxel"] = float(chosen)  # scenes are sampled like the model
        valid = np.isfinite(np.asarray(self.model_features_.descriptors)).all(axis=1)
        if valid.sum() < self.min_correspondences:
            from ..errors import InputError
            raise InputError(f"model gives {int(valid.sum())} valid descriptors, at least "
                             f"{self.min_correspondences} needed", field="model")
        from .verify import flip_candidates
        self.flips_ = flip_candidates(np.asarray(self.model_features_.keypoints), self.diameter_)
        self._fit_method()

    def _fit_method(self) -> None:
        """Per-method training on ``self.model_features_`` (e.g. Hough votes)."""

    def describe_scene(self, scene: PointCloud):
        """The scene ``Features`` with this estimator's stage parameters."""
        self._check_fitted()
        return describe(scene, role="scene", describe_fn=getattr(self, "describe_fn", None), **self.stage_)

    def _estimate(self, scene: PointCloud, rng):
        feats = self.describe_scene(scene)
        return self._estimate_from(feats, rng)

    def estimate_features(self, scene_features, correspondences: Correspondences | None = None) -> PoseEstimate:
        """The pose from precomputed scene ``Features`` (and optionally correspondences).

        ``time_s`` then counts only matching and grouping.
        """
        self._check_fitted()
        t0 = time.perf_counter()
        rng = np.random.default_rng(getattr(self, "seed", None))
        try:
            T, score, extras = self._estimate_from(scene_features, rng, correspondences)
        except EstimationError as exc:
            return PoseEstimate.failed(str(exc), time.perf_counter() - t0)
        return PoseEstimate(np.asarray(T, dtype=np.float64), float(score), time.perf_counter() - t0, extras)

    def _estimate_from(self, scene_features, rng, corr: Correspondences | None = None):
        if len(scene_features.keypoints) < self.min_correspondences:
            raise EstimationError(f"scene gives {len(scene_features.keypoints)} keypoints")
        if corr is None:
            corr = match_features(scene_features, self.model_features_, getattr(self, "match_fn", None))
        keep = np.isfinite(corr.distance)
        corr = corr.select(keep)
        limit = getattr(self, "max_correspondences", None)
        if limit is not None and len(corr) > limit:
            corr = corr.select(np.argsort(corr.distance, kind="stable")[:int(limit)])
        if len(corr) < self.min_correspondences:
            raise EstimationError(f"{len(corr)} correspondences, at least {self.min_correspondences} needed")
        src = np.asarray(self.model_features_.keypoints, dtype=np.float64)[corr.model]
        dst = np.asarray(scene_features.keypoints, dtype=np.float64)[corr.scene]
        T, score, extras = self._group(src, dst, corr, self.model_features_, scene_features, rng)
        hypotheses = extras.pop("hypotheses", [])
        extras = {"n_correspondences": len(corr), **extras}
        if getattr(self, "verify", False):
            T, info = self._verify([T, *hypotheses], scene_features)
            extras.update({f"verify_{k}": v for k, v in info.items()})
        return T, score, extras

    def _n_alternatives(self) -> int:
        """How many next-best hypotheses a RANSAC-based method should offer to the verification."""
        return self.verify_max_hypotheses - 1 if getattr(self, "verify", False) else 0

    def _verify(self, hypotheses, scene_features):
        """The shared verification stage (``verify.verify_poses``) on the scene keypoints."""
        from .verify import verify_poses

        mf = self.model_features_
        flips = getattr(self, "flips_", np.zeros((0, 4, 4)))
        normals = getattr(scene_features, "normals", None)
        return verify_poses(hypotheses[:self.verify_max_hypotheses], flips, np.asarray(mf.keypoints, dtype=np.float64),
                            None if mf.normals is None else np.asarray(mf.normals, dtype=np.float64),
                            np.asarray(scene_features.keypoints, dtype=np.float64),
                            None if normals is None else np.asarray(normals, dtype=np.float64),
                            distance=self.verify_distance_factor * float(self.stage_["keypoint_voxel"]))

    def group(self, src, dst, corr: Correspondences | None = None, model_features=None, scene_features=None,
              rng=None):
        """Run the grouping alone on given correspondences (tests, fixtures).

        Returns ``(T_sensor_model or None, score, extras)``.
        """
        src = np.asarray(src, dtype=np.float64)
        dst = np.asarray(dst, dtype=np.float64)
        if corr is None:
            n = len(src)
            corr = Correspondences(np.arange(n), np.arange(n), np.zeros(n), np.zeros(n))
        if not hasattr(self, "diameter_"):
            ext = np.concatenate([src, dst])
            self.diameter_ = float(np.linalg.norm(np.ptp(src, axis=0))) or float(np.linalg.norm(np.ptp(ext, axis=0)))
        rng = np.random.default_rng(getattr(self, "seed", None) if rng is None else rng)
        try:
            return self._group(src, dst, corr, model_features, scene_features, rng)
        except EstimationError as exc:
            return None, 0.0, {"failure": str(exc)}

    def _group(self, src, dst, corr, model_features, scene_features, rng):  # pragma: no cover - abstract
        raise NotImplementedError


def _option(name: str) -> property:
    return property(lambda self: getattr(self.options, name), doc=f"``options.{name}`` (``StageOptions``)")


for _name in _STAGE_FIELDS:  # est.voxel reads est.options.voxel
    setattr(CorrespondenceEstimator, _name, _option(_name))
