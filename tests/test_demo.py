"""The README's main job: `lerobot-dats --demo`, run as a user runs it."""

import json
import os
import subprocess
import sys
from pathlib import Path

from lerobot.datasets.lerobot_dataset import LeRobotDataset


def test_demo_builds_retimes_and_audits_the_lid_eraser_example(tmp_path):
    folder = tmp_path / "demo"
    script = Path(sys.executable).parent / "lerobot-dats"
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    result = subprocess.run(
        [str(script), "--demo", "--output-root", str(folder)], capture_output=True, text=True, env=env, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "| All / macro-mean | 4 | 16 |" in result.stdout
    assert f"Retimed dataset (dats): local/lid_eraser_dats at {folder / 'lid_eraser_dats'}" in result.stdout

    report = json.loads((folder / "lid_eraser_dats/meta/dats/report.json").read_text())
    for episode in report["episodes"]:
        d, c = episode["durations_s"], episode["coverage"]
        assert d["dats"] < d["gap"] < d["raw"] and c["dats"] > c["raw"]
        assert episode["status"] == "OPTIMAL"
    out = LeRobotDataset("local/lid_eraser_dats", root=folder / "lid_eraser_dats", video_backend="pyav")
    assert out.num_episodes == 4 and len(out.meta.video_keys) == 3
    assert out[len(out) - 1]["observation.images.aux_wrist"].shape == (3, 96, 128)

    # Run again: the demo folder is rebuilt, not refused.
    again = subprocess.run(
        [str(script), "--demo", "--output-root", str(folder), "--timeline", "gap"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert again.returncode == 0, again.stderr[-3000:]
    assert (folder / "lid_eraser_gap/meta/dats/report.json").exists()
