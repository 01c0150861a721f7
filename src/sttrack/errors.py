"""Errors that the command line turns into one-line messages with a non-zero exit."""

from __future__ import annotations


class SttrackError(Exception):
    """Base class for every error caused by the user's input or environment (not by a bug)."""


class InputError(SttrackError, ValueError):
    """Malformed input: names the file, and where known the column and the row.

    Args:
        message: what is wrong and, where useful, what to do about it.
        path: the offending file.
        column: the offending column.
        row: the offending row (0-based row number in the file).
    """

    def __init__(
        self,
        message: str,
        path: object | None = None,
        column: str | None = None,
        row: int | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.column = column
        self.row = row
        self.reason = message
        where = []
        if self.path is not None:
            where.append(self.path)
        if column is not None:
            where.append(f"column {column!r}")
        if row is not None:
            where.append(f"row {row}")
        super().__init__(f"{': '.join([', '.join(where), message]) if where else message}")
