"""Which task model: the estimators by name, one loader for any model file, the benchmark's default.

Two estimators fit P(X=1|θ) from the same samples:

- ``nw``: the paper's Nadaraya-Watson estimate (``SuccessModel``, Sec. 3.1), the paper's model;
- ``boundary``: soft faces around the canonical grasp (``BoundaryModel``, issue 17).

A model file names its form in its ``format`` member; ``load_task_model`` reads that member
alone (bounded, ``inputs.read_npz``) and hands the file to the class that reads it. The
benchmark's default task model is ``DEFAULT_ESTIMATOR``: the paper's until the boundary model
meets the validation goals (issue 17), then switched here, in one line.

Beside a task's samples a model is stored as ``<task>.npz`` (nw: the file every dataset and
task file has named since the first release) or ``<task>_<estimator>.npz`` (``model_file_name``).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from . import boundary, model

__all__ = ["ESTIMATORS", "PAPER_ESTIMATOR", "DEFAULT_ESTIMATOR", "TASK_MODEL_CHOICES", "FORMATS",
           "load_task_model", "model_format", "estimator_of", "model_file_name", "estimator_for_choice",
           "describe_estimator"]

#: The estimators of ``taskpose fit --estimator``, by name.
ESTIMATORS = {"nw": model.SuccessModel, "boundary": boundary.BoundaryModel}
#: The paper's estimator (Sec. 3.1): ``--task-model paper``.
PAPER_ESTIMATOR = "nw"
#: The estimator of the benchmark's default task model (``--task-model default``, new datasets'
#: ``default``). The paper's until the boundary model validates (issue 17's goals).
DEFAULT_ESTIMATOR = "nw"
#: What ``--task-model`` accepts: a role (``default``, ``paper``) or an estimator's name.
TASK_MODEL_CHOICES = ("default", "paper", *ESTIMATORS)
#: Model file format -> estimator name.
FORMATS = {model.FORMAT: "nw", boundary.FORMAT: "boundary"}
_DESCRIPTIONS = {"nw": "the paper's Nadaraya-Watson estimate", "boundary": "the boundary model"}


def model_format(path) -> str:
    """The ``format`` member of a task model file (only that member is read).

    Raises
    ------
    InputError : the file is missing, not an ``.npz``, or has no ``format`` member
    """
    from ..inputs import read_npz

    path = Path(path)
    if not path.is_file():
        raise InputError("task model file not found", path=path)
    return str(read_npz(path, {"format": ("U", ())}, what="taskpose model file", others="skip")["format"])


def load_task_model(path):
    """Read any task model file: the class that reads it is chosen by its ``format`` member.

    Parameters
    ----------
    path : a ``.npz`` written by ``SuccessModel.save`` or ``BoundaryModel.save``

    Returns
    -------
    a fitted ``SuccessModel`` or ``BoundaryModel`` (``predict_proba((M, 6)) -> (M,)``)

    Raises
    ------
    InputError : naming the file and the field ``format`` when the format is none of
        ``FORMATS``; whatever the chosen reader refuses otherwise
    """
    fmt = model_format(path)
    name = FORMATS.get(fmt)
    if name is None:
        raise InputError(f"unknown task model format {fmt!r}; this taskpose reads {sorted(FORMATS)}",
                         path=path, field="format")
    return ESTIMATORS[name].load(path)


def estimator_of(obj) -> str | None:
    """The estimator name of a fitted model (``nw``, ``boundary``), None for any other object."""
    for name, cls in ESTIMATORS.items():
        if isinstance(obj, cls):
            return name
    return None


def describe_estimator(name) -> str:
    """``name`` in words, for reports: "the paper's Nadaraya-Watson estimate (nw)"."""
    return f"{_DESCRIPTIONS[name]} ({name})" if name in _DESCRIPTIONS else str(name)


def model_file_name(task_name: str, estimator: str) -> str:
    """The file name of a task's model of ``estimator``: ``task1.npz`` (nw), ``task1_boundary.npz``."""
    if estimator not in ESTIMATORS:
        raise InputError(f"unknown estimator {estimator!r}; known: {', '.join(ESTIMATORS)}", field="estimator")
    return f"{task_name}.npz" if estimator == PAPER_ESTIMATOR else f"{task_name}_{estimator}.npz"


def estimator_for_choice(choice: str, default: str = DEFAULT_ESTIMATOR) -> str:
    """The estimator a ``--task-model`` choice names where no dataset says otherwise.

    ``paper`` is ``PAPER_ESTIMATOR``, ``default`` is ``default``, an estimator's name itself.
    """
    if choice == "paper":
        return PAPER_ESTIMATOR
    if choice == "default":
        return default
    if choice in ESTIMATORS:
        return choice
    raise InputError(f"unknown task model {choice!r}; choose one of {', '.join(TASK_MODEL_CHOICES)}",
                     field="task_model")
