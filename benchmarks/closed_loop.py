"""Raw vs DATS policies in closed loop on the simulated suite, trained to convergence: the paper's Table II here.

The study runs in parts, one task and one training seed each; a part stores its results as
`--results/{task}_seed{seed}.json` and is skipped once stored, so the study can stop and go on across sessions.
Per task (shared by its parts, under `--work/{task}`): `--demonstrations` scripted pairwise demonstrations
(`lerobot-triman-sim-demos`, seeds from `--train-seed`) and `--heldout` more (from `--heldout-seed`), by the
person-like operator (`--operator person`: starts in the first segment's pair, re-aligns each leader after a switch
at hand speed, tremor, pauses; `paper`: the paper's regime, with `--staging paper`), objects moved per episode
(`--object-jitter-m`), start poses varied, noisy proprioception and wrist views; both retimed by stock
`lerobot-dats` (DATS; the audit gives Raw, Gap and DATS coverage at H = the chunk). Data and checkpoints are
reused only while the code that made them is unchanged (`provenance.code_fingerprint` of `CODE`). Per part:

1. Training, identical ACT settings, Raw and DATS side by side: Raw for S_raw = E epochs of Raw's frames; DATS
   for S_raw steps as well, its checkpoint at E epochs of DATS's frames kept. So policies `raw` and `dats` have
   equal epochs, and `raw` and `dats_equal_steps` equal steps (the paper's protocol, Raw still getting E epochs).
   State observations train with `closed_loop_train.py` (LeRobot's own training step on frames in memory), which
   records every `--checkpoint-every` steps the training L1 and the L1 on the held-out demonstrations (ACT in
   eval mode, the latent at zero, as deployed; Raw's held-out for Raw, DATS's for DATS); images with stock
   `lerobot-train` (its logged L1 only).
2. Trials in `triman_sim` through LeRobot's own `rollout` (the loop of `lerobot-eval`), trial seeds
   `--trial-seed` + 100 x seed + i: each policy with whole chunks and with ACT's temporal ensembling
   (`--temporal-ensemble`, the paper's 0.01), and the zero-training reference `knn_raw` / `knn_dats`
   (`knn_chunk_policy`). A trial fails when the task made no progress for `--stall-s` (the paper's 10 s rule) or at
   the cap, `--cap-factor` x the longest Raw demonstration; completion time is the time to success.

`--table` prints the tables of every stored part (success with Wilson intervals per policy and execution,
completion time over successes and the median with failures at the cap, ratios to Raw; training budgets;
convergence; the training sets' durations and coverage).

    python benchmarks/closed_loop.py [--tasks lid_eraser,bag_tape,tray_hold] [--seeds 0,1,2] [--max-parts N]
    python benchmarks/closed_loop.py --table
    python benchmarks/closed_loop.py --verify bag_tape 0    # rerun a stored part from scratch, trial by trial
"""

import argparse
import contextlib
import datetime
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

BENCHMARKS = Path(__file__).parent
sys.path.insert(0, str(BENCHMARKS))

import closed_loop_stats as stats  # noqa: E402
from provenance import code_fingerprint, dirty_files, git_revision  # noqa: E402

from lerobot_triman.sim.choices import OPERATORS, STAGINGS  # noqa: E402

