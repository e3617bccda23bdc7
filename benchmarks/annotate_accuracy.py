"""How close `lerobot-dats-annotate`'s proposal comes to the ground truth, in sample and out of it, and how fast.

Two sources of episodes, reported apart:
- **human** (out of sample): `human_motion.py`, a generator that shares nothing with the scripted operator or with
  the detector's model of motion: random tasks (4-8 segments, random order and counts), human-like velocity
  profiles (skewed, two strokes, overshoot and correction, late corrective strokes, joints lagging each other),
  blends, a resting hand's sag and tremor through onsets, jitter, encoder noise 0-0.05 deg, dropped and repeated
  frames. The detector's defaults are tuned (`--tune`) on its tuning split (seeds from 0) and only its held-out
  split (seeds from 100000) is reported.
- **scripted** (in sample): the simulator's scripted operator on the three task scripts, with other velocity
  profiles, tremor on idle leaders and 0.001 quantisation; a template from one other episode.

Per noise level it prints boundary error (median / p95, s), segment precision and recall (one-to-one, overlap at
least half the union, an arm in common), arm-set accuracy, ordering precision / recall (with a template and
without), the DATS makespan error on the proposed graph and with the truth's edges on the proposed segments
(boundaries alone), the share flagged for review; and how many edits a reviewer needs to reach the truth. The
figures go to `benchmarks/results/annotate_accuracy.json` with seeds, settings and the git revision.

    python benchmarks/annotate_accuracy.py [--episodes 40] [--tune] [--no-timing]
"""

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import human_motion
import numpy as np
from annotate_scoring import Tally, clustered_ci, graph_of
from provenance import git_revision

from lerobot_triman.piper_spec import FEATURES
from lerobot_triman.processors.annotate.propose import ArmStream, EpisodeData, Settings, propose
from lerobot_triman.processors.annotate.templates import template_from_episode
from lerobot_triman.teleoperators.triman_pairwise.scripted import TASKS, ScriptedOperator, min_jerk, min_jerk_motion

FPS = 50
HELD_OUT = 100_000  # the held-out split's seeds start here
NOISE_DEG = (0.0, 0.01, 0.02, 0.03, 0.05)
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


def scripted_episodes(task: str, episodes: int, seed: int):
    """(episode, data, truth, blends, template) of the scripted operator's episodes (the in-sample generator), the
    template from one other episode."""
    reference = generate(task, seed + 10_000, "min_jerk", False)[2]
    template = template_from_episode(graph_of(reference))
    for k in range(episodes):
        profile = list(PROFILES)[k % len(PROFILES)]
        commands, pairs, truth = generate(task, seed + k, profile, tremor=k % 2 == 1)
        data = EpisodeData(0, FPS, {arm: ArmStream(commands[arm], IS_GRIPPER) for arm in ARMS}, pairs)
        yield k, data, truth, set(), template


