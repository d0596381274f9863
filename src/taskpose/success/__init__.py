"""taskpose.success: the task-success model P(X=1|θ) of the paper (Sec. 3.1).

``SuccessModel`` is the Nadaraya-Watson estimator with the wrapped product
Gaussian kernel and LOO bandwidth search; ``diagnostics`` holds its quality
measures, ``synthetic`` a built-in success function and sampler.
"""
from .model import SuccessModel

__all__ = ["SuccessModel"]
