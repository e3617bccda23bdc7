"""`act_siglip2` speed: per-tick inference latency and training step time, and what caching the frozen tower's
image embeddings would save.

A base-size SigLIP 2 tower (Base-Patch16-256 architecture, random weights: nothing is downloaded) with ACT at
its paper configuration (dim 512, chunk 100), three 256x256 cameras, a 21-value state; the baseline, in the same
process, is stock ACT with its ResNet18. Prints milliseconds on the CPU, and on a GPU when one is available.
The 50 Hz budget is 20 ms per tick.

    python benchmarks/policy_latency.py [--repeats 10] [--batch 16] [--device cpu|cuda]
"""

import argparse
import statistics
import time

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from transformers import Siglip2VisionConfig

from lerobot_triman.policies.act_siglip2 import ACTSiglip2Config
from lerobot_triman.policies.act_siglip2.modeling_act_siglip2 import VISION_CONFIG_KEYS, ACTSiglip2Policy

CAMERAS = [f"observation.images.{p}_wrist" for p in ("left", "right", "aux")]
BASE = Siglip2VisionConfig(
    hidden_size=768,
    intermediate_size=3072,
    num_hidden_layers=12,
    num_attention_heads=12,
    patch_size=16,
    num_patches=256,
)
# The tests' tiny tower (tests/conftest.py, TINY_SIGLIP2): 32 px, 4x4 patches of 8 px, width 32.
TINY = Siglip2VisionConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2)
TINY.patch_size, TINY.num_patches = 8, 16


def features():
    inputs = {cam: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 256, 256)) for cam in CAMERAS}
    inputs["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(21,))
    return inputs, {"action": PolicyFeature(type=FeatureType.ACTION, shape=(21,))}


def build(kind: str, device: str):
    inputs, outputs = features()
    if kind == "act_siglip2":
        config = ACTSiglip2Config(
            input_features=inputs,
            output_features=outputs,
            device=device,
            siglip2_vision_config={k: getattr(BASE, k) for k in VISION_CONFIG_KEYS},
        )
        return ACTSiglip2Policy(config).to(device)
    config = ACTConfig(input_features=inputs, output_features=outputs, device=device, pretrained_backbone_weights=None)
    return ACTPolicy(config).to(device)


def batch(b: int, device: str, chunk: int = 100):
    out = {cam: torch.rand(b, 3, 256, 256, device=device) for cam in CAMERAS}
    out["observation.state"] = torch.randn(b, 21, device=device)
    out["action"] = torch.randn(b, chunk, 21, device=device)
    out["action_is_pad"] = torch.zeros(b, chunk, dtype=torch.bool, device=device)
    return out


def timed(fn, repeats: int, device: str) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        if device == "cuda":
            torch.cuda.synchronize()
        began = time.perf_counter()
        fn()
        if device == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - began)
    return statistics.median(times) * 1e3


def measure(kind: str, device: str, repeats: int, batch_size: int) -> dict[str, float]:
    policy = build(kind, device)
    obs = {k: v[:1] for k, v in batch(1, device).items() if not k.startswith("action")}
    policy.eval()
    with torch.inference_mode():
        chunk = timed(lambda: policy.predict_action_chunk(obs), repeats, device)
        images = timed(lambda: [policy.model.backbone(obs[c]) for c in CAMERAS], repeats, device)
    policy.train()
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-5)
    train_batch = batch(batch_size, device)

    def step():
        loss, _ = policy.forward(train_batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    return {"chunk": chunk, "images": images, "train": timed(step, max(2, repeats // 3), device)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args()
    torch.manual_seed(0)
    name = torch.cuda.get_device_name() if args.device == "cuda" else f"CPU ({torch.get_num_threads()} threads)"
    print(f"device: {name}; batch {args.batch} for training; median of {args.repeats} runs")
    results = {kind: measure(kind, args.device, args.repeats, args.batch) for kind in ("act", "act_siglip2")}
    print(f"{'':14}{'action chunk ms':>17}{'3 cameras ms':>14}{'train step ms':>15}")
    for kind, r in results.items():
        print(f"{kind:14}{r['chunk']:>17.1f}{r['images']:>14.1f}{r['train']:>15.1f}")
    ours, base = results["act_siglip2"], results["act"]
    share = ours["images"] / ours["chunk"]
    print(
        f"\nact_siglip2 / act: inference {ours['chunk'] / base['chunk']:.2f}x, training step "
        f"{ours['train'] / base['train']:.2f}x. The frozen tower is {100 * share:.0f}% of an inference: caching its "
        f"embeddings would bring a tick to about {ours['chunk'] - ours['images']:.1f} ms (50 Hz budget 20 ms; with "
        "n_action_steps=100 only one tick in 100 infers, with temporal ensembling every tick does)."
    )


if __name__ == "__main__":
    main()
