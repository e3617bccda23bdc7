"""A simulated AgileX Piper arm: the part of the Piper CAN protocol piper_sdk uses, as a state machine.

`handle(id, data)` takes a frame sent to the arm and returns its replies; `step(dt)` advances the motors;
`feedback(tick)` gives the frames the arm broadcasts on a 200 Hz tick. `lerobot_triman.sim.server` puts it on a
CAN channel, so the real SDK (and every line of the robot above it) runs unchanged against it.

| id | direction | payload (big-endian) |
|---|---|---|
| 0x150 | command | motion control 1: emergency stop (0x01 stop, 0x02 resume: cuts power, the arm falls) |
| 0x151 | command | motion control 2: ctrl mode (0x01 CAN), move mode, speed %, MIT mode |
| 0x155-0x157 | command | joint targets J1..J6, int32 pairs, 0.001 deg (obeyed only enabled, in CAN mode) |
| 0x159 | command | gripper: int32 opening 0.001 mm, uint16 effort, uint8 code (0x01 enable and go, 0x00 disable) |
| 0x470 | command | master/slave config: 0xFA leader (teaching), 0xFC follower |
| 0x471 | command | motor enable: motor (7 = all), 0x02 enable / 0x01 disable |
| 0x472 | query | motor limits -> 0x473: motor, int16 max / min angle 0.1 deg, uint16 max speed 0.01 rad/s |
| 0x4AF | query | firmware -> 0x4AF frames holding "S-V1.6-3" (or the `firmware` it boots with) |
| 0x2A1 | 200 Hz | status: ctrl mode, arm status, move mode, teach, motion status, trajectory, uint16 error bits |
| 0x2A2-0x2A4 | 200 Hz | end pose X, Y, Z (0.001 mm), RX, RY, RZ (0.001 deg), int32 pairs, from piper_sdk's kinematics |
| 0x2A5-0x2A7 | 200 Hz | joint positions, int32 pairs, 0.001 deg |
| 0x2A8 | 200 Hz | gripper: int32 0.001 mm, int16 effort, uint8 driver status (bit 6 enabled) |
| 0x251-0x256 | 200 Hz | driver high speed: int16 speed 0.001 rad/s, int16 current 0.001 A, int32 position |
| 0x261-0x266 | 40 Hz | driver low speed: uint16 voltage, int16 / int8 temperatures, uint8 status, uint16 current |

Rates are assumptions: the Piper's documentation gives none; 200 Hz matches what piper_sdk's FPS counter reports
on real arms for the joint frames, and we assume the same for every high-rate frame, a fifth of it for the
low-speed driver frames (about 3,100 frames per second per arm).

Status bits (as piper_sdk decodes them): the error word's bits 0-5 are joint communication faults and bits 8-13
"joint at its angle limit"; a driver status byte's bits are 0 low voltage, 1 motor over-temperature,
2 over-current, 3 driver over-temperature, 4 collision protection, 5 driver error, 6 enabled, 7 stall protection.

A leader (booted with `teaching`, or set with MasterSlaveConfig(0xFA)) sends only control frames, as
`double_piper.MD` 2.1 says: 0x151 (CAN, MOVE J, high follow 0xAD), 0x155-0x157 and 0x159, the pose an operator's
hand gives it; no status, joint, gripper or driver feedback.

Read pessimistically where AgileX is silent: the controller keeps its last joint target across disable (joint
commands in CAN mode load it, enabled or not; only standby, MotionCtrl_2 with ctrl mode 0x00, clears it) and
chases it the moment the motors are enabled; the 0x473 speed is in 0.01 rad/s (AgileX support, piper_sdk issue
122), which piper_sdk's parser stores in one reused object, so every motor reads as the last reply; firmware
older than V1.5-2 (`firmware=b"S-V1.5-1"`) reports the old driver bits (4 sensor status, 7 zeroed: set on a
healthy arm); a gripper whose stroke was never configured moves nothing and reads zero (`Q&A.MD`).

Dynamics: each joint follows its target with a first-order lag (`time_constant_s`) capped at the commanded
speed (speed % of `max_speed_deg_s`, which the limit query reports); the gripper likewise, capped at
`gripper_speed_mm_s`. A motor with a driver fault stops. Disabled off its rests (J2 and J3 above their stops),
the arm falls onto them under gravity, and `falls` counts it. Fault injection for tests: `feedback` off,
`silent_frames` (ids it stops sending), `refuse_enable`, `error_bits`, `arm_status`, `ctrl_mode` (teach button,
standby), `driver_faults`, `gripper_faults`, `gripper_block_mm` (an object in the hand: the fingers stop there
when closing).
"""

