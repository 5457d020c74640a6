"""The one error type for bad input.

Raised where input is read; carries the file, the row and the field so the CLI can print one line
and exit with code 2.
"""
from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad input: a file, row or field that strokelab cannot accept.

    Parameters
    ----------
    message : str
        What is wrong, in a few words.
    file : str or Path, optional
        The file (or folder) the problem is in.
    row : int, optional
        1-based data row (the header is row 0) in a CSV file.
    field : str, optional
        Column name or JSON key.
    """

    def __init__(self, message: str, file: str | Path | None = None,
                 row: int | None = None, field: str | None = None):
        self.message = message
        self.file = None if file is None else str(file)
        self.row = row
        self.field = field
        super().__init__(self.one_line())

    def one_line(self) -> str:
        where = []
        if self.file is not None:
            where.append(self.file)
        if self.row is not None:
            where.append(f"row {self.row}")
        if self.field is not None:
            where.append(f"field '{self.field}'")
        prefix = ", ".join(where)
        text = " ".join(str(self.message).split())
        return f"{prefix}: {text}" if prefix else text
