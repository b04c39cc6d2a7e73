"""The plan's control-cycle gaps in the summary (issue 14, section 4), on synthetic times."""

from __future__ import annotations

import pytest

from flightapp.runtime.events import LoopGaps


def test_gaps_between_sends_with_a_stall_and_a_pause() -> None:
    g = LoopGaps()
    assert g.summary() is None
    t = 0.0
    for _ in range(200):  # 100 Hz
        g.sent(t)
        t += 0.01
    g.sent(t + 0.15)  # one 160 ms stall
    g.pause()  # e.g. the plan left: the gap to the next send is not the loop's
    g.sent(t + 10.0)
    g.sent(t + 10.05)  # 50 ms
    s = g.summary()
    assert s is not None
    assert s.n == 201
    assert s.median_ms == pytest.approx(10.0)
    assert s.max_ms == pytest.approx(160.0)
    assert (s.over_40ms, s.over_100ms) == (2, 1)
    assert s.as_json()["p99_ms"] == pytest.approx(10.0)