BIN = Path(sys.executable).parent
RESULTS = BENCHMARKS / "results" / "closed_loop"
L1 = re.compile(r"l1_loss:([0-9.]+)")  # lerobot-train's log
# The code a task's data, a part's checkpoints and its trials come from: each reused only while the fingerprint
# of its code is unchanged (`provenance.code_fingerprint`; the commands that made them are compared as well).
DATA_CODE = ["lerobot_triman"]
TRAIN_CODE = [*DATA_CODE, "benchmarks/closed_loop_train.py"]
CODE = [*TRAIN_CODE, "benchmarks/closed_loop.py", "benchmarks/knn_chunk_policy.py"]
# What a part's stored results depend on: a part is reused only with the same values.
STUDY_KEYS = (
    "demonstrations",
    "staging",
    "train_seed",
    "heldout_seed",
    "trial_seed",
    "heldout",
    "epochs",
    "fps",
    "chunk_s",
    "batch_size",
    "dim_model",
    "layers",
    "lr",
    "checkpoint_every",
    "trials",
    "temporal_ensemble",
    "operator",
    "start_noise_deg",
    "object_jitter_m",
    "state_noise",
    "view_noise_m",
    "stall_s",
    "cap_factor",
    "knn_k",
    "observation",
    "siglip2_model",
)
# The values of keys added since the first parts were stored, as those parts ran.
FIRST_VALUES = {"staging": "task", "train_seed": 0, "heldout_seed": 1000, "trial_seed": 10_000}


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="lid_eraser,bag_tape,tray_hold")
    parser.add_argument("--seeds", default="0,1,2", help="training seeds: one part per task and seed")
    parser.add_argument("--max-parts", type=int, default=None, help="stop after running this many parts")
    parser.add_argument(
        "--demonstrations", default="10", help="training demonstrations per task: N, or task=N,... for each task"
    )
    parser.add_argument("--heldout", type=int, default=2, help="held-out demonstrations per task (loss only)")
    parser.add_argument("--train-seed", type=int, default=0, help="the training demonstrations' first seed")
    parser.add_argument("--heldout-seed", type=int, default=1000, help="the held-out demonstrations' first seed")
    parser.add_argument("--trial-seed", type=int, default=10_000, help="trial i of training seed s: this + 100 s + i")
    parser.add_argument("--epochs", type=float, default=10.0, help="E: Raw's epochs, and DATS's matched ones")
    parser.add_argument("--fps", type=int, default=25)
    parser.add_argument("--chunk-s", type=float, default=2.0, help="ACT's chunk = n_action_steps (s)")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--dim-model", type=int, default=64, help="ACT's width (feed-forward: 4x)")
    parser.add_argument("--layers", type=int, default=2, help="ACT's encoder and VAE encoder layers")
    parser.add_argument("--lr", type=float, default=5e-4)
    parser.add_argument("--checkpoint-every", type=int, default=250, help="steps between checkpoints")
    parser.add_argument("--trials", type=int, default=10, help="trials per policy, execution and part")
    parser.add_argument("--temporal-ensemble", type=float, default=0.01, help="0: chunked execution only")
    parser.add_argument("--operator", default="person", choices=OPERATORS)
    parser.add_argument("--staging", default="task", choices=STAGINGS, help="the tasks' scripts")
    parser.add_argument("--start-noise-deg", type=float, default=3.0)
    parser.add_argument("--object-jitter-m", type=float, default=0.025)
    parser.add_argument("--state-noise", type=float, default=0.1, help="deg and mm, standard deviation")
    parser.add_argument("--view-noise-m", type=float, default=0.003, help="m, standard deviation")
    parser.add_argument("--stall-s", type=float, default=10.0)
    parser.add_argument("--cap-factor", type=float, default=3.0)
    parser.add_argument("--knn-k", type=int, default=1)
    parser.add_argument("--observation", default="wrist_view", choices=("wrist_view", "wrist_cameras"))
    parser.add_argument("--siglip2-model", default=None, help="a local SigLIP 2 checkpoint: act_siglip2 instead")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch/OpenMP threads of every step")
    parser.add_argument("--num-workers", type=int, default=1, help="lerobot-train's data loader workers")
    parser.add_argument("--work", default="outputs/closed_loop", help="datasets and checkpoints")
    parser.add_argument("--results", default=str(RESULTS), help="one JSON per part")
    parser.add_argument("--table", action="store_true", help="print the tables of the stored parts and exit")
    parser.add_argument(
        "--verify",
        nargs=2,
        metavar=("TASK", "SEED"),
        help="rerun one stored part from scratch (its own settings, a fresh --work) and compare it trial by trial",
    )
    return parser.parse_args(argv)


