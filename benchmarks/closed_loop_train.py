"""ACT trained by LeRobot's own training step on a LeRobotDataset's frames held in memory: the closed-loop
study's trainer for state observations (no video).

Stock `lerobot-train` spends most of a step on this machine in `LeRobotDataset.__getitem__` (an Arrow query and
one tensor per row for every action of the chunk: about 10 ms an item). Here the frames are read once
(`knn_chunk_policy.read_frames`) and a batch is an index: the observations at t, the actions t..t+H-1 of the same
episode, the last one repeated past its end with `action_is_pad` set, exactly as LeRobotDataset's
`delta_timestamps` gives them (`tests/test_closed_loop_train.py` compares them). Everything else is LeRobot's:
`make_policy`, `make_pre_post_processors` with the dataset's stats, the policy's optimizer preset, and
`lerobot.scripts.lerobot_train.update_policy` (forward, backward, gradient clipping, optimizer step) on an
`accelerate.Accelerator`. Frames are drawn as lerobot-train's shuffled loader draws them: a new permutation
every epoch. Every `--checkpoint-every` steps it records the mean training L1 since the last checkpoint and the
L1 on `--heldout`'s frames (eval mode: ACT's latent at zero, as deployed); the steps in `--keep` are saved as
`{out}/checkpoints/{step:06d}/pretrained_model` (`policy.save_pretrained` and the processors', what
`lerobot-eval --policy.path` loads). Writes `{out}/curve.json`.

    python benchmarks/closed_loop_train.py --dataset DIR --heldout DIR --steps N --keep N --out DIR \\
        [--policy '{"type": "act", "dim_model": 64, ...}'] [--batch-size 16] [--seed 0]
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))

from knn_chunk_policy import chunk_indices, read_frames

OBSERVATION_KEYS = ("observation.state", "observation.environment_state")


class Frames:
    """A dataset's frames in memory and its batches: observation keys, `action` chunks and `action_is_pad`."""

    def __init__(self, dataset, chunk_size: int):
        self.keys = tuple(k for k in OBSERVATION_KEYS if k in dataset.meta.features)
        observations, self.actions, episodes = read_frames(dataset, self.keys)
        widths = np.cumsum([0] + [dataset.meta.features[k]["shape"][0] for k in self.keys])
        self.observations = {
            k: observations[:, a:b] for k, a, b in zip(self.keys, widths[:-1], widths[1:], strict=True)
        }
        self.index = chunk_indices(episodes, chunk_size)
        self.padded = self.index != np.arange(len(episodes))[:, None] + np.arange(chunk_size)  # past the end

    def __len__(self) -> int:
        return len(self.index)

    def batch(self, rows: np.ndarray) -> dict[str, torch.Tensor]:
        batch = {k: torch.from_numpy(v[rows]) for k, v in self.observations.items()}
        batch["action"] = torch.from_numpy(self.actions[self.index[rows]])
        batch["action_is_pad"] = torch.from_numpy(self.padded[rows])
        return batch


def heldout_l1(policy, preprocessor, frames: Frames, batch_size: int = 256) -> float:
    """The policy's L1 on every frame (normalised actions, padded steps masked), in eval mode: the latent at zero."""
    training = policy.training
    policy.eval()
    total, count = 0.0, 0
    with torch.no_grad():
        for start in range(0, len(frames), batch_size):
            rows = np.arange(start, min(start + batch_size, len(frames)))
            _, output = policy.forward(preprocessor(frames.batch(rows)))
            valid = int((~frames.padded[rows]).sum())
            total, count = total + output["l1_loss"] * valid, count + valid
    policy.train(training)
    return total / count


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="the training set's LeRobotDataset root")
    parser.add_argument("--heldout", required=True, help="held-out demonstrations, the same features")
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--keep", default="", help="comma-separated steps whose checkpoints are saved")
    parser.add_argument("--checkpoint-every", type=int, default=250)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policy", default='{"type": "act"}', help="the policy config's fields, as JSON")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", required=True)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from accelerate import Accelerator
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_train import update_policy
    from lerobot.utils.logging_utils import AverageMeter, MetricsTracker
    from lerobot.utils.random_utils import set_seed

    fields = json.loads(args.policy)
    config = PreTrainedConfig.get_choice_class(fields.pop("type"))(device=args.device, **fields)
    accelerator = Accelerator(cpu=args.device == "cpu")
    set_seed(args.seed, accelerator=accelerator)
    dataset = LeRobotDataset(f"local/{Path(args.dataset).name}", root=args.dataset)
    heldout = Frames(LeRobotDataset(f"local/{Path(args.heldout).name}", root=args.heldout), config.chunk_size)
    frames = Frames(dataset, config.chunk_size)
    policy = make_policy(config, ds_meta=dataset.meta)
    preprocessor, postprocessor = make_pre_post_processors(config, dataset_stats=dataset.meta.stats)
    preset = config.get_optimizer_preset()
    optimizer = preset.build(policy.get_optim_params())
    policy, optimizer = accelerator.prepare(policy, optimizer)
    meters = {"loss": AverageMeter("loss", ":.3f"), "grad_norm": AverageMeter("grdn", ":.3f")}
    meters |= {"lr": AverageMeter("lr", ":0.1e"), "update_s": AverageMeter("updt_s", ":.3f")}
    tracker = MetricsTracker(args.batch_size, len(frames), dataset.num_episodes, meters, accelerator=accelerator)
    keep = {int(s) for s in args.keep.split(",") if s}
    generator = np.random.default_rng(args.seed)
    order, cursor, window = generator.permutation(len(frames)), 0, []
    curve = {"train_l1": [], "heldout_l1": [], "frames": len(frames), "heldout_frames": len(heldout)}
    started = time.monotonic()
    for step in range(1, args.steps + 1):
        if cursor + args.batch_size > len(order):  # an epoch's permutation used up (its tail joins the next)
            order, cursor = np.r_[order[cursor:], generator.permutation(len(frames))], 0
        rows = order[cursor : cursor + args.batch_size]
        cursor += args.batch_size
        tracker, output = update_policy(
            tracker, policy, preprocessor(frames.batch(rows)), optimizer, preset.grad_clip_norm, accelerator
        )
        window.append(output["l1_loss"])
        if step % args.checkpoint_every == 0 or step == args.steps:
            curve["train_l1"].append([step, round(float(np.mean(window)), 5)])
            curve["heldout_l1"].append([step, round(heldout_l1(policy, preprocessor, heldout), 5)])
            window = []
            print(
                f"step {step}: train L1 {curve['train_l1'][-1][1]} held-out L1 {curve['heldout_l1'][-1][1]}", flush=True
            )
        if step in keep:
            target = Path(args.out) / "checkpoints" / f"{step:06d}" / "pretrained_model"
            accelerator.unwrap_model(policy).save_pretrained(target)
            preprocessor.save_pretrained(target)
            postprocessor.save_pretrained(target)
    curve["wall_s"] = round(time.monotonic() - started, 1)
    (Path(args.out) / "curve.json").write_text(json.dumps(curve))
    return 0


if __name__ == "__main__":
    sys.exit(main())
