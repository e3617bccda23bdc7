"""A simulated AgileX Piper arm: the part of the Piper CAN protocol piper_sdk uses, as a state machine.

`handle(id, data)` takes a frame sent to the arm and returns its replies; `step(dt)` advances the motors;
`feedback(tick)` gives the frames the arm broadcasts on a 200 Hz tick; `power_cycle()` is the power switch.
`lerobot_triman.sim.server` puts it on a CAN channel, so the real SDK (and every line of the robot above it)
runs unchanged against it.

| id | direction | payload (big-endian) |
|---|---|---|
| 0x150 | command | motion control 1: 0x01 emergency stop (damped descent, motion ignored), 0x02 reset (cuts power) |
| 0x151 | command | motion control 2: ctrl mode, move mode, speed %, MIT mode (0x00 / 0xAD); installation pos ignored |
| 0x155-0x157 | command | joint targets J1..J6, int32 pairs, 0.001 deg (in CAN control, MOVE J, inside the limits) |
| 0x159 | command | gripper: int32 opening 0.001 mm, uint16 effort, uint8 code (0x01 enable, 0x00 disable, 0x02 clear) |
| 0x470 | command | master/slave config: 0xFA leader (teaching), 0xFC follower; takes effect at the next power-up |
| 0x471 | command | motor enable: motor 1-6, 7 (the gripper; see `motor_7`) or 0xFF (all), 0x02 enable / 0x01 disable |
| 0x472 | query | motor limits -> 0x473: motor, int16 max / min angle 0.1 deg, uint16 max speed 0.01 rad/s |
| 0x477 | query | parameters: byte 0 = 0x02 -> 0x47B collision levels; byte 1 = 0x02 restores the default limits |
| 0x47A | command | collision protection level per joint, 0 (off) .. 8 |
| 0x4AF | query | firmware -> 0x4AF frames holding "S-V1.6-3" (or the `firmware` it boots with) |
| 0x2A1 | 200 Hz | status: ctrl mode, arm status, mode feed (move mode in force), teach status, motion, -, error bits |
| 0x2A2-0x2A4 | 200 Hz | end pose X, Y, Z (0.001 mm), RX, RY, RZ (0.001 deg), int32 pairs, from piper_sdk's kinematics |
| 0x2A5-0x2A7 | 200 Hz | joint positions, int32 pairs, 0.001 deg |
| 0x2A8 | 200 Hz | gripper: int32 0.001 mm, int16 effort, uint8 driver status (bit 6 enabled) |
| 0x251-0x256 | 200 Hz | driver high speed: int16 speed 0.001 rad/s, int16 current 0.001 A, int32 position |
| 0x261-0x266 | 40 Hz | driver low speed: uint16 voltage, int16 / int8 temperatures, uint8 status, uint16 current |

Rates are assumptions: the Piper's documentation gives none; 200 Hz matches what piper_sdk's FPS counter reports
on real arms for the joint frames, and we assume the same for every high-rate frame, a fifth of it for the
low-speed driver frames (3,040 frames per second per arm, the figure AgileX gives in piper_sdk issue 42).

Status bits (as piper_sdk decodes them): the error word's bits 0-5 are joint communication faults and bits 8-13
"joint at its angle limit"; a driver status byte's bits are 0 low voltage, 1 motor over-temperature,
2 over-current, 3 driver over-temperature, 4 collision protection, 5 driver error, 6 enabled, 7 stall protection.

A leader (booted with `teaching`, or set with MasterSlaveConfig(0xFA) and a power cycle) sends only control
frames, as `double_piper.MD` 2.1 says: 0x151 (CAN, MOVE J, high follow 0xAD), 0x155-0x157 and 0x159, the pose an
operator's hand gives it; no status, joint, gripper or driver feedback.

Read pessimistically where AgileX is silent or contradicts itself:
- the controller keeps its last joint target across disable (joint commands in CAN mode load it, enabled or
  not; only standby, MotionCtrl_2 with ctrl mode 0x00, clears it) and chases it the moment the motors are
  enabled;
- 0x471's motor 7 is the gripper alone (the message's docstring; its interface's says "all"), 0xFF is all;
- an emergency stop (0x150 0x01) lowers J2 and J3 with damping and ignores motion until a reset (0x150 0x02),
  which cuts motor power at once (piper_sdk issue 66): the arm falls;
- MIT mode and high follow (MotionCtrl_2 with 0xAD) are left only through a reset (`piper_ctrl_reset.py`,
  `double_piper.MD` 2.2); the speed percentage does not apply in them;
- a joint target beyond the arm's own limits is not followed and sets arm status 0x04 (piper_sdk issue 94);
- MasterSlaveConfig takes effect only after a power cycle (`piper_set_slave.py`);
- the 0x473 speed is in 0.01 rad/s (AgileX support, piper_sdk issue 122), which piper_sdk's parser stores in one
  reused object, so every motor reads as the last reply; the limits it reports are the ones it enforces
  (`angle_limits`, narrower than the documented ones on an arm whose limits were changed or corrupted);
- firmware older than V1.5-2 (`firmware=b"S-V1.5-1"`) reports the old driver bits (4 sensor status, 7 zeroed:
  set on a healthy arm); a gripper whose stroke was never configured moves nothing and reads zero (`Q&A.MD`).

Dynamics: each joint follows its target with a first-order lag (`time_constant_s`) capped at the commanded
speed (speed % of `max_speed_deg_s`, which the limit query reports); the gripper likewise, capped at
`gripper_speed_mm_s`. A motor with a driver fault stops. A J2 or J3 motor disabled off its stop lets the arm
fall onto its stops under gravity, and `falls` counts it. Fault injection for tests: `feedback` off,
`silent_frames` (ids it stops sending), `refuse_enable`, `refuse_disable`, `error_bits`, `arm_status`, `teach_status`,
`ctrl_mode` (teach button, standby), `driver_faults`, `gripper_faults`, `gripper_block_mm` (an object in the
hand: the fingers stop there when closing), `collision_levels`.
"""

