"""Task files: what a programmed grasp-and-assembly task is (DESIGN.md, Files).

A task names its part and gripper, the canonical grasp ``T_model_grasp``,
the sampling limits (paper Table 1; metres and radians), the installation
tolerances τ_t, τ_r (paper eq. verif), the force limit per stage, its
success criterion and the grasp symmetries under which the task is the same.
The built-in tasks ``task1`` ... ``task4`` ship in ``taskpose/data/tasks``.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .errors import InputError
from .files import atomic_write
from .inputs import check_name, json_int, json_number, json_numbers, read_json

__all__ = ["AXES", "STAGES", "CRITERIA", "Task", "load_task", "save_task", "builtin_task_names",
           "check_limits", "limit_units"]

SCHEMA_VERSION = 1
AXES = ("tx", "ty", "tz", "rx", "ry", "rz")
STAGES = ("grasp", "carry", "install")
CRITERIA = ("install_pose", "in_container")


#: Rotation limits may exceed π by this much: a rotation vector from Φ⁻¹ (|r| <= π) can, by rounding.
PI_TOLERANCE = 1e-12


def check_limits(limits, source="limits", *, around_grasp: bool = True) -> np.ndarray:
    """Validate limits on θ: a (6, 2) array of [low, high] per axis, m and rad; the one rule of taskpose.

    Every axis: finite, ``low <= high``, rotations within π (+ ``PI_TOLERANCE``; beyond, they are
    degrees). Sampling limits (``around_grasp=True``: a task's, ``--limits``) also have ``low < high``
    and contain 0, the canonical grasp: the paper samples around it. A task model's box
    (``around_grasp=False``: where p may be non-zero) need not: fitted without limits, it is the
    samples' bounding box, which may miss 0 or be flat on an axis that did not vary.

    Parameters
    ----------
    limits : array-like (6, 2), m and rad
    source : str or path, named in the errors
    around_grasp : bool, check the sampling limits' two conditions too

    Returns
    -------
    (6, 2) float64 array

    Raises
    ------
    InputError : naming ``source`` and the axis (``limits.<axis>``)
    """
    lim = np.asarray(limits, dtype=np.float64)
    if lim.shape != (6, 2):
        raise InputError(f"expected a (6, 2) array of [low, high] per axis, got shape {lim.shape}",
                         path=source, field="limits")
    for k, axis in enumerate(AXES):
        lo, hi = lim[k]
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise InputError(f"non-finite limit {lim[k].tolist()}", path=source, field=f"limits.{axis}")
        if not (lo < hi if around_grasp else lo <= hi):
            raise InputError(f"low {lo} must be below high {hi}", path=source, field=f"limits.{axis}")
        if around_grasp and not (lo <= 0.0 <= hi):
            raise InputError(f"[{lo}, {hi}] must contain 0, the canonical grasp", path=source,
                             field=f"limits.{axis}")
        if k >= 3 and max(abs(lo), abs(hi)) > np.pi + PI_TOLERANCE:
            raise InputError(f"rotation limit beyond pi rad ({lim[k].tolist()}); are these degrees?",
                             path=source, field=f"limits.{axis}")
    return lim


def limit_units(theta, limits) -> np.ndarray:
    """θ in units of the limits on its side of 0, signed: u_k = θ_k / high_k (θ_k >= 0), θ_k / |low_k| below.

    Parameters
    ----------
    theta : (..., 6) float, m and rad
    limits : (6, 2) float; an axis whose limit on a side is 0 is left in m or rad on that side

    Returns
    -------
    u : (..., 6) float, 1 (or -1) at a single-axis limit
    """
    limits = np.asarray(limits, dtype=np.float64)
    hi = np.where(limits[:, 1] > 0, limits[:, 1], 1.0)
    lo = np.where(limits[:, 0] < 0, -limits[:, 0], 1.0)
    return np.where(theta >= 0, theta / hi, theta / lo)


#: Task fields that do not change what an attempt does (see ``Task.sampling_sha256``).
NOT_SAMPLED = ("description", "symmetries", "model", "notes")


def _content_hash(doc: dict) -> str:
    """SHA-256 of a JSON document's content, not of its formatting."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class Task:
    """A programmed task of a robot cell.

    Attributes
    ----------
    name : str
    part : str, the part's name in ``taskpose.parts``
    obj_id : int, the part's BOP object id
    gripper : str
    T_model_grasp : (4, 4) float, canonical grasp in the model frame
    limits : (6, 2) float, sampling limits, metres and radians (paper Table 1)
    tau_t : float, metres; tau_r : float, radians (paper eq. verif)
    f_max : dict stage -> newtons (paper Sec. 3.2, Detection of failures)
    criterion : "install_pose" or "in_container"
    symmetries : (S, 4, 4) float, grasp transforms giving the same task (may be empty)
    model : str or None, path of the fitted task model relative to the task file
    description, notes : free text
    """

    name: str
    part: str
    obj_id: int
    gripper: str
    T_model_grasp: np.ndarray
    limits: np.ndarray
    tau_t: float
    tau_r: float
    f_max: dict
    criterion: str = "install_pose"
    symmetries: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    model: str | None = None
    description: str = ""
    notes: str = ""
    path: str | None = None

    def to_json(self) -> dict:
        return {
            "schema_version": SCHEMA_VERSION,
            "name": self.name,
            "description": self.description,
            "part": self.part,
            "obj_id": int(self.obj_id),
            "gripper": self.gripper,
            "T_model_grasp": np.asarray(self.T_model_grasp).tolist(),
            "limits": {axis: [float(lo), float(hi)] for axis, (lo, hi) in zip(AXES, self.limits)},
            "limits_units": {"tx": "m", "ty": "m", "tz": "m", "rx": "rad", "ry": "rad", "rz": "rad"},
            "tau_t": float(self.tau_t),
            "tau_r": float(self.tau_r),
            "f_max": {stage: float(self.f_max[stage]) for stage in STAGES},
            "criterion": self.criterion,
            "symmetries": np.asarray(self.symmetries).reshape(-1, 4, 4).tolist(),
            "model": self.model,
            "notes": self.notes,
        }

    @property
    def sha256(self) -> str:
        """Hash of the task's content (not of its file's formatting)."""
        return _content_hash(self.to_json())

    @property
    def sampling_sha256(self) -> str:
        """Hash of what an attempt depends on: the content without ``NOT_SAMPLED`` fields.

        A sample log records it and ``--resume`` compares it, so adding a
        symmetry, a note or a fitted model to a task keeps its logs resumable.
        """
        return _content_hash({k: v for k, v in self.to_json().items() if k not in NOT_SAMPLED})

    def model_path(self) -> Path | None:
        """Absolute path of the fitted model, when the task names one."""
        if self.model is None:
            return None
        base = Path(self.path).parent if self.path else Path(".")
        return (base / self.model).resolve()


def _require(doc: dict, key: str, source):
    if key not in doc:
        raise InputError("missing field", path=source, field=key)
    return doc[key]


def _matrices(value, source, field: str, *, many: bool) -> np.ndarray:
    """A JSON 4x4 matrix (rows of numbers), or a list of them when ``many``; (4, 4) or (S, 4, 4) float."""
    items = value if many else [value]
    if not isinstance(items, list):
        raise InputError("expected a list of 4x4 matrices", path=source, field=field)
    out = []
    for k, m in enumerate(items):
        where = f"{field}[{k}]" if many else field
        if not isinstance(m, list) or len(m) != 4:
            raise InputError("expected a 4x4 matrix: 4 rows of 4 numbers", path=source, field=where)
        out.append([json_numbers(row, 4, source, f"{where}[{r}]") for r, row in enumerate(m)])
    arr = np.array(out, dtype=np.float64).reshape(-1, 4, 4)
    return arr if many else arr[0]


def _text(doc: dict, key: str, source, default=None) -> str:
    value = doc.get(key, default) if default is not None else _require(doc, key, source)
    if not isinstance(value, str):
        raise InputError(f"expected a string, got {type(value).__name__}", path=source, field=key)
    return value


UNITS = {"tx": "m", "ty": "m", "tz": "m", "rx": "rad", "ry": "rad", "rz": "rad"}


def task_from_json(doc: dict, source="task") -> Task:
    """Build a Task from its JSON document, checking every field's type and value.

    The name, part and gripper must be safe names (``taskpose.inputs.check_name``):
    output files are named after them.
    """
    if not isinstance(doc, dict):
        raise InputError("a task file holds a JSON object", path=source)
    version = json_int(_require(doc, "schema_version", source), source, "schema_version")
    if version != SCHEMA_VERSION:
        raise InputError(f"schema version {version} is not supported (this taskpose reads {SCHEMA_VERSION})",
                         path=source, field="schema_version")
    name = check_name(_require(doc, "name", source), path=source, field="name", what="task name")
    part = check_name(_require(doc, "part", source), path=source, field="part", what="part name")
    gripper = check_name(_require(doc, "gripper", source), path=source, field="gripper", what="gripper name")
    obj_id = json_int(_require(doc, "obj_id", source), source, "obj_id")
    lim_doc = _require(doc, "limits", source)
    if not isinstance(lim_doc, dict) or set(lim_doc) != set(AXES):
        raise InputError(f"expected one [low, high] for each of {list(AXES)}", path=source, field="limits")
    limits = check_limits([json_numbers(lim_doc[a], 2, source, f"limits.{a}") for a in AXES], source)
    units = doc.get("limits_units", UNITS)
    if units != UNITS:
        raise InputError(f"limits are in {UNITS} (SI), got {units!r}", path=source, field="limits_units")
    T = _matrices(_require(doc, "T_model_grasp", source), source, "T_model_grasp", many=False)
    from .se3 import is_rigid

    if not is_rigid(T):
        raise InputError("not a rigid 4x4 transform", path=source, field="T_model_grasp")
    f_max = _require(doc, "f_max", source)
    if not isinstance(f_max, dict) or set(f_max) != set(STAGES):
        raise InputError(f"expected a force limit (N) for each stage {list(STAGES)}", path=source, field="f_max")
    f_max = {stage: json_number(f_max[stage], source, f"f_max.{stage}", positive=True) for stage in STAGES}
    tau_t = json_number(_require(doc, "tau_t", source), source, "tau_t", positive=True)
    tau_r = json_number(_require(doc, "tau_r", source), source, "tau_r", positive=True)
    criterion = _require(doc, "criterion", source)
    if criterion not in CRITERIA:
        raise InputError(f"unknown criterion {criterion!r}; expected one of {list(CRITERIA)}", path=source,
                         field="criterion")
    sym = _matrices(doc.get("symmetries", []), source, "symmetries", many=True)
    if len(sym) and not is_rigid(sym).all():
        raise InputError("every symmetry must be a rigid 4x4 transform", path=source, field="symmetries")
    model = doc.get("model")
    if model is not None and (not isinstance(model, str) or not model or "\x00" in model):
        raise InputError("expected the path of the fitted model (a string) or null", path=source, field="model")
    return Task(
        name=name, part=part, obj_id=obj_id, gripper=gripper,
        T_model_grasp=T, limits=limits, tau_t=tau_t, tau_r=tau_r,
        f_max=f_max, criterion=criterion, symmetries=sym,
        model=model, description=_text(doc, "description", source, ""), notes=_text(doc, "notes", source, ""),
        path=None if source == "task" else str(source),
    )


def builtin_task_names() -> list[str]:
    """Names of the tasks shipped with taskpose."""
    folder = resources.files("taskpose") / "data" / "tasks"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


def load_task(name_or_path) -> Task:
    """Load a task by built-in name (``task1``) or from a JSON file."""
    text = str(name_or_path)
    path = Path(text)
    if not path.suffix and not path.exists():
        builtin = resources.files("taskpose") / "data" / "tasks" / f"{text}.json"
        if "/" in text or text.startswith(".") or not builtin.is_file():  # a name, never a path out
            raise InputError(f"unknown task {text!r}; built-in tasks are {builtin_task_names()}, "
                             "or give the path of a task file")
        path = Path(str(builtin))
    return task_from_json(read_json(path, "task file"), source=path)


def save_task(task: Task, path) -> None:
    """Write a task file atomically."""
    with atomic_write(path) as fh:
        fh.write(dumps_compact(task.to_json()) + "\n")


def dumps_compact(doc) -> str:
    """JSON with indentation, but each innermost list of numbers on one line (matrices stay readable)."""
    import re

    text = json.dumps(doc, indent=2)
    return re.sub(r"\[\s*([-+0-9.eE,\s]+?)\s*\]", lambda m: "[" + ", ".join(m.group(1).split()).replace(",,", ",") + "]",
                  text)
