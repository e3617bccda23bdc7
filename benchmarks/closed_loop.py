"""Raw vs DATS (and Gap) policies in closed loop on the simulated suite: the paper's Table II, reproduced here.

Per task: N scripted pairwise demonstrations (`lerobot-triman-sim-demos`) -> stock `lerobot-dats` (the DATS
timeline, and `--timeline gap`) -> stock `lerobot-train` with identical ACT settings on each training set ->
closed-loop trials in `triman_sim` through LeRobot's own `rollout` (`lerobot-eval`'s loop; it does not report
completion time, so the steps to success are read from its per-step `done`/`success`). Every policy of a task
meets the same trial seeds (the same start poses). Prints success (count / trials), completion time (mean ± SD,
successes only), the ratio DATS / Raw and the co-window coverage of each training set (lerobot-dats' audit).

Observations: `wrist_view` (CPU): the 21 joint values and each arm's wrist view (`observation.environment_state`,
entries owned by the arms, retimed with them); `wrist_cameras` (GPU): the 21 joint values and three 96x128
wrist cameras drawn from the world, stock ACT with its ResNet18 from scratch (or `act_siglip2` with
`--siglip2-model DIR`). The objects' places are fixed by the task; trials differ by the start pose (each joint
within ±1 deg of home, seeded) and the policy.

    python benchmarks/closed_loop.py [--tasks lid_eraser,bag_tape,tray_wipe] [--demonstrations 20] \\
        [--steps 1200] [--trials 10] [--seed 0] [--device cpu] [--observation wrist_view] [--out DIR]
"""

