"""`act_siglip2` at 50 Hz on `triman_piper` (sim backend): the robot loop's per-tick latency with the policy in it.

The loop is lerobot-rollout's base strategy: per tick read the robot (21 joints, three 96x128 wrist cameras), run
LeRobot's `SyncInferenceEngine` (the engine lerobot-rollout uses: preprocessor, `select_action`, postprocessor),
send the action, sleep to the next 20 ms tick. ACT at the paper's configuration (dim 512, chunk 100), untrained
(random weights: timing does not depend on them), with the tiny SigLIP 2 tower of the tests and with the
Base-Patch16-256 architecture; each with chunked execution (`n_action_steps` = 100: one inference per 100 ticks)
and with temporal ensembling (`n_action_steps` = 1, coefficient 0.01, the paper's: an inference every tick).

Prints two tables. Per synchronous configuration, the work of a tick (read + act + send, ms) p50/p90/p99/max, the
share of ticks whose work fits the 20 ms tick, and the action-chunk latency (`predict_action_chunk` alone,
median). Then, for every configuration, synchronous and async alike, one metric with one definition: the
intervals between consecutive actions sent to the robot (ms) p50/p90/p99/max, their share within 22 ms (20 ms +
10 %), and the rate of actions sent (actions per second, first to last). A synchronous loop that overruns runs
late (no ticks skipped), as lerobot-rollout's does. The robot loop with no policy runs first, in the same process,
as the baseline. Then async inference (`--async-towers`): lerobot-triman-policy-server in its own process,
LeRobot's `RobotClient` here with its own control loop, chunks of 100, requesting the next chunk at half a queue.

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
    period, work, sent = 1.0 / fps, [], []
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        began = time.perf_counter()
        obs = robot.get_observation()
        if engine is None:
            action = {k: obs[k] for k in names}
        else:
            values = engine.get_action(build_dataset_frame(features, obs, prefix=OBS_STR))
            action = dict(zip(names, values.tolist(), strict=True))
        robot.send_action(action)
        sent.append(time.perf_counter())
        work.append(sent[-1] - began)
        precise_sleep(max(period - (time.perf_counter() - began), 0.0))
    return {"work": np.array(work) * 1e3, "sent": np.array(sent)}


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


def report_work(name: str, r: dict, fps: int, chunk_ms: float | None) -> None:
    w, budget = r["work"], 1e3 / fps
    p = np.percentile(w, [50, 90, 99])
    chunk = f"{chunk_ms:8.1f}" if chunk_ms is not None else f"{'-':>8}"
    fits = 100 * (w <= budget).mean()
    print(f"{name:46}{len(w):>6}{p[0]:>8.1f}{p[1]:>8.1f}{p[2]:>8.1f}{w.max():>8.1f}{fits:>8.1f}%{chunk}")


def report_actions(name: str, sent: np.ndarray, fps: int) -> None:
    """The intervals between consecutive actions sent to the robot, and the rate of actions sent."""
    gaps = np.diff(sent) * 1e3
    p = np.percentile(gaps, [50, 90, 99]) if len(gaps) else [float("nan")] * 3
    rate = (len(sent) - 1) / (sent[-1] - sent[0]) if len(sent) > 1 else float("nan")
    late = 100 * (gaps <= 1e3 / fps * 1.1).mean() if len(gaps) else float("nan")
    top = gaps.max() if len(gaps) else float("nan")
    print(f"{name:46}{len(sent):>8}{p[0]:>8.1f}{p[1]:>8.1f}{p[2]:>8.1f}{top:>8.1f}{late:>8.1f}%{rate:>10.1f}")


def async_run(robot_config, policy, pre, post, seconds: float, fps: int, device: str) -> dict:
    """LeRobot's async inference on localhost: lerobot-triman-policy-server in its own process, LeRobot's
    RobotClient here running its own control loop; returns the times (s) the robot was sent each action."""
    import signal
    import socket
    import subprocess
    import sys
    import threading
    from pathlib import Path

    from lerobot.async_inference.configs import RobotClientConfig
    from lerobot.async_inference.robot_client import RobotClient

    work = Path(tempfile.mkdtemp(prefix="deploy-async-"))
    for part in (policy, pre, post):
        part.save_pretrained(work / "policy")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = (work / "server.log").open("w")
    server_cmd = [str(Path(sys.executable).parent / "lerobot-triman-policy-server"), f"--port={port}", f"--fps={fps}"]
    server = subprocess.Popen([*server_cmd, "--host=127.0.0.1"], stdout=log, stderr=subprocess.STDOUT, cwd=work)
    while "PolicyServer started" not in (work / "server.log").read_text():
        time.sleep(0.2)
    client = RobotClient(
        RobotClientConfig(
            robot=robot_config,
            server_address=f"127.0.0.1:{port}",
            policy_type="act_siglip2",
            pretrained_name_or_path=str(work / "policy"),
            policy_device=device,
            actions_per_chunk=policy.config.chunk_size,
            chunk_size_threshold=0.5,
            fps=fps,
            task="bench",
        )
    )
    stamps: list[float] = []
    send = client.robot.send_action
    client.robot.send_action = lambda action: (stamps.append(time.perf_counter()), send(action))[1]
    try:
        assert client.start()
        threading.Thread(target=client.receive_actions, daemon=True).start()
        loop_thread = threading.Thread(target=client.control_loop, args=("bench",), daemon=True)
        loop_thread.start()
        began = time.perf_counter()
        while not stamps and time.perf_counter() - began < 120:
            time.sleep(0.05)  # the first chunk (server loads the policy)
        first = time.perf_counter()
        time.sleep(seconds)
        window = [t for t in stamps if t >= first]
    finally:
        client.stop()
        server.send_signal(signal.SIGINT)
        server.wait(timeout=60)
    return {"sent": np.array(window)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="per configuration")
    parser.add_argument("--fps", type=int, default=50)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--towers", default="tiny,base")
    parser.add_argument("--async-towers", default="tiny", help="async inference runs ('' for none)")
    args = parser.parse_args()
    os.environ.setdefault("HF_LEROBOT_CALIBRATION", tempfile.mkdtemp(prefix="deploy-bench-"))
    from lerobot_triman.robots import TriManPiper, TriManPiperConfig

    name = torch.cuda.get_device_name() if args.device == "cuda" else f"CPU ({torch.get_num_threads()} threads)"
    print(f"device: {name}; load average {os.getloadavg()[0]:.1f}; {args.seconds:.0f} s per configuration")
    robot = TriManPiper(TriManPiperConfig(backend="sim", id="bench", feedback_timeout_s=0.5))
    robot.connect()
    actions = []  # (configuration, times actions were sent)
    try:
        print("synchronous (lerobot-rollout's base loop): the work of a tick")
        print(f"{'':46}{'ticks':>6}{'p50':>8}{'p90':>8}{'p99':>8}{'max':>8}{'<=20ms':>9}{'chunk':>8}")
        print(f"{'':46}{'':>6}{'ms':>8}{'ms':>8}{'ms':>8}{'ms':>8}{'':>9}{'ms':>8}")
        baseline = loop(robot, None, args.seconds, args.fps)
        report_work("robot loop, no policy (baseline)", baseline, args.fps, None)
        actions.append(("robot loop, no policy (baseline)", baseline["sent"]))
        for tower in [t for t in args.towers.split(",") if t]:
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
                r = loop(robot, engine, args.seconds, args.fps)
                report_work(f"{tower} tower, {mode_name}", r, args.fps, chunk)
                actions.append((f"{tower} tower, {mode_name}", r["sent"]))
    finally:
        robot.disconnect()
    for tower in [t for t in args.async_towers.split(",") if t]:
        policy, pre, post = make_policy(robot, tower, args.device, {})
        config = TriManPiperConfig(backend="sim", id="bench", feedback_timeout_s=0.5)
        r = async_run(config, policy, pre, post, args.seconds, args.fps, args.device)
        actions.append((f"async, {tower} tower, chunks of {policy.config.chunk_size}", r["sent"]))
    print("every configuration: the intervals between consecutive actions sent to the robot")
    print(f"{'':46}{'actions':>8}{'p50':>8}{'p90':>8}{'p99':>8}{'max':>8}{'<=22ms':>9}{'actions/s':>10}")
    print(f"{'':46}{'':>8}{'ms':>8}{'ms':>8}{'ms':>8}{'ms':>8}")
    for name, sent in actions:
        report_actions(name, sent, args.fps)
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
