"""The one error type of the config layer: every problem found, each naming file, field path, reason."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class ConfigIssue:
    """One problem in the input.

    file: the file the offending value came from (or "--set" for a malformed override);
    path: the field path inside it, e.g. "vehicles[1].mass" ("" for the whole file);
    reason: what is wrong, in plain words.
    """

    file: str
    path: str
    reason: str

    def __str__(self) -> str:
        where = f"{self.file}: {self.path}" if self.path else self.file
        return f"{where}: {self.reason}"


class ConfigError(Exception):
    """Invalid configuration: carries every issue found (not just the first)."""

    def __init__(self, issues: Iterable[ConfigIssue]) -> None:
        self.issues: tuple[ConfigIssue, ...] = tuple(issues)
        if not self.issues:
            raise ValueError("ConfigError needs at least one issue")
        super().__init__(self.format())

    def format(self) -> str:
        n = len(self.issues)
        head = "invalid configuration: 1 error" if n == 1 else f"invalid configuration: {n} errors"
        return "\n".join([head, *(f"  {issue}" for issue in self.issues)])