import re
import struct
from dataclasses import dataclass, field

import numpy as np

from lerobot_triman.piper_spec import JOINTS, LIMITS

from .piper_model import end_pose, slew_step

FIRMWARE = b"S-V1.6-3"
CTRL_STANDBY, CTRL_CAN, CTRL_TEACHING, CTRL_LINKAGE_TEACHING = 0x00, 0x01, 0x02, 0x06
CTRL_MODES_SETTABLE = (0x00, 0x01, 0x03, 0x04, 0x07)  # what MotionCtrl_2 may select (piper_sdk's Literal)
MOVE_J, MOVE_M = 0x01, 0x04
MIT = 0xAD  # MotionCtrl_2 byte 3: MIT mode (with MOVE M) or high follow (with MOVE J)
ARM_EMERGENCY_STOP, ARM_TARGET_BEYOND_LIMIT = 0x01, 0x04
ENABLED_BIT = 1 << 6
ZEROED_BIT = 1 << 7  # old firmware only
LOW_SPEED_EVERY = 5  # ticks: 40 Hz at 200 Hz
FALL_SPEED_DEG_S = 120.0  # how fast an unpowered arm drops onto its stops
DAMPED_SPEED_DEG_S = 10.0  # how fast it sinks after an emergency stop (damping, motors still powered)
REST_TOLERANCE_DEG = 2.0  # J2 / J3 this close to their stops count as resting on them
FOLD_JOINTS = (1, 2)  # J2 and J3 (indices): the joints that fall without torque
DEFAULT_COLLISION_LEVEL = 1  # 0 = detection off; piper_control's CLI sets 1, AgileX's demo sets 0

# Where the simulated arms boot: enabled and holding a pose far from the rest pose, as a previous session's
# `disconnect_mode=hold` leaves them, so that nothing can assume the arm starts where the code expects.
BOOT_POSE = (35.0, 70.0, -80.0, 25.0, -30.0, 40.0, 20.0)  # J1..J6 (deg), gripper (mm)


