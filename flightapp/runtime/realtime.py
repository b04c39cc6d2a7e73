"""Real-time scheduling for a flight (`flightapp fly --rt-priority N`): SCHED_FIFO for the process.

Why: on a shared machine the control loop's tail latency is set by the scheduler, not by the
loop's own work. Under the default policy (SCHED_OTHER) any runnable process can hold the core a
mocap frame arrives on; under SCHED_FIFO the flight's threads run before every normal process.
docs/benchmarks.md shows the effect (p99, skipped frames) at 250 Hz on this project's 2-core
machine.

How: `enter_realtime` sets SCHED_FIFO on the calling thread (Linux: pid 0 of sched_setscheduler is
the caller). Threads started afterwards inherit the policy, so the launcher calls it before the
flight starts any thread (MAVSDK's, the log writer's, asyncio's executor). It refuses rather than
flying without what the operator asked for: the reason names the limit to raise.

Safety net: Linux throttles real-time tasks to `sched_rt_runtime_us` per `sched_rt_period_us`
(default 0.95 s per 1 s), so a runaway loop at SCHED_FIFO cannot take a core away from the rest of
the machine for good; `rt_throttling` reads it so the launcher can log it (and warn if it is off).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

PROC_RT_RUNTIME = Path("/proc/sys/kernel/sched_rt_runtime_us")
PROC_RT_PERIOD = Path("/proc/sys/kernel/sched_rt_period_us")


class RealtimeError(Exception):
    """Real-time scheduling cannot be entered as asked (says why)."""


@dataclass(frozen=True, slots=True)
class RtThrottling:
    runtime_us: int  # -1: no throttling (a runaway real-time task can hold a core)
    period_us: int


def priority_range() -> tuple[int, int]:
    if not hasattr(os, "sched_setscheduler"):
        raise RealtimeError("real-time scheduling (SCHED_FIFO) is not available on this OS")
    return os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)


def check_priority(priority: int) -> None:
    """Raise RealtimeError unless `priority` is a valid SCHED_FIFO priority here."""
    lo, hi = priority_range()
    if not lo <= priority <= hi:
        raise RealtimeError(f"--rt-priority {priority}: out of range (SCHED_FIFO: {lo}..{hi})")


def _rtprio_limit() -> str:
    try:
        import resource

        soft, hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    except (ImportError, AttributeError, OSError):
        return "unknown"
    inf = resource.RLIM_INFINITY
    return f"{'unlimited' if soft == inf else soft} (hard {'unlimited' if hard == inf else hard})"


def enter_realtime(priority: int) -> None:
    """SCHED_FIFO at `priority` for the calling thread and every thread it starts from now on."""
    check_priority(priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise RealtimeError(
            f"--rt-priority {priority}: not permitted: SCHED_FIFO needs CAP_SYS_NICE or an "
            f"RLIMIT_RTPRIO of at least {priority} (this process's: {_rtprio_limit()}; raise it "
            "with `ulimit -r` or an rtprio line in /etc/security/limits.conf)"
        ) from None
    except OSError as exc:
        raise RealtimeError(f"--rt-priority {priority}: sched_setscheduler failed: {exc}") from None


@contextmanager
def sched_fifo(priority: int) -> Iterator[None]:
    """SCHED_FIFO `priority` inside the block (`enter_realtime`), the calling thread's own policy
    put back after it, so that a library caller gets its thread back as it was."""
    before = (os.sched_getscheduler(0), os.sched_getparam(0))
    enter_realtime(priority)
    try:
        yield
    finally:
        os.sched_setscheduler(0, before[0], before[1])


def current_policy() -> tuple[str, int]:
    """(policy name, priority) of the calling thread."""
    pol = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    return names.get(pol, str(pol)), os.sched_getparam(0).sched_priority


def rt_throttling() -> RtThrottling | None:
    """The kernel's real-time throttling (None where /proc does not say)."""
    try:
        return RtThrottling(
            int(PROC_RT_RUNTIME.read_text().strip()), int(PROC_RT_PERIOD.read_text().strip())
        )
    except (OSError, ValueError):
        return None
