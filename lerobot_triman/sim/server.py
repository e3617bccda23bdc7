"""The simulator process: simulated Pipers on CAN channels, stepped at 200 Hz, in a process of their own.

`python -m lerobot_triman.sim.server DIR CONFIG_JSON` serves, in folder DIR, one `triman_sim` CAN channel per
arm (`DIR/<arm>.can`, see `can_link`) and a control socket (`DIR/control`) through which `SimWorld` in the
robot's process reads the world's state (for cameras and tests) and injects faults. It runs apart from the
robot's process so that a busy recording process (LeRobot's encoder, image writers, the GIL) cannot stall the
arms: like real arms, they keep talking whatever the robot's process is doing. One process holds the whole
world, so arms, cameras and task objects stay one consistent world. It exits when the control connection closes.
"""

import contextlib
import json
import os
import selectors
import socket
import sys
import time

import numpy as np

from .can_link import PACKET, limit_queue, pack, unpack
from .piper_can import SimulatedPiper

RATE_HZ = 200.0
SETTABLE = (
    "feedback",
    "silent_frames",
    "refuse_enable",
    "refuse_disable",
    "error_bits",
    "arm_status",
    "teach_status",
    "ctrl_mode",
    "driver_faults",
    "gripper_faults",
    "gripper_block_mm",
    "collision_levels",
)


class Server:
    def __init__(self, folder: str, config: dict):
        self.folder = folder
        per_arm = config.get("per_arm", {})
        self.arms = {
            name: SimulatedPiper(**{**config.get("arm", {}), **per_arm.get(name, {})}) for name in config["arms"]
        }
        for name in config.get("teaching", []):
            self.arms[name].state.ctrl_mode = 0x06
        self.trace_path = config.get("trace")
        self.trace: dict[str, list] = {name: [] for name in self.arms}
        self.events: list[tuple[float, str, str]] = []
        self.clients: dict[str, list[socket.socket]] = {name: [] for name in self.arms}
        self.selector = selectors.DefaultSelector()
        self.running = True
        for name in self.arms:
            self._listen(os.path.join(folder, f"{name}.can"), ("listen", name))
        self._listen(os.path.join(folder, "control"), ("listen", None))

    def _listen(self, path: str, key) -> None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        sock.bind(path)
        sock.listen()
        self.selector.register(sock, selectors.EVENT_READ, key)

    # Loop ------------------------------------------------------------------------------------------------------
    def run(self) -> None:
        period, tick = 1.0 / RATE_HZ, 0
        next_tick, last = time.perf_counter(), time.time()
        while self.running:
            for key, _ in self.selector.select(max(next_tick - time.perf_counter(), 0.0)):
                self._on_readable(key.fileobj, *key.data)
            now = time.perf_counter()
            if now < next_tick:
                continue
            stamp = time.time()
            self._tick(tick, stamp, min(stamp - last, 4 * period))  # simulated time follows the wall clock
            last, tick = stamp, tick + 1
            next_tick = max(next_tick + period, now - period)
        self._save_trace()

    def _tick(self, tick: int, stamp: float, dt: float) -> None:
        for name, arm in self.arms.items():
            arm.step(dt)
            if frames := arm.feedback(tick):
                self._broadcast(name, b"".join(pack(cid, data, stamp) for cid, data in frames))
            if self.trace_path:
                s = arm.state
                self.trace[name].append([stamp, *s.joints_deg, s.gripper_mm, float(s.enabled)])

    def _broadcast(self, channel: str, packet: bytes, sender: socket.socket | None = None) -> None:
        for client in self.clients[channel]:
            if client is not sender:
                with contextlib.suppress(BlockingIOError, OSError):  # a full receive queue drops, as on CAN
                    client.send(packet)

    def _on_readable(self, sock: socket.socket, kind: str, channel: str | None) -> None:
        if kind == "listen":
            client, _ = sock.accept()
            client.setblocking(False)
            if channel is None:
                self.selector.register(client, selectors.EVENT_READ, ("control", None))
            else:
                limit_queue(client)
                self.clients[channel].append(client)
                self.selector.register(client, selectors.EVENT_READ, ("frames", channel))
            return
        try:
            packet = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            packet = b""
        if not packet:
            self._drop(sock, kind, channel)
        elif kind == "frames":
            _stamp, cid, data, loopback = unpack(packet[: PACKET.size])
            if loopback:  # other nodes see it; piper_sdk's sockets (no local loopback) reach the arm only
                self._broadcast(channel, packet, sender=sock)
            for reply_id, reply in self.arms[channel].handle(cid, data):
                self._broadcast(channel, pack(reply_id, reply))
        else:
            sock.setblocking(True)
            sock.send(json.dumps(self._control(json.loads(packet))).encode())
            sock.setblocking(False)

    def _drop(self, sock: socket.socket, kind: str, channel: str | None) -> None:
        self.selector.unregister(sock)
        sock.close()
        if kind == "frames":
            self.clients[channel].remove(sock)
        else:
            self.running = False  # the robot's process has gone: so does the world

    # Control ---------------------------------------------------------------------------------------------------
    def _control(self, request: dict):
        op, arm = request["op"], self.arms.get(request.get("arm"))
        if op == "snapshot":
            return {name: [*a.state.joints_deg.tolist(), a.state.gripper_mm] for name, a in self.arms.items()}
        if op == "state":
            s = arm.state
            fields = {k: v for k, v in vars(s).items() if not isinstance(v, np.ndarray) and k != "target_gripper_mm"}
            return {
                **fields,
                "enabled": s.enabled,
                "joints_deg": s.joints_deg.tolist(),
                "received": {str(k): v for k, v in arm.received.items()},
            }
        if op == "set":
            if request["field"] not in SETTABLE:
                return {"error": f"unknown field {request['field']}"}
            setattr(arm.state, request["field"], request["value"])
        elif op == "hand_guide":
            arm.hand_guide(request["joints_deg"], request["gripper_mm"])
        elif op == "power_cycle":
            arm.power_cycle()
        elif op == "receive":  # a frame from a node of the test's, as if it came over the wire
            for reply_id, reply in arm.handle(request["id"], bytes(request["data"])):
                self._broadcast(request["arm"], pack(reply_id, reply))
        elif op == "mark":
            self.events.append((time.time(), request["arm"], request["event"]))
        elif op == "stop":
            self.running = False
        return {"ok": True}

    def _save_trace(self) -> None:
        if not self.trace_path:
            return
        arrays = {f"arm_{name}": np.asarray(rows, dtype=np.float64).reshape(-1, 9) for name, rows in self.trace.items()}
        events = np.asarray([(t, arm, event) for t, arm, event in self.events], dtype=object).reshape(-1, 3)
        tmp = f"{self.trace_path}.partial.npz"
        np.savez(tmp, events=events.astype(str), **arrays)
        os.replace(tmp, self.trace_path)


def main() -> None:
    folder, config = sys.argv[1], json.loads(sys.argv[2])
    with contextlib.suppress(OSError):
        os.nice(-10)  # simulated arms stand in for hardware, which the host's load never starves (needs root)
    Server(folder, config).run()


if __name__ == "__main__":
    main()