import argparse
import contextlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent
TIMELINES = ("raw", "dats", "gap")
LABELS = {"raw": "Raw", "dats": "DATS", "gap": "Gap"}


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="lid_eraser,bag_tape,tray_wipe")
    parser.add_argument("--demonstrations", type=int, default=20, help="scripted demonstrations per task")
    parser.add_argument("--steps", type=int, default=1200, help="lerobot-train steps per policy")
    parser.add_argument("--trials", type=int, default=10, help="closed-loop trials per task and policy")
    parser.add_argument("--seed", type=int, default=0, help="demonstration i: seed + i; training: seed; trials")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--observation", default="wrist_view", choices=("wrist_view", "wrist_cameras"))
    parser.add_argument("--timelines", default="raw,dats,gap", help="training sets of raw, dats, gap")
    parser.add_argument("--fps", type=int, default=50)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--chunk-size", type=int, default=100, help="ACT's chunk and n_action_steps (2 s)")
    parser.add_argument("--dim-model", type=int, default=64, help="ACT's width (feed-forward: 4x)")
    parser.add_argument("--layers", type=int, default=2, help="ACT's encoder and VAE encoder layers")
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--episode-length", type=int, default=None, help="trial length in steps (task's default)")
    parser.add_argument("--siglip2-model", default=None, help="a local SigLIP 2 checkpoint: act_siglip2 instead")
    parser.add_argument("--threads", type=int, default=1, help="torch/OpenMP threads of every step")
    parser.add_argument("--num-workers", type=int, default=0, help="lerobot-train's data loader workers")
    parser.add_argument("--out", default="outputs/closed_loop")
    parser.add_argument("--overwrite", action="store_true", help="remove --out first")
    parser.add_argument("--table", action="store_true", help="print the table of the run in --out and exit")
    parser.add_argument(
        "--temporal-ensemble",
        type=float,
        default=None,
        help="trials with ACT's temporal ensembling at this coefficient (the paper's: 0.01) instead of whole chunks",
    )
    parser.add_argument(
        "--eval-only",
        action="store_true",
        help="run the trials again on the policies a finished run in --out trained (e.g. with --temporal-ensemble)",
    )
    return parser.parse_args(argv)


def run(cmd: list[str], env: dict, log: Path) -> None:
    """Run a stock command, its output into `log`; stop with the log's tail on failure."""
    with log.open("w") as f:
        code = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
    if code != 0:
        sys.exit(f"{cmd[0]} failed ({code}); see {log}:\n{log.read_text()[-3000:]}")


def obs_type(args) -> str:
    return "wrist_view_agent_pos" if args.observation == "wrist_view" else "wrist_cameras_agent_pos"


def prepare(task: str, args, out: Path, env: dict) -> dict[str, Path]:
    """The task's training sets: raw demonstrations and their retimed versions (timeline -> dataset root). The
    DATS run's audit covers all three timelines; the Gap dataset is written only when it is trained."""
    roots = {t: out / task / t for t in TIMELINES}
    run(
        [
            str(BIN / "lerobot-triman-sim-demos"),
            f"--task={task}",
            f"--num-episodes={args.demonstrations}",
            f"--repo-id=local/{task}_raw",
            f"--root={roots['raw']}",
            f"--seed={args.seed}",
            f"--fps={args.fps}",
            f"--obs-type={obs_type(args)}",
        ],
        env,
        out / task / "demos.log",
    )
    for timeline in ("dats", "gap") if "gap" in args.timelines.split(",") else ("dats",):
        run(
            [
                str(BIN / "lerobot-dats"),
                f"--repo-id=local/{task}_raw",
                f"--root={roots['raw']}",
                f"--output-repo-id=local/{task}_{timeline}",
                f"--output-root={roots[timeline]}",
                f"--timeline={timeline}",
                f"--report={out / task / f'audit_{timeline}.json'}",
            ],
            env,
            out / task / f"dats_{timeline}.log",
        )
    return roots


def train(task: str, timeline: str, root: Path, args, out: Path, env: dict) -> Path:
    """Stock lerobot-train, the same ACT settings for every training set; returns the last checkpoint."""
    train_dir = out / task / f"train_{timeline}"
    if args.siglip2_model:
        policy = ["--policy.type=act_siglip2", f"--policy.siglip2_model={args.siglip2_model}"]
    else:
        policy = ["--policy.type=act", "--policy.pretrained_backbone_weights=null"]
    run(
        [
            str(BIN / "lerobot-train"),
            f"--dataset.repo_id=local/{task}_{timeline}",
            f"--dataset.root={root}",
            "--dataset.video_backend=pyav",
            *policy,
            f"--policy.device={args.device}",
            "--policy.push_to_hub=false",
            f"--policy.dim_model={args.dim_model}",
            f"--policy.dim_feedforward={4 * args.dim_model}",
            f"--policy.n_encoder_layers={args.layers}",
            f"--policy.n_vae_encoder_layers={args.layers}",
            f"--policy.chunk_size={args.chunk_size}",
            f"--policy.n_action_steps={args.chunk_size}",
            f"--policy.optimizer_lr={args.lr}",
            f"--batch_size={args.batch_size}",
            f"--steps={args.steps}",
            f"--seed={args.seed}",
            f"--num_workers={args.num_workers}",
            f"--log_freq={max(1, args.steps // 10)}",
            f"--save_freq={args.steps}",
            "--wandb.enable=false",
            f"--output_dir={train_dir}",
        ],
        env,
        out / task / f"train_{timeline}.log",
    )
    return train_dir / "checkpoints" / f"{args.steps:06d}" / "pretrained_model"


def evaluate(task: str, checkpoint: Path, args) -> dict:
    """`args.trials` closed-loop episodes (seeds 10_000 + seed + i) with LeRobot's rollout; steps to success."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import rollout

    from lerobot_triman.envs.triman_sim import TriManSimEnvConfig

    env_cfg = TriManSimEnvConfig(task=task, fps=args.fps, obs_type=obs_type(args), episode_length=args.episode_length)
    policy_cfg = PreTrainedConfig.from_pretrained(checkpoint)
    policy_cfg.pretrained_path, policy_cfg.device = checkpoint, args.device
    if args.temporal_ensemble is not None:  # inference only: ACT queried every step, its chunks averaged
        policy_cfg.temporal_ensemble_coeff, policy_cfg.n_action_steps = args.temporal_ensemble, 1
    policy = make_policy(policy_cfg, env_cfg=env_cfg)
    policy.eval()
    overrides = {"device_processor": {"device": args.device}}
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg, pretrained_path=checkpoint, preprocessor_overrides=overrides
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    vector = make_env(env_cfg, n_envs=args.trials)["triman_sim"][0]
    seeds = [10_000 + args.seed + i for i in range(args.trials)]
    with torch.no_grad():
        data = rollout(vector, policy, env_pre, env_post, preprocessor, postprocessor, seeds=seeds)
    vector.close()
    done_at = data["done"].to(int).argmax(dim=1)  # the first done step of each trial
    steps = []
    for i in range(args.trials):
        first = int(done_at[i])
        succeeded = bool(data["success"][i, : first + 1].any())
        steps.append(int(data["success"][i].to(int).argmax()) + 1 if succeeded else -1)
    return {"seeds": seeds, "steps_to_success": steps}


def audit(out: Path, task: str) -> dict[str, dict[str, float]]:
    """Per timeline (raw, gap, dats) the training set's mean co-window coverage (%) and episode length (s), from
    lerobot-dats' audit of the DATS run."""
    summary = json.loads((out / task / "audit_dats.json").read_text())["summary"]["tasks"][0]
    return {
        t: {"coverage": 100 * summary["coverage"][t]["mean"], "length_s": summary["durations_s"][t]["mean"]}
        for t in TIMELINES
    }


def mean_sd(values: list[float]) -> str:
    if not values:
        return "-"
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.mean(values):.2f} ± {sd:.2f}"


