"""piper_sdk's interface on one CAN channel: opened without the SDK's own port checks, closed without leaks.

`C_PiperInterface_V2(channel, judge_flag=False, can_auto_init=False)` then `CreateCanBus(channel, bustype=...)`
works on any python-can interface (socketcan for arms, `triman_sim` for the simulator). piper_sdk 0.6.2 returns the
same object for a channel name it has seen, and its `DisconnectPort` stops only the reading thread: the CanMonitor
thread (every 50 ms) and the frame-rate counter go on for the life of the process, so `close_interface` stops them.
"""

from lerobot_triman.piper_frames import FrameLog


def open_interface(channel: str, bustype: str, *, piper_init: bool) -> tuple[object, FrameLog]:
    """A connected piper_sdk interface on `channel` and the FrameLog hooked to it before its first frame.
    `piper_init`: send the SDK's connect queries (joint limits 0x472, firmware 0x4AF); without it nothing is sent."""
    from piper_sdk import C_PiperInterface_V2

    sdk = C_PiperInterface_V2(channel, judge_flag=False, can_auto_init=False)
    sdk.CreateCanBus(channel, bustype=bustype, judge_flag=False)
    frames = FrameLog(sdk)
    sdk.ConnectPort(piper_init=piper_init)
    return sdk, frames


def close_interface(sdk) -> None:
    """Disconnect, and stop the two threads piper_sdk's DisconnectPort leaves running (ConnectPort starts them
    again)."""
    sdk.DisconnectPort()
    own = vars(sdk)  # piper_sdk's private attributes (a stand-in for the SDK may have none)
    monitor_stop = own.get("_C_PiperInterface_V2__can_monitor_stop_event")
    fps_counter = own.get("_C_PiperInterface_V2__fps_counter")
    if monitor_stop is not None:
        monitor_stop.set()
    if fps_counter is not None:
        fps_counter.stop()
