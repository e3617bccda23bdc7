"""The paper's protocol on the simulated suite: its six tasks, its operator's regime, its numbers of demonstrations.

Two results, stored in `benchmarks/results/`:

- `--regime`: the training demonstrations of every task (the paper's N; `--operator paper --staging paper` at
  10 Hz, seeds from 20000, objects moved by up to 3 cm, start poses within 3 deg, noisy state and wrist views)
  audited by stock `lerobot-dats` at H = 2 s, beside the paper's Tables III and IV. The operator's
  regime was chosen on seeds 0-19 of the scripted operator alone; these seeds were not looked at before. Stored
  as `paper_suite_regime.json`.
- the parts (one task and training seed each, `closed_loop.py`'s protocol with the settings below), stored as
  `paper_suite/{task}_seed{seed}.json`; `--table` prints them, the Table II comparison (`targets`) and the regime.

Everything else is `closed_loop.py`'s: arguments after the mode go to it (`--max-parts 1`, `--verify TASK SEED`).

    python benchmarks/paper_suite.py --regime
    python benchmarks/paper_suite.py --parts [--tasks bag_tape --seeds 0]   # the suite's parts, stored ones skipped
    python benchmarks/paper_suite.py --table
"""

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).parent
sys.path.insert(0, str(BENCHMARKS))

import closed_loop as study  # noqa: E402
from provenance import code_fingerprint, dirty_files, git_revision  # noqa: E402

from lerobot_triman.teleoperators.triman_pairwise.task_scripts import task_script  # noqa: E402

RESULTS = BENCHMARKS / "results" / "paper_suite"
TIMELINES = ("raw", "gap", "dats")
# The paper (TriManPolicy): per task its N, Table III's Raw / Gap / DATS durations (s, mean) and Table IV's Raw /
# Gap / DATS co-window coverage (%, episode mean), in its Table I's order.
PAPER = {
    "towel_hang": {"n": 47, "duration_s": (94.8, 89.5, 69.7), "coverage_pct": (9.0, 32.3, 98.8)},
    "bin_towel": {"n": 30, "duration_s": (94.7, 79.4, 55.5), "coverage_pct": (2.9, 9.1, 50.5)},
    "tote_cards": {"n": 50, "duration_s": (65.3, 65.3, 66.1), "coverage_pct": (0.0, 0.0, 94.0)},
    "bag_tape": {"n": 30, "duration_s": (49.8, 44.1, 38.2), "coverage_pct": (0.3, 8.1, 24.4)},
    "lid_eraser": {"n": 30, "duration_s": (47.5, 41.7, 29.0), "coverage_pct": (3.3, 9.8, 63.8)},
    "tray_hold": {"n": 50, "duration_s": (48.0, 48.0, 47.9), "coverage_pct": (9.5, 9.5, 71.2)},
}
# The bounds on ours against the paper's: duration ratios within 0.06, DATS coverage within 15 points, Raw
# coverage at most 10 points above.
RATIO_TOLERANCE, DATS_COVERAGE_POINTS, RAW_COVERAGE_POINTS = 0.06, 15.0, 10.0
SUITE = [
    f"--tasks={','.join(PAPER)}",
    "--seeds=0",
    "--demonstrations=" + ",".join(f"{task}={row['n']}" for task, row in PAPER.items()),
    "--operator=paper",
    "--staging=paper",
    "--fps=10",
    "--trials=25",
    "--object-jitter-m=0.03",
    "--train-seed=20000",
    "--heldout-seed=30000",
    "--trial-seed=40000",
    f"--results={RESULTS}",
    "--work=outputs/paper_suite",
]


def regime_path(args) -> Path:
    """Where the regime is stored: beside the parts' folder, `{results}_regime.json`."""
    results = Path(args.results)
    return results.with_name(f"{results.name}_regime.json")


def suite_args(extra: list[str]) -> argparse.Namespace:
    return study.parse_args([*SUITE, *extra])


def ratios(durations: tuple[float, float, float]) -> dict[str, float]:
    raw, gap, dats = durations
    return {"gap_raw": round(gap / raw, 3), "dats_raw": round(dats / raw, 3)}


def mean_sd(values: list[float]) -> dict[str, float]:
    return {"mean": round(statistics.mean(values), 3), "sd": round(statistics.stdev(values), 3)}


def longest_still_s(episode: dict, timeline: str, supports: set[str], tick_s: float) -> float:
    """The longest stretch (s) between an episode's motions on one timeline ("raw": as recorded, "dats") with no
    arm moving: no segment active but supports (annotated, their arms still). A memoryless chunked policy cannot
    time a stretch longer than its chunk from a still observation."""
    start = "raw_start_tick" if timeline == "raw" else "start_tick"
    spans = sorted(
        (seg[start], seg[start] + seg["raw_end_tick"] - seg["raw_start_tick"])
        for seg in episode["segments"]
        if seg["id"] not in supports
    )
    longest, reached = 0, spans[0][1]
    for first, last in spans[1:]:
        longest, reached = max(longest, first - reached), max(reached, last)
    return round(longest * tick_s, 3)


