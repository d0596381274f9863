"""Importing taskpose changes nothing in the caller's process; its entry points configure it."""
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import taskpose

# What taskpose's entry points set (taskpose.runtime): removed from the child's environment so
# that an import which set them would be seen.
_SET_BY_ENTRY_POINTS = ("NUMBA_THREADING_LAYER", "NUMBA_CPU_FEATURES", "MUJOCO_GL", "PYOPENGL_PLATFORM",
                        "TASKPOSE_VECTOR_WIDTH", "DISPLAY")

_CHILD = r"""
import importlib, json, os, sys
import numba

def umask():
    old = os.umask(0o022)
    os.umask(old)
    return old

def state():
    return {"environ": dict(os.environ), "umask": umask(),
            "numba": {k: repr(getattr(numba.config, k)) for k in
                      ("CPU_FEATURES", "CPU_NAME", "THREADING_LAYER", "NUMBA_NUM_THREADS", "OPT",
                       "DISABLE_JIT", "BOUNDSCHECK")}}

before = state()
for name in json.loads(sys.argv[1]):
    importlib.import_module(name)
after = state()
changed = {part: {k: (before[part].get(k), after[part].get(k)) for k in set(before[part]) | set(after[part])
                  if before[part].get(k) != after[part].get(k)}
           for part in ("environ", "numba")}
changed["umask"] = [before["umask"], after["umask"]] if before["umask"] != after["umask"] else {}
print(json.dumps(changed))
"""


def _modules():
    root = Path(taskpose.__file__).parent
    names = ["taskpose"] + [m.name for m in pkgutil.walk_packages([str(root)], "taskpose.")
                            if m.name != "taskpose.__main__"]  # __main__ runs the command
    return names


def test_the_walk_finds_every_subpackage():
    names = _modules()
    subpackages = {p.name for p in Path(taskpose.__file__).parent.iterdir() if (p / "__init__.py").is_file()}
    assert {f"taskpose.{s}" for s in subpackages} <= set(names)
    assert {"taskpose.success", "taskpose.estimators", "taskpose.sim", "taskpose.cli"} <= set(names)


def test_importing_every_module_changes_nothing_in_the_process():
    import json

    env = {k: v for k, v in os.environ.items() if k not in _SET_BY_ENTRY_POINTS}
    out = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(_modules())], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    changed = json.loads(out.stdout.strip().splitlines()[-1])
    # documented in taskpose.runtime: OpenCV's own import prepends its bundled libraries (for subprocesses)
    lib = changed["environ"].pop("LD_LIBRARY_PATH", None)
    assert lib is None or ("cv2" in lib[1] and lib[1].endswith(lib[0] or ""))
    assert changed == {"environ": {}, "numba": {}, "umask": {}}


def test_the_entry_points_configuration_is_reversible():
    from taskpose.runtime import configure_process, restore_process

    env = {"DISPLAY": ":0", "NUMBA_CPU_FEATURES": "+avx2"}
    changed = configure_process(env)
    assert env["NUMBA_THREADING_LAYER"] == "omp" and env["MUJOCO_GL"] == "egl"
    assert env["NUMBA_CPU_FEATURES"] == "+avx2" and "PYOPENGL_PLATFORM" not in env  # the user's choices stay
    restore_process(changed, env)
    assert env == {"DISPLAY": ":0", "NUMBA_CPU_FEATURES": "+avx2"}