def table(results: dict, fps: int) -> str:
    rows = [
        "| task | policy | success | completion time (s) | ratio to Raw | training set: episode (s), coverage (%) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for task, by_timeline in results.items():
        times = {t: [s / fps for s in r["steps_to_success"] if s > 0] for t, r in by_timeline["trials"].items()}
        for timeline, trial in by_timeline["trials"].items():
            ok, raw = len(times[timeline]), times.get("raw")
            ratio = f"{statistics.mean(times[timeline]) / statistics.mean(raw):.2f}" if ok and raw else "-"
            data = by_timeline["audit"][timeline]
            rows.append(
                f"| {task} | {LABELS[timeline]} | {ok}/{len(trial['seeds'])} | {mean_sd(times[timeline])} | {ratio} "
                f"| {data['length_s']:.1f}, {data['coverage']:.0f} |"
            )
    return "\n".join(rows)


def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    results_file = out / (
        "results.json" if args.temporal_ensemble is None else f"results_te{args.temporal_ensemble}.json"
    )
    if args.table:
        report = json.loads(results_file.read_text())
        for task, result in report["results"].items():
            result["audit"] = audit(out, task)
        print(table(report["results"], report["args"]["fps"]))
        return 0
    if args.eval_only:
        trained = json.loads((out / "results.json").read_text())["args"]
        for key in ("steps", "fps", "observation", "timelines", "tasks"):
            setattr(args, key, trained[key])
    elif args.overwrite and out.exists():
        shutil.rmtree(out)
    if out.exists() and any(out.iterdir()) and not args.eval_only:
        sys.exit(f"{out} exists and is not empty (--overwrite removes it)")
    import torch

    torch.set_num_threads(args.threads)
    threads = str(args.threads)
    env = {**os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads, "HF_HUB_OFFLINE": "1"}
    env["HF_LEROBOT_HOME"] = str(out.resolve() / "hf_lerobot_home")
    timelines = args.timelines.split(",")
    started, results = time.monotonic(), {}
    for task in args.tasks.split(","):
        (out / task).mkdir(parents=True, exist_ok=True)
        roots = {t: out / task / t for t in TIMELINES} if args.eval_only else prepare(task, args, out, env)
        results[task] = {"audit": audit(out, task), "trials": {}, "train_s": {}, "eval_s": {}}
        for timeline in timelines:
            tick = time.monotonic()
            if args.eval_only:
                checkpoint = out / task / f"train_{timeline}" / "checkpoints" / f"{args.steps:06d}" / "pretrained_model"
            else:
                checkpoint = train(task, timeline, roots[timeline], args, out, env)
            results[task]["train_s"][timeline] = round(time.monotonic() - tick, 1)
            tick = time.monotonic()
            log_file = out / task / f"{results_file.stem.replace('results', 'eval')}_{timeline}.log"
            with log_file.open("w") as log, contextlib.redirect_stderr(log):
                results[task]["trials"][timeline] = evaluate(task, checkpoint, args)  # its progress bar to the log
            results[task]["eval_s"][timeline] = round(time.monotonic() - tick, 1)
            print(f"{task} {timeline}: {results[task]['trials'][timeline]['steps_to_success']}", flush=True)
    report = {"args": vars(args), "wall_s": round(time.monotonic() - started, 1), "results": results}
    results_file.write_text(json.dumps(report, indent=2))
    print(table(results, args.fps))
    print(f"wall time {report['wall_s']:.0f} s; results in {results_file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
