"""A whole recording session on the sim backend, with every default: does it survive, and does it keep time?

Runs `lerobot-triman-record` as the README does (the scripted operator performing `lid_eraser`, three 96x128 sim
wrist cameras, default feedback timeout 0.1 s), for --episodes episodes of --episode-time-s, in a subprocess, and
reports whether it recorded to the end, its wall time, how often the record loop ran slower than 50 Hz (LeRobot's
own warning), and from the simulator's trace (`tests/sim_trace.py`) how far and how fast each arm moved before it
engaged (the largest joint's travel, deg, and its peak speed, deg/s). The baseline, in the same run, is one episode
of the same session: the time of a session is compared with episodes x the baseline's.

    python benchmarks/record_session.py [--episodes 10] [--episode-time-s 20]
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parents[1]))
from tests.sim_trace import load, peak_speeds

BIN = Path(sys.executable).parent


def record(folder: Path, episodes: int, episode_time_s: float) -> tuple[int, float, str]:
    cmd = [
        str(BIN / "lerobot-triman-record"),
        "--robot.type=triman_piper",
        "--robot.backend=sim",
        "--robot.id=sim",
        f"--robot.sim_trace={folder / 'trace.npz'}",
        "--teleop.type=triman_pairwise",
        "--teleop.leader=scripted",
        "--teleop.script=lid_eraser",
        "--dataset.repo_id=local/raw",
        f"--dataset.root={folder / 'raw'}",
        "--dataset.fps=50",
        f"--dataset.num_episodes={episodes}",
        f"--dataset.episode_time_s={episode_time_s}",
        "--dataset.reset_time_s=0",
        "--dataset.push_to_hub=false",
        "--dataset.single_task=Put both erasers in the box and close the lid",
        "--display_data=false",
        "--play_sounds=false",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    began = time.perf_counter()
    result = subprocess.run(cmd, capture_output=True, text=True, env=env)
    return result.returncode, time.perf_counter() - began, result.stderr


def summary(folder: Path, episodes: int) -> str:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/raw", root=folder / "raw", video_backend="pyav")
    slow = sum(line.count("slower") for line in (folder / "stderr.txt").read_text().splitlines())
    trace, engaged = load(folder / "trace.npz")
    rows = trace["left"]
    before = []
    for arm, arm_rows in trace.items():
        until = engaged.get(arm, np.inf)
        moved = arm_rows[arm_rows[:, 0] < until]
        travel = float(np.abs(moved[-1, 1:7] - moved[0, 1:7]).max()) if len(moved) else 0.0
        before.append(f"{arm} {travel:.2f} deg at up to {peak_speeds(arm_rows, until)[0]:.1f} deg/s")
    return (
        f"{ds.num_episodes}/{episodes} episodes, {ds.num_frames} frames; record loop 'slower than 50 Hz' warnings: "
        f"{slow}; simulator trace {len(rows)} steps over {rows[-1, 0] - rows[0, 0]:.0f} s; before engaging: "
        + ", ".join(before)
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--episode-time-s", type=float, default=20.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name, episodes in (("baseline (1 episode)", 1), (f"session ({args.episodes} episodes)", args.episodes)):
            folder = Path(tmp) / name.split()[0]
            folder.mkdir()
            rc, wall, stderr = record(folder, episodes, args.episode_time_s)
            (folder / "stderr.txt").write_text(stderr)
            if rc != 0:
                print(f"{name}: FAILED (exit {rc}) after {wall:.0f} s:\n{stderr[-2000:]}")
                sys.exit(1)
            print(f"{name}: recorded to the end in {wall:.0f} s; {summary(folder, episodes)}")
            if episodes == 1:
                baseline = wall
        print(f"session / ({args.episodes} x baseline) = {wall / (args.episodes * baseline):.2f}")


if __name__ == "__main__":
    main()