def firmware_version(firmware: bytes) -> tuple[int, ...]:
    """b"S-V1.6-3" -> (1, 6, 3)."""
    return tuple(int(n) for n in re.findall(rb"\d+", firmware)[:3])


def off_its_stop(joint: int, joints_deg: np.ndarray) -> bool:
    """J2 (index 1) above its lower or J3 (index 2) below its upper mechanical stop."""
    if joint == 1:
        return joints_deg[1] > LIMITS["joint_2.pos"][0] + REST_TOLERANCE_DEG
    return joint == 2 and joints_deg[2] < LIMITS["joint_3.pos"][1] - REST_TOLERANCE_DEG


def resting(joints_deg: np.ndarray) -> bool:
    """On its mechanical stops: J2 at its lower and J3 at its upper limit (folded)."""
    return not any(off_its_stop(joint, joints_deg) for joint in FOLD_JOINTS)


@dataclass
class PiperArmState:
    """Everything the simulated arm is. Angles in deg, opening in mm."""

    joints_deg: np.ndarray = field(default_factory=lambda: np.array(BOOT_POSE[:6]))
    gripper_mm: float = BOOT_POSE[6]
    target_deg: np.ndarray | None = None
    target_gripper_mm: float | None = None
    motors_enabled: list[bool] = field(default_factory=lambda: [True] * 6)
    gripper_enabled: bool = True
    ctrl_mode: int = CTRL_CAN
    move_mode: int = MOVE_J  # in force: what the status frame's mode feed says
    mit_mode: int = 0x00  # in force: 0x00 position-speed, MIT (0xAD) MIT mode or high follow
    speed_percent: int = 0
    arm_status: int = 0
    teach_status: int = 0
    emergency_stopped: bool = False
    leader_at_power_up: bool = False  # MasterSlaveConfig 0xFA (True) / 0xFC (False), applied at power-up
    error_bits: int = 0  # bits 0-5: joint communication faults (limit bits 8-13 are computed)
    driver_faults: list[int] = field(default_factory=lambda: [0] * 6)  # per motor, status bits
    gripper_faults: int = 0
    collision_levels: list[int] = field(default_factory=lambda: [DEFAULT_COLLISION_LEVEL] * 6)
    feedback: bool = True
    silent_frames: list[int] = field(default_factory=list)  # arbitration ids the arm stops sending
    gripper_block_mm: float | None = None  # an object in the hand: closing stops at this opening
    refuse_enable: bool = False
    refuse_disable: bool = False  # motors that stay enabled when told to disable (a driver that does not answer)
    power_cuts: int = 0  # times a reset frame cut motor power
    falls: int = 0  # times a J2 / J3 motor was disabled off its stop and the arm fell

    @property
    def enabled(self) -> bool:
        """Every joint motor is enabled."""
        return all(self.motors_enabled)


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
        angle_limits: dict[str, list[float]] | None = None,  # per joint [min, max] deg it enforces and reports
        motor_7: str = "gripper",  # what 0x471's motor 7 addresses: "gripper", or "all" (AgileX's demos assume)
    ):
        self.max_speed_deg_s = np.broadcast_to(np.asarray(max_speed_deg_s, dtype=np.float64), (6,)).copy()
        self.gripper_speed_mm_s = gripper_speed_mm_s
        self.time_constant_s = time_constant_s
        self.firmware = firmware.encode() if isinstance(firmware, str) else bytes(firmware)
        self.old_driver_bits = firmware_version(self.firmware) < (1, 5, 2)
        self.gripper_stroke_configured = gripper_stroke_configured
        self.angle_limits = {key: tuple((angle_limits or {}).get(key, LIMITS[key])) for key in JOINTS}
        if motor_7 not in ("gripper", "all"):
            raise ValueError(f"motor_7 must be 'gripper' or 'all', got {motor_7!r}")
        self.motor_7 = motor_7
        self.state = PiperArmState(
            joints_deg=np.asarray(boot_pose[:6], dtype=np.float64).copy(),
            gripper_mm=float(boot_pose[6]) if gripper_stroke_configured else 0.0,
            motors_enabled=[boot_enabled] * 6,
            gripper_enabled=boot_enabled,
            ctrl_mode=boot_ctrl_mode,
            speed_percent=boot_speed_percent,  # what the last session left set: full speed, pessimistically
            # a target the controller kept from before (a session that ended disabled, in CAN mode)
            target_deg=None if boot_target is None else np.asarray(boot_target, dtype=np.float64).copy(),
        )
        self.received: dict[int, int] = {}  # arbitration id -> frames received
        self._beyond: set[int] = set()  # joint frames whose last target was beyond the limits
        self._pose_cache: tuple[bytes, list[bytes]] | None = None

    # Motion ----------------------------------------------------------------------------------------------------
    def follows(self) -> bool:
        s = self.state
        return s.ctrl_mode == CTRL_CAN and s.arm_status == 0 and s.error_bits & 0x3F == 0

    def step(self, dt: float) -> None:
        s = self.state
        if s.emergency_stopped:
            self._sink(dt, DAMPED_SPEED_DEG_S, FOLD_JOINTS)
            return
        self._sink(dt, FALL_SPEED_DEG_S, [j for j in FOLD_JOINTS if not s.motors_enabled[j]])
        if self.follows() and s.target_deg is not None:
            percent = 100 if s.mit_mode == MIT else max(s.speed_percent, 1)  # high follow ignores the speed
            move = slew_step(s.joints_deg, s.target_deg, dt, self.time_constant_s, self.max_speed_deg_s * percent / 100)
            move[[i for i in range(6) if s.driver_faults[i] or not s.motors_enabled[i]]] = 0.0
            s.joints_deg = s.joints_deg + move
        if s.gripper_enabled and s.target_gripper_mm is not None and not s.gripper_faults:
            target = s.target_gripper_mm
            if not self.gripper_stroke_configured:
                return  # an unconfigured stroke moves nothing
            if s.gripper_block_mm is not None and target < s.gripper_block_mm:
                target = min(s.gripper_mm, s.gripper_block_mm)  # the fingers close on the object and stop
            s.gripper_mm += float(slew_step(s.gripper_mm, target, dt, self.time_constant_s, self.gripper_speed_mm_s))

    def _sink(self, dt: float, speed_deg_s: float, joints) -> None:
        """J2 and / or J3 (indices) drop toward their stops at `speed_deg_s`."""
        s, drop = self.state, speed_deg_s * dt
        if 1 in joints:
            s.joints_deg[1] = max(s.joints_deg[1] - drop, LIMITS["joint_2.pos"][0])
        if 2 in joints:
            s.joints_deg[2] = min(s.joints_deg[2] + drop, LIMITS["joint_3.pos"][1])

    def _set_enabled(self, motors, enabled: bool) -> None:
        """Enable or disable joint motors (indices); the target stays: on enable the motors chase it."""
        s = self.state
        dropped = [j for j in FOLD_JOINTS if j in motors and s.motors_enabled[j] and not enabled]
        if any(off_its_stop(j, s.joints_deg) for j in dropped):
            s.falls += 1
        for motor in motors:
            s.motors_enabled[motor] = enabled

    def _cut_power(self) -> None:
        """Every motor and the gripper lose power at once: the arm falls onto its stops if it is off them."""
        self._set_enabled(range(6), False)
        self.state.gripper_enabled = False

    def power_cycle(self) -> None:
        """The power switch off and on: the arm drops onto its stops, then boots disabled, in standby, with its
        MasterSlaveConfig role and without the target, modes and stop it had."""
        s = self.state
        self._cut_power()
        self._sink(1.0, 1000.0, FOLD_JOINTS)
        s.ctrl_mode = CTRL_LINKAGE_TEACHING if s.leader_at_power_up else CTRL_STANDBY
        s.move_mode, s.mit_mode, s.arm_status, s.teach_status = MOVE_J, 0x00, 0, 0
        s.emergency_stopped, s.target_deg, s.target_gripper_mm = False, None, None
        self._beyond.clear()

    # Frames ----------------------------------------------------------------------------------------------------
    def limit_bits(self) -> int:
        """Bits 8-13: joints at (within 0.5 deg of) their angle limits."""
        bits = 0
        for i, key in enumerate(JOINTS):
            low, high = self.angle_limits[key]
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
            (0x151, struct.pack(">BBBB", CTRL_CAN, MOVE_J, 100, MIT)),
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
        status = (s.ctrl_mode, s.arm_status, s.move_mode, s.teach_status, int(moving), 0, errors)
        frames = [
            (0x2A1, struct.pack(">BBBBBBH", *status)),
            *self._end_pose_frames(milli),
            (0x2A5, struct.pack(">ii", milli[0], milli[1])),
            (0x2A6, struct.pack(">ii", milli[2], milli[3])),
            (0x2A7, struct.pack(">ii", milli[4], milli[5])),
            (0x2A8, struct.pack(">ihBB", round(s.gripper_mm * 1000), 0, gripper_status, 0)),
        ]
        frames += [(0x251 + i, struct.pack(">hhi", 0, 0, int(milli[i]))) for i in range(6)]
        if tick % LOW_SPEED_EVERY == 0:
            zeroed = ZEROED_BIT if self.old_driver_bits else 0
            frames += [
                (0x261 + i, struct.pack(">HhbBH", 240, 30, 30, self._driver_status(i) | zeroed, 100)) for i in range(6)
            ]
        return frames

    def _driver_status(self, motor: int) -> int:
        s = self.state
        return (ENABLED_BIT if s.motors_enabled[motor] else 0) | s.driver_faults[motor]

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
        data = bytes(data).ljust(8, b"\0")
        self.received[cid] = self.received.get(cid, 0) + 1
        handler = HANDLERS.get(cid)
        replies = (handler(self, cid, data) if handler else None) or []
        return [(rid, reply) for rid, reply in replies if rid not in self.state.silent_frames]

    def _motion_ctrl_1(self, _cid: int, data: bytes) -> None:
        s = self.state
        if data[0] == 0x01:  # emergency stop: damped, motion ignored until a reset
            s.emergency_stopped, s.arm_status, s.target_deg = True, ARM_EMERGENCY_STOP, None
        elif data[0] == 0x02:  # reset: power cut, errors and internal flags cleared
            s.power_cuts += 1
            self._cut_power()
            s.emergency_stopped, s.arm_status, s.teach_status, s.target_deg = False, 0, 0, None
            s.ctrl_mode, s.move_mode, s.mit_mode = CTRL_STANDBY, MOVE_J, 0x00
            self._beyond.clear()

    def _motion_ctrl_2(self, _cid: int, data: bytes) -> None:
        s = self.state
        if s.ctrl_mode in (CTRL_LINKAGE_TEACHING, CTRL_TEACHING) or s.emergency_stopped:
            return
        if data[0] in CTRL_MODES_SETTABLE:
            s.ctrl_mode = data[0]
            if s.ctrl_mode == CTRL_STANDBY:
                s.target_deg = None  # standby drops the motion target
        if s.mit_mode != MIT or data[3] == MIT:  # MIT mode and high follow are left only through a reset
            s.move_mode = data[1]
            s.mit_mode = data[3] if data[3] in (0x00, MIT) else s.mit_mode
        s.speed_percent = min(data[2], 100)

    def _joint_frame(self, cid: int, data: bytes) -> None:
        s = self.state
        if s.ctrl_mode != CTRL_CAN or s.emergency_stopped or s.move_mode != MOVE_J:
            return  # loaded enabled or not, in CAN control and MOVE J; followed once enabled
        if s.arm_status not in (0, ARM_TARGET_BEYOND_LIMIT):
            return  # a fault the arm reports
        first = 2 * (cid - 0x155)
        values = np.array(struct.unpack(">ii", data)) / 1000
        limits = [self.angle_limits[JOINTS[first + k]] for k in range(2)]
        if any(not low - 1e-3 <= v <= high + 1e-3 for v, (low, high) in zip(values, limits, strict=True)):
            self._beyond.add(cid)  # not followed, until this frame's joints are commanded inside the limits
            s.arm_status = ARM_TARGET_BEYOND_LIMIT
            return
        self._beyond.discard(cid)
        if not self._beyond:
            s.arm_status = 0
        if s.target_deg is None:
            s.target_deg = s.joints_deg.copy()
        s.target_deg[first : first + 2] = values

    def _gripper_ctrl(self, _cid: int, data: bytes) -> None:
        s = self.state
        opening, _effort, code, _zero = struct.unpack(">iHBB", data)
        s.gripper_enabled = bool(code & 0x01)
        if code & 0x02:
            s.gripper_faults = 0  # 0x02 / 0x03: clear errors
        s.target_gripper_mm = opening / 1000 if s.gripper_enabled else None

    def _master_slave(self, _cid: int, data: bytes) -> None:
        if data[0] in (0xFA, 0xFC):
            self.state.leader_at_power_up = data[0] == 0xFA  # takes effect after a power cycle

    def _motor_enable(self, _cid: int, data: bytes) -> None:
        s, motor, enable = self.state, data[0], data[1] == 0x02
        refused = s.refuse_enable or s.emergency_stopped if enable else s.refuse_disable
        if refused or data[1] not in (0x01, 0x02):
            return
        gripper = motor == 0xFF or motor == 7
        joints = range(6) if motor == 0xFF or (motor == 7 and self.motor_7 == "all") else []
        if 1 <= motor <= 6:
            joints, gripper = [motor - 1], False
        self._set_enabled(joints, enable)
        if gripper:
            s.gripper_enabled = enable

    def _limit_query(self, _cid: int, data: bytes):
        motor = data[0]
        if data[1] != 0x01 or not 1 <= motor <= 6:
            return []
        low, high = self.angle_limits[JOINTS[motor - 1]]
        speed = round(np.radians(self.max_speed_deg_s[motor - 1]) * 100)  # 0.01 rad/s
        return [(0x473, struct.pack(">BhhH", motor, round(high * 10), round(low * 10), speed).ljust(8, b"\0"))]

    def _param_query(self, _cid: int, data: bytes):
        if data[1] == 0x02:  # every joint limit, top speed and acceleration back to the defaults
            self.angle_limits = {key: LIMITS[key] for key in JOINTS}
        if data[0] == 0x02:
            return [(0x47B, bytes(self.state.collision_levels).ljust(8, b"\0"))]
        return []

    def _collision_config(self, _cid: int, data: bytes) -> None:
        levels = list(data[:6])
        if all(level <= 8 for level in levels):
            self.state.collision_levels = levels

    def _firmware_query(self, _cid: int, _data: bytes):
        return [(0x4AF, self.firmware[i : i + 8]) for i in range(0, len(self.firmware), 8)]

    # Operator's hand ------------------------------------------------------------------------------------------
    def hand_guide(self, joints_deg, gripper_mm: float) -> None:
        """Move the arm by hand, as an operator moves a leader (or a disabled arm)."""
        self.state.joints_deg = np.asarray(joints_deg, dtype=np.float64).copy()
        self.state.gripper_mm = float(gripper_mm)


HANDLERS = {  # frame id -> SimulatedPiper method taking (id, data), returning replies or None
    0x150: SimulatedPiper._motion_ctrl_1,
    0x151: SimulatedPiper._motion_ctrl_2,
    **dict.fromkeys((0x155, 0x156, 0x157), SimulatedPiper._joint_frame),
    0x159: SimulatedPiper._gripper_ctrl,
    0x470: SimulatedPiper._master_slave,
    0x471: SimulatedPiper._motor_enable,
    0x472: SimulatedPiper._limit_query,
    0x477: SimulatedPiper._param_query,
    0x47A: SimulatedPiper._collision_config,
    0x4AF: SimulatedPiper._firmware_query,
}
