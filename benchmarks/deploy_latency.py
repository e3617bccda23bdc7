"""`act_siglip2` at 50 Hz on `triman_piper` (sim backend): the robot loop's per-tick latency with the policy in it.

The loop is lerobot-rollout's base strategy: per tick read the robot (21 joints, three 96x128 wrist cameras), run
LeRobot's `SyncInferenceEngine` (the engine lerobot-rollout uses: preprocessor, `select_action`, postprocessor),
send the action, sleep to the next 20 ms tick. ACT at the paper's configuration (dim 512, chunk 100), untrained
(random weights: timing does not depend on them), with the tiny SigLIP 2 tower of the tests and with the
Base-Patch16-256 architecture; each with chunked execution (`n_action_steps` = 100: one inference per 100 ticks)
and with temporal ensembling (`n_action_steps` = 1, coefficient 0.01, the paper's: an inference every tick).

Prints per configuration: ticks run, per-tick work (read + act + send) p50/p90/p99/max, the share of ticks whose
work fits 20 ms, the action-chunk latency (`predict_action_chunk` alone, median), and the loop's achieved rate.
A loop that overruns runs late (no ticks skipped), as lerobot-rollout's does. The robot loop with no policy runs
first, in the same process, as the baseline.

    python benchmarks/deploy_latency.py [--seconds 10] [--device cpu|cuda] [--towers tiny,base]

On a GPU (`--device cuda`) the same script prints the same figures for the paper's configuration; a run of the
default settings takes about 2-3 minutes there (mostly start-up and the base tower's CPU-side work).
"""

import argparse
import os
import statistics
import tempfile
import time

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.factory import make_pre_post_processors
from lerobot.rollout.inference.sync import SyncInferenceEngine
from lerobot.utils.constants import ACTION, OBS_STR
from lerobot.utils.feature_utils import build_dataset_frame, hw_to_dataset_features
from lerobot.utils.robot_utils import precise_sleep
from policy_latency import BASE, TINY

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config
from lerobot_triman.policies.act_siglip2.modeling_act_siglip2 import VISION_CONFIG_KEYS, ACTSiglip2Policy

MODES = {
    "chunked (n_action_steps=100)": {},
    "temporal ensembling (0.01)": {"n_action_steps": 1, "temporal_ensemble_coeff": 0.01},
}


def make_policy(robot, tower: str, device: str, mode: dict):
    features = hw_to_dataset_features(robot.observation_features, OBS_STR)
    inputs = {
        key: PolicyFeature(FeatureType.VISUAL, (3, *spec["shape"][:2]))
        if spec["dtype"] == "video"
        else PolicyFeature(FeatureType.STATE, spec["shape"])
        for key, spec in features.items()
    }
    vision = {k: getattr(TINY if tower == "tiny" else BASE, k) for k in VISION_CONFIG_KEYS}
    config = ACTSiglip2Config(
        input_features=inputs,
        output_features={ACTION: PolicyFeature(FeatureType.ACTION, (21,))},
        siglip2_vision_config=vision,
        device=device,
        **mode,
    )
    torch.manual_seed(0)
    policy = ACTSiglip2Policy(config).to(device).eval()
    vector = {"mean": torch.zeros(21), "std": torch.full((21,), 30.0)}
    pre, post = make_pre_post_processors(config, dataset_stats={"observation.state": vector, ACTION: vector})
    return policy, pre, post


def loop(robot, engine, seconds: float, fps: int) -> dict:
    """lerobot-rollout's base loop for `seconds`; `engine` None: read and hold position (the baseline)."""
    features = hw_to_dataset_features(robot.observation_features, OBS_STR)
    names = list(robot.action_features)
    period, work, periods = 1.0 / fps, [], []
    start = last = time.perf_counter()
    while time.perf_counter() - start < seconds:
        began = time.perf_counter()
        obs = robot.get_observation()
        if engine is None:
            action = {k: obs[k] for k in names}
        else:
            values = engine.get_action(build_dataset_frame(features, obs, prefix=OBS_STR))
            action = dict(zip(names, values.tolist(), strict=True))
        robot.send_action(action)
        work.append(time.perf_counter() - began)
        precise_sleep(max(period - (time.perf_counter() - began), 0.0))
        now = time.perf_counter()
        periods.append(now - last)
        last = now
    return {"work": np.array(work) * 1e3, "period": np.array(periods[1:]) * 1e3}


def chunk_latency(policy, pre, robot, device: str, repeats: int = 5) -> float:
    from lerobot.policies.utils import prepare_observation_for_inference

    features = hw_to_dataset_features(robot.observation_features, OBS_STR)
    frame = build_dataset_frame(features, robot.get_observation(), prefix=OBS_STR)
    with torch.inference_mode():
        batch = pre(prepare_observation_for_inference(frame, torch.device(device), "bench", "triman_piper"))
        times = []
        for _ in range(repeats + 1):
            if device == "cuda":
                torch.cuda.synchronize()
            began = time.perf_counter()
            policy.predict_action_chunk(batch)
            if device == "cuda":
                torch.cuda.synchronize()
            times.append(time.perf_counter() - began)
    return statistics.median(times[1:]) * 1e3


def report(name: str, r: dict, fps: int, chunk_ms: float | None) -> None:
    w, budget = r["work"], 1e3 / fps
    p = np.percentile(w, [50, 90, 99])
    chunk = f"{chunk_ms:8.1f}" if chunk_ms is not None else f"{'-':>8}"
    rate = 1e3 / r["period"].mean() if len(r["period"]) else float("nan")
    print(
        f"{name:46}{len(w):>6}{p[0]:>8.1f}{p[1]:>8.1f}{p[2]:>8.1f}{w.max():>8.1f}"
        f"{100 * (w <= budget).mean():>8.1f}%{chunk}{rate:>8.1f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="per configuration")
    parser.add_argument("--fps", type=int, default=50)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--towers", default="tiny,base")
    args = parser.parse_args()
    os.environ.setdefault("HF_LEROBOT_CALIBRATION", tempfile.mkdtemp(prefix="deploy-bench-"))
    from lerobot_triman.robots import TriManPiper, TriManPiperConfig

    name = torch.cuda.get_device_name() if args.device == "cuda" else f"CPU ({torch.get_num_threads()} threads)"
    print(f"device: {name}; load average {os.getloadavg()[0]:.1f}; {args.seconds:.0f} s per configuration")
    robot = TriManPiper(TriManPiperConfig(backend="sim", id="bench", feedback_timeout_s=0.5))
    robot.connect()
    try:
        print(f"{'':46}{'ticks':>6}{'p50':>8}{'p90':>8}{'p99':>8}{'max':>8}{'<=20ms':>9}{'chunk':>8}{'Hz':>8}")
        print(f"{'':46}{'':>6}{'ms':>8}{'ms':>8}{'ms':>8}{'ms':>8}{'':>9}{'ms':>8}")
        report("robot loop, no policy (baseline)", loop(robot, None, args.seconds, args.fps), args.fps, None)
        for tower in args.towers.split(","):
            for mode_name, mode in MODES.items():
                policy, pre, post = make_policy(robot, tower, args.device, mode)
                chunk = chunk_latency(policy, pre, robot, args.device)
                engine = SyncInferenceEngine(
                    policy,
                    pre,
                    post,
                    {**hw_to_dataset_features(robot.action_features, ACTION)},
                    list(robot.action_features),
                    "bench",
                    args.device,
                    "triman_piper",
                )
                policy.reset()
                report(f"{tower} tower, {mode_name}", loop(robot, engine, args.seconds, args.fps), args.fps, chunk)
    finally:
        robot.disconnect()
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