def demonstrations(task: str, args) -> int:
    """The task's number of training demonstrations (`--demonstrations`: N, or task=N,...)."""
    if "=" not in args.demonstrations:
        return int(args.demonstrations)
    counts = dict(item.split("=") for item in args.demonstrations.split(","))
    if task not in counts:
        sys.exit(f"--demonstrations names no count for {task}: {args.demonstrations}")
    return int(counts[task])


def run(cmd: list[str], env: dict, log: Path) -> None:
    """Run a stock command, its output into `log`; stop with the log's tail on failure."""
    with log.open("w") as f:
        code = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
    if code != 0:
        sys.exit(f"{cmd[0]} failed ({code}); see {log}:\n{log.read_text()[-3000:]}")


def obs_type(args) -> str:
    return "wrist_view_agent_pos" if args.observation == "wrist_view" else "wrist_cameras_agent_pos"


def chunk(args) -> int:
    return round(args.chunk_s * args.fps)


def variation(args) -> dict:
    """The env's variation per episode, as `TriManSimEnv` takes it."""
    from lerobot_triman.envs.triman_sim import VARIATION

    return {name: getattr(args, name) for name in VARIATION}


def record_commands(task: str, name: str, first_seed: int, count: int, args, root: Path) -> list[tuple[list, Path]]:
    """The stock commands (and their logs) that make one demonstration set: `count` scripted demonstrations from
    seed `first_seed` into `root/name`, and lerobot-dats' DATS version of it with its audit."""
    flags = [f"--{key.replace('_', '-')}={value}" for key, value in variation(args).items()]
    demos = [
        str(BIN / "lerobot-triman-sim-demos"),
        f"--task={task}",
        f"--num-episodes={count}",
        f"--repo-id=local/{task}_{name}",
        f"--root={root / name}",
        f"--seed={first_seed}",
        f"--fps={args.fps}",
        f"--obs-type={obs_type(args)}",
        f"--operator={args.operator}",
        f"--staging={args.staging}",
        f"--summary={root / f'summary_{name}.json'}",
        *flags,
    ]
    dats = [
        str(BIN / "lerobot-dats"),
        f"--repo-id=local/{task}_{name}",
        f"--root={root / name}",
        f"--output-repo-id=local/{task}_{name}_dats",
        f"--output-root={root / f'{name}_dats'}",
        f"--horizon={chunk(args)}",
        f"--report={root / f'audit_{name}.json'}",
    ]
    return [(demos, root / f"{name}.log"), (dats, root / f"dats_{name}.log")]


def prepare(task: str, args, env: dict) -> Path:
    """The task's datasets under `--work/{task}` (made once, shared by its parts): `train` and `heldout` raw
    demonstrations and their DATS versions (`train_dats`, `heldout_dats`), with lerobot-dats' audits. Made again
    when the commands or the package's code (`DATA_CODE`) that made them changed; refused under other settings."""
    root = Path(args.work) / task
    stamp = root / "data.json"
    plan = [
        *record_commands(task, "train", args.train_seed, demonstrations(task, args), args, root),
        *record_commands(task, "heldout", args.heldout_seed, args.heldout, args, root),
    ]
    data_keys = ("heldout", "train_seed", "heldout_seed", "fps", "chunk_s", "operator", "staging", "observation")
    wanted = {key: getattr(args, key) for key in (*data_keys, *variation(args))}
    wanted["demonstrations"] = demonstrations(task, args)
    commands = [[Path(cmd[0]).name, *cmd[1:]] for cmd, _ in plan]
    made_by = {"commands": commands, "fingerprint": code_fingerprint(DATA_CODE)}
    if stamp.exists():
        made = json.loads(stamp.read_text())
        if {k: made.get(k) for k in wanted} != wanted:
            sys.exit(f"{root} holds data made with other settings ({stamp}); remove it or pass another --work")
        if all(made.get(k) == v for k, v in made_by.items()):
            return root
        print(f"{root}: made by other commands or code (fingerprint {made.get('fingerprint')}); making it again")
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    for cmd, log in plan:
        run(cmd, env, log)
    stamp.write_text(json.dumps(wanted | made_by, indent=2))
    return root


