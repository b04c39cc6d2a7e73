"""The results file: Parquet and CSV hold the same rows; resume refuses another campaign's file."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flightapp.campaign.results import ResultsFormatError, Row, done_ids, read_rows, write_rows


def rows(digest: str = "abc") -> list[Row]:
    return [
        {
            "sample_id": 2,
            "campaign_digest": digest,
            "p:bar.mass": 1.25,
            "mode": "completed",
            "completed": True,
            "settling_s": None,
            "faults": "",
            "overrides": "a=1\nb=2",
        },
        {
            "sample_id": 0,
            "campaign_digest": digest,
            "p:bar.mass": 1.5,
            "mode": "x: #",
            "completed": False,
            "settling_s": 3.5,
            "faults": "mocap_drop:bar",
            "overrides": "a=2",
        },
    ]


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_round_trip_sorted_by_sample(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"r{suffix}"
    write_rows(path, rows())
    back = read_rows(path)
    assert [r["sample_id"] for r in back] == [0, 2]
    want = sorted(rows(), key=lambda r: int(r["sample_id"] or 0))
    for got, exp in zip(back, want, strict=True):
        for k, v in exp.items():
            if suffix == ".csv" and v == "":
                assert got[k] is None  # CSV cannot tell '' from missing
            else:
                assert got[k] == v, (k, got[k], v)
    assert not list(tmp_path.glob(".*tmp"))  # the temporary file was renamed


def test_nan_is_written_as_missing(tmp_path: Path) -> None:
    path = tmp_path / "r.parquet"
    write_rows(path, [{"sample_id": 0, "x": math.nan}, {"sample_id": 1, "x": 1.0}])
    assert [r["x"] for r in read_rows(path)] == [None, 1.0]


def test_resume_ids_and_another_campaigns_file(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    assert read_rows(path) == []
    write_rows(path, rows())
    assert done_ids(path, read_rows(path), "abc") == {0, 2}
    with pytest.raises(ResultsFormatError, match="made by another campaign"):
        done_ids(path, read_rows(path), "zzz")


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ResultsFormatError, match=r"\.parquet or \.csv"):
        write_rows(tmp_path / "r.txt", rows())
    bad = tmp_path / "r.parquet"
    bad.write_text("not parquet")
    with pytest.raises(ResultsFormatError, match="not a Parquet file"):
        read_rows(bad)


def test_each_local_worker_gets_its_own_port_slice() -> None:
    from flightapp.campaign.runner import worker_port_range

    assert [worker_port_range(k, 2, None) for k in (0, 1)] == ["20000-25999", "26000-31999"]
    # inside a test worker's slice (tests/conftest.py), disjoint again
    assert [worker_port_range(k, 2, "20000-25999") for k in (0, 1)] == [
        "20000-22999",
        "23000-25999",
    ]
