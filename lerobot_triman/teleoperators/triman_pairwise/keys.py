"""Mode-switch keys: LeRobot's usual pynput listener where a display exists, evdev on a headless Linux box.

Foot pedals usually enumerate as keyboards, so a three-pedal switch works as keys 1, 2 and 3.
"""

import logging
import os
import threading
from collections.abc import Callable

logger = logging.getLogger(__name__)


def start_key_listener(kind: str, on_char: Callable[[str], None]) -> Callable[[], None] | None:
    """Start listening; returns a stop function, or None when no keyboard is available (switch in code)."""
    if kind in ("auto", "pynput") and (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        try:
            from pynput import keyboard

            listener = keyboard.Listener(on_press=lambda key: on_char(getattr(key, "char", None) or ""))
            listener.start()
            return listener.stop
        except Exception as exc:  # pynput raises many kinds of errors without a usable display
            logger.warning("pynput keyboard unavailable (%s)", exc)
    if kind in ("auto", "evdev"):
        try:
            return _start_evdev(on_char)
        except Exception as exc:
            logger.warning("evdev keyboard unavailable (%s)", exc)
    logger.warning("no keyboard for mode switching: use TriManPairwise.set_mode()")
    return None


def _start_evdev(on_char: Callable[[str], None]) -> Callable[[], None]:
    import evdev

    devices = [evdev.InputDevice(p) for p in evdev.list_devices()]
    keyboards = [d for d in devices if evdev.ecodes.EV_KEY in d.capabilities()]
    if not keyboards:
        raise RuntimeError("no input device with keys (is this user in the 'input' group?)")
    stop = threading.Event()

    def loop(device):
        for event in device.read_loop():
            if stop.is_set():
                return
            if event.type == evdev.ecodes.EV_KEY and event.value == 1:
                name = evdev.ecodes.KEY.get(event.code, "")
                on_char(name.removeprefix("KEY_").lower() if isinstance(name, str) else "")

    for device in keyboards:
        threading.Thread(target=loop, args=(device,), daemon=True).start()
    return stop.set
