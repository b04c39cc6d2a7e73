"""The results file: one row per flown sample, its parameters and its outcomes, in columns.

Parquet (pyarrow) when the file ends in .parquet, CSV when it ends in .csv (no extra package). The
whole file is rewritten (to a temporary file, then renamed) after every finished flight: a crash or
Ctrl-C never leaves a half-written file, and a rerun resumes from the sample ids it holds. Every row
carries the campaign's digest; rows of another campaign are refused rather than mixed in.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable
from pathlib import Path

from flightapp.config import ConfigError, ConfigIssue

Cell = float | int | str | bool | None
Row = dict[str, Cell]  # one flat record: column -> scalar (the file's schema, not nested data)

DIGEST = "campaign_digest"
SAMPLE_ID = "sample_id"


class ResultsFormatError(ConfigError):
    pass


def _is_parquet(path: Path) -> bool:
    if path.suffix == ".parquet":
        return True
    if path.suffix == ".csv":
        return False
    raise ResultsFormatError(
        [ConfigIssue(str(path), "", "results file must end in .parquet or .csv")]
    )


def parquet_available() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def default_results_path(name: str) -> Path:
    return Path(f"{name}.parquet" if parquet_available() else f"{name}.csv")


def read_rows(path: Path) -> list[Row]:
    """Every row of a results file (empty when it does not exist)."""
    if not path.exists():
        return []
    if _is_parquet(path):
        import pyarrow.parquet as pq

        try:
            return [dict(r) for r in pq.read_table(path).to_pylist()]
        except Exception as e:  # pyarrow raises its own types for a damaged file
            raise ResultsFormatError(
                [ConfigIssue(str(path), "", f"not a Parquet file: {e}")]
            ) from None
    with path.open(newline="", encoding="utf-8") as f:
        return [{k: _parse_cell(v) for k, v in r.items()} for r in csv.DictReader(f)]


def _parse_cell(text: str | None) -> Cell:
    # CSV has no types: the writer's spelling of each one, read back
    if text is None or text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def write_rows(path: Path, rows: Iterable[Row]) -> None:
    """Write all rows (sorted by sample id), atomically."""
    data = sorted(rows, key=lambda r: int(r[SAMPLE_ID] or 0))
    columns: list[str] = []
    for r in data:
        columns += [c for c in r if c not in columns]
    tmp = path.with_name(f".{path.name}.tmp")
    path.parent.mkdir(parents=True, exist_ok=True)
    if _is_parquet(path):
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist([{c: _cell(r.get(c)) for c in columns} for r in data])
        pq.write_table(table, tmp)
    else:
        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=columns)
            w.writeheader()
            for r in data:
                w.writerow({c: "" if r.get(c) is None else r.get(c) for c in columns})
    os.replace(tmp, path)


def _cell(v: Cell) -> Cell:
    # NaN is a number; None is "not measured" and lets a column mix measured and missing values
    return None if isinstance(v, float) and math.isnan(v) else v


def done_ids(path: Path, rows: list[Row], digest: str) -> set[int]:
    """The sample ids already in the file; ConfigError if it was made by another campaign."""
    other = {str(r.get(DIGEST)) for r in rows} - {digest}
    if other:
        raise ResultsFormatError(
            [
                ConfigIssue(
                    str(path),
                    DIGEST,
                    f"made by another campaign (digest {sorted(other)[0]}, this one {digest}): "
                    "choose another results file (-o) or delete it",
                )
            ]
        )
    return {int(r[SAMPLE_ID] or 0) for r in rows}
