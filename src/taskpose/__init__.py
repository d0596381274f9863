"""taskpose: benchmark 6D object pose estimation by robotic task success.

Implements Hietanen et al., "Object Pose Estimation in Robotics Revisited":
a Nadaraya-Watson model of P(X=1|θ) over grasp displacements, the sampling
procedure that collects its samples, and the evaluation of pose estimators
by the success probability of the grasp they lead to.
"""
import os as _os

# Open3D bundles an old TBB that numba cannot use (it warns, then falls back);
# choose OpenMP up front. Users can still override it.
_os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")
# Without a display MuJoCo must render through EGL; it reads this once, when first imported.
if not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")
    _os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

__version__ = "0.1.0"
