"""What arrived on a Piper's CAN bus, and when: freshness per frame, measured apart from piper_sdk's parsing.

piper_sdk keeps the latest value of each message, but not which of the three joint frames (0x2A5-0x2A7: J1-J2,
J3-J4, J5-J6) are fresh, and it stores the six 0x473 limit replies in one reused object (piper_sdk 0.6.2, so
every motor reads as the last reply). `FrameLog` taps the SDK's receive callback and keeps, per arbitration id,
when its latest frame arrived (`Message.timestamp`: the kernel's receive time on socketcan, the wire time on the
simulator's link), and the raw 0x473 replies per motor.

piper_sdk silently drops a joint frame with a value beyond 3,000,000 (0.001 deg: 3000 deg, though its comment
says 300) and a gripper frame beyond 150,000 (0.001 mm), after the frame arrived: its getters then keep the old
values (zeros, before the first good frame). Such a frame is not counted as arrived, so nothing reads a value the
SDK never decoded as fresh; it is kept in `dropped` (arrival time and raw values) for the error message.

On socketcan piper_sdk opens its sockets without local loopback, so a process never sees its own frames: a
command frame (0x151, 0x155-0x159) that arrives was sent by another node on the bus, a leader or another program.
"""

import math
import select
import struct
import time

STATUS_FRAME = 0x2A1
JOINT_FRAMES = (0x2A5, 0x2A6, 0x2A7)  # joint feedback: J1-J2, J3-J4, J5-J6
GRIPPER_FRAME = 0x2A8
FEEDBACK_FRAMES = (*JOINT_FRAMES, GRIPPER_FRAME)
DRIVER_FRAMES = tuple(range(0x261, 0x267))  # each joint driver's status, at a lower rate
JOINT_COMMANDS = (0x155, 0x156, 0x157)
GRIPPER_COMMAND = 0x159
MOTION_CONTROL = 0x151
COMMAND_FRAMES = (MOTION_CONTROL, *JOINT_COMMANDS, GRIPPER_COMMAND)  # what a leader sends, and a driver
LIMIT_REPLY = 0x473  # motor, max / min angle (0.1 deg), max joint speed (raw, unit disputed)
# Frames the driver never reads: end pose (0x2A2-0x2A4) and high-speed driver info (0x251-0x256), 9 of a Piper's
# 16 frames per 5 ms. They are not handed to piper_sdk's parser (about 40 us a frame in Python), so its getters
# for them stay empty; their arrival is still logged.
UNREAD_FRAMES = frozenset((0x2A2, 0x2A3, 0x2A4, *range(0x251, 0x257)))
CATCH_UP_S = 1.0  # longest wait for this process to read frames that have already arrived
SDK_JOINT_LIMIT = 3_000_000  # 0.001 deg: piper_sdk drops a joint frame holding a value beyond this
SDK_GRIPPER_LIMIT = 150_000  # 0.001 mm: and a gripper frame beyond this


def sdk_drops(arbitration_id: int, data: bytes) -> tuple[int, ...] | None:
    """The raw values of a joint or gripper feedback frame that piper_sdk's abnormal-data filter drops, else None."""
    data = bytes(data)
    if arbitration_id in JOINT_FRAMES and len(data) >= 8:
        values = struct.unpack(">ii", data[:8])
        return values if max(abs(v) for v in values) > SDK_JOINT_LIMIT else None
    if arbitration_id == GRIPPER_FRAME and len(data) >= 4:
        (value,) = struct.unpack(">i", data[:4])
        return (value,) if abs(value) > SDK_GRIPPER_LIMIT else None
    return None


class ReaderBehind(RuntimeError):
    """This process reads the bus so late that it does not catch up; `age_s` is how old its latest frame is."""

    def __init__(self, age_s: float):
        super().__init__(f"frames read {age_s:.3f} s late")
        self.age_s = age_s