def frames(root: Path) -> int:
    return json.loads((root / "meta" / "info.json").read_text())["total_frames"]


def steps_for(epochs: float, frame_count: int, args) -> int:
    """Steps for `epochs` of `frame_count` frames, rounded up to whole checkpoints."""
    unit = args.checkpoint_every
    return math.ceil(epochs * frame_count / args.batch_size / unit) * unit


# ACT's normalisation with the environment state standardised too. ACT's default maps no ENV feature, so the wrist
# view reaches the network as it comes (part offsets in metres, a few hundredths), and a trained policy's grasps
# then hardly follow where an object lies.
NORMALISED_VIEW = {"VISUAL": "MEAN_STD", "STATE": "MEAN_STD", "ENV": "MEAN_STD", "ACTION": "MEAN_STD"}


def policy_fields(args) -> dict:
    """The policy config's fields, the same for every training set."""
    if args.siglip2_model:
        fields = {"type": "act_siglip2", "siglip2_model": args.siglip2_model}
    else:
        fields = {"type": "act", "pretrained_backbone_weights": None}
    if args.observation == "wrist_view":
        fields["normalization_mapping"] = NORMALISED_VIEW
    return fields | {
        "dim_model": args.dim_model,
        "dim_feedforward": 4 * args.dim_model,
        "n_encoder_layers": args.layers,
        "n_vae_encoder_layers": args.layers,
        "chunk_size": chunk(args),
        "n_action_steps": chunk(args),
        "optimizer_lr": args.lr,
    }


def train_commands(task: str, name: str, dataset: Path, heldout: Path, steps: int, keep, seed, out, args) -> list:
    """The command that trains one policy into `out/train_{name}`: `closed_loop_train.py` (LeRobot's training step
    on frames in memory) for state observations, stock lerobot-train for images (video)."""
    train_dir = out / f"train_{name}"
    if args.observation == "wrist_view":
        return [
            sys.executable,
            str(BENCHMARKS / "closed_loop_train.py"),
            f"--dataset={dataset}",
            f"--heldout={heldout}",
            f"--steps={steps}",
            f"--keep={','.join(map(str, keep))}",
            f"--checkpoint-every={args.checkpoint_every}",
            f"--batch-size={args.batch_size}",
            f"--seed={seed}",
            f"--policy={json.dumps(policy_fields(args))}",
            f"--device={args.device}",
            f"--out={train_dir}",
        ]
    flags = [f"--policy.{k}={'null' if v is None else v}" for k, v in policy_fields(args).items()]
    return [
        str(BIN / "lerobot-train"),
        f"--dataset.repo_id=local/{task}_{dataset.name}",
        f"--dataset.root={dataset}",
        "--dataset.video_backend=pyav",
        *flags,
        f"--policy.device={args.device}",
        "--policy.push_to_hub=false",
        f"--batch_size={args.batch_size}",
        f"--steps={steps}",
        f"--seed={seed}",
        f"--num_workers={args.num_workers}",
        f"--log_freq={args.checkpoint_every}",
        f"--save_freq={args.checkpoint_every}",
        "--wandb.enable=false",
        f"--output_dir={train_dir}",
    ]


