"""The link budgets in `flightapp check` (rich table and the JSON `links` array): what each
vehicle's link must carry per direction against its capacity (flightapp.safety.bandwidth)."""

from __future__ import annotations

from typing import Any

from rich.table import Table

from flightapp.config.linkbudget import link_budgets
from flightapp.config.loader import Mission
from flightapp.safety.bandwidth import Direction, LinkBudget


def _need(b: LinkBudget, d: Direction) -> str:
    s = b.share(d)
    return f"{b.need(d):.0f}" + ("" if s is None else f" ({100 * s:.0f} %)")


def link_budget_table(mission: Mission) -> Table:
    """One row per vehicle: capacity, the need each way (share of the capacity), the verdict."""
    t = Table(
        title="Link budgets [B/s] (docs/links.md)", title_justify="left", show_edge=False
    )
    t.add_column("vehicle")
    t.add_column("url", overflow="fold")
    for col in ("capacity", "up", "down"):
        t.add_column(col, justify="right")
    t.add_column("verdict")
    for b in link_budgets(mission.config):
        cap = b.capacity_bytes_per_s
        if cap is None:
            verdict = "no capacity given"
        else:
            verdict = ("OVER " if b.problems() else "fits ") + f"{100 * b.max_share:.0f} %"
        t.add_row(
            b.vehicle_id,
            b.url,
            "-" if cap is None else f"{cap:.0f}",
            _need(b, Direction.UP),
            _need(b, Direction.DOWN),
            verdict,
        )
    return t


def links_json(mission: Mission) -> list[dict[str, Any]]:
    """The `links` array of docs/check-json.md."""
    out = []
    for b in link_budgets(mission.config):
        out.append(
            {
                "vehicle": b.vehicle_id,
                "url": b.url,
                "capacity_bytes_per_s": b.capacity_bytes_per_s,
                "capacity_source": b.capacity_source,
                "max_share": b.max_share,
                "uplink_bytes_per_s": b.need(Direction.UP),
                "downlink_bytes_per_s": b.need(Direction.DOWN),
                "fits": not b.problems(),
                "checked": b.checked,
                "flows": [
                    {
                        "message": f.name,
                        "direction": f.direction.value,
                        "rate_hz": f.rate_hz,
                        "frame_bytes": f.frame_bytes,
                    }
                    for f in b.flows
                ],
            }
        )
    return out