class FrameLog:
    """Arrival times per frame id, and the raw limit replies, of one piper_sdk interface (hooked before
    `ConnectPort`)."""

    def __init__(self, sdk):
        self.arrival: dict[int, float] = {}
        self.latest = 0.0  # arrival of the latest frame of any id
        self.max_speed_raw: dict[int, int] = {}  # motor 1..6 -> 0x473 max joint speed as sent
        self.angle_limits_raw: dict[int, tuple[int, int]] = {}  # motor 1..6 -> 0x473 (min, max), 0.1 deg
        self.dropped: dict[int, tuple[float, tuple[int, ...]]] = {}  # id -> (arrival, raw values) piper_sdk dropped
        port = sdk.GetCanBus()
        self._bus = port.recv_bus  # piper_sdk 0.6 reads and writes on separate buses
        parse = getattr(port.callback_function, "parse", port.callback_function)  # piper_sdk reuses its interface

        def on_frame(msg):
            if msg.arbitration_id not in UNREAD_FRAMES:
                parse(msg)  # first: a frame counted as arrived has its values in the SDK's getters
            if (values := sdk_drops(msg.arbitration_id, msg.data)) is not None:
                self.dropped[msg.arbitration_id] = (msg.timestamp, values)
            else:
                self.arrival[msg.arbitration_id] = msg.timestamp
            self.latest = msg.timestamp
            if msg.arbitration_id == LIMIT_REPLY and len(msg.data) >= 7:
                motor, high, low, speed = struct.unpack(">BhhH", bytes(msg.data[:7]))
                self.max_speed_raw[motor] = speed
                self.angle_limits_raw[motor] = (low, high)

        on_frame.parse = parse
        port.callback_function = on_frame

    def age_s(self, ids, at: float | None = None) -> float:
        """How old the stalest of these frames is (s) at time `at` (default now); inf if one never arrived."""
        oldest = min(self.arrival.get(i, 0.0) for i in ids)
        return (time.time() if at is None else at) - oldest if oldest else math.inf

    def since(self, ids, stamp: float) -> bool:
        """Every one of `ids` has arrived after `stamp` (s, `time.time()`'s clock)."""
        return all(self.arrival.get(i, 0.0) > stamp for i in ids)

    def missing(self, ids, max_age_s: float) -> list[int]:
        """The ids whose latest frame is older than `max_age_s`, or never came."""
        now = time.time()
        return [i for i in ids if now - self.arrival.get(i, -math.inf) > max_age_s]

    def lagging(self, ids, max_gap_s: float) -> list[int]:
        """The ids whose latest frame is more than `max_gap_s` older than the newest of them: the frames that
        stopped while the others went on (empty when all stopped together, or none did)."""
        newest = max(self.arrival.get(i, 0.0) for i in ids)
        return [i for i in ids if newest - self.arrival.get(i, -math.inf) > max_gap_s]

    def backlog(self) -> bool:
        """Frames wait in the receive queue (the SDK's reader thread is behind)."""
        if hasattr(self._bus, "pending"):  # the simulator's link also holds the rest of a packet
            return self._bus.pending()
        try:
            return bool(select.select([self._bus.fileno()], [], [], 0)[0])
        except (NotImplementedError, OSError, ValueError):
            return False

    def await_fresh(self, ids, max_age_s: float, timeout_s: float) -> float:
        """How old the stalest of `ids` was when asked, once this process has read what had arrived by then.

        A busy process (a long GIL hold in LeRobot's save_episode, a loaded machine) leaves frames queued for the
        SDK's reader thread, so the frames it has parsed look old although the arm sent them on time: wait while
        the reader works through the queue, until it has read a frame that arrived after the moment of asking,
        up to CATCH_UP_S (then raise ReaderBehind). Once it has caught up (or nothing is queued), wait up to
        `timeout_s` more for `ids` to arrive; a node or frame that stays silent returns its age now. A queue that
        overflowed while the process was busy (socketcan loses what arrives while it is full) holds only frames
        from before the moment of asking: read through, it is empty until the node's next frame."""
        asked, start = time.time(), time.monotonic()
        current_since = None  # when the reader was first found to have read all that had arrived
        while (age := self.age_s(ids, at=asked)) > max_age_s:
            now = time.monotonic()
            if self.latest >= asked or not self.backlog():
                if current_since is None:
                    current_since = now
                if now - current_since > timeout_s:
                    return self.age_s(ids)
            elif now - start > CATCH_UP_S:
                raise ReaderBehind(asked - self.latest)
            time.sleep(0.001)  # lets the SDK's reader thread take the GIL
        return max(age, 0.0)
