"""Errors about user input: each names the file, the row and the field."""
from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad input, with where it came from.

    >>> str(InputError("not a number", path="s.csv", row=3, field="ty"))
    "s.csv: row 3: field 'ty': not a number"
    """

    def __init__(self, message: str, *, path=None, row: int | None = None, field: str | None = None):
        self.path, self.row, self.field, self.reason = path, row, field, message
        where = []
        if path is not None:
            where.append(str(path))
        if row is not None:
            where.append(f"row {row}")
        if field is not None:
            where.append(f"field '{field}'")
        super().__init__(": ".join(where + [message]))
