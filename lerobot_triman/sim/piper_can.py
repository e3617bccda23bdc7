"""A simulated AgileX Piper arm that speaks the Piper CAN protocol on a python-can `virtual` channel.

It implements the part of the protocol piper_sdk uses, so the real SDK (and every line of the robot class above
it) runs unchanged against it:

| id | direction | payload (big-endian) |
|---|---|---|
| 0x150 | command | motion control 1: emergency stop (0x01 stop, 0x02 resume: cuts power, the arm falls) |
| 0x151 | command | motion control 2: ctrl mode (0x01 CAN), move mode, speed %, MIT mode |
| 0x155-0x157 | command | joint targets J1..J6, int32 pairs, 0.001 deg |
| 0x159 | command | gripper: int32 opening 0.001 mm, uint16 effort 0.001 N·m, uint8 code (bit 0 enable) |
| 0x470 | command | master/slave config: 0xFA leader (teaching), 0xFC follower |
| 0x471 | command | motor enable: motor (7 = all), 0x02 enable / 0x01 disable |
| 0x472 | query | motor limits -> 0x473: motor, int16 max / min angle 0.1 deg, uint16 max speed 0.001 rad/s |
| 0x4AF | query | firmware -> 0x4AF frames holding "S-V1.6-3" |
| 0x2A1 | feedback | status: ctrl mode, arm status, move mode, teach, motion status, trajectory, uint16 error bits |
| 0x2A5-0x2A7 | feedback | joint positions, int32 pairs, 0.001 deg (200 Hz) |
| 0x2A8 | feedback | gripper: int32 0.001 mm, int16 effort, uint8 status (bit 6 enabled) |
| 0x261-0x266 | feedback | driver low speed: uint16 voltage, int16 / int8 temperatures, uint8 status (bit 6 enabled) |

In teaching (leader) mode the arm also broadcasts its pose as joint and gripper commands (0x155-0x157, 0x159),
as a Piper leader does; `hand_guide` moves it as an operator's hand would.

Dynamics: each joint follows its target with a first-order lag (time constant `time_constant_s`) capped at the
commanded speed (speed % of `max_speed_deg_s`). Fault injection for tests: `stop_feedback`, `refuse_enable`,
`set_error`, `set_teaching_mode`.
"""

import contextlib
import struct
import threading
import time
from dataclasses import dataclass, field

import can
import numpy as np

from lerobot_triman.piper_spec import JOINTS, LIMITS, REST_POSE

FIRMWARE = b"S-V1.6-3"
CTRL_STANDBY, CTRL_CAN, CTRL_LINKAGE_TEACHING = 0x00, 0x01, 0x06
ENABLED_BIT = 1 << 6


@dataclass
class PiperArmState:
    """Everything the simulated arm is; read by cameras and task worlds. Angles in deg, opening in mm."""

    joints_deg: np.ndarray = field(default_factory=lambda: np.array([REST_POSE[j] for j in JOINTS]))
    gripper_mm: float = REST_POSE["gripper.pos"]
    target_deg: np.ndarray | None = None
    target_gripper_mm: float | None = None
    enabled: bool = False
    ctrl_mode: int = CTRL_STANDBY
    move_mode: int = 0x01
    speed_percent: int = 0
    error_code: int = 0
    power_cuts: int = 0  # times a resume/reset frame cut motor power (the real arm would drop)


