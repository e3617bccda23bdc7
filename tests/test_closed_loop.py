"""`benchmarks/closed_loop.py` end to end at toy size: scripted demonstrations, stock lerobot-dats and
lerobot-train, LeRobot's rollout in `triman_sim`, and the table."""

import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "closed_loop.py"


def test_closed_loop_pipeline_runs_through_the_stock_commands(tmp_path):
    out = tmp_path / "closed_loop"
    command = [sys.executable, str(SCRIPT), "--tasks=bag_tape", "--demonstrations=2", "--steps=2", "--trials=1"]
    command += ["--timelines=dats", "--episode-length=20", "--dim-model=16", "--layers=1", f"--out={out}"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, env={**os.environ, "CI": "1"})
    assert result.returncode == 0, result.stderr[-3000:] + result.stdout[-3000:]

    report = json.loads((out / "results.json").read_text())["results"]["bag_tape"]
    assert report["trials"]["dats"] == {"seeds": [10_000], "steps_to_success": [-1]}  # 20 steps cannot tape a bag
    raw, dats = report["audit"]["raw"], report["audit"]["dats"]
    assert raw["coverage"] < dats["coverage"] <= 100.0 and dats["length_s"] < raw["length_s"]
    config = json.loads((out / "bag_tape/train_dats/checkpoints/000002/pretrained_model/config.json").read_text())
    assert config["input_features"]["observation.environment_state"]["shape"] == [30]  # the retimed wrist views
    assert config["chunk_size"] == 100 and config["dim_model"] == 16
    row = next(line for line in result.stdout.splitlines() if line.startswith("| bag_tape | DATS | 0/1 | - | - | "))
    again = subprocess.run([sys.executable, str(SCRIPT), "--table", f"--out={out}"], capture_output=True, text=True)
    assert again.returncode == 0 and row in again.stdout.splitlines()
