"""Vicon Tracker's UDP object stream, as Tracker pushes it (flightapp.mocap.vicon has the layout)."""

from __future__ import annotations

from collections.abc import Sequence

from flightapp.mocap.conventions import Mat3, SourceConvention, quat_to_matrix
from flightapp.mocap.vicon import encode_packet
from flightapp.mocap.wire import MocapFrame
from flightapp.sim.mocap_servers.base import UdpSender


class ViconTrackerSink:
    """Pushes each frame to `target` as Tracker does: objects in a fixed order, at most
    `items_per_packet` per datagram (several datagrams with the same frame number beyond that)."""

    def __init__(
        self,
        target: tuple[str, int],
        body_names: Sequence[str] = (),
        convention: SourceConvention | None = None,
        items_per_packet: int = 255,
    ) -> None:
        self.target = target
        self.names = list(body_names)
        self.conv = convention or SourceConvention(unit="mm")
        self.items_per_packet = max(1, min(255, items_per_packet))
        self._udp = UdpSender()
        self.frames = 0

    async def start(self) -> None:
        await self._udp.start()

    def encode(self, frame: MocapFrame) -> list[bytes]:
        if not self.names:
            self.names = [b.name for b in frame.bodies]
        by_name = {b.name: b for b in frame.bodies}
        objects: list[tuple[str, tuple[float, float, float], Mat3 | None]] = []
        for n in self.names:
            b = by_name.get(n)
            if b is None or not b.valid:
                objects.append((n, (0.0, 0.0, 0.0), None))
                continue
            p = self.conv.position_from_world(b.position)
            r = self.conv.rotation_from_world(quat_to_matrix(b.quaternion))
            objects.append((n, p, r))
        k = self.items_per_packet
        return [
            encode_packet(frame.frame_number, objects[i : i + k])
            for i in range(0, max(1, len(objects)), k)
        ]

    def send(self, frame: MocapFrame) -> None:
        for dgram in self.encode(frame):
            self._udp.sendto(dgram, self.target)
        self.frames += 1

    def inject(self, data: bytes) -> None:
        """Send raw bytes (fault injection: malformed datagrams)."""
        self._udp.sendto(data, self.target)

    async def close(self) -> None:
        self._udp.close()
