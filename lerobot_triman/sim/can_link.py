"""A CAN bus between processes: python-can interface `triman_sim` over a Unix SEQPACKET socket.

python-can's `virtual` bus connects only threads of one process, and kernel `vcan` needs a module this kind of
machine may not have. The simulator (`lerobot_triman.sim.server`) listens on one socket per simulated CAN
channel; every bus that connects to it is a node on that channel: a frame one node sends reaches every other
node and the simulated arm, as on a real bus (and as socketcan's local loopback does). The channel name is the
socket's path, so piper_sdk's `CreateCanBus(path, bustype="triman_sim")` opens it.

Each frame travels as one packet: the time it was put on the wire (`time.time()`, s), the identifier, the data
length and 8 data bytes. The receiver keeps the sender's time as `Message.timestamp`, as socketcan keeps the
kernel's arrival time: how old a frame is does not depend on when a busy process gets round to reading it.
"""

import contextlib
import select
import socket
import struct
import time

import can

PACKET = struct.Struct("<dIB8s")  # wire time (s), arbitration id, dlc, data


def pack(arbitration_id: int, data: bytes, stamp: float | None = None) -> bytes:
    return PACKET.pack(time.time() if stamp is None else stamp, arbitration_id, len(data), bytes(data))


def unpack(packet: bytes) -> tuple[float, int, bytes]:
    stamp, arbitration_id, dlc, data = PACKET.unpack(packet)
    return stamp, arbitration_id, data[:dlc]


class SimLinkBus(can.BusABC):
    """A node on a simulated CAN channel (`channel` = the simulator's socket path)."""

    def __init__(self, channel: str, **kwargs):
        self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._socket.connect(channel)
        except OSError as exc:
            self._socket.close()
            raise can.CanInitializationError(f"no simulated CAN channel at {channel}: {exc}") from exc
        self.channel_info = f"triman_sim {channel}"
        super().__init__(channel, **kwargs)

    def fileno(self) -> int:
        return self._socket.fileno()

    def pending(self) -> bool:
        """True when frames wait to be read."""
        return bool(select.select([self._socket], [], [], 0)[0])

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not select.select([self._socket], [], [], timeout)[0]:
            return None, False
        try:
            packet = self._socket.recv(PACKET.size)
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: {exc}") from exc
        if not packet:
            raise can.CanOperationError(f"{self.channel_info}: the simulator closed the channel")
        stamp, arbitration_id, data = unpack(packet)
        return can.Message(timestamp=stamp, arbitration_id=arbitration_id, data=data, is_extended_id=False), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self._socket.send(pack(msg.arbitration_id, bytes(msg.data)))
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: {exc}") from exc

    def shutdown(self) -> None:
        super().shutdown()
        with contextlib.suppress(OSError):
            self._socket.shutdown(socket.SHUT_RDWR)  # wakes a reader blocked in recv()
        self._socket.close()
