"""Mode-switch keys: LeRobot's usual pynput listener where a display exists, evdev on a headless Linux box.

Foot pedals usually enumerate as keyboards, so a three-pedal switch works as keys 1, 2 and 3. A key is reported
as its character ('1', 'h') or, for keys without one, as one of `KEY_NAMES` (both backends agree on these).
"""

import logging
import os
import sys
import threading
from collections.abc import Callable

logger = logging.getLogger(__name__)

KEY_NAMES = (
    *("space", "enter", "tab", "esc", "up", "down", "left", "right", "home", "end"),
    *(f"f{i}" for i in range(1, 13)),
)


class NoKeyboardError(RuntimeError):
    """No key backend could start; `reasons` maps each backend tried to why it is unusable."""

    def __init__(self, reasons: dict[str, str]):
        self.reasons = reasons
        super().__init__("; ".join(f"{backend}: {why}" for backend, why in reasons.items()))


def start_key_listener(kind: str, on_key: Callable[[str], None]) -> Callable[[], None] | None:
    """Call `on_key(key)` on every key press, from a listener thread; an exception in `on_key` is logged and the
    listener goes on. `kind`: "auto" (pynput, else evdev), "pynput", "evdev" or "none". Returns a stop function
    (None for "none"); raises NoKeyboardError saying why each backend tried is unusable."""
    if kind == "none":
        return None
    guarded = _guarded(on_key)
    reasons = {}
    for backend, start in (("pynput", _start_pynput), ("evdev", _start_evdev)):
        if kind not in ("auto", backend):
            continue
        try:
            stop = start(guarded)
        except Exception as exc:  # pynput and evdev raise many kinds of errors where they cannot work
            reasons[backend] = str(exc) or type(exc).__name__
            continue
        logger.info("triman_pairwise: mode keys read with %s", backend)
        return stop
    raise NoKeyboardError(reasons)


def _guarded(on_key: Callable[[str], None]) -> Callable[[str], None]:
    def call(key: str) -> None:
        try:
            on_key(key)
        except Exception:
            logger.exception("triman_pairwise: handling key %r failed; the key listener goes on", key)

    return call


def _start_pynput(on_key: Callable[[str], None]) -> Callable[[], None]:
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RuntimeError("no DISPLAY or WAYLAND_DISPLAY (pynput needs a desktop session)")
    try:
        from pynput import keyboard
    except Exception as exc:
        raise RuntimeError(f"pynput cannot start ({exc})") from exc

    def on_press(key) -> None:
        on_key(getattr(key, "char", None) or getattr(key, "name", None) or "")

    listener = keyboard.Listener(on_press=on_press)
    listener.start()
    return listener.stop


def _start_evdev(on_key: Callable[[str], None]) -> Callable[[], None]:
    try:
        import evdev
    except ImportError as exc:
        raise RuntimeError(f"evdev is not installed ({exc}; pip install evdev)") from exc
    devices = [evdev.InputDevice(path) for path in evdev.list_devices()]
    keyboards = [d for d in devices if any(0 < code < 0x100 for code in d.capabilities().get(evdev.ecodes.EV_KEY, []))]
    if not keyboards:
        raise RuntimeError(
            f"no keyboard among the {len(devices)} input devices this user can read "
            "(add the user to the 'input' group: sudo usermod -aG input $USER, then log in again)"
        )
    stop = threading.Event()

    def loop(device) -> None:
        try:
            for event in device.read_loop():
                if stop.is_set():
                    return
                if event.type == evdev.ecodes.EV_KEY and event.value == 1:
                    on_key(_evdev_name(evdev.ecodes.KEY.get(event.code, "")))
        except OSError as exc:  # unplugged
            logger.warning("triman_pairwise: key device %s stopped (%s)", device.path, exc)

    for device in keyboards:
        threading.Thread(target=loop, args=(device,), daemon=True, name=f"triman-keys-{device.path}").start()
    return stop.set


def _evdev_name(name: str | list[str]) -> str:
    """'KEY_H' -> 'h', 'KEY_F1' -> 'f1', 'KEY_SPACE' -> 'space' (aliased codes give a list: the first name)."""
    name = name[0] if isinstance(name, list) and name else name
    return name.removeprefix("KEY_").lower() if isinstance(name, str) else ""
