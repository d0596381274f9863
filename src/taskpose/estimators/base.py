"""The estimator interface, its result type and the registry of methods.

Every pose estimator of taskpose is an ``Estimator``: parameters are keyword
arguments of ``__init__`` (stored, never validated there), ``fit(model)`` is
called once per object (descriptors, tables), ``estimate(scene)`` once per
image. Estimators are found by name (``ransac nnsr hg st gc si ppf fpfh c2f``),
by ``module:Class``, or through the entry-point group ``taskpose.estimators``
of installed plugins.
"""
from __future__ import annotations

import inspect
import re
import time
from dataclasses import dataclass, field

import numpy as np

from ..cloud import PointCloud, diameter
from ..errors import InputError
from ..inputs import check_name
from ..plugins import entry_points, load_object

__all__ = ["PoseEstimate", "Estimator", "EstimationError", "get_estimator", "available_estimators",
           "builtin_estimators", "register_estimator", "estimator_class", "ENTRY_POINT_GROUP", "model_diameter"]

ENTRY_POINT_GROUP = "taskpose.estimators"

# The built-in methods, imported on first use (OpenCV and Open3D load slowly).
_BUILTIN = {
    "ransac": "taskpose.estimators.ransac:RansacEstimator",
    "nnsr": "taskpose.estimators.nnsr:NnsrEstimator",
    "hg": "taskpose.estimators.hough:HoughEstimator",
    "st": "taskpose.estimators.spectral:SpectralEstimator",
    "gc": "taskpose.estimators.geometric_consistency:GeometricConsistencyEstimator",
    "si": "taskpose.estimators.search_of_inliers:SearchOfInliersEstimator",
    "ppf": "taskpose.estimators.ppf:PpfEstimator",
    "fpfh": "taskpose.estimators.fpfh:FpfhEstimator",
    "c2f": "taskpose.estimators.coarse_to_fine:CoarseToFineEstimator",
}
_REGISTERED: dict[str, type] = {}


class EstimationError(RuntimeError):
    """The method could not produce a pose for this input; the message is the reason."""


@dataclass(frozen=True)
class PoseEstimate:
    """The result of one ``Estimator.estimate`` call.

    Attributes
    ----------
    T_sensor_model : (4, 4) float64, metres, or None when no pose was found
    score : float, higher is more confident (method-specific scale, documented per method)
    time_s : float, wall time of the estimate in seconds (features included when computed)
    extras : dict, method-specific diagnostics (inlier counts, ICP fitness, ...)
    failure : str or None, the reason when no pose was found
    """

    T_sensor_model: np.ndarray | None
    score: float = 0.0
    time_s: float = 0.0
    extras: dict = field(default_factory=dict)
    failure: str | None = None

    @classmethod
    def failed(cls, reason: str, time_s: float = 0.0, **extras) -> "PoseEstimate":
        """A result without a pose."""
        return cls(None, 0.0, float(time_s), dict(extras), str(reason))

    @property
    def ok(self) -> bool:
        return self.T_sensor_model is not None and self.failure is None


def model_diameter(points: np.ndarray, max_points: int = 2000) -> float:
    """Largest distance between two model points (metres), exact on a subsample: ``cloud.diameter``.

    Parameters
    ----------
    points : (N, 3) float, metres
    max_points : points kept (evenly strided) before the search
    """
    return diameter(points, max_points)


