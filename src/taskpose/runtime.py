"""Process-wide settings that taskpose's entry points apply, never ``import taskpose``.

Importing the package (or any of its modules) changes nothing in the caller's
process. The ``taskpose`` command, the scripts and benchmarks, and the workers of
a Dask cluster call :func:`configure_process` first, before numba and MuJoCo
load; local worker processes inherit their parent's environment as it is, so a
run gives the same results in one process or many. A library user who wants
the command's settings calls it too.

Every setting is a default: a variable the user set is left alone.

One change is not taskpose's: importing OpenCV (``taskpose.setups.marker`` does) prepends
its bundled libraries to ``LD_LIBRARY_PATH``, for subprocesses.
"""
from __future__ import annotations

import os
import sys

__all__ = ["configure_process", "restore_process"]


def _full_width_features() -> str | None:
    """``NUMBA_CPU_FEATURES`` that let numba's LLVM fill 512-bit registers on AVX-512 CPUs, else None.

    LLVM's tuning for these CPUs caps loop vectorisation at 256 bits ("prefer-256-bit");
    the success model's kernels are compute-bound and run faster at full width
    (``benchmarks/bench_success.py`` measures both widths in one run).
    """
    try:
        import llvmlite.binding as ll
        features = ll.get_host_cpu_features()
    except Exception:  # noqa: BLE001 - no LLVM host query on this platform: keep numba's defaults
        return None
    if not features.get("avx512f"):
        return None
    return features.flatten() + ",-prefer-256-bit"


def configure_process(environ=None) -> dict:
    """Set the defaults taskpose's commands run with; returns what it changed.

    - ``NUMBA_THREADING_LAYER=omp``: Open3D bundles an old TBB that numba cannot use
      (it warns, then falls back); choose OpenMP up front.
    - ``MUJOCO_GL=egl`` (and ``PYOPENGL_PLATFORM=egl`` when there is no ``DISPLAY``): the
      simulated cells render off-screen through EGL; MuJoCo reads this once, when first imported.
    - ``NUMBA_CPU_FEATURES``: full-width vectors on AVX-512 CPUs (``_full_width_features``),
      unless the user chose features or set ``TASKPOSE_VECTOR_WIDTH=256``. When numba is
      already imported its ``config.CPU_FEATURES`` is set as well (effective until its first
      compile).

    Parameters
    ----------
    environ : mapping to configure, default ``os.environ``

    Returns
    -------
    dict : ``{variable: previous value or None}`` of every variable set, for
        :func:`restore_process`
    """
    env = os.environ if environ is None else environ
    wanted = {"NUMBA_THREADING_LAYER": "omp", "MUJOCO_GL": "egl"}
    if not env.get("DISPLAY"):
        wanted["PYOPENGL_PLATFORM"] = "egl"
    if "NUMBA_CPU_FEATURES" not in env and env.get("TASKPOSE_VECTOR_WIDTH") != "256":
        features = _full_width_features()
        if features is not None:
            wanted["NUMBA_CPU_FEATURES"] = features
    changed = {}
    for var, value in wanted.items():
        if var not in env:
            changed[var] = None
            env[var] = value
    if "NUMBA_CPU_FEATURES" in changed and environ is None and "numba" in sys.modules:
        changed["numba.config.CPU_FEATURES"] = sys.modules["numba"].config.CPU_FEATURES
        sys.modules["numba"].config.CPU_FEATURES = env["NUMBA_CPU_FEATURES"]
    return changed


def restore_process(changed: dict, environ=None) -> None:
    """Undo :func:`configure_process` (its return value); compiled numba code keeps its features."""
    env = os.environ if environ is None else environ
    for var, value in changed.items():
        if var == "numba.config.CPU_FEATURES":
            if "numba" in sys.modules:
                sys.modules["numba"].config.CPU_FEATURES = value
        elif value is None:
            env.pop(var, None)
        else:
            env[var] = value