def train_both(task: str, root: Path, steps: dict, seed: int, out: Path, args, env: dict) -> dict:
    """Raw and DATS trained side by side (one process each), or reused when their last checkpoints are there;
    returns their curves: `train_l1` and (state observations) `heldout_l1`, [step, L1] pairs."""
    running = {}
    for name, keep in (("raw", [steps["raw"]]), ("dats", sorted({steps["dats"], steps["dats_equal_steps"]}))):
        train_dir = out / f"train_{name}"
        suffix = "" if name == "raw" else "_dats"
        dataset, heldout = root / f"train{suffix}", root / f"heldout{suffix}"
        command = train_commands(task, name, dataset, heldout, steps["raw"], keep, seed, out, args)
        made = {"command": command[1:], "fingerprint": code_fingerprint(TRAIN_CODE)}
        stamp = train_dir / "made.json"
        if stamp.exists() and json.loads(stamp.read_text()) == made and (train_dir / "curve.json").exists():
            continue  # the same command and code made these checkpoints
        shutil.rmtree(train_dir, ignore_errors=True)  # an interrupted run, or other code, starts again
        log = (out / f"train_{name}.log").open("w")
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
        running[name] = (process, log, train_dir, made)
    for name, (process, log, train_dir, made) in running.items():
        code = process.wait()
        log.close()
        if code != 0:
            sys.exit(f"training {name} failed ({code}); see {log.name}:\n{Path(log.name).read_text()[-3000:]}")
        (train_dir / "made.json").write_text(json.dumps(made, indent=1))
        if args.observation != "wrist_view":  # stock lerobot-train: its log's L1 every checkpoint
            found = L1.findall(Path(log.name).read_text())
            curve = [[(i + 1) * args.checkpoint_every, float(v)] for i, v in enumerate(found)]
            (train_dir / "curve.json").write_text(json.dumps({"train_l1": curve, "heldout_l1": []}))
    return {name: json.loads((out / f"train_{name}" / "curve.json").read_text()) for name in ("raw", "dats")}


def checkpoint(train_dir: Path, step: int) -> Path:
    return train_dir / "checkpoints" / f"{step:06d}" / "pretrained_model"


