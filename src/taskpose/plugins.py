"""Objects named ``module:attribute``: how the estimator and setup registries load built-ins and plugins."""
from __future__ import annotations

import importlib
from importlib import metadata

from .errors import InputError

__all__ = ["load_object", "entry_points"]


def entry_points(group: str) -> dict:
    """The installed entry points of ``group``, by name (Python >= 3.10)."""
    return {ep.name: ep for ep in metadata.entry_points(group=group)}


def load_object(spec: str, *, field: str, kind: str, name: str | None = None):
    """The object ``module:attr`` (``attr`` may be dotted) names.

    Parameters
    ----------
    spec : "module:attr"; field : the input field named in errors ("method", "setup");
    kind : what the object is, for the errors ("Class", "factory"); name : what the user gave, if
        not ``spec`` (a registry name whose built-in is ``spec``)

    Raises
    ------
    InputError : not of the form ``module:attr``, a module that cannot be imported, a missing attribute
    """
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise InputError(f"expected 'module:{kind}', got {spec!r}", field=field)
    what = f"{kind} {name or spec!r}"
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise InputError(f"cannot load {what}: cannot import module {module_name!r}: {exc}", field=field) from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise InputError(f"cannot load {what}: module {module_name!r} has no attribute {attr!r}",
                             field=field) from None
    return obj
