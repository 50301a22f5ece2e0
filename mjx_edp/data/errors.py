"""The one exception the dataset readers raise for bad input.

Every message names the file, the key inside it (when there is one), the problem, and the fix, so
that `python -m mjx_edp.data info` can print it as one line instead of a traceback.
"""

from __future__ import annotations

import os


class DatasetError(Exception):
    """Bad or missing dataset input: `path`, `key`, `problem` and `fix` are kept as attributes."""

    def __init__(
        self,
        path: str | os.PathLike | None,
        key: str | None,
        problem: str,
        fix: str | None = None,
    ):
        self.path = None if path is None else os.fspath(path)
        self.key = key
        self.problem = problem
        self.fix = fix
        where = self.path if self.path is not None else "<dataset>"
        if key:
            where += f" [key '{key}']"
        message = f"{where}: {problem}"
        if fix:
            message += f" -- fix: {fix}"
        super().__init__(message)
