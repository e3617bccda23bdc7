"""Run one of AgileX's demo scripts, as shipped in the piper_sdk wheel (`piper_sdk/demo/V2/`), unchanged but for
the channel: piper_sdk's CAN wrapper is handed the simulator's channel (python-can interface `triman_sim`) for
whatever interface name the demo opens ("can0"), without the kernel checks a socketcan name gets.

    python -u -m tests.agilex_demo CHANNEL piper_ctrl_enable.py
"""

import runpy
import sys
from pathlib import Path

import piper_sdk
from piper_sdk.interface import piper_interface_v2

DEMOS = Path(piper_sdk.__file__).parent / "demo" / "V2"


def main() -> None:
    channel, demo = sys.argv[1], sys.argv[2]
    wrapper = piper_interface_v2.C_STD_CAN

    def on_the_simulator(_name, _bustype, bitrate, _judge_flag, auto_init, callback):
        return wrapper(channel, "triman_sim", bitrate, False, auto_init, callback)

    piper_interface_v2.C_STD_CAN = on_the_simulator
    runpy.run_path(str(DEMOS / demo), run_name="__main__")


if __name__ == "__main__":
    main()