def human_episodes(conditions: human_motion.Conditions, split: int, episodes: int, per_task: int = 5):
    """(task seed, data, truth, blends, template) of `human_motion` episodes, `per_task` recordings of each random
    task, each drawn anew, the template from one more recording of the task; `split` 0 is the tuning split, 1 the
    held-out."""
    for k in range(episodes):
        task_seed = HELD_OUT * split + k // per_task
        task = human_motion.random_task(np.random.default_rng(task_seed))
        reference = human_motion.episode(task, HELD_OUT * split + 90_000 + k // per_task, conditions, FPS).truth
        ep = human_motion.episode(task, HELD_OUT * split + 50_000 + k, conditions, FPS)
        data = EpisodeData(
            0, FPS, {a: ArmStream(ep.commands[a], IS_GRIPPER) for a in ARMS}, ep.pairs, None, ep.timestamps
        )
        yield task_seed, data, ep.truth, ep.blends, template_from_episode(graph_of(reference))


def evaluate(source, settings: Settings, modes=("with_template", "without_template"), dats: bool = True) -> dict:
    """Proposals for every episode of `source`, with its template and without one (`modes`), scored (without the
    DATS figures unless `dats`), with 95 % intervals that resample whole tasks (`ci95`)."""
    tallies: dict[str, dict[int, Tally]] = {mode: {} for mode in modes}
    began, proposals = time.perf_counter(), 0
    for task, data, truth, blends, template in source:
        samples = len(next(iter(data.arms.values())).command)
        for mode, by_task in tallies.items():
            proposal = propose(data, settings, template if mode == "with_template" else None)
            proposals += 1
            by_task.setdefault(task, Tally()).add(proposal, truth, FPS, samples, blends, dats)
    out = {}
    for mode, by_task in tallies.items():
        out[mode] = Tally.merged(list(by_task.values())).summary()
        out[mode]["tasks"] = len(by_task)
        out[mode]["ci95"] = clustered_ci(list(by_task.values()))
    out["proposal_s"] = (time.perf_counter() - began) / max(proposals, 1)
    return out


def write_bench_dataset(root: Path, episodes: int, distinct: int | None = None) -> None:
    """`episodes` x 20 s of the scripted operator on lid_eraser, written with LeRobot's writer (actions, state,
    mode trace; no cameras); with `distinct`, that many episodes generated and cycled."""
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    datasets.disable_progress_bars()
    names = [f"{p}_{k}" for p in ("left", "right", "aux") for k in FEATURES]
    features = {
        "action": {"dtype": "float32", "shape": (21,), "names": names},
        "observation.state": {"dtype": "float32", "shape": (21,), "names": names},
        "teleop.mode": {"dtype": "int64", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("local/bench", FPS, root=root, features=features, use_videos=False)
    modes = {frozenset(m): v for m, v in {"LR": 0, "LO": 1, "RO": 2}.items()}
    made = {}
    for k in range(episodes):
        seed = k % distinct if distinct else k
        if seed not in made:
            commands, pairs, _ = generate("lid_eraser", seed, list(PROFILES)[seed % 4], tremor=seed % 2 == 1)
            made[seed] = np.concatenate([commands[a] for a in ARMS], axis=1).astype(np.float32), pairs
        action, pairs = made[seed]
        for t in range(len(pairs)):
            frame = {"action": action[t], "observation.state": action[t], "teleop.mode": np.array([modes[pairs[t]]])}
            ds.add_frame(frame | {"task": "Put both erasers in the box and close the lid"})
        ds.save_episode()
    ds.finalize()


def timing(folder: Path, episodes: int = 50) -> str:
    """Write `episodes` x 20 s (`write_bench_dataset`), then time the command against a plain read of the same
    actions."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    write_bench_dataset(folder / "raw", episodes)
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


GRID = {  # the thresholds `--tune` varies, each around the defaults
    "rest_deg_s": (0.6, 1.0, 1.5),
    "min_rest_s": (0.15, 0.2, 0.3),
    "fit_sigmas": (10.0, 15.0, 20.0, 30.0),
    "fit_rise": (0.03, 0.05, 0.1),
    "fit_lead_s": (0.2, 0.3, 0.4),
    "fit_lag_s": (0.0, 0.05, 0.1),
    "blend_dip": (0.25, 0.35, 0.5),
    "couple_tolerance_s": (0.1, 0.15, 0.2, 0.25, 0.35),
}


def objective(r: dict) -> float:
    """What tuning minimises: the boundary median and p95 (ms), and 10 ms per percentage point of segment
    precision, recall and arm-set accuracy lost."""
    lost = 3 - r["segment_precision"] - r["segment_recall"] - r["arm_sets_right"]
    return 1000 * (r["boundary_median_s"] + r["boundary_p95_s"]) + 1000 * lost


def with_value(settings: Settings, name: str, value: float) -> Settings:
    if name == "couple_tolerance_s":
        return dataclasses.replace(settings, coupling=dataclasses.replace(settings.coupling, tolerance_s=value))
    return dataclasses.replace(settings, thresholds=dataclasses.replace(settings.thresholds, **{name: value}))


def tune(episodes: int, settings: Settings, passes: int = 2) -> tuple[Settings, list[dict]]:
    """Coordinate descent over GRID on the tuning split (0.03 deg, drift, tremor, blends, dropped frames): each
    threshold in turn takes the value with the least `objective`, the others fixed; `passes` rounds."""
    rows, cache = [], {}
    for round_ in range(passes):
        for name, values in GRID.items():
            scored = []
            for value in values:
                trial = with_value(settings, name, value)
                key = json.dumps(dataclasses.asdict(trial), sort_keys=True)
                if key not in cache:
                    source = human_episodes(human_motion.Conditions(), 0, episodes)
                    cache[key] = evaluate(source, trial, ("without_template",), False)["without_template"]
                r = cache[key]
                scored.append((objective(r), value))
                rows.append({"pass": round_, "threshold": name, "value": value, "objective": objective(r)} | r)
                print(
                    f"tune pass {round_} {name}={value}: objective {objective(r):.0f}; boundary median "
                    f"{r['boundary_median_s'] * 1000:.0f} ms, p95 {r['boundary_p95_s'] * 1000:.0f} ms; segments P "
                    f"{r['segment_precision']:.1%} R {r['segment_recall']:.1%}; arm sets {r['arm_sets_right']:.1%}",
                    flush=True,
                )
            settings = with_value(settings, name, min(scored)[1])
    return settings, rows


def interval(r: dict, metric: str, scale: float, unit: str) -> str:
    lo, hi = r["ci95"][metric]
    return f"{lo * scale:.1f}-{hi * scale:.1f} {unit}"


def line(name: str, r: dict) -> str:
    w, n = r["with_template"], r["without_template"]
    return (
        f"{name}: boundary median {n['boundary_median_s'] * 1000:.0f} ms, p95 {n['boundary_p95_s'] * 1000:.0f} ms; "
        f"segments P {n['segment_precision']:.1%} R {n['segment_recall']:.1%}; arm sets {n['arm_sets_right']:.1%}\n"
        f"  95 % intervals over its {n['tasks']} tasks: p95 {interval(n, 'boundary_p95_s', 1000, 'ms')}, "
        f"P {interval(n, 'segment_precision', 100, '%')}, R {interval(n, 'segment_recall', 100, '%')}, "
        f"arm sets {interval(n, 'arm_sets_right', 100, '%')}\n"
        f"  orderings without a template P {n['ordering_precision']:.1%} R {n['ordering_recall']:.1%}; with one "
        f"P {w['ordering_precision']:.1%} R {w['ordering_recall']:.1%} (matched {w['matched_template']:.0%})\n"
        f"  DATS makespan error (median |rel|): boundaries alone {n['boundary_makespan_error_median']:.2%} "
        f"(p95 {n['boundary_makespan_error_p95']:.2%}); with the template's edges "
        f"{w['makespan_error_median']:.2%}\n"
        f"  review edits per episode: without a template {n['review_edits_per_episode']:.1f}, with one "
        f"{w['review_edits_per_episode']:.1f}; flagged {n['flagged']:.0%} / {w['flagged']:.0%}; "
        f"blends flagged {n['blends_flagged'] if n['blends_flagged'] is None else format(n['blends_flagged'], '.0%')}; "
        f"{r['proposal_s'] * 1000:.0f} ms a proposal"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=40, help="episodes per noise level and split (per task)")
    parser.add_argument("--seed", type=int, default=0, help="the scripted generator's first seed")
    parser.add_argument("--tune", action="store_true", help="vary the thresholds on the tuning split first")
    parser.add_argument("--no-timing", action="store_true")
    parser.add_argument("--results", type=Path, default=Path(__file__).parent / "results/annotate_accuracy.json")
    args = parser.parse_args()
    settings = Settings()
    results = {"revision": git_revision(), "episodes": args.episodes, "held_out_seeds_from": HELD_OUT}
    if args.tune:
        settings, results["tuning"] = tune(args.episodes, settings)
        chosen = {name: getattr(settings.thresholds, name, settings.coupling.tolerance_s) for name in GRID}
        print(f"tuned (set these as the defaults): {chosen}")
        results["tuned"] = chosen
    results["settings"] = dataclasses.asdict(settings)
    results["human_held_out"] = {}
    for noise in NOISE_DEG:
        r = evaluate(human_episodes(human_motion.Conditions(noise_deg=noise), 1, args.episodes), settings)
        results["human_held_out"][str(noise)] = r
        print(line(f"human, held out, noise {noise} deg (drift, tremor, blends, dropped frames)", r), flush=True)
    results["scripted"] = {}
    for task in TASKS:
        r = evaluate(scripted_episodes(task, args.episodes, args.seed), settings)
        results["scripted"][task] = r
        print(line(f"scripted (in sample), {task}", r), flush=True)
    if not args.no_timing:
        with tempfile.TemporaryDirectory() as tmp:
            results["timing"] = timing(Path(tmp))
            print(results["timing"])
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(results, indent=1) + "\n")
    print(f"stored in {args.results}")


if __name__ == "__main__":
    main()