class PiperCanSimulator:
    """One simulated Piper arm on one virtual CAN channel, stepped by its own thread at `rate_hz`."""

    def __init__(
        self,
        channel: str,
        *,
        rate_hz: float = 200.0,
        max_speed_deg_s: float = 180.0,
        gripper_speed_mm_s: float = 100.0,
        time_constant_s: float = 0.04,
        initial_joints_deg=None,
    ):
        self.channel = channel
        self.rate_hz = rate_hz
        self.max_speed_deg_s = max_speed_deg_s
        self.gripper_speed_mm_s = gripper_speed_mm_s
        self.time_constant_s = time_constant_s
        self.state = PiperArmState()
        if initial_joints_deg is not None:
            self.state.joints_deg = np.asarray(initial_joints_deg, dtype=np.float64).copy()
        self.received: list[int] = []  # arbitration ids of every command received, in order
        self.feedback = True
        self.refuse_enable = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._bus: can.BusABC | None = None

    # Lifecycle -------------------------------------------------------------------------------------------------
    def start(self) -> "PiperCanSimulator":
        self._bus = can.Bus(interface="virtual", channel=self.channel, receive_own_messages=False)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"piper-sim-{self.channel}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    # Fault injection -------------------------------------------------------------------------------------------
    def stop_feedback(self) -> None:
        self.feedback = False

    def resume_feedback(self) -> None:
        self.feedback = True

    def set_error(self, code: int) -> None:
        with self._lock:
            self.state.error_code = code

    def set_teaching_mode(self, on: bool = True) -> None:
        with self._lock:
            self.state.ctrl_mode = CTRL_LINKAGE_TEACHING if on else CTRL_STANDBY

    def hand_guide(self, joints_deg, gripper_mm: float) -> None:
        """Move the arm by hand, as an operator moves a leader in teaching mode."""
        with self._lock:
            self.state.joints_deg = np.asarray(joints_deg, dtype=np.float64).copy()
            self.state.gripper_mm = float(gripper_mm)

    def snapshot(self) -> tuple[np.ndarray, float]:
        with self._lock:
            return self.state.joints_deg.copy(), self.state.gripper_mm

    # The loop --------------------------------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_tick, tick = time.perf_counter(), 0
        while not self._stop.is_set():
            while (msg := self._bus.recv(timeout=0)) is not None:
                self._handle(msg)
            with self._lock:
                self._step(period)
                frames = self._feedback_frames(low_speed=tick % 4 == 0) if self.feedback else []
            for arbitration_id, data in frames:
                self._send(arbitration_id, data)
            tick += 1
            next_tick += period
            delay = next_tick - time.perf_counter()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_tick = time.perf_counter()

    def _send(self, arbitration_id: int, data: bytes) -> None:
        with contextlib.suppress(can.CanError, AttributeError):  # shut down meanwhile
            self._bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))

    def _step(self, dt: float) -> None:
        s = self.state
        if not (s.enabled and s.ctrl_mode == CTRL_CAN and s.error_code == 0):
            return
        cap = self.max_speed_deg_s * max(s.speed_percent, 1) / 100 * dt
        if s.target_deg is not None:
            move = (s.target_deg - s.joints_deg) * (1 - np.exp(-dt / self.time_constant_s))
            s.joints_deg = s.joints_deg + np.clip(move, -cap, cap)
        if s.target_gripper_mm is not None:
            move = (s.target_gripper_mm - s.gripper_mm) * (1 - np.exp(-dt / self.time_constant_s))
            s.gripper_mm += float(np.clip(move, -self.gripper_speed_mm_s * dt, self.gripper_speed_mm_s * dt))

    def _feedback_frames(self, low_speed: bool) -> list[tuple[int, bytes]]:
        s = self.state
        milli = np.round(s.joints_deg * 1000).astype(np.int64)
        moving = s.target_deg is not None and bool(np.any(np.abs(s.target_deg - s.joints_deg) > 0.05))
        status = 0x00 if s.error_code == 0 else 0x08
        frames = [
            (0x2A1, struct.pack(">BBBBBBH", s.ctrl_mode, status, s.move_mode, 0, int(moving), 0, s.error_code)),
            (0x2A5, struct.pack(">ii", milli[0], milli[1])),
            (0x2A6, struct.pack(">ii", milli[2], milli[3])),
            (0x2A7, struct.pack(">ii", milli[4], milli[5])),
            (0x2A8, struct.pack(">ihBB", round(s.gripper_mm * 1000), 0, ENABLED_BIT if s.enabled else 0, 0)),
        ]
        if s.ctrl_mode == CTRL_LINKAGE_TEACHING:  # a leader broadcasts the commands a follower would take
            frames += [
                (0x155, struct.pack(">ii", milli[0], milli[1])),
                (0x156, struct.pack(">ii", milli[2], milli[3])),
                (0x157, struct.pack(">ii", milli[4], milli[5])),
                (0x159, struct.pack(">iHBB", round(s.gripper_mm * 1000), 1000, 0x01, 0)),
            ]
        if low_speed:
            foc = ENABLED_BIT if s.enabled else 0
            frames += [(0x261 + i, struct.pack(">HhbBH", 240, 30, 30, foc, 100)) for i in range(6)]
        return frames

    def _handle(self, msg: can.Message) -> None:
        cid, data = msg.arbitration_id, bytes(msg.data).ljust(8, b"\0")
        self.received.append(cid)
        with self._lock:
            s = self.state
            if cid == 0x150 and data[0] in (0x01, 0x02):  # e-stop, or resume (which cuts power)
                s.target_deg = None
                if data[0] == 0x02:
                    s.enabled, s.power_cuts = False, s.power_cuts + 1
            elif cid == 0x151:
                if s.ctrl_mode != CTRL_LINKAGE_TEACHING:
                    s.ctrl_mode = data[0]
                s.move_mode, s.speed_percent = data[1], min(data[2], 100)
            elif cid in (0x155, 0x156, 0x157):
                if s.target_deg is None:
                    s.target_deg = s.joints_deg.copy()
                first = 2 * (cid - 0x155)
                s.target_deg[first : first + 2] = np.array(struct.unpack(">ii", data)) / 1000
            elif cid == 0x159:
                opening, _effort, code, _zero = struct.unpack(">iHBB", data)
                if code & 0x01:
                    s.target_gripper_mm = opening / 1000
            elif cid == 0x470 and data[0] in (0xFA, 0xFC):
                s.ctrl_mode = CTRL_LINKAGE_TEACHING if data[0] == 0xFA else CTRL_STANDBY
            elif cid == 0x471:
                enable = data[1] == 0x02
                if not (enable and self.refuse_enable):
                    s.enabled = enable
            elif cid == 0x472 and data[1] == 0x01:
                motor = data[0]
                low, high = LIMITS[JOINTS[motor - 1]]
                reply = struct.pack(">BhhH", motor, round(high * 10), round(low * 10), 3000).ljust(8, b"\0")
                self._send(0x473, reply)
            elif cid == 0x4AF:
                self._send(0x4AF, FIRMWARE)
