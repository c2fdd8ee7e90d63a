"""Errors that tell the user which file and which field is wrong."""

from __future__ import annotations

from pathlib import Path


class InterpriorError(Exception):
    """Base class of every error interprior raises on purpose."""


class InputError(InterpriorError, ValueError):
    """Bad input data: names the file, the field (key, dataset, attribute) and what is wrong.

    >>> raise InputError("seq.npz", "poses", "expected shape (T, 156), got (10, 72)")
    """

    def __init__(self, path: str | Path | None, field: str | None, reason: str):
        self.path = str(path) if path is not None else None
        self.field = field
        self.reason = reason
        where = self.path or "<input>"
        if field:
            where += f" [{field}]"
        super().__init__(f"{where}: {reason}")

    def as_dict(self) -> dict:
        return {"file": self.path, "field": self.field, "reason": self.reason}


class FormatVersionError(InputError):
    """A reference file written by a newer interprior than this one."""


class UnsafePickleError(InputError):
    """A pickle asked for something other than plain data (a code-execution attempt or an unknown class)."""