import re
import struct
from dataclasses import dataclass, field

import numpy as np

from lerobot_triman.piper_spec import JOINTS, LIMITS

from .piper_model import end_pose, slew_step

FIRMWARE = b"S-V1.6-3"
CTRL_STANDBY, CTRL_CAN, CTRL_TEACHING, CTRL_LINKAGE_TEACHING = 0x00, 0x01, 0x02, 0x06
ENABLED_BIT = 1 << 6
ZEROED_BIT = 1 << 7  # old firmware only
HIGH_FOLLOW = 0xAD
LOW_SPEED_EVERY = 5  # ticks: 40 Hz at 200 Hz
FALL_SPEED_DEG_S = 120.0  # how fast an unpowered arm drops onto its stops
REST_TOLERANCE_DEG = 2.0  # J2 / J3 this close to their stops count as resting on them

# Where the simulated arms boot: enabled and holding a pose far from the rest pose, as a previous session's
# `disconnect_mode=hold` leaves them, so that nothing can assume the arm starts where the code expects.
BOOT_POSE = (35.0, 70.0, -80.0, 25.0, -30.0, 40.0, 20.0)  # J1..J6 (deg), gripper (mm)


def firmware_version(firmware: bytes) -> tuple[int, ...]:
    """b"S-V1.6-3" -> (1, 6, 3)."""
    return tuple(int(n) for n in re.findall(rb"\d+", firmware)[:3])


def resting(joints_deg: np.ndarray) -> bool:
    """On its mechanical stops: J2 at its lower and J3 at its upper limit (folded)."""
    return joints_deg[1] <= LIMITS["joint_2.pos"][0] + REST_TOLERANCE_DEG and (
        joints_deg[2] >= LIMITS["joint_3.pos"][1] - REST_TOLERANCE_DEG
    )


@dataclass
class PiperArmState:
    """Everything the simulated arm is. Angles in deg, opening in mm."""

    joints_deg: np.ndarray = field(default_factory=lambda: np.array(BOOT_POSE[:6]))
    gripper_mm: float = BOOT_POSE[6]
    target_deg: np.ndarray | None = None
    target_gripper_mm: float | None = None
    enabled: bool = True
    gripper_enabled: bool = True
    ctrl_mode: int = CTRL_CAN
    move_mode: int = 0x01
    speed_percent: int = 0
    arm_status: int = 0
    error_bits: int = 0  # bits 0-5: joint communication faults (limit bits 8-13 are computed)
    driver_faults: list[int] = field(default_factory=lambda: [0] * 6)  # per motor, status bits
    gripper_faults: int = 0
    feedback: bool = True
    silent_frames: list[int] = field(default_factory=list)  # arbitration ids the arm stops sending
    gripper_block_mm: float | None = None  # an object in the hand: closing stops at this opening
    refuse_enable: bool = False
    power_cuts: int = 0  # times a resume/reset frame cut motor power
    falls: int = 0  # times the arm was disabled off its rests and fell