def task_regime(task: str, root: Path) -> dict:
    """One task's row: ours (per timeline, mean and SD over episodes) beside the paper's, and the bounds met."""
    report = json.loads((root / "audit_train.json").read_text())
    episodes = report["episodes"]
    supports = {segment.id for segment in task_script(task, "paper") if segment.until}
    still = {t: [longest_still_s(e, t, supports, report["tick_s"]) for e in episodes] for t in ("raw", "dats")}
    durations = {t: mean_sd([e["durations_s"][t] for e in episodes]) for t in TIMELINES}
    coverage = {t: mean_sd([100 * e["coverage"][t] for e in episodes]) for t in TIMELINES}
    ours = tuple(durations[t]["mean"] for t in TIMELINES)
    paper = PAPER[task]
    mine, theirs = ratios(ours), ratios(paper["duration_s"])
    meets = {
        "gap_raw": abs(mine["gap_raw"] - theirs["gap_raw"]) <= RATIO_TOLERANCE,
        "dats_raw": abs(mine["dats_raw"] - theirs["dats_raw"]) <= RATIO_TOLERANCE,
        "dats_coverage": abs(coverage["dats"]["mean"] - paper["coverage_pct"][2]) <= DATS_COVERAGE_POINTS,
        "raw_coverage": coverage["raw"]["mean"] <= paper["coverage_pct"][0] + RAW_COVERAGE_POINTS,
    }
    return {
        "task": task,
        "episodes": len(episodes),
        "segments": statistics.mean(len(e["segments"]) for e in episodes),
        "eligible_pairs": statistics.mean(e["eligible_pairs"] for e in episodes),
        "duration_s": durations,
        "coverage_pct": coverage,
        "longest_still_s": {t: {"mean": round(statistics.mean(v), 3), "max": max(v)} for t, v in still.items()},
        "ratios": mine,
        "paper": {**paper, "ratios": theirs},
        "meets": meets,
    }


def regime(args, env: dict) -> dict:
    rows = [task_regime(task, study.prepare(task, args, env)) for task in args.tasks.split(",")]
    return {
        "revision": git_revision(),
        "dirty": dirty_files(),
        "fingerprint": code_fingerprint(study.CODE),
        "settings": study.settings(args) | {"horizon_s": args.chunk_s},
        "bounds": {
            "ratio": RATIO_TOLERANCE,
            "dats_coverage_points": DATS_COVERAGE_POINTS,
            "raw_coverage_points_above": RAW_COVERAGE_POINTS,
        },
        "tasks": rows,
    }