class Estimator:
    """Base class of every pose estimator.

    Subclasses define a keyword-only ``__init__`` that stores its arguments as
    attributes of the same name (no work there), ``_fit(model, info)`` and
    ``_estimate(scene, rng)``. ``fit`` and ``estimate`` wrap them with input
    checks and timing, and turn an ``EstimationError`` into a failed
    ``PoseEstimate``.

    Parameters common to all methods
    --------------------------------
    seed : int or None, seed of the method's random choices (same seed, same result)
    """

    name: str = ""
    min_model_points: int = 10

    def get_params(self) -> dict:
        """The constructor arguments and their current values."""
        sig = inspect.signature(type(self).__init__)
        return {k: getattr(self, k) for k, p in sig.parameters.items()
                if k != "self" and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({args})"

    # ----------------------------------------------------------------- fit
    def fit(self, model: PointCloud, *, diameter: float | None = None, **info) -> "Estimator":
        """Learn what the method needs about one object.

        Parameters
        ----------
        model : PointCloud in the model frame, metres (normals used when present)
        diameter : object diameter in metres (BOP ``models_info``); computed when None
        **info : other model information (symmetries, obj_id, ...), kept in ``info_``
        """
        if not isinstance(model, PointCloud):
            raise InputError(f"model must be a PointCloud, got {type(model).__name__}", field="model")
        pts = model.points
        finite = np.isfinite(pts).all(axis=1)
        if not finite.all():
            model = model.select(finite)
        if len(model) < self.min_model_points:
            raise InputError(f"model has {len(model)} valid points, at least {self.min_model_points} needed",
                             field="model")
        d = model_diameter(model.points) if diameter is None else float(diameter)
        if not np.isfinite(d) or d <= 0:
            raise InputError(f"model diameter must be > 0, got {d}", field="diameter")
        self.diameter_ = d
        self.info_ = dict(info)
        self._fit(model)
        self.fitted_ = True
        return self

    def _fit(self, model: PointCloud) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _check_fitted(self) -> None:
        if not getattr(self, "fitted_", False):
            raise RuntimeError(f"{type(self).__name__} is not fitted: call fit(model) first")

    # ------------------------------------------------------------ estimate
    def estimate(self, scene: PointCloud) -> PoseEstimate:
        """The pose of the fitted object in ``scene``.

        Parameters
        ----------
        scene : PointCloud in the sensor frame, metres (the whole image, or a crop)

        Returns
        -------
        PoseEstimate ; a failed one (``T_sensor_model=None``, ``failure`` set) when
        the scene has too few valid points or the method finds nothing.
        """
        self._check_fitted()
        t0 = time.perf_counter()
        finite = np.isfinite(scene.points).all(axis=1) & (np.abs(scene.points).sum(axis=1) > 0)
        if finite.sum() < 3:
            return PoseEstimate.failed("scene has no valid depth", time.perf_counter() - t0)
        if not finite.all():
            scene = scene.select(finite)
        rng = np.random.default_rng(getattr(self, "seed", None))
        try:
            T, score, extras = self._estimate(scene, rng)
        except EstimationError as exc:
            return PoseEstimate.failed(str(exc), time.perf_counter() - t0)
        return PoseEstimate(np.asarray(T, dtype=np.float64), float(score), time.perf_counter() - t0, extras)

    def _estimate(self, scene: PointCloud, rng: np.random.Generator):  # pragma: no cover - abstract
        """Return ``(T_sensor_model (4,4), score, extras)`` or raise ``EstimationError``."""
        raise NotImplementedError


# ------------------------------------------------------------------ registry
def register_estimator(name: str, cls: type) -> None:
    """Make ``cls`` available as ``name`` in this process (tests, notebooks).

    ``name`` must be a safe file name (``taskpose.inputs.check_name``): results
    files are named after methods.
    """
    _REGISTERED[check_method_name(name)] = cls


_SPEC = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_.]*")


def check_method_name(name) -> str:
    """A method name safe as a file name, or a ``module:Class`` spec of identifiers; else InputError."""
    if isinstance(name, str) and ":" in name:
        if not _SPEC.fullmatch(name) or ".." in name:
            raise InputError(f"{name!r} is not a 'module:Class' spec of Python identifiers", field="method")
        return name
    return check_name(name, field="method", what="method name")


def _entry_points() -> dict:
    return entry_points(ENTRY_POINT_GROUP)


def available_estimators() -> list[str]:
    """Names accepted by ``get_estimator``: built-ins, registered classes and plugins."""
    return sorted(set(_BUILTIN) | set(_REGISTERED) | set(_entry_points()))


def builtin_estimators() -> list[str]:
    """The names of the methods taskpose ships, in the paper's order (the contract tests run over them)."""
    return list(_BUILTIN)


def _load_spec(spec: str) -> type:
    return load_object(spec, field="method", kind="Class")


def estimator_class(name_or_spec: str) -> type:
    """The class behind a registry name or a ``module:Class`` spec."""
    name = check_method_name(str(name_or_spec))
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in _BUILTIN:
        return _load_spec(_BUILTIN[name])
    eps = _entry_points()
    if name in eps:
        return eps[name].load()
    if ":" in name:
        return _load_spec(name)
    raise InputError(f"unknown estimator {name!r}; available: {', '.join(available_estimators())}, "
                     "or module:Class", field="method")


def get_estimator(name_or_spec: str, **params):
    """An unfitted estimator by name (``ransac``, ...) or ``module:Class``, with ``params``.

    Plugins need not subclass ``Estimator``: any class with ``fit(model, **info)``
    and ``estimate(scene) -> PoseEstimate`` (or a (4, 4) matrix) is accepted by
    ``run_estimation``.
    """
    cls = estimator_class(name_or_spec)
    try:
        return cls(**params)
    except TypeError as exc:
        raise InputError(f"bad parameters for {name_or_spec}: {exc}", field="params") from exc
