"""`triman_pairwise` configuration checks, the key map (hold / resume) and the key listener's robustness."""

import logging
import sys
import types

import pytest

from lerobot_triman.piper_spec import REST_POSE
from lerobot_triman.teleoperators import TriManPairwise, TriManPairwiseConfig
from lerobot_triman.teleoperators.triman_pairwise import keys
from lerobot_triman.teleoperators.triman_pairwise.keys import NoKeyboardError, start_key_listener


def test_the_defaults_are_valid_and_keys_are_normalised():
    config = TriManPairwiseConfig()
    assert config.keys == {"1": "LR", "2": "LO", "3": "RO", "h": "hold", "r": "resume"}
    config = TriManPairwiseConfig(keys={1: "LR", "F1": "LO", "Space": "RO", "H": "hold"})
    assert config.keys == {"1": "LR", "f1": "LO", "space": "RO", "h": "hold"}


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"keys": {"12": "LR", "2": "LO", "3": "RO"}}, r"'12' is not a key: use one character .* or one of space"),
        ({"keys": {"1": "LR", "2": "LO", "3": "RR"}}, r"'3' maps to 'RR'; use one of LR, LO, RO, hold, resume"),
        ({"keys": {"h": "LR", "H": "hold", "2": "LO", "3": "RO"}}, r"'H' collides .* \('LR' and 'hold'.*keep one"),
        (
            {"keys": {"1": "LR", "2": "LO", "h": "hold"}},
            r"--teleop.keys gives no key for RO: every mode needs one .* 3: RO",
        ),
        ({"mapping": {"LR": ["L", "R"], "LO": ["L", "O"]}}, r"--teleop.mapping gives no arms for RO: add e.g."),
        ({"mapping": {"LR": ["L", "L"], "LO": ["L", "O"], "RO": ["O", "R"]}}, r"LR -> \['L', 'L'\] must be the two"),
        ({"mapping": {"LR": ["L", "O"], "LO": ["L", "R"], "RO": ["O", "R"]}}, r"LR -> \['L', 'O'\] must be the two"),
        ({"mapping": {"LR": ["L", "R"], "LO": ["L", "O"], "RO": ["O", "R"], "LX": ["L", "X"]}}, r"unknown mode 'LX'"),
        ({"mode": "OL"}, r"--teleop.mode must be one of LR, LO, RO; got 'OL'"),
        ({"engage": "snap"}, r"--teleop.engage must be one of gate, offset"),
        ({"leader": "gello"}, r"--teleop.leader must be one of piper, sim, scripted"),
        ({"keyboard": "x11"}, r"--teleop.keyboard must be one of auto"),
        ({"tolerance_deg": 0.0}, r"--teleop.tolerance_deg must be a positive number, got 0.0"),
        ({"max_step_mm": -1.0}, r"--teleop.max_step_mm must be a positive number"),
        ({"max_step_deg": float("nan")}, r"--teleop.max_step_deg must be a positive number"),
        ({"leader_timeout_s": 0}, r"--teleop.leader_timeout_s must be a positive number"),
        ({"leader_gripper_range_mm": [70.0, 0.0]}, r"leader_gripper_range_mm must be \[closed, open\] in mm"),
        ({"follower_gripper_range_mm": [0.0]}, r"follower_gripper_range_mm must be \[closed, open\]"),
    ],
)
def test_bad_configurations_say_which_entry_and_how_to_fix_it(changes, message):
    with pytest.raises(ValueError, match=message):
        TriManPairwiseConfig(**changes)


def test_swapped_leaders_in_a_mode_are_allowed():
    config = TriManPairwiseConfig(mapping={"LR": ["R", "L"], "LO": ["O", "L"], "RO": ["O", "R"]})
    assert TriManPairwise(config).switch.mapping["LR"] == ("R", "L")


def test_hold_and_resume_keys():
    keymap = {"1": "LR", "2": "LO", "3": "RO", "space": "hold", "R": "resume"}
    t = TriManPairwise(TriManPairwiseConfig(leader="sim", keyboard="none", keys=keymap))
    leaders = {c: dict(REST_POSE) for c in "AB"}

    def press(key):
        t._on_key(key)
        t.switch.step(leaders)
        return t.switch.mode, t.switch.on_hold

    assert press("space") == ("LR", True)
    assert press("2") == ("LO", True)  # the pair resume engages; still on hold
    assert press("R") == ("LO", False)  # letters match either case
    assert press("x") == ("LO", False)  # not a key of the map


class FakeKey:
    def __init__(self, char=None, name=None):
        self.char, self.name = char, name


def fake_pynput(monkeypatch):
    listeners = []

    class Listener:
        def __init__(self, on_press):
            self.on_press, self.running = on_press, False
            listeners.append(self)

        def start(self):
            self.running = True

        def stop(self):
            self.running = False

    monkeypatch.setitem(sys.modules, "pynput", types.SimpleNamespace(keyboard=types.SimpleNamespace(Listener=Listener)))
    monkeypatch.setenv("DISPLAY", ":0")
    return listeners


def test_an_exception_in_the_key_callback_never_kills_the_listener(monkeypatch, caplog):
    listeners = fake_pynput(monkeypatch)
    pressed = []

    def on_key(key):
        pressed.append(key)
        if key == "1":
            raise RuntimeError("boom")

    stop = start_key_listener("pynput", on_key)
    (listener,) = listeners
    with caplog.at_level(logging.ERROR):
        listener.on_press(FakeKey(char="1"))  # pynput stops its listener when a callback raises: this must not
    listener.on_press(FakeKey(name="f1"))
    assert pressed == ["1", "f1"] and "handling key '1' failed" in caplog.text
    stop()
    assert not listener.running


def no_keyboard(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setitem(sys.modules, "evdev", None)  # import evdev fails


def test_the_listener_says_why_each_backend_is_unusable(monkeypatch):
    no_keyboard(monkeypatch)
    with pytest.raises(NoKeyboardError) as info:
        start_key_listener("auto", print)
    assert set(info.value.reasons) == {"pynput", "evdev"}
    assert "no DISPLAY or WAYLAND_DISPLAY" in info.value.reasons["pynput"]
    assert "evdev is not installed" in info.value.reasons["evdev"]
    assert start_key_listener("none", print) is None


def test_evdev_without_readable_keyboards_points_at_the_input_group(monkeypatch):
    no_keyboard(monkeypatch)
    monkeypatch.setitem(sys.modules, "evdev", types.SimpleNamespace(list_devices=lambda: []))
    with pytest.raises(NoKeyboardError, match=r"evdev: no keyboard among the 0 input devices .*'input' group"):
        start_key_listener("evdev", print)


def test_real_leaders_without_a_key_backend_fail_connect_with_the_fix(monkeypatch):
    no_keyboard(monkeypatch)
    t = TriManPairwise(TriManPairwiseConfig(leader="piper"))
    with pytest.raises(ConnectionError) as info:
        t.connect()
    message = str(info.value)
    for part in (
        "pynput: no DISPLAY",
        "evdev: evdev is not installed",
        "desktop session",
        "pip install evdev",
        "'input' group",
        "--teleop.keyboard=none",
    ):
        assert part in message
    assert t.leaders == {} and not t.is_connected  # failed before touching the CAN interfaces


def test_evdev_key_names():
    assert keys._evdev_name("KEY_H") == "h" and keys._evdev_name(["KEY_F1", "KEY_X"]) == "f1"
    assert keys._evdev_name("KEY_SPACE") == "space" and keys._evdev_name(None) == ""
