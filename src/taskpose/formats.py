"""What every taskpose file format shares: the ``# key: value`` header lines and the format's version.

A CSV file that taskpose writes opens with ``# key: value`` lines (BOP readers and
``pandas.read_csv(comment="#")`` skip them), the first naming the format and its
version::

    # format: taskpose-executed 1
    # dataset: ...
    method,scene_id,...

A JSON file names it in its ``format`` key. ``format_header`` writes the lines,
``header_entry`` parses one, ``read_header`` the leading block and ``check_format``
the version: a file of a version this taskpose does not read is refused with an
``InputError`` naming the file and the ``format`` field; a file without a version
(written before its format had one) is version 1.

Each format is read and written by one module, side by side:

==========================  ============================================================
results CSV and failures    ``taskpose.results`` (``taskpose-results 1``)
sample log, attempts.csv    ``sampling.log`` (``taskpose-sample-log 1``)
samples CSV                 ``samples`` (the sample log's format, or none: version 1)
validation.csv              ``sampling.validation_file`` (``taskpose-validation 1``)
off-axis points and log     ``evaluation.offaxis`` (``taskpose-offaxis 1``, ``-offaxis-log 1``)
executed truth              ``evaluation.truth`` (``taskpose-executed 1``)
execution log               ``evaluation.execute`` (``taskpose-execution-log 1``)
BOP dataset files           ``dataset.bop`` (BOP's own versions)
task files                  ``tasks``; task models: ``success.model``, ``success.boundary``
==========================  ============================================================
"""
from __future__ import annotations

from .errors import InputError

__all__ = ["header_entry", "format_header", "read_header", "format_name", "check_format"]


def header_entry(line: str):
    """``(key, value)`` of a ``# key: value`` header line, else None (a ``#`` comment, or not a ``#`` line)."""
    if not line.startswith("#"):
        return None
    key, sep, value = line[1:].partition(":")
    return (key.strip(), value.strip()) if sep else None


def format_header(meta: dict) -> str:
    """The ``# key: value`` lines of ``meta``, in order, each with its newline.

    Raises
    ------
    ValueError : a key that is empty or holds ':' or a line break, a value holding a line break
        (``read_header`` could not read it back)
    """
    lines = []
    for key, value in meta.items():
        key, value = str(key).strip(), str(value)
        if not key or ":" in key or any(c in key + value for c in "\r\n"):
            raise ValueError(f"metadata {key!r}: {value!r} cannot be a '# key: value' line")
        lines.append(f"# {key}: {value}\n")
    return "".join(lines)


def read_header(lines) -> tuple[dict, int]:
    """The ``# key: value`` entries of the leading ``#`` lines and how many lines they are.

    Parameters
    ----------
    lines : iterable of str, the file's lines (with or without their newlines)

    Returns
    -------
    meta : dict str -> str (a later line with the same key wins); n : int, the leading ``#`` lines
    """
    meta, n = {}, 0
    for line in lines:
        if not line.startswith("#"):
            break
        entry = header_entry(line)
        if entry:
            meta[entry[0]] = entry[1]
        n += 1
    return meta, n


def format_name(name: str, version: int = 1) -> str:
    """The ``format`` value of version ``version`` of format ``name``: ``"taskpose-results 1"``."""
    return f"{name} {int(version)}"


def check_format(value, name: str, *, path=None, what: str = "a taskpose file", versions=(1,), required: bool = False,
                 row: int | None = None, json: bool = False) -> int:
    """The version of a file's ``format`` value, refused unless it is format ``name`` of one of ``versions``.

    Parameters
    ----------
    value : str or None, the ``format`` header value (``"taskpose-results 1"``) or JSON key
    name : the format's name (``"taskpose-results"``)
    path, what, row : for the error: the file, what it should be ("a results file"), its line
    versions : the versions this taskpose reads
    required : a file without a ``format`` is refused (else it is version 1: written before its
        format named itself)
    json : the format is a JSON document's ``format`` key (for the message)

    Returns
    -------
    int, the version

    Raises
    ------
    InputError : naming the file and the field ``format``: another format, a version not in
        ``versions``, or no format when ``required``
    """
    expected = format_name(name, versions[-1])
    expected = f'"format": "{expected}"' if json else f"'# format: {expected}'"
    words = None if value is None else str(value).split()
    if words is None and not required:
        return 1
    if not words or words[0] != name or len(words) > 2:
        raise InputError(f"not {what}: expected {expected}, got {value!r}", path=path, row=row, field="format")
    if len(words) == 1:
        return 1
    try:
        version = int(words[1])
    except ValueError:
        version = None
    if version not in versions:
        raise InputError(f"{name} version {words[1]!r} is not one this taskpose reads (a newer taskpose's file?): "
                         f"expected {expected}", path=path, row=row, field="format")
    return version
