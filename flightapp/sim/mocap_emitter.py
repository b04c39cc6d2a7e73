"""SITL mocap emitter: UDP datagrams in the wire format of flightapp.mocap.wire (docs/mocap-wire.md).

It samples body poses through a callable (it does not own the World), at a fixed rate on the
injected Clock, and models a real tracker's imperfections: Gaussian position noise, small random
rotations, a capture-to-send latency with jitter, whole-frame dropouts, and per-body faults (drop =
reported not tracked, freeze = stuck at the last pose, delay = pose from `seconds` ago).

Timestamps are the capture time on the clock, in microseconds; the latency field is the delay from
capture to transmission of that datagram. All randomness comes from one seeded RNG.

Output: by default the SITL wire format to `target`. `EmitterConfig.output` (or a `sink`) makes it
speak a real system's protocol instead (flightapp.sim.mocap_servers): "vicon" pushes Tracker's UDP
object stream to `target`; "qtm" and "natnet" run a QTM RT / Motive NatNet server bound at `target`
(port 0: OS-chosen, see `emitter.sink.port` / `.command_port` once running), so SITL flights decode
the stream with the same adapter code as real flights.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import random
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from flightapp.clock import Clock
from flightapp.mocap.wire import (
    MAX_BODIES,
    MocapFrame,
    RigidBodyPose,
    WireConvention,
)
from flightapp.sim.mocap_servers.base import FORMATS, FrameSink, make_sink

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
MAX_RATE_HZ = 500.0


class PoseLike(Protocol):
    """What the pose source returns per body (flightapp.sim.physics.BodyPose fits)."""

    @property
    def name(self) -> str: ...
    @property
    def position(self) -> Vec3: ...
    @property
    def quaternion(self) -> Quat: ...


PoseSource = Callable[[], Sequence[PoseLike]]


@dataclass(frozen=True, slots=True)
class EmitterConfig:
    rate_hz: float = 100.0
    position_noise_std_m: float = 0.0  # per axis
    orientation_noise_std_rad: float = 0.0  # per axis of a small body-frame rotation vector
    latency_s: float = 0.0  # capture -> send
    jitter_std_s: float = 0.0  # Gaussian on the latency, clipped at 0 (frames may reorder)
    dropout_prob: float = 0.0  # probability a whole frame is not sent
    convention: WireConvention = field(default_factory=WireConvention)
    seed: int = 0
    history_s: float = 2.0  # pose history kept for delay faults
    first_id: int = 1  # body k of the source gets id first_id + k
    output: str = "sitl"  # sitl | qtm | natnet | vicon (flightapp.sim.mocap_servers)

    def __post_init__(self) -> None:
        if self.output not in FORMATS:
            raise ValueError(f"output must be one of {', '.join(FORMATS)}, got {self.output!r}")
        if not 0.0 < self.rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"rate_hz must be in (0, {MAX_RATE_HZ}], got {self.rate_hz}")
        if not 0.0 <= self.dropout_prob <= 1.0:
            raise ValueError("dropout_prob must be in [0, 1]")
        for name in (
            "position_noise_std_m",
            "orientation_noise_std_rad",
            "latency_s",
            "jitter_std_s",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")


@dataclass(frozen=True, slots=True)
class EmitterStats:
    captured: int
    sent: int
    dropped: int


class MocapEmitter:
    """Sends mocap frames to `target` (host, port) at config.rate_hz on `clock`."""

    def __init__(
        self,
        source: PoseSource,
        target: tuple[str, int],
        clock: Clock,
        config: EmitterConfig | None = None,
        sink: FrameSink | None = None,
    ) -> None:
        self._source = source
        self._target = target
        self._clock = clock
        self.cfg = config or EmitterConfig()
        self._rng = random.Random(self.cfg.seed)
        self._dropped_bodies: set[int] = set()
        self._frozen: dict[int, tuple[Vec3, Quat]] = {}
        self._freeze_pending: set[int] = set()
        self._delay: dict[int, float] = {}
        self._extra_latency_s = 0.0  # stream-wide faults, on top of the configured latency
        self._extra_jitter_s = 0.0
        self._history: deque[tuple[float, list[tuple[Vec3, Quat]]]] = deque()
        self._captured = 0
        self._sent = 0
        self._dropped = 0
        self._queue: list[tuple[float, int, MocapFrame]] = []
        self.sink: FrameSink | None = sink

    # ---------------------------------------------------------------- fault hooks
    def drop_body(self, body_id: int, on: bool = True) -> None:
        """Report the body as not tracked (valid flag cleared) until cleared."""
        (self._dropped_bodies.add if on else self._dropped_bodies.discard)(body_id)

    def freeze_body(self, body_id: int, on: bool = True) -> None:
        """Keep reporting the body's current pose (valid) until cleared: a stuck tracker."""
        if on:
            self._freeze_pending.add(body_id)
        else:
            self._freeze_pending.discard(body_id)
            self._frozen.pop(body_id, None)

    def delay_body(self, body_id: int, seconds: float) -> None:
        """Report the body's pose from `seconds` ago (0 clears); bounded by config.history_s."""
        if seconds <= 0:
            self._delay.pop(body_id, None)
        else:
            self._delay[body_id] = min(seconds, self.cfg.history_s)

    def degrade_stream(self, latency_s: float = 0.0, jitter_std_s: float = 0.0) -> None:
        """Every frame sent `latency_s` later, with `jitter_std_s` more jitter (0, 0 clears):
        a congested network or an overloaded mocap PC. Frames already queued keep their times."""
        self._extra_latency_s = latency_s
        self._extra_jitter_s = jitter_std_s

    def clear_faults(self) -> None:
        self._extra_latency_s = 0.0
        self._extra_jitter_s = 0.0
        self._dropped_bodies.clear()
        self._frozen.clear()
        self._freeze_pending.clear()
        self._delay.clear()

    @property
    def stats(self) -> EmitterStats:
        return EmitterStats(self._captured, self._sent, self._dropped)

    # ---------------------------------------------------------------- frames
    def capture(self, t: float) -> MocapFrame:
        """Sample the source at clock time t and build the (noisy, faulted) world-frame frame."""
        cfg = self.cfg
        poses = self._source()
        if len(poses) > MAX_BODIES:
            raise ValueError(f"{len(poses)} bodies > {MAX_BODIES}")
        now = [(tuple(p.position), tuple(p.quaternion)) for p in poses]
        self._history.append((t, now))  # type: ignore[arg-type]
        while self._history and self._history[0][0] < t - cfg.history_s:
            self._history.popleft()
        g = self._rng.gauss
        bodies = []
        for k, pose in enumerate(poses):
            bid = cfg.first_id + k
            pos: Vec3 = now[k][0]  # type: ignore[assignment]
            q: Quat = now[k][1]  # type: ignore[assignment]
            if bid in self._delay:
                pos, q = self._past(t - self._delay[bid], k)
            if bid in self._freeze_pending:
                self._freeze_pending.discard(bid)
                self._frozen[bid] = (pos, q)
            if bid in self._frozen:
                pos, q = self._frozen[bid]
            else:
                if cfg.position_noise_std_m > 0:
                    s = cfg.position_noise_std_m
                    pos = (pos[0] + g(0.0, s), pos[1] + g(0.0, s), pos[2] + g(0.0, s))
                if cfg.orientation_noise_std_rad > 0:
                    s = cfg.orientation_noise_std_rad
                    q = _perturb(q, (g(0.0, s), g(0.0, s), g(0.0, s)))
            valid = bid not in self._dropped_bodies
            if not valid:
                pos, q = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
            bodies.append(RigidBodyPose(bid, pose.name, pos, _unit(q), valid))
        frame = MocapFrame(
            frame_number=self._captured,
            timestamp_us=round(t * 1e6),
            latency_us=0,
            bodies=tuple(bodies),
            convention=cfg.convention,
        )
        self._captured += 1
        return frame

    def _past(self, t: float, k: int) -> tuple[Vec3, Quat]:
        best = self._history[0]
        for entry in self._history:
            if entry[0] <= t + 1e-9:
                best = entry
            else:
                break
        return best[1][k]

    # ---------------------------------------------------------------- the loop
    async def run(self, duration: float | None = None) -> EmitterStats:
        """Emit until cancelled (or for `duration` seconds of clock time)."""
        if self.sink is None:
            names = [p.name for p in self._source()]
            self.sink = make_sink(self.cfg.output, self._target, names)
        sink = self.sink
        await sink.start()
        try:
            await self._loop(sink, duration)
        finally:
            await sink.close()
        return self.stats

    async def _loop(self, sink: FrameSink, duration: float | None) -> None:
        cfg = self.cfg
        period = 1.0 / cfg.rate_hz
        t0 = self._clock.now()
        t_end = math.inf if duration is None else t0 + duration
        k = 0
        seq = 0
        while True:
            t_cap = t0 + k * period
            if t_cap >= t_end and not self._queue:
                return
            # send everything due before the next capture
            while self._queue and (self._queue[0][0] <= t_cap or t_cap >= t_end):
                t_send, _, frame = self._queue[0]
                await self._clock.sleep_until(t_send)
                heapq.heappop(self._queue)
                with contextlib.suppress(OSError):  # e.g. ICMP port unreachable on loopback
                    sink.send(frame)
                    self._sent += 1
            if t_cap >= t_end:
                continue
            await self._clock.sleep_until(t_cap)
            frame = self.capture(t_cap)
            k += 1
            if cfg.dropout_prob > 0 and self._rng.random() < cfg.dropout_prob:
                self._dropped += 1
                continue
            delay = cfg.latency_s + self._extra_latency_s
            jitter = cfg.jitter_std_s + self._extra_jitter_s
            if jitter > 0:
                delay = max(0.0, delay + self._rng.gauss(0.0, jitter))
            frame = MocapFrame(
                frame.frame_number,
                frame.timestamp_us,
                round(delay * 1e6),
                frame.bodies,
                frame.convention,
            )
            heapq.heappush(self._queue, (t_cap + delay, seq, frame))
            seq += 1


def _unit(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _perturb(q: Quat, rv: Vec3) -> Quat:
    """q (x) exp(rv/2): a body-frame rotation by the rotation vector rv."""
    th = math.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2])
    if th < 1e-12:
        return q
    s = math.sin(th / 2) / th
    dw, dx, dy, dz = math.cos(th / 2), rv[0] * s, rv[1] * s, rv[2] * s
    w, x, y, z = q
    return (
        w * dw - x * dx - y * dy - z * dz,
        w * dx + x * dw + y * dz - z * dy,
        w * dy - x * dz + y * dw + z * dx,
        w * dz + x * dy - y * dx + z * dw,
    )