def regime_table(result: dict) -> str:
    rows = [
        "| task | N | Raw / Gap / DATS (s) | Gap/Raw (paper) | DATS/Raw (paper) | coverage Raw / Gap / DATS (%) | "
        "paper's coverage | within bounds | longest still, Raw / DATS (s, max) |",
        "|---|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for row in result["tasks"]:
        length = " / ".join(f"{row['duration_s'][t]['mean']:.1f}" for t in TIMELINES)
        cover = " / ".join(f"{row['coverage_pct'][t]['mean']:.1f}" for t in TIMELINES)
        paper = row["paper"]
        mine, theirs = row["ratios"], paper["ratios"]
        missed = [name for name, ok in row["meets"].items() if not ok]
        cells = [
            row["task"],
            row["episodes"],
            length,
            f"{mine['gap_raw']:.3f} ({theirs['gap_raw']:.3f})",
            f"{mine['dats_raw']:.3f} ({theirs['dats_raw']:.3f})",
            cover,
            " / ".join(f"{v:.1f}" for v in paper["coverage_pct"]),
            "yes" if not missed else "no: " + ", ".join(missed),
            " / ".join(f"{row['longest_still_s'][t]['max']:.1f}" for t in ("raw", "dats")),
        ]
        rows.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(rows)


# The targets on chunked execution (the paper's Table II: Raw 126/150, DATS 129/150, time -42.5 %).
RAW_SUCCESS_MIN, DATS_BELOW_RAW_MAX, TIME_OVER_DATA_MAX = 0.70, 0.05, 0.05
COMPRESSED = ("towel_hang", "bin_towel", "bag_tape", "lid_eraser")  # DATS shortens their timelines
PAPER_TIME_S = {  # Table II: time over successes (s), Baseline and DATS
    "towel_hang": (150.4, 83.6),
    "bin_towel": (83.6, 57.5),
    "tote_cards": (94.1, 50.2),
    "bag_tape": (55.5, 31.4),
    "lid_eraser": (63.1, 31.6),
    "tray_hold": (52.0, 32.4),
}


def targets(results: list[dict], policy: str = "dats_equal_steps", execution: str = "chunk") -> dict:
    """The Table II comparison of the stored parts, on `execution`: per task Raw's and `policy`'s successes and
    mean time over successes, their ratio beside the data's own (the demonstrations' mean time to success on DATS
    over Raw), and the pooled figures against the targets above."""
    rows, pooled = [], {"raw": [0, 0], policy: [0, 0]}
    for task in PAPER:
        parts = [r for r in results if task in r["config"]]
        trials = [t for r in parts for t in r["trials"] if t["execution"] == execution]
        if not parts:
            continue
        row = {"task": task, "parts": len(parts)}
        for name in ("raw", policy):
            mine = [t for t in trials if t["policy"] == name]
            times = [t["completion_s"] for t in mine if t["success"]]
            row[name] = {
                "successes": len(times),
                "trials": len(mine),
                "mean_s": statistics.mean(times) if times else None,
            }
            pooled[name][0] += len(times)
            pooled[name][1] += len(mine)
        data = [
            statistics.mean(x for x in r["data"]["demonstration_success_s"][t] if x is not None)
            for r in parts
            for t in ("raw", "dats")
        ]
        row["data_ratio"] = round(sum(data[1::2]) / sum(data[0::2]), 3)
        raw_s, dats_s = row["raw"]["mean_s"], row[policy]["mean_s"]
        row["time_ratio"] = None if raw_s is None or dats_s is None else round(dats_s / raw_s, 3)
        row["realises_data"] = task not in COMPRESSED or (
            row["time_ratio"] is not None and row["time_ratio"] <= row["data_ratio"] + TIME_OVER_DATA_MAX
        )
        rows.append(row)
    raw_rate, dats_rate = (k / n if n else None for k, n in pooled.values())
    timed = [(r["raw"]["mean_s"], r[policy]["mean_s"]) for r in rows if r["time_ratio"] is not None]
    return {
        "policy": policy,
        "execution": execution,
        "tasks": rows,
        "raw_success": raw_rate,
        "dats_success": dats_rate,
        "raw_success_met": raw_rate is not None and raw_rate >= RAW_SUCCESS_MIN,
        "dats_success_met": None not in (raw_rate, dats_rate) and dats_rate >= raw_rate - DATS_BELOW_RAW_MAX,
        "macro_time_reduction": macro_reduction(timed) if timed else None,
        "paper_macro_time_reduction": macro_reduction(list(PAPER_TIME_S.values())),
    }


def macro_reduction(times: list[tuple[float, float]]) -> float:
    """The paper's macro-mean time reduction: 1 - (mean of the tasks' DATS times) / (mean of their Raw times)."""
    return 1 - statistics.mean(d for _, d in times) / statistics.mean(r for r, _ in times)


def targets_table(result: dict) -> str:
    policy = result["policy"]
    rows = [
        f"| task | parts | Raw success | {policy} success | Raw time (s) | {policy} time (s) | time ratio | "
        "data's own ratio | paper's ratio |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in result["tasks"]:
        raw, dats = row["raw"], row[policy]
        paper = PAPER_TIME_S[row["task"]]
        cells = [
            row["task"],
            row["parts"],
            f"{raw['successes']}/{raw['trials']}",
            f"{dats['successes']}/{dats['trials']}",
            study.stats._number(raw["mean_s"], 1),
            study.stats._number(dats["mean_s"], 1),
            study.stats._number(row["time_ratio"], 3),
            study.stats._number(row["data_ratio"], 3),
            f"{paper[1] / paper[0]:.3f}",
        ]
        rows.append("| " + " | ".join(map(str, cells)) + " |")
    return "\n".join(rows)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    modes = [mode for mode in ("--regime", "--parts", "--table") if mode in argv]
    if len(modes) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    rest = [a for a in argv if a != modes[0]]
    if modes[0] == "--parts":
        return study.main([*SUITE, *rest])
    args = suite_args(rest)
    path = regime_path(args)
    if modes[0] == "--table":
        print(regime_table(json.loads(path.read_text())), end="\n\n")
        if not any(Path(args.results).glob("*_seed*.json")):
            return 0
        print(targets_table(targets(study.stats.load_results(args.results))), end="\n\n")
        return study.main([*SUITE, *rest, "--table"])
    study.refuse_uncommitted(Path(args.results))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    env["HF_LEROBOT_HOME"] = str(Path(args.work).resolve() / "hf_lerobot_home")
    result = regime(args, env)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1))
    print(regime_table(result))
    print(f"{path}")
    return 0 if all(all(row["meets"].values()) for row in result["tasks"]) else 1


if __name__ == "__main__":
    sys.exit(main())
