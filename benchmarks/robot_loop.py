"""The 50 Hz control loop of `triman_piper` on the sim backend: period, compute time and feedback age.

Runs the loop LeRobot's record loop runs (read all three arms and cameras, send a command to all three arms,
sleep to the next 20 ms tick with LeRobot's `precise_sleep`) for --seconds, with the scripted operator driving.
The baseline, run first in the same process, is the same loop doing nothing but sleeping: the machine's own
timing jitter. The three simulated arms (200 Hz CAN feedback each) run in this process too, so the figures are
pessimistic for hardware, where the arms are not simulated by the same interpreter. Target: p99 period within
2 ms of 20 ms.

    python benchmarks/robot_loop.py [--seconds 60] [--fps 50] [--out benchmarks/results/robot_loop.json]

`--out` also stores the figures (ms), the configuration and the git revision as JSON.
"""

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from lerobot.utils.robot_utils import precise_sleep

from lerobot_triman.robots import TriManPiper, TriManPiperConfig
from lerobot_triman.teleoperators import TriManScripted, TriManScriptedConfig


def run(seconds: float, fps: int, step) -> dict[str, list[float]]:
    period = 1.0 / fps
    periods, work = [], []
    last = start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        began = time.perf_counter()
        step()
        work.append(time.perf_counter() - began)
        precise_sleep(max(period - (time.perf_counter() - began), 0.0))
        now = time.perf_counter()
        periods.append(now - last)
        last = now
    return {"period": periods[1:], "work": work}


def pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--fps", type=int, default=50)
    parser.add_argument("--out", type=Path, help="also write the figures as JSON here")
    args = parser.parse_args()

    baseline = run(args.seconds, args.fps, lambda: None)

    # Feedback older than 0.5 s (not the 0.1 s default) stops the loop: this measures ages rather than failing.
    robot = TriManPiper(TriManPiperConfig(backend="sim", id="bench", feedback_timeout_s=0.5))
    teleop = TriManScripted(TriManScriptedConfig())
    robot.connect()
    teleop.connect()
    ages: list[float] = []

    def step():
        robot.get_observation()
        now = time.time()
        ages.extend(now - arm.sdk.GetArmJointMsgs().time_stamp for arm in robot.arms.values())
        robot.send_action(teleop.get_action())

    try:
        loop = run(args.seconds, args.fps, step)
    finally:
        robot.disconnect()

    target = 1e3 / args.fps
    series = {
        "baseline period (sleep only)": baseline["period"],
        "robot loop period": loop["period"],
        "robot loop work": loop["work"],
        "feedback age": ages,
    }
    print(f"{'':28}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}")
    for name, values in series.items():
        print(f"{name:28}{pct(values, 50):>9.2f}{pct(values, 99):>9.2f}{max(values) * 1e3:>9.2f}")
    for name, values in (("baseline", baseline["period"]), ("robot loop", loop["period"])):
        p99 = pct(values, 99)
        print(
            f"{name}: {len(values)} ticks at {args.fps} Hz, mean period {statistics.fmean(values) * 1e3:.2f} ms, "
            f"p99 {p99:.2f} ms: {'within' if abs(p99 - target) <= 2 else 'OUTSIDE'} {target:.0f} ± 2 ms"
        )
    ratio = pct(loop["period"], 99) / pct(baseline["period"], 99)
    print(f"robot loop p99 period / baseline p99 period: {ratio:.3f}")
    if args.out:
        revision = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
        figures = {
            name: {"p50_ms": pct(v, 50), "p99_ms": pct(v, 99), "max_ms": max(v) * 1e3} for name, v in series.items()
        }
        result = {
            "command": " ".join(["python", *sys.argv]),
            "seconds": args.seconds,
            "fps": args.fps,
            "git_revision": revision,
            "machine": f"{platform.processor() or platform.machine()}, CPython {platform.python_version()}",
            "figures": figures,
            "p99_period_ratio_to_baseline": ratio,
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
