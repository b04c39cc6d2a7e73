"""The building blocks every section's model uses: strict number and text types, the `Strict` base
model, and `FieldIssues`, which a validator raises to name the exact sub-field of a problem (so that
the loader can report e.g. `vehicles[1].d` rather than `vehicles`).

Every model forbids unknown keys and reads numbers strictly (a quoted "2.2" is not a number, nor is
true).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Loc = tuple[str | int, ...]


class FieldIssues(ValueError):
    """Raised by validators to report problems at sub-paths of the validated value."""

    def __init__(self, issues: list[tuple[Loc, str]]) -> None:
        self.issues = issues
        super().__init__("; ".join(reason for _, reason in issues))


def raise_issues(issues: list[tuple[Loc, str]]) -> None:
    """Raise FieldIssues if there are any."""
    if issues:
        raise FieldIssues(issues)


Real = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Positive = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)]
NonNegative = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)]
Percent = Annotated[int, Field(strict=True, ge=0, le=100)]  # [%], a whole number
Fraction = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=1)]  # (0, 1]
Text = Annotated[str, Field(strict=True)]
NonEmptyText = Annotated[str, Field(strict=True, min_length=1)]
Identifier = Annotated[str, Field(strict=True, pattern=r"^[A-Za-z][A-Za-z0-9_-]*$", max_length=32)]
Vec3 = tuple[Real, Real, Real]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def fmt(x: float) -> str:
    return f"{x:.6g}"
