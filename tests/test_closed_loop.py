"""`benchmarks/closed_loop.py` end to end at toy size: person-like demonstrations with objects moved, stock
lerobot-dats and lerobot-train, held-out loss per checkpoint, LeRobot's rollout in `triman_sim`, the stored part
and the tables rebuilt from it; a stored part is reused, and refused under other settings."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from benchmarks import closed_loop as study
from benchmarks import closed_loop_stats as stats
from benchmarks.knn_chunk_policy import identity_processors
from lerobot_triman.envs.triman_sim import TriManSimEnv
from lerobot_triman.envs.triman_sim.demonstrations import ScriptedDriver, run_episode

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "closed_loop.py"
TOY = [
    "--tasks=bag_tape",
    "--seeds=0",
    "--demonstrations=1",
    "--heldout=1",
    "--epochs=0.02",
    "--checkpoint-every=5",
    "--trials=1",
    "--temporal-ensemble=0",
    "--dim-model=16",
    "--layers=1",
    "--cap-factor=0.05",
]


def closed_loop(*args, tmp_path):
    command = [sys.executable, str(SCRIPT), *args, f"--work={tmp_path / 'work'}", f"--results={tmp_path / 'results'}"]
    return subprocess.run(command, capture_output=True, text=True, timeout=600, env={**os.environ, "CI": "1"})


def test_a_part_trains_measures_and_stores_its_trials_and_the_table_is_rebuilt(tmp_path):
    result = closed_loop(*TOY, tmp_path=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:] + result.stdout[-3000:]

    [part] = stats.load_results(tmp_path / "results")  # the schema of #21, validated
    assert part["file"] == "bag_tape_seed0.json" and part["settings"]["operator"] == "person"
    config = part["config"]["bag_tape"]
    raw, dats = config["raw"], config["dats"]
    assert raw["frames"] > dats["frames"] > 0 and raw["steps"] % 5 == 0 and dats["steps"] <= raw["steps"]
    assert config["dats_equal_steps"]["steps"] == raw["steps"]  # the paper's protocol: equal steps
    assert raw["epochs"] == round(raw["steps"] * 16 / raw["frames"], 2) >= 0.02
    for name in ("raw", "dats"):
        held = part["training"][name]["heldout_l1"]
        assert [step for step, _ in held] == list(range(5, raw["steps"] + 1, 5)) and all(v > 0 for _, v in held)
        assert part["training"][name]["train_l1"]
    policies = {t["policy"] for t in part["trials"]}
    assert policies == {"raw", "dats", "dats_equal_steps", "knn_raw", "knn_dats"}
    cap = part["trials"][0]["cap_s"]
    assert cap == round(round(0.05 * max(part["data"]["demonstration_s"]) * 25) / 25, 3)
    assert all(t["end"] == "cap" and t["completion_s"] is None and t["trial_seed"] == 10_000 for t in part["trials"])
    assert part["data"]["coverage_pct"]["raw"] < part["data"]["coverage_pct"]["dats"]
    times = part["data"]["demonstration_success_s"]  # the demonstration's own time to success, per timeline
    assert times["dats"][0] < times["gap"][0] < times["raw"][0] < part["data"]["demonstration_s"][0]
    assert len(part["fingerprint"]) == 16 and isinstance(part["dirty"], list)
    checkpoint = tmp_path / "work/bag_tape/seed0/train_dats/checkpoints" / f"{raw['steps']:06d}" / "pretrained_model"
    saved = json.loads((checkpoint / "config.json").read_text())
    assert saved["chunk_size"] == saved["n_action_steps"] == 50 and saved["dim_model"] == 16  # 2 s at 25 Hz

    row = next(line for line in result.stdout.splitlines() if line.startswith("| bag_tape | raw | chunk | 0/1 |"))
    again = closed_loop("--table", tmp_path=tmp_path)
    assert again.returncode == 0 and row in again.stdout.splitlines()

    reused = closed_loop(*TOY, tmp_path=tmp_path)  # stored: nothing runs again
    assert reused.returncode == 0 and "bag_tape seed 0" not in reused.stdout and row in reused.stdout.splitlines()
    other = closed_loop(*TOY, "--trials=2", tmp_path=tmp_path)
    assert other.returncode != 0 and "was made with other settings" in other.stderr


class Replay(torch.nn.Module):
    """One demonstration's actions, one per step and the last one held: open loop, it succeeds where the
    demonstration did, at the same step."""

    def __init__(self, actions):
        super().__init__()
        self.actions = torch.as_tensor(np.asarray(actions), dtype=torch.float32)
        self.step = 0

    def reset(self) -> None:
        self.step = 0

    def select_action(self, batch: dict) -> torch.Tensor:
        action = self.actions[min(self.step, len(self.actions) - 1)]
        self.step += 1
        return action.expand(len(batch["observation.state"]), -1)


def test_a_successful_trial_reports_the_step_the_env_first_saw_success():
    """The closed-loop study's success path: LeRobot's rollout of a policy that replays the scripted operator's
    demonstration of the trial's own seed succeeds, its completion time the env's `steps_to_success` / fps."""
    args = study.parse_args([])
    seed = 10_000
    env = TriManSimEnv("bag_tape", fps=args.fps, terminate_on_success=False, render_mode=None, **study.variation(args))
    demonstration = run_episode(env, ScriptedDriver("bag_tape", args.fps, seed), seed)
    assert demonstration["success"] and demonstration["steps_to_success"] < len(demonstration["actions"])
    cap = len(demonstration["actions"]) + args.fps
    trials = study.evaluate("bag_tape", Replay(demonstration["actions"]), identity_processors(), args, [seed], cap)
    completion = round(demonstration["steps_to_success"] / args.fps, 4)
    assert trials == [{"trial_seed": seed, "success": True, "completion_s": completion, "end": "success"}]
