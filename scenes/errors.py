"""Errors raised on bad input. Every message names the file and the field at fault."""
from __future__ import annotations

import os


class DataError(ValueError):
    """Bad or missing input data.

    Attributes:
        path: the file (or directory) at fault.
        field: the field, table column, array or token within it.
    """

    def __init__(self, path: str | os.PathLike | None, field: str | None, problem: str):
        self.path = None if path is None else os.fspath(path)
        self.field = field
        self.problem = problem
        where = " ".join(p for p in (self.path and f"{self.path}:", field and f"[{field}]") if p)
        super().__init__(f"{where} {problem}".strip())


class UnknownTokenError(DataError, KeyError):
    """A token that no record of the named table carries."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return self.args[0]
