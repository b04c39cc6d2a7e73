"""The runtime's instrumentation seam: named stage hooks, injected like the clock.

The runtime calls these at fixed points of its work; the benchmarks (tools/_benchapp.py) pass a
probe that time-stamps them, nothing patches the runtime's names from outside. The default is
`NULL_PROBE`, whose hooks are empty methods: a call to one costs about 40 ns
(docs/benchmarks.md, "The probe's cost", measured with timeit), a dozen per cycle.

Hook order for one mocap frame the control loop takes:
    frame_taken -> frame_estimated -> [cycle_started -> law_done -> setpoint_sent(0) ->
    setpoint_sent(1) -> output_done -> supervised -> record_built] -> frame_done
(the bracket only when a cycle sends; `frame_done` always, with the cycle's result or None when
the control rate skipped the frame). Off the cycle: `watch_started` / `watch_done` around the
sequencer's supervisor tick, `vision_started` / `vision_sent` around each vision send,
`log_batch_started` / `log_batch_done` around a logger batch (in the logger's worker thread),
`flight_started(runtime)` once, when the runtime starts.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from flightapp.mocap.receiver import MocapObservation
    from flightapp.runtime.control import CycleResult


class Probe:
    """The hooks, each a no-op: subclass and override the ones you need."""

    def flight_started(self, runtime: Any) -> None:
        """The runtime's run() began (the benchmarks keep a handle to read its counters)."""

    def frame_taken(self, obs: MocapObservation) -> None:
        """The control loop took the newest frame from the receiver's slot."""

    def frame_estimated(self) -> None:
        """The estimator has this frame (update, and estimate when a cycle runs)."""

    def cycle_started(self) -> None:
        """The cycle will send: the profile's command is next."""

    def law_done(self) -> None:
        """The command and both vehicles' laws and setpoints are computed."""

    def setpoint_sent(self, i: int) -> None:
        """Vehicle i's setpoint is handed to its link."""

    def output_done(self) -> None:
        """The rest of the law's output (tensions, errors) and the statistics."""

    def supervised(self) -> None:
        """The supervisor has seen this cycle."""

    def record_built(self) -> None:
        """The /control record is built and encoded."""

    def frame_done(self, result: CycleResult | None) -> None:
        """The frame is handled: its cycle's result (result.setpoints is None when it sent
        nothing), or None when no cycle ran on it (the control rate is below the mocap rate)."""

    def watch_started(self) -> None:
        """The sequencer's supervisor tick (outside the control loop) begins."""

    def watch_done(self) -> None:
        """... and ends."""

    def vision_started(self) -> None:
        """One vehicle's vision pose is about to be sent."""

    def vision_sent(self) -> None:
        """One vehicle's vision pose is handed to its link."""

    def log_batch_started(self) -> None:
        """The logger's worker thread starts writing a batch."""

    def log_batch_done(self, records: int) -> None:
        """... and wrote `records` records."""


NULL_PROBE = Probe()
