"""Typed errors. The CLI turns each into one line on stderr and exit code 1 (``UsageError``: 2)."""

from __future__ import annotations

from pathlib import Path


class LsiError(Exception):
    """Base class: a problem with the data or the request, never a bug in lsi_tools."""


class UsageError(LsiError):
    """The request itself is malformed (an option value out of range, a bad name): exit code 2."""


class SourceLayoutError(LsiError):
    """A source file does not hold what its format promises.

    ``line`` is a 1-based line number or, for XML, an element path such as ``pose[17]/rotation/w``.
    """

    def __init__(self, path: str | Path, line: int | str | None, expected: str, found: str = "") -> None:
        self.path = str(path)
        self.line = line
        self.expected = expected
        self.found = found
        where = self.path if line is None else f"{self.path}:{line}"
        msg = f"{where}: expected {expected}"
        if found:
            msg += f", found {found}"
        super().__init__(msg)


class ValidationError(LsiError):
    """A frame table or manifest breaks the schema; ``problems`` lists every finding."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        head = problems[0] if problems else "invalid dataset"
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        super().__init__(head + more)


class OutputExistsError(LsiError):
    """The output exists and overwrite was not requested."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        super().__init__(f"{path}: already exists (pass --overwrite to replace it)")


class MissingExtraError(LsiError):
    """An optional dependency is not installed."""

    def __init__(self, module: str, extra: str) -> None:
        super().__init__(f"this needs the '{module}' package: pip install 'lsi-tools[{extra}]'")
