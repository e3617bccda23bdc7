"""Waiting on an arm that answers over CAN, as plain helpers: poll a condition, or ask until it is answered.

A frame can be lost (a busy bus, piper_sdk's firmware-query race) and an arm answers a few milliseconds after it
is asked, so every question to it is asked again until its answer arrives or time runs out. Times in seconds.
"""

import time
from collections.abc import Callable

POLL_S = 0.005


def await_condition(condition: Callable[[], bool], timeout_s: float) -> bool:
    """Poll `condition()` until it holds (True) or `timeout_s` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(POLL_S)
    return True


def ask_until(ask: Callable[[], None], answered: Callable[[], bool], timeout_s: float, every_s: float) -> bool:
    """`ask()` now and again every `every_s` until `answered()` holds (True) or `timeout_s` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ask()
        if await_condition(answered, min(every_s, max(deadline - time.monotonic(), 0.0))):
            return True
    return answered()
