"""The arm's own speed setting during an approach, as plain logic, grounded in AgileX's stated top joint speed.

MotionCtrl_2's speed (1..100 %) scales the arm's top joint speed. Each motor's 0x473 reply gives a maximum joint
speed, but in a unit that piper_sdk and AgileX disagree on (the SDK's comment: 0.001 rad/s; AgileX support,
piper_sdk issue 122: 0.01 rad/s). So a reply is read both ways, only readings in a plausible range count, and
AgileX's stated maximum, about 180 deg/s (30 rpm), is the floor: the fastest top speed the arm could have sets
the percent, and whichever unit is right, no joint can move faster than the approach speed.
"""

import math
from dataclasses import dataclass

AGILEX_TOP_SPEED_DEG_S = 180.0  # 30 rpm, AgileX's figure for the Piper's joints
PLAUSIBLE_TOP_SPEED_DEG_S = (60.0, 720.0)  # a reply read in a unit that gives a figure outside this is not it
REPLY_UNITS_RAD_S = (0.01, 0.001)


@dataclass(frozen=True)
class SpeedSetting:
    percent: int  # MotionCtrl_2 speed, 1..100
    top_speed_deg_s: float  # the fastest a joint could move at 100 %, as assumed
    why: str  # how `top_speed_deg_s` was found, for the log


def plausible_top_speeds(raw: int) -> list[float]:
    """The readings (deg/s) of one 0x473 speed reply in each candidate unit that fall in the plausible range."""
    low, high = PLAUSIBLE_TOP_SPEED_DEG_S
    readings = (math.degrees(raw * unit) for unit in REPLY_UNITS_RAD_S)
    return [deg_s for deg_s in readings if low <= deg_s <= high]


def approach_speed_setting(speed_deg_s: float, replies: dict[int, int]) -> SpeedSetting:
    """The speed percent at which no joint exceeds `speed_deg_s` (deg/s), from the raw 0x473 speed replies per
    motor (possibly none)."""
    readings = {motor: plausible_top_speeds(raw) for motor, raw in sorted(replies.items())}
    fastest = max((v for values in readings.values() for v in values), default=0.0)
    top = max(AGILEX_TOP_SPEED_DEG_S, fastest)
    if not replies:
        why = f"no 0x473 reply: AgileX's stated {AGILEX_TOP_SPEED_DEG_S:g} deg/s"
    elif fastest > AGILEX_TOP_SPEED_DEG_S:
        why = f"the fastest plausible reading of the replies, {fastest:.0f} deg/s"
    else:
        why = f"AgileX's stated {AGILEX_TOP_SPEED_DEG_S:g} deg/s, no plausible reading above it"
    percent = max(1, min(100, math.floor(100 * speed_deg_s / top)))
    return SpeedSetting(percent=percent, top_speed_deg_s=top, why=why)
