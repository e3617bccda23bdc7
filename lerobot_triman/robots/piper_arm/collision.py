"""The arm's collision protection, as it reports it: a level per joint, 0 = detection off, 1-8 = thresholds rising.

Asked with 0x477 param_enquiry 0x02 (piper_sdk's `ArmParamEnquiryAndConfig(0x02, 0x00, 0x00, 0x00, 0x03)`:
no parameter set, end load 0x03 "invalid", so nothing changes), answered on 0x47B. AgileX's own
`piper_read_crash_protectation.py` sets every joint to level 0 before reading, so an arm that ran it detects no
collision; three arms share one workspace, so connect and `lerobot-triman-can doctor` warn about it.
"""

import time

from .polling import ask_until

QUERY = (0x02, 0x00, 0x00, 0x00, 0x03)  # ArmParamEnquiryAndConfig: collision levels, change nothing
REPLY = 0x47B
ASK_EVERY_S = 0.1


def ask_collision_levels(sdk) -> None:
    """Send the collision-level query on a connected piper_sdk interface."""
    sdk.ArmParamEnquiryAndConfig(*QUERY)


def collision_levels(sdk) -> tuple[int, ...] | None:
    """The levels of joints 1..6 piper_sdk decoded from the latest 0x47B, or None if none came."""
    reply = sdk.GetCrashProtectionLevelFeedback()
    if not reply.time_stamp:
        return None
    levels = reply.crash_protection_level_feedback
    return tuple(int(getattr(levels, f"joint_{i}_protection_level")) for i in range(1, 7))


def await_collision_levels(sdk, frames, timeout_s: float) -> tuple[int, ...] | None:
    """Ask (again every ASK_EVERY_S) until a 0x47B reply arrives after the first question, up to `timeout_s`."""
    asked_at = time.time()
    if ask_until(lambda: ask_collision_levels(sdk), lambda: frames.since((REPLY,), asked_at), timeout_s, ASK_EVERY_S):
        return collision_levels(sdk)
    return None


def collision_warning(levels: tuple[int, ...] | None, interface: str) -> str | None:
    """What to tell the operator about these levels (None: every joint detects collisions)."""
    if levels is None:
        return (
            "no reply (0x47B) to the collision-level query, so whether it detects collisions is unknown"
            f"{set_levels_hint(interface)}"
        )
    off = [joint for joint, level in enumerate(levels, start=1) if level == 0]
    if not off:
        return None
    return (
        f"collision protection is off on joint(s) {off} (level 0): three arms share one workspace, and a collision "
        f"between them would go undetected{set_levels_hint(interface)}"
    )


def set_levels_hint(interface: str) -> str:
    return (
        '. Fix: set a level once, 1 (the most sensitive) to 8, with piper_sdk: python -c "from piper_sdk import '
        f"C_PiperInterface_V2; C_PiperInterface_V2('{interface}').CrashProtectionConfig(1, 1, 1, 1, 1, 1)\""
    )