def evaluate(task: str, policy, processors, args, seeds: list[int], cap_steps: int, policy_cfg=None) -> list[dict]:
    """Closed-loop trials with LeRobot's rollout, one env per seed: [{trial_seed, success, completion_s, end}]."""
    import torch
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.scripts.lerobot_eval import rollout

    from lerobot_triman.envs.triman_sim import TriManSimEnvConfig

    env_cfg = TriManSimEnvConfig(
        task=task,
        fps=args.fps,
        obs_type=obs_type(args),
        episode_length=cap_steps,
        stall_s=args.stall_s,
        staging=args.staging,
        **variation(args),
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    vector = make_env(env_cfg, n_envs=len(seeds))["triman_sim"][0]
    with torch.no_grad():
        data = rollout(vector, policy, env_pre, env_post, *processors, seeds=seeds)
    vector.close()
    trials = []
    for i, seed in enumerate(seeds):
        done = int(data["done"][i].to(int).argmax())  # the trial's last step
        success = bool(data["success"][i, : done + 1].any())
        steps = int(data["success"][i].to(int).argmax()) + 1 if success else None
        end = "success" if success else ("cap" if done + 1 >= cap_steps else "stall")
        completion = None if steps is None else round(steps / args.fps, 4)
        trials.append({"trial_seed": seed, "success": success, "completion_s": completion, "end": end})
    return trials


def act_trials(task: str, path: Path, args, seeds, cap_steps: int, ensemble: float | None) -> list[dict]:
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_triman.envs.triman_sim import TriManSimEnvConfig

    config = PreTrainedConfig.from_pretrained(path)
    config.pretrained_path, config.device = path, args.device
    if ensemble is not None:  # inference only: ACT queried every step, its chunks averaged
        config.temporal_ensemble_coeff, config.n_action_steps = ensemble, 1
    env_cfg = TriManSimEnvConfig(task=task, fps=args.fps, obs_type=obs_type(args), staging=args.staging)
    policy = make_policy(config, env_cfg=env_cfg).eval()
    overrides = {"device_processor": {"device": args.device}}
    processors = make_pre_post_processors(config, pretrained_path=path, preprocessor_overrides=overrides)
    return evaluate(task, policy, processors, args, seeds, cap_steps, policy_cfg=config)


def knn_trials(task: str, dataset: Path, args, seeds, cap_steps: int) -> list[dict]:
    from knn_chunk_policy import KnnChunkPolicy, identity_processors
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    data = LeRobotDataset(f"local/{dataset.name}", root=dataset)
    policy = KnnChunkPolicy(data, chunk_size=chunk(args), n_action_steps=chunk(args), k=args.knn_k)
    return evaluate(task, policy, identity_processors(), args, seeds, cap_steps)


def audit(root: Path) -> dict:
    """The training set's mean coverage (%) and episode length (s) per timeline (raw, gap, dats), lerobot-dats'."""
    summary = json.loads((root / "audit_train.json").read_text())["summary"]["tasks"][0]
    return {
        "coverage_pct": {t: round(100 * v["mean"], 2) for t, v in summary["coverage"].items()},
        "duration_s": {t: round(v["mean"], 3) for t, v in summary["durations_s"].items()},
    }


def demonstration_times(dataset: Path, fps: int) -> list[float]:
    episodes = dataset / "meta" / "episodes"
    import pandas as pd

    table = pd.concat(pd.read_parquet(f) for f in sorted(episodes.rglob("*.parquet")))
    return [round(n / fps, 3) for n in table["length"]]


def success_times(root: Path) -> dict[str, list[float | None]]:
    """Each training demonstration's time to success (s) on each timeline: on Raw's clock as the scripted
    operator recorded it, on Gap's and DATS's that moment moved with the segment it falls in (the latest one begun
    by then, as lerobot-dats placed it); None where a demonstration never succeeded."""
    recorded = {row["episode_index"]: row["success_s"] for row in json.loads((root / "summary_train.json").read_text())}
    report = json.loads((root / "audit_train.json").read_text())
    times = {"raw": [], "gap": [], "dats": []}
    for episode in report["episodes"]:
        raw_s = recorded[episode["episode_index"]]
        tick = None if raw_s is None else round(raw_s / report["tick_s"])
        active = [seg for seg in episode["segments"] if tick is not None and seg["raw_start_tick"] <= tick]
        segment = max(active, key=lambda seg: seg["raw_start_tick"], default=None)
        for timeline, start in (("raw", "raw_start_tick"), ("gap", "gap_start_tick"), ("dats", "start_tick")):
            moved = None if segment is None else tick - segment["raw_start_tick"] + segment[start]
            times[timeline].append(None if moved is None else round(moved * report["tick_s"], 3))
    return times


def settings(args) -> dict:
    return {key: getattr(args, key) for key in STUDY_KEYS}


def same_settings(stored: dict, args) -> bool:
    """Whether a stored part ran with `args`' settings (keys added since it ran at their first values)."""
    values = {key: stored.get(key, FIRST_VALUES.get(key)) for key in STUDY_KEYS}
    values["demonstrations"] = str(values["demonstrations"])
    return values == settings(args)


def run_part(task: str, seed: int, args, env: dict) -> dict:
    """One task and training seed: train, measure convergence, run the trials; the part's results."""
    started, revision, dirty, fingerprint = time.monotonic(), git_revision(), dirty_files(), code_fingerprint(CODE)
    root = prepare(task, args, env)
    out = Path(args.work) / task / f"seed{seed}"
    out.mkdir(parents=True, exist_ok=True)
    sets = {"raw": root / "train", "dats": root / "train_dats"}
    counts = {name: frames(path) for name, path in sets.items()}
    raw_steps = steps_for(args.epochs, counts["raw"], args)
    steps = {"raw": raw_steps, "dats": steps_for(args.epochs, counts["dats"], args), "dats_equal_steps": raw_steps}
    config = {
        policy: {
            "steps": n,
            "batch_size": args.batch_size,
            "epochs": round(n * args.batch_size / counts[policy.split("_")[0]], 2),
            "frames": counts[policy.split("_")[0]],
        }
        for policy, n in steps.items()
    }
    tick = time.monotonic()
    training = train_both(task, root, steps, seed, out, args, env)
    for name, curve in training.items():
        curve["wall_s"] = curve.get("wall_s", round(time.monotonic() - tick, 1))
        print(f"{task} seed {seed} {name}: {raw_steps} steps, L1 {curve['train_l1'][-1][1]}", flush=True)
    demos = demonstration_times(sets["raw"], args.fps)
    cap_steps = round(args.cap_factor * max(demos) * args.fps)
    seeds = [args.trial_seed + 100 * seed + i for i in range(args.trials)]
    runs = {"raw": ("raw", raw_steps), "dats": ("dats", steps["dats"]), "dats_equal_steps": ("dats", raw_steps)}
    executions = {"chunk": None} | (
        {f"te{args.temporal_ensemble}": args.temporal_ensemble} if args.temporal_ensemble else {}
    )
    trials, tick = [], time.monotonic()
    log = (out / "trials.log").open("w")
    with contextlib.redirect_stderr(log):  # rollout's progress bars
        for policy, (name, step) in runs.items():
            for execution, ensemble in executions.items():
                found = act_trials(task, checkpoint(out / f"train_{name}", step), args, seeds, cap_steps, ensemble)
                trials += [{"policy": policy, "execution": execution, **t} for t in found]
                print(f"{task} seed {seed} {policy} {execution}: {[t['completion_s'] for t in found]}", flush=True)
        for name in ("raw", "dats"):
            found = knn_trials(task, sets[name], args, seeds, cap_steps)
            trials += [{"policy": f"knn_{name}", "execution": "chunk", **t} for t in found]
            print(f"{task} seed {seed} knn_{name}: {[t['completion_s'] for t in found]}", flush=True)
    log.close()
    config |= {f"knn_{name}": {"steps": 0, "batch_size": 0, "epochs": 0.0, "frames": counts[name]} for name in sets}
    for trial in trials:
        trial |= {"task": task, "training_seed": seed, "cap_s": round(cap_steps / args.fps, 3)}
    return {
        "revision": revision,
        "dirty": dirty,
        "fingerprint": fingerprint,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": " ".join(sys.argv),
        "settings": settings(args) | {"device": args.device},
        "config": {task: config},
        "data": audit(root)
        | {"demonstration_s": demos, "heldout_frames": frames(root / "heldout")}
        | {"demonstration_success_s": success_times(root)},
        "training": training,
        "trials": trials,
        "wall_s": {"part": round(time.monotonic() - started, 1), "trials": round(time.monotonic() - tick, 1)},
    }


def convergence_table(results: list[dict]) -> str:
    """Per part and training set: the last training L1s and the held-out L1 at the last three checkpoints, and
    the held-out L1's change over the last quarter of training."""
    rows = [
        "| task | seed | set | steps | training L1, last 10 % (mean) | held-out L1 at the last 3 checkpoints | "
        "held-out change, last quarter |",
        "|---|---:|---|---:|---:|---|---:|",
    ]
    for result in results:
        task = next(iter(result["config"]))
        seed = result["trials"][0]["training_seed"]
        for name, curve in result["training"].items():
            train_l1, held = curve["train_l1"], curve["heldout_l1"] or [[0, math.nan]]
            last = [v for s, v in train_l1 if s >= 0.9 * train_l1[-1][0]]
            quarter = next(v for s, v in held if s >= 0.75 * held[-1][0])
            change = 100 * (held[-1][1] - quarter) / quarter
            late = ", ".join(f"{v:.3f}" for _, v in held[-3:])
            cells = [task, seed, name, train_l1[-1][0], f"{statistics.mean(last):.3f}", late, f"{change:+.1f} %"]
            rows.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(rows)


def data_table(results: list[dict]) -> str:
    rows = [
        "| task | demonstrations (s) | Raw / Gap / DATS episode (s) | Raw / Gap / DATS coverage (%) |",
        "|---|---:|---:|---:|",
    ]
    seen = set()
    for result in results:
        task = next(iter(result["config"]))
        if task in seen:
            continue
        seen.add(task)
        data = result["data"]
        demos = data["demonstration_s"]
        length = " / ".join(f"{data['duration_s'][t]:.1f}" for t in ("raw", "gap", "dats"))
        cover = " / ".join(f"{data['coverage_pct'][t]:.0f}" for t in ("raw", "gap", "dats"))
        rows.append(
            f"| {task} | {statistics.mean(demos):.1f} ({min(demos):.1f}-{max(demos):.1f}) | {length} | {cover} |"
        )
    return "\n".join(rows)


def print_tables(folder: Path) -> None:
    results = stats.load_results(folder)
    trials = [t for r in results for t in r["trials"]]
    print(stats.markdown_table(stats.summarise(trials)), end="\n\n")
    print(stats.config_table(results), end="\n\n")
    print(convergence_table(results), end="\n\n")
    print(data_table(results))


def refuse_uncommitted(folder: Path) -> None:
    """Results stored in the repository's `benchmarks/results` must come from committed code: stop when any file
    of `CODE` differs from the revision."""
    stored = BENCHMARKS.resolve() / "results"
    if not folder.resolve().is_relative_to(stored):
        return
    changed = [line for line in dirty_files() if any(line[3:].startswith(path) for path in CODE)]
    if changed:
        sys.exit(f"{folder}: the code differs from the revision ({', '.join(changed)}); commit it first")


def verify(task: str, seed: int, folder: Path, args, env: dict) -> int:
    """Rerun the stored part `task`, `seed` from scratch with its own settings, in a fresh `--work/verify`, and
    compare every trial (policy, execution, seed, success, completion time) with the stored ones. 0 if all match."""
    path = folder / f"{task}_seed{seed}.json"
    stored = json.loads(path.read_text())
    if not same_settings(stored["settings"], args):
        sys.exit(f"{path} was made with other settings than these: pass its settings to --verify it")
    fresh = argparse.Namespace(**{**vars(args), "work": str(Path(args.work) / "verify")})
    shutil.rmtree(Path(fresh.work) / task, ignore_errors=True)
    env = {**env, "HF_LEROBOT_HOME": str(Path(fresh.work).resolve() / "hf_lerobot_home")}
    again = run_part(task, seed, fresh, env)

    def key(trial: dict) -> tuple:
        return trial["policy"], trial["execution"], trial["trial_seed"]

    now = {key(t): (t["success"], t["completion_s"]) for t in again["trials"]}
    before = {key(t): (t["success"], t["completion_s"]) for t in stored["trials"]}
    differ = sorted(k for k in before.keys() | now.keys() if before.get(k) != now.get(k))
    for k in differ:
        print(f"{task} seed {seed} {k}: stored {before.get(k)}, rerun {now.get(k)}")
    print(
        f"{path}: {len(before) - len(differ)} of {len(before)} trials the same on a rerun from scratch "
        f"(stored at {stored['revision']}, rerun at {again['revision']})"
    )
    Path(fresh.work).mkdir(parents=True, exist_ok=True)
    (Path(fresh.work) / f"{task}_seed{seed}.json").write_text(json.dumps(again, indent=1))
    return 1 if differ else 0


def main(argv=None) -> int:
    args = parse_args(argv)
    folder = Path(args.results)
    if args.table:
        print_tables(folder)
        return 0
    import torch

    torch.set_num_threads(args.threads)
    threads = str(args.threads)
    env = {**os.environ, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads, "HF_HUB_OFFLINE": "1"}
    env["HF_LEROBOT_HOME"] = str(Path(args.work).resolve() / "hf_lerobot_home")
    if args.verify:
        return verify(args.verify[0], int(args.verify[1]), folder, args, env)
    refuse_uncommitted(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ran = 0
    for task in args.tasks.split(","):
        for seed in map(int, args.seeds.split(",")):
            path = folder / f"{task}_seed{seed}.json"
            if path.exists():
                stored = json.loads(path.read_text())
                if not same_settings(stored["settings"], args):
                    sys.exit(f"{path} was made with other settings: remove it, or pass its settings (or --results)")
                if stored.get("fingerprint") != code_fingerprint(CODE):
                    print(
                        f"{path}: stored by other code (fingerprint {stored.get('fingerprint')}); --verify "
                        f"{task} {seed} reruns it",
                        flush=True,
                    )
                continue
            if args.max_parts is not None and ran >= args.max_parts:
                return 0
            result = run_part(task, seed, args, env)
            path.write_text(json.dumps(result, indent=1))
            print(f"{path}: {result['wall_s']['part']:.0f} s", flush=True)
            ran += 1
    print_tables(folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
