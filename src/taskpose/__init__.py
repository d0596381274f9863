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


def _full_width_vectors():
    """Let numba's LLVM fill 512-bit registers on AVX-512 CPUs.

    LLVM's tuning for these CPUs caps loop vectorisation at 256 bits
    ("prefer-256-bit"); the success model's kernels are compute-bound and run
    1.3-1.5x faster at full width (benchmarks/bench_success.py prints both).
    A user's own NUMBA_CPU_FEATURES wins; ``TASKPOSE_VECTOR_WIDTH=256`` keeps LLVM's default.
    """
    if "NUMBA_CPU_FEATURES" in _os.environ or _os.environ.get("TASKPOSE_VECTOR_WIDTH") == "256":
        return
    try:
        import llvmlite.binding as _ll
        features = _ll.get_host_cpu_features()
    except Exception:       # no LLVM host query on this platform: keep numba's defaults
        return
    if features.get("avx512f"):
        _os.environ["NUMBA_CPU_FEATURES"] = features.flatten() + ",-prefer-256-bit"
        import sys as _sys
        if "numba" in _sys.modules:      # read at numba's import; effective until its first compile
            _sys.modules["numba"].config.CPU_FEATURES = _os.environ["NUMBA_CPU_FEATURES"]


_full_width_vectors()

__version__ = "0.1.0"
