"""The same campaign on a local Ray instance gives the local pool's rows (markers `ray` and `soak`:
not in the default suite, which must not need Ray, nor in `tools/dev test`'s selection; run it with
`pytest -m ray tests/campaign/test_campaign_ray.py`, flightapp[ray] installed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightapp.campaign.results import read_rows
from flightapp.campaign.runner import LocalPool, RayPool, RunResult, run_campaign
from flightapp.campaign.spec import load_campaign
from tests.campaign.test_campaign_sitl import SMALL, same_outcome

pytestmark = [pytest.mark.sitl, pytest.mark.ray, pytest.mark.soak]

pytest.importorskip("ray", reason="the Ray path needs flightapp[ray]")


@pytest.mark.timeout(900)
def test_ray_gives_the_local_pools_rows(tmp_path: Path) -> None:
    c = load_campaign(SMALL)
    pool_file, ray_file = tmp_path / "pool.parquet", tmp_path / "ray.parquet"
    assert run_campaign(c, pool_file, LocalPool(2), 2, samples=2) == RunResult(2, 0, 2, False)
    assert run_campaign(c, ray_file, RayPool(2, None), 2, samples=2) == RunResult(2, 0, 2, False)
    by_pool, by_ray = read_rows(pool_file), read_rows(ray_file)
    assert [r["sample_id"] for r in by_ray] == [0, 1]
    for a, b in zip(by_pool, by_ray, strict=True):
        same_outcome(a, b)