class SimulatedPiper:
    """One simulated Piper. Not thread-safe: the simulator's loop owns it."""

    def __init__(
        self,
        *,
        boot_pose=BOOT_POSE,
        boot_enabled: bool = True,
        max_speed_deg_s: float | list[float] = 180.0,  # per motor, or one for all
        gripper_speed_mm_s: float = 100.0,
        time_constant_s: float = 0.04,
        firmware: bytes | str = FIRMWARE,
        boot_ctrl_mode: int = CTRL_CAN,
        boot_speed_percent: int = 100,
        boot_target=None,
        gripper_stroke_configured: bool = True,
    ):
        self.max_speed_deg_s = np.broadcast_to(np.asarray(max_speed_deg_s, dtype=np.float64), (6,)).copy()
        self.gripper_speed_mm_s = gripper_speed_mm_s
        self.time_constant_s = time_constant_s
        self.firmware = firmware.encode() if isinstance(firmware, str) else bytes(firmware)
        self.old_driver_bits = firmware_version(self.firmware) < (1, 5, 2)
        self.gripper_stroke_configured = gripper_stroke_configured
        self.state = PiperArmState(
            joints_deg=np.asarray(boot_pose[:6], dtype=np.float64).copy(),
            gripper_mm=float(boot_pose[6]) if gripper_stroke_configured else 0.0,
            enabled=boot_enabled,
            gripper_enabled=boot_enabled,
            ctrl_mode=boot_ctrl_mode,
            speed_percent=boot_speed_percent,  # what the last session left set: full speed, pessimistically
            # a target the controller kept from before (a session that ended disabled, in CAN mode)
            target_deg=None if boot_target is None else np.asarray(boot_target, dtype=np.float64).copy(),
        )
        self.received: dict[int, int] = {}  # arbitration id -> frames received
        self._pose_cache: tuple[bytes, list[bytes]] | None = None

    # Motion ----------------------------------------------------------------------------------------------------
    def follows(self) -> bool:
        s = self.state
        return s.enabled and s.ctrl_mode == CTRL_CAN and s.arm_status == 0 and s.error_bits & 0x3F == 0

    def step(self, dt: float) -> None:
        s = self.state
        if not s.enabled:
            self._fall(dt)
            return
        if self.follows() and s.target_deg is not None:
            speed = self.max_speed_deg_s * max(s.speed_percent, 1) / 100
            move = slew_step(s.joints_deg, s.target_deg, dt, self.time_constant_s, speed)
            move[[i for i in range(6) if s.driver_faults[i]]] = 0.0  # a faulted motor stops
            s.joints_deg = s.joints_deg + move
        if s.gripper_enabled and s.target_gripper_mm is not None and not s.gripper_faults:
            target = s.target_gripper_mm
            if not self.gripper_stroke_configured:
                return  # an unconfigured stroke moves nothing
            if s.gripper_block_mm is not None and target < s.gripper_block_mm:
                target = min(s.gripper_mm, s.gripper_block_mm)  # the fingers close on the object and stop
            s.gripper_mm += float(slew_step(s.gripper_mm, target, dt, self.time_constant_s, self.gripper_speed_mm_s))

    def _fall(self, dt: float) -> None:
        """Unpowered, J2 and J3 drop onto their stops."""
        s = self.state
        drop = FALL_SPEED_DEG_S * dt
        s.joints_deg[1] = max(s.joints_deg[1] - drop, LIMITS["joint_2.pos"][0])
        s.joints_deg[2] = min(s.joints_deg[2] + drop, LIMITS["joint_3.pos"][1])

    def _set_enabled(self, enabled: bool) -> None:
        s = self.state
        if s.enabled and not enabled and not resting(s.joints_deg):
            s.falls += 1
        s.enabled = enabled  # the target stays: on enable the motors chase it

    # Frames ----------------------------------------------------------------------------------------------------
    def limit_bits(self) -> int:
        """Bits 8-13: joints at (within 0.5 deg of) their angle limits."""
        bits = 0
        for i, key in enumerate(JOINTS):
            low, high = LIMITS[key]
            if not low + 0.5 < self.state.joints_deg[i] < high - 0.5:
                bits |= 1 << (8 + i)
        return bits

    def feedback(self, tick: int) -> list[tuple[int, bytes]]:
        """The frames broadcast on one 200 Hz tick (none while feedback is off)."""
        s = self.state
        if not s.feedback:
            return []
        frames = self._leader_frames() if s.ctrl_mode == CTRL_LINKAGE_TEACHING else self._follower_frames(tick)
        return [(cid, data) for cid, data in frames if cid not in s.silent_frames]

    def _leader_frames(self) -> list[tuple[int, bytes]]:
        """A leader's control frames: the pose the operator's hand gives it, as commands a follower would take."""
        s = self.state
        milli = np.round(s.joints_deg * 1000).astype(np.int64)
        return [
            (0x151, struct.pack(">BBBB", CTRL_CAN, 0x01, 100, HIGH_FOLLOW)),
            (0x155, struct.pack(">ii", milli[0], milli[1])),
            (0x156, struct.pack(">ii", milli[2], milli[3])),
            (0x157, struct.pack(">ii", milli[4], milli[5])),
            (0x159, struct.pack(">iHBB", round(s.gripper_mm * 1000), 1000, 0x01, 0)),
        ]

    def _follower_frames(self, tick: int) -> list[tuple[int, bytes]]:
        s = self.state
        milli = np.round(s.joints_deg * 1000).astype(np.int64)
        moving = s.target_deg is not None and bool(np.any(np.abs(s.target_deg - s.joints_deg) > 0.05))
        errors = (s.error_bits & 0x3F) | self.limit_bits()
        gripper_status = (ENABLED_BIT if s.gripper_enabled else 0) | s.gripper_faults
        frames = [
            (0x2A1, struct.pack(">BBBBBBH", s.ctrl_mode, s.arm_status, s.move_mode, 0, int(moving), 0, errors)),
            *self._end_pose_frames(milli),
            (0x2A5, struct.pack(">ii", milli[0], milli[1])),
            (0x2A6, struct.pack(">ii", milli[2], milli[3])),
            (0x2A7, struct.pack(">ii", milli[4], milli[5])),
            (0x2A8, struct.pack(">ihBB", round(s.gripper_mm * 1000), 0, gripper_status, 0)),
        ]
        frames += [(0x251 + i, struct.pack(">hhi", 0, 0, int(milli[i]))) for i in range(6)]
        if tick % LOW_SPEED_EVERY == 0:
            status = (ENABLED_BIT if s.enabled else 0) | (ZEROED_BIT if self.old_driver_bits else 0)
            frames += [
                (0x261 + i, struct.pack(">HhbBH", 240, 30, 30, status | s.driver_faults[i], 100)) for i in range(6)
            ]
        return frames

    def _end_pose_frames(self, milli: np.ndarray) -> list[tuple[int, bytes]]:
        key = milli.tobytes()
        if self._pose_cache is None or self._pose_cache[0] != key:
            pose = end_pose(milli / 1000.0)
            ints = [round(v * 1000) for v in pose]
            frames = [(0x2A2 + i, struct.pack(">ii", ints[2 * i], ints[2 * i + 1])) for i in range(3)]
            self._pose_cache = (key, frames)
        return self._pose_cache[1]

    def handle(self, cid: int, data: bytes) -> list[tuple[int, bytes]]:
        """Take one frame sent to the arm; returns the reply frames (less any silenced)."""
        return [(rid, reply) for rid, reply in self._handle(cid, data) if rid not in self.state.silent_frames]

    def _handle(self, cid: int, data: bytes) -> list[tuple[int, bytes]]:
        data = bytes(data).ljust(8, b"\0")
        self.received[cid] = self.received.get(cid, 0) + 1
        s = self.state
        if cid == 0x150 and data[0] in (0x01, 0x02):  # e-stop, or resume (which cuts power)
            s.target_deg = None
            if data[0] == 0x02:
                s.power_cuts += 1
                self._set_enabled(False)
        elif cid == 0x151:
            if s.ctrl_mode not in (CTRL_LINKAGE_TEACHING, CTRL_TEACHING):
                s.ctrl_mode = data[0]
                if s.ctrl_mode == CTRL_STANDBY:
                    s.target_deg = None  # standby drops the motion target
            s.move_mode, s.speed_percent = data[1], min(data[2], 100)
        elif cid in (0x155, 0x156, 0x157):
            if s.ctrl_mode == CTRL_CAN and s.arm_status == 0:  # loaded enabled or not; followed once enabled
                if s.target_deg is None:
                    s.target_deg = s.joints_deg.copy()
                first = 2 * (cid - 0x155)
                s.target_deg[first : first + 2] = np.array(struct.unpack(">ii", data)) / 1000
        elif cid == 0x159:
            opening, _effort, code, _zero = struct.unpack(">iHBB", data)
            s.gripper_enabled = bool(code & 0x01)
            if code & 0x02:
                s.gripper_faults = 0  # 0x02 / 0x03: clear errors
            s.target_gripper_mm = opening / 1000 if s.gripper_enabled else None
        elif cid == 0x470 and data[0] in (0xFA, 0xFC):
            s.ctrl_mode = CTRL_LINKAGE_TEACHING if data[0] == 0xFA else CTRL_STANDBY
        elif cid == 0x471:
            enable = data[1] == 0x02
            if not (enable and s.refuse_enable):
                self._set_enabled(enable)
        elif cid == 0x472 and data[1] == 0x01:
            motor = data[0]
            low, high = LIMITS[JOINTS[motor - 1]]
            speed = round(np.radians(self.max_speed_deg_s[motor - 1]) * 100)  # 0.01 rad/s
            return [(0x473, struct.pack(">BhhH", motor, round(high * 10), round(low * 10), speed).ljust(8, b"\0"))]
        elif cid == 0x4AF:
            return [(0x4AF, self.firmware[i : i + 8]) for i in range(0, len(self.firmware), 8)]
        return []

    # Operator's hand ------------------------------------------------------------------------------------------
    def hand_guide(self, joints_deg, gripper_mm: float) -> None:
        """Move the arm by hand, as an operator moves a leader (or a disabled arm)."""
        self.state.joints_deg = np.asarray(joints_deg, dtype=np.float64).copy()
        self.state.gripper_mm = float(gripper_mm)
