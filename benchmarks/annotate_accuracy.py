"""How close the kinematic proposal (`lerobot-dats-annotate`) comes to the ground truth, and how fast it is.

Episodes are generated offline by the scripted operator (the same task scripts, switching pauses and timing noise
as in the simulator), with the motion itself varied so the defaults are not tuned to one generator: velocity
profiles of other shapes (minimum jerk, trapezoidal, fast-start/slow-settle, a slow via point inside a motion),
the tremor of a hand resting on a leader that is selected but idle, and leader encoder quantisation. The ground
truth is the operator's own record, on the command clock. Per task it prints: boundary error (median / p95, s),
required-arm accuracy, edge precision / recall with a template taken from one reviewed episode and without one,
the share of episodes flagged for review, the share matched to the template, and the DATS makespan and co-window
coverage on the proposed graphs against the ground truth's. The timing part writes 50 episodes of 20 s with
LeRobot's writer and times `lerobot-dats-annotate` on them, against reading the same dataset's actions.

    python benchmarks/annotate_accuracy.py [--episodes 40] [--seed 0]
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.processors.annotate.edges import closure
from lerobot_triman.processors.annotate.propose import ArmStream, EpisodeData, Settings, propose
from lerobot_triman.processors.annotate.templates import template_from_episode
from lerobot_triman.processors.dats.annotations import parse_sidecar
from lerobot_triman.processors.dats.audit import audit_episode
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.teleoperators.triman_pairwise.scripted import TASKS, ScriptedOperator, min_jerk, min_jerk_motion

FPS = 50
ARMS = ("L", "R", "O")
IS_GRIPPER = np.array([k == "gripper.pos" for k in FEATURES])


def trapezoid(u: float, accel: float = 0.25) -> float:
    """Position share under a trapezoidal velocity profile (accelerate, cruise, decelerate)."""
    u = min(max(u, 0.0), 1.0)
    peak = 1 / (1 - accel)
    if u < accel:
        return peak * u * u / (2 * accel)
    if u > 1 - accel:
        return 1 - peak * (1 - u) ** 2 / (2 * accel)
    return peak * (u - accel / 2)


def out_and_back(shape):
    return lambda u, hold: shape(u) if hold else shape(2 * u) - shape(2 * u - 1)


def via_point(u: float, hold: bool) -> float:
    """Minimum jerk with a slow stretch (a fifth of the speed) a fifth of the way in."""
    warped = float(np.interp(u, [0.0, 0.2, 0.4, 1.0], [0.0, 0.3, 0.34, 1.0]))
    return min_jerk_motion(warped, hold)


PROFILES = {
    "min_jerk": min_jerk_motion,
    "trapezoid": out_and_back(trapezoid),
    "fast_start": out_and_back(lambda u: min_jerk(max(u, 0.0) ** 0.6)),
    "via_point": via_point,
}


def generate(task: str, seed: int, profile: str, tremor: bool, seconds: float = 20.0):
    """One episode: per-arm commands (T, 7), the driven pair per sample, and the ground-truth sidecar line."""
    rng = np.random.default_rng(seed)
    op = ScriptedOperator(task, FPS, seed=seed, profile=PROFILES[profile])
    start = {arm: rng.uniform(-20, 20, len(FEATURES)) + np.array([0, 60, -60, 0, 20, 0, 30]) for arm in ARMS}
    held = {arm: dict(zip(FEATURES, start[arm].tolist(), strict=True)) for arm in ARMS}
    rows, pairs = {arm: [] for arm in ARMS}, []
    for _ in range(round(seconds * FPS)):
        mode, _ = op.step(held, True)
        pairs.append(frozenset(mode))
        for arm in ARMS:
            rows[arm].append(op.poses[arm].copy())
    truth = op.annotation(0)
    commands = {arm: np.array(rows[arm]) for arm in ARMS}
    if tremor:
        add_tremor(commands, pairs, truth, rng)
    for arm in ARMS:  # a leader's encoder resolution, 0.001 deg / 0.001 mm
        commands[arm] = np.round(commands[arm], 3)
    return commands, pairs, truth


def add_tremor(commands: dict, pairs: list, truth: dict, rng) -> None:
    """A hand resting on a selected leader that is not moving: 0.05-0.2 deg at 6-10 Hz (0.1 mm on the gripper)."""
    t = np.arange(len(pairs)) / FPS
    for arm in ARMS:
        busy = np.zeros(len(pairs), bool)
        for s in truth["segments"]:
            if arm in s["arms"]:
                busy[round(s["start"] * FPS) : round(s["end"] * FPS)] = True
        idle = np.array([arm in p for p in pairs]) & ~busy
        amplitude = np.where(IS_GRIPPER, 0.1, rng.uniform(0.05, 0.2, len(FEATURES)))
        wave = amplitude * np.sin(
            2 * np.pi * rng.uniform(6, 10) * t[:, None] + rng.uniform(0, 2 * np.pi, len(FEATURES))
        )
        commands[arm] = commands[arm] + wave * idle[:, None]


def graph_of(line: dict):
    episodes, problems = parse_sidecar([json.dumps(line)], "benchmark", ARMS)
    assert episodes, [str(p) for p in problems]
    return episodes[0].graph


def pair_up(proposed: list[dict], truth: list[dict]) -> dict[str, str]:
    """Ground-truth id -> proposed id: the proposed segment sharing an arm that overlaps it most."""
    pairs = {}
    for g in truth:
        best, most = None, 0.0
        for p in proposed:
            overlap = min(g["end"], p["end"]) - max(g["start"], p["start"])
            if set(g["arms"]) & set(p["arms"]) and overlap > most:
                best, most = p["id"], overlap
        if best is not None:
            pairs[g["id"]] = best
    return pairs


def orderings(segments: list[dict], rename: dict[str, str] | None = None) -> set[tuple[str, str]]:
    """Every (a, b) with b waiting for a, directly or transitively (a transitive reduction loses nothing)."""
    rename = rename or {}
    after = {rename.get(s["id"], s["id"]): [rename.get(p, p) for p in s["after"]] for s in segments}
    return closure(after)


def dats(line: dict, samples: int) -> tuple[float, float | None]:
    graph = graph_of(line)
    audit = audit_episode(
        graph, schedule(graph, num_workers=1), task="", fps=FPS, recorded_samples=samples, horizon=100
    )
    return audit.durations_s["dats"], audit.coverage["dats"]


def evaluate(task: str, episodes: int, seed: int, settings: Settings) -> dict:
    reference = generate(task, seed + 10_000, "min_jerk", False)[2]
    template = template_from_episode(graph_of(reference))
    stats = {k: [] for k in ("boundary", "arms", "flag_t", "flag_n", "matched", "span", "cover", "span_gt", "cover_gt")}
    counts = {"with": np.zeros(3), "without": np.zeros(3)}  # true positives, proposed, ground truth
    for k in range(episodes):
        profile = list(PROFILES)[k % len(PROFILES)]
        commands, pairs, truth = generate(task, seed + k, profile, tremor=k % 2 == 1)
        data = EpisodeData(0, FPS, {arm: ArmStream(commands[arm], IS_GRIPPER) for arm in ARMS}, pairs)
        for mode, tmpl in (("with", template), ("without", None)):
            proposal = propose(data, settings, tmpl)
            segments = proposal.line["segments"]
            paired = pair_up(segments, truth["segments"])
            back = {p: g for g, p in paired.items()}
            found = orderings(segments, back)
            real = orderings(truth["segments"])
            counts[mode] += [len(found & real), len(found), len(real)]
            stats["flag_t" if mode == "with" else "flag_n"].append(proposal.flagged)
            if mode != "with":
                continue
            stats["matched"].append(bool(proposal.matched))
            by_id = {s["id"]: s for s in segments}
            for g in truth["segments"]:
                p = by_id.get(paired.get(g["id"]))
                stats["arms"].append(p is not None and set(p["arms"]) == set(g["arms"]))
                if p is not None and set(p["arms"]) == set(g["arms"]):
                    stats["boundary"] += [abs(p["start"] - g["start"]), abs(p["end"] - g["end"])]
            if segments:
                span, cover = dats(proposal.line, len(pairs))
                span_gt, cover_gt = dats(truth, len(pairs))
                stats["span"].append(span / span_gt - 1)
                stats["cover"].append((cover or 0) - (cover_gt or 0))
    b = np.array(stats["boundary"])
    precision = {m: c[0] / max(c[1], 1) for m, c in counts.items()}
    recall = {m: c[0] / max(c[2], 1) for m, c in counts.items()}
    return {
        "boundary_median_s": float(np.median(b)),
        "boundary_p95_s": float(np.percentile(b, 95)),
        "arms_right": float(np.mean(stats["arms"])),
        "edges_with_template": (precision["with"], recall["with"]),
        "edges_without": (precision["without"], recall["without"]),
        "flagged_with_template": float(np.mean(stats["flag_t"])),
        "flagged_without": float(np.mean(stats["flag_n"])),
        "matched_template": float(np.mean(stats["matched"])),
        "makespan_error_median": float(np.median(np.abs(stats["span"]))) if stats["span"] else float("nan"),
        "makespan_error_max": float(np.max(np.abs(stats["span"]))) if stats["span"] else float("nan"),
        "coverage_diff_mean": float(np.mean(stats["cover"])) if stats["cover"] else float("nan"),
    }


def timing(folder: Path, episodes: int = 50) -> str:
    """Write `episodes` x 20 s with LeRobot's writer (actions, state, mode trace; no cameras), then time the command
    against a plain read of the same actions."""
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    datasets.disable_progress_bars()
    names = [f"{p}_{k}" for p in ("left", "right", "aux") for k in FEATURES]
    features = {
        "action": {"dtype": "float32", "shape": (21,), "names": names},
        "observation.state": {"dtype": "float32", "shape": (21,), "names": names},
        "teleop.mode": {"dtype": "int64", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("local/bench", FPS, root=folder / "raw", features=features, use_videos=False)
    modes = {"LR": 0, "LO": 1, "RO": 2}
    for k in range(episodes):
        commands, pairs, _ = generate("lid_eraser", k, list(PROFILES)[k % 4], tremor=k % 2 == 1)
        action = np.concatenate([commands[a] for a in ARMS], axis=1).astype(np.float32)
        for t in range(len(pairs)):
            mode = next(m for m, v in modes.items() if frozenset(m) == pairs[t])
            frame = {"action": action[t], "observation.state": action[t], "teleop.mode": np.array([modes[mode]])}
            ds.add_frame(frame | {"task": "Put both erasers in the box and close the lid"})
        ds.save_episode()
    ds.finalize()
    began = time.perf_counter()
    LeRobotDataset("local/bench", root=folder / "raw", video_backend="pyav").hf_dataset.with_format("numpy")["action"]
    read_s = time.perf_counter() - began
    cmd = [
        str(Path(sys.executable).parent / "lerobot-dats-annotate"),
        "--repo-id",
        "local/bench",
        "--root",
        str(folder / "raw"),
    ]
    began = time.perf_counter()
    result = subprocess.run(cmd, capture_output=True, text=True)
    took = time.perf_counter() - began
    assert result.returncode == 0, result.stderr[-2000:]
    began = time.perf_counter()
    subprocess.run([*cmd[:1], "--help"], capture_output=True, check=True)
    start_s = time.perf_counter() - began
    return (
        f"{episodes} episodes x 20 s: lerobot-dats-annotate {took:.1f} s in all; its start-up alone (--help) "
        f"{start_s:.1f} s; reading the actions alone {read_s:.2f} s"
    )


def sweep(episodes: int, seed: int) -> None:
    """How the shortest rest, the settle tolerance and the motion speed the defaults come from trade boundary
    accuracy against segmentation (the worst task of the three)."""
    from dataclasses import replace

    base = Settings()
    grid = (("min_rest_s", (0.1, 0.15, 0.2, 0.3)), ("settle_deg", (0.02, 0.05, 0.1, 0.2)), ("move_deg_s", (2, 4, 8)))
    for field, values in grid:
        for value in values:
            th = replace(base.thresholds, **{field: value})
            results = [evaluate(task, episodes, seed, replace(base, thresholds=th)) for task in TASKS]
            p95 = max(r["boundary_p95_s"] for r in results)
            without = min(r["edges_without"][1] for r in results)
            print(
                f"sweep {field}={value}: worst boundary p95 {p95 * 1000:.0f} ms, worst arm sets "
                f"{min(r['arms_right'] for r in results):.1%}, worst ordering recall without a template {without:.1%}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=40, help="episodes per task")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-timing", action="store_true")
    parser.add_argument("--sweep", action="store_true", help="also vary the rest thresholds the defaults come from")
    args = parser.parse_args()
    settings = Settings()
    if args.sweep:
        sweep(args.episodes, args.seed)
    for task in TASKS:
        r = evaluate(task, args.episodes, args.seed, settings)
        (pt, rt), (pn, rn) = r["edges_with_template"], r["edges_without"]
        print(
            f"{task}: boundary error median {r['boundary_median_s'] * 1000:.0f} ms, "
            f"p95 {r['boundary_p95_s'] * 1000:.0f} ms; arm sets right {r['arms_right']:.1%}\n"
            f"  orderings with a template: precision {pt:.1%} recall {rt:.1%}; without: {pn:.1%} / {rn:.1%}\n"
            f"  matched the template {r['matched_template']:.1%}; flagged for review: with a template "
            f"{r['flagged_with_template']:.1%}, without {r['flagged_without']:.1%}\n"
            f"  DATS makespan on proposed graphs vs ground truth: median |error| {r['makespan_error_median']:.2%}, "
            f"max {r['makespan_error_max']:.2%}; coverage difference {r['coverage_diff_mean']:+.3f}"
        )
    if not args.no_timing:
        with tempfile.TemporaryDirectory() as tmp:
            print(timing(Path(tmp)))


if __name__ == "__main__":
    main()
