"""taskpose.success: the task-success model P(X=1|θ) of the paper (Sec. 3.1).

``SuccessModel`` is the Nadaraya-Watson estimator with the wrapped product
Gaussian kernel and LOO bandwidth search; ``diagnostics`` holds its quality
measures, ``synthetic`` a built-in success function and sampler. ``BoundaryModel``
(issue 17) fits the success region's boundary instead: soft faces and soft
ℓ_q bodies around θ = 0 (:mod:`taskpose.success.boundary`); not a default yet.
``load_task_model`` reads either from its file (:mod:`taskpose.success.task_models`,
which also holds ``DEFAULT_ESTIMATOR``, the benchmark's default).
"""
from .boundary import BoundaryModel
from .model import SuccessModel
from .task_models import DEFAULT_ESTIMATOR, ESTIMATORS, PAPER_ESTIMATOR, TASK_MODEL_CHOICES, load_task_model

__all__ = ["SuccessModel", "BoundaryModel", "load_task_model", "ESTIMATORS", "DEFAULT_ESTIMATOR", "PAPER_ESTIMATOR",
           "TASK_MODEL_CHOICES"]
