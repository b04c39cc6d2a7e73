"""The links' figures at a low rate: each vehicle's LinkTraffic counters sampled at 1 Hz of the
flight's clock (and once at the end), turned into rates over the window since the previous sample
and set against the bandwidth budget's capacity: the /link record (docs/links.md, "In flight").

Sampled from the logger task, never the control cycle: a sample reads counters and does a few
divisions, but the cycle's time budget belongs to the setpoints. Pure apart from the traffic it is
handed: time is an argument.
"""

from __future__ import annotations

from collections.abc import Sequence

from flightapp.links.base import LinkTraffic, RadioStatus
from flightapp.log.records import LinkFigures, LinkRecord, RadioFigures
from flightapp.safety.bandwidth import LinkBudget

LINK_PERIOD_S = 1.0  # [s of the flight's clock] between /link records


def _rate(now: int | None, before: int | None, dt: float) -> float | None:
    if now is None or before is None or dt <= 0.0:
        return None
    return (now - before) / dt


def _share(rate: float | None, capacity: float | None) -> float | None:
    return None if rate is None or capacity is None or capacity <= 0.0 else rate / capacity


ModeState = tuple[str | None, bool | None]  # the autopilot's reported mode name, armed


def radio_figures(r: RadioStatus | None) -> RadioFigures | None:
    if r is None:
        return None
    return RadioFigures(
        age_s=r.age_s, rssi=r.rssi, remrssi=r.remrssi, txbuf=r.txbuf, noise=r.noise,
        remnoise=r.remnoise, rxerrors=r.rxerrors, fixed=r.fixed,
    )  # fmt: skip


def figures(
    cur: LinkTraffic,
    prev: LinkTraffic | None,
    dt: float,
    budget: LinkBudget | None,
    state: ModeState = (None, None),
) -> LinkFigures:
    """One vehicle's figures; the rates over `dt` seconds since `prev` (None: counters from zero,
    the link's state when it was made, before the flight's TaskGroup ran it)."""
    p = prev or LinkTraffic(cur.vehicle_id, cur.url, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    cap = None if budget is None else budget.capacity_bytes_per_s
    tx = _rate(cur.tx_bytes, p.tx_bytes, dt)
    rx = _rate(cur.rx_bytes, p.rx_bytes, dt)
    return LinkFigures(
        vehicle=cur.vehicle_id,
        url=cur.url,
        mode=state[0],
        armed=state[1],
        rx_packets=cur.rx_packets,
        rx_bad=cur.rx_bad,
        rx_lost=cur.rx_lost,
        tx_setpoints=cur.tx_setpoints,
        tx_bytes=cur.tx_bytes,
        rx_bytes=cur.rx_bytes,
        tx_dropped_queue=cur.tx_dropped_queue,
        queue_bytes=cur.queue_bytes,
        connects=cur.connects,
        disconnects=cur.disconnects,
        tx_bytes_per_s=tx,
        rx_bytes_per_s=rx,
        setpoints_per_s=_rate(cur.tx_setpoints, p.tx_setpoints, dt),
        rx_lost_per_s=_rate(cur.rx_lost, p.rx_lost, dt),
        tx_dropped_per_s=_rate(cur.tx_dropped_queue, p.tx_dropped_queue, dt),
        capacity_bytes_per_s=cap,
        tx_share=_share(tx, cap),
        rx_share=_share(rx, cap),
        max_share=0.8 if budget is None else budget.max_share,
        radio=radio_figures(cur.radio),
    )


class LinkMeter:
    """Keeps the previous sample; `sample` gives the /link record and keeps it as `latest` (the
    dashboard's snapshot shows it)."""

    def __init__(self, budgets: Sequence[LinkBudget], t_start: float = 0.0) -> None:
        self._budgets = {b.vehicle_id: b for b in budgets}
        self._t_prev = t_start
        self._prev: tuple[LinkTraffic, LinkTraffic] | None = None
        self.latest: LinkRecord | None = None

    def due(self, t: float) -> bool:
        return t - self._t_prev >= LINK_PERIOD_S - 1e-9

    def sample(
        self,
        t: float,
        traffic: tuple[LinkTraffic, LinkTraffic],
        states: tuple[ModeState, ModeState] = ((None, None), (None, None)),
    ) -> LinkRecord:
        """`states`: each autopilot's mode and armed flag as it reported them (the Foxglove
        layout's mode panel reads them at this record's 1 Hz; every change is also an event)."""
        dt = t - self._t_prev
        prev = self._prev
        figs = tuple(
            figures(
                cur,
                None if prev is None else prev[k],
                dt,
                self._budgets.get(cur.vehicle_id),
                states[k],
            )
            for k, cur in enumerate(traffic)
        )
        window = round(dt, 4) if dt > 0.0 else None
        rec = LinkRecord(t=round(t, 4), window_s=window, links=(figs[0], figs[1]))
        self._t_prev, self._prev, self.latest = t, traffic, rec
        return rec
