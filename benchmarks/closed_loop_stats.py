"""Statistics of the closed-loop study's trials (`benchmarks/closed_loop.py`), read from its result files.

A result file (`benchmarks/results/closed_loop/*.json`, one per run part) holds the run's `revision`, its `trials`
and the training `config` of each task and policy (see `load_results`). Times are in seconds. A trial that fails
(stalls or reaches its time cap) never finishes: completion times are right-censored at the cap.

    python benchmarks/closed_loop_stats.py [FOLDER]  # prints the results table and the training configuration
"""

import argparse
import json
import math
import statistics
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

POLICY_ORDER = ("raw", "dats", "dats_equal_steps", "gap", "knn_raw", "knn_dats")
ENDS = ("success", "stall", "cap")
TRIAL_TYPES = {
    "task": (str, "a task name, e.g. 'bag_tape'"),
    "policy": (str, "a policy name, e.g. 'raw'"),
    "execution": (str, "'chunk' or e.g. 'te0.01' (may be left out: 'chunk')"),
    "training_seed": (int, "an integer"),
    "trial_seed": (int, "an integer"),
    "success": (bool, "true or false"),
    "cap_s": (float, "the trial's time cap in s, a positive number"),
    "end": (str, f"one of {', '.join(ENDS)}"),
}
CONFIG_TYPES = {
    "steps": (int, "an integer"),
    "batch_size": (int, "an integer"),
    "epochs": (float, "a number"),
    "frames": (int, "an integer"),
}
DEFAULT_FOLDER = Path(__file__).parent / "results" / "closed_loop"


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of a binomial proportion `successes / n`; z = 1.96: 95 %. n = 0: (0, 1)."""
    if not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p, z2 = successes / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def _is(value, kind: type) -> bool:
    """JSON type check: a bool is no number, an int is a float."""
    if isinstance(value, bool):
        return kind is bool
    return isinstance(value, (int, float) if kind is float else kind)


def _typed(where: str, entry: dict, types: dict, optional=()) -> list[str]:
    """Problems with the keys of `entry` against `types` (key -> (type, what it must be))."""
    problems = []
    for key, (kind, what) in types.items():
        if key not in entry:
            if key not in optional:
                problems.append(f"{where}: '{key}' is missing; add it ({what})")
        elif not _is(entry[key], kind):
            problems.append(f"{where}: '{key}' is {entry[key]!r}; it must be {what}")
    return problems


def _trial_problems(where: str, trial) -> list[str]:
    if not isinstance(trial, dict):
        return [f"{where}: is {trial!r}; it must be an object with {', '.join(TRIAL_TYPES)}, completion_s"]
    problems = _typed(where, trial, TRIAL_TYPES, optional=("execution",))
    cap, success, end = trial.get("cap_s"), trial.get("success"), trial.get("end")
    if _is(cap, float) and not 0 < cap < math.inf:
        problems.append(f"{where}: 'cap_s' is {cap!r}; it must be a positive number of s")
    if _is(end, str) and end not in ENDS:
        problems.append(f"{where}: 'end' is {end!r}; it must be one of {', '.join(ENDS)}")
    if _is(success, bool) and end in ENDS and success != (end == "success"):
        problems.append(f"{where}: 'success' is {success} but 'end' is {end!r}; 'end' is 'success' iff success")
    if "completion_s" not in trial:
        problems.append(f"{where}: 'completion_s' is missing; add it (the time to success in s, null on failure)")
        return problems
    completion = trial["completion_s"]
    if completion is None:
        if success is True:
            problems.append(f"{where}: 'completion_s' is null but 'success' is true; give the time to success in s")
    elif not _is(completion, float) or not 0 < completion < math.inf:
        problems.append(f"{where}: 'completion_s' is {completion!r}; it must be a positive time in s or null")
    elif success is False:
        problems.append(f"{where}: 'completion_s' is {completion} but 'success' is false; it must be null")
    elif _is(cap, float) and completion > cap:
        problems.append(f"{where}: 'completion_s' {completion} exceeds 'cap_s' {cap}; a success ends by the cap")
    return problems


def _config_problems(where: str, config) -> list[str]:
    if not isinstance(config, dict):
        return [f"{where}: is {config!r}; it must be an object {{task: {{policy: {{{', '.join(CONFIG_TYPES)}}}}}}}"]
    problems = []
    for task, policies in config.items():
        if not isinstance(policies, dict):
            problems.append(f"{where}.{task}: is {policies!r}; it must be an object {{policy: {{...}}}}")
            continue
        for policy, entry in policies.items():
            if isinstance(entry, dict):
                problems += _typed(f"{where}.{task}.{policy}", entry, CONFIG_TYPES)
            else:
                problems.append(f"{where}.{task}.{policy}: is {entry!r}; it must be an object")
    return problems


def _file_problems(name: str, result) -> list[str]:
    if not isinstance(result, dict):
        return [f"{name}: is not a JSON object; it must be an object with revision, trials and config"]
    problems = []
    if not isinstance(result.get("revision"), str):
        problems.append(f"{name}: 'revision' is {result.get('revision')!r}; it must be the run's git sha (a string)")
    trials = result.get("trials")
    if isinstance(trials, list):
        for index, trial in enumerate(trials):
            problems += _trial_problems(f"{name}: trials[{index}]", trial)
    else:
        problems.append(f"{name}: 'trials' is {trials!r}; it must be a list of trial objects")
    if "config" in result:
        problems += _config_problems(f"{name}: config", result["config"])
    else:
        problems.append(f"{name}: 'config' is missing; add it ({{task: {{policy: {{{', '.join(CONFIG_TYPES)}}}}}}})")
    return problems


def _group_key(trial: dict) -> tuple[str, str, str]:
    return trial["task"], trial["policy"], trial.get("execution", "chunk")


def _trial_key(trial: dict) -> tuple:
    return (*_group_key(trial), trial["training_seed"], trial["trial_seed"])


def load_results(folder: str | Path) -> list[dict]:
    """Every `*.json` result file in `folder` (sorted by name), validated; each is the file's object with `file`
    (its name) added. A file holds `revision` (git sha), `trials` (list of objects: task, policy, execution
    ('chunk' when left out), training_seed, trial_seed, success, completion_s (s, null iff not success), cap_s (s),
    end ('success', 'stall' or 'cap')) and `config` ({task: {policy: {steps, batch_size, epochs, frames}}});
    other keys are ignored. Raises one ValueError listing every problem found, a trial repeated across the files
    (same task, policy, execution and seeds) included, or when the folder holds no result file."""
    folder = Path(folder)
    paths = sorted(folder.glob("*.json"))
    if not paths:
        raise ValueError(f"no result files (*.json) in {folder}; run benchmarks/closed_loop.py with its output here")
    results, problems, seen = [], [], {}
    for path in paths:
        try:
            result = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            problems.append(f"{path.name}: is not valid JSON ({error}); rewrite or remove it")
            continue
        file_problems = _file_problems(path.name, result)
        problems += file_problems
        if file_problems:
            continue
        for index, trial in enumerate(result["trials"]):
            where = f"{path.name}: trials[{index}]"
            if (first := seen.setdefault(_trial_key(trial), where)) != where:
                problems.append(f"{where}: repeats {first} (same task, policy, execution and seeds); remove one")
        results.append({**result, "file": path.name})
    if problems:
        raise ValueError(f"{len(problems)} problem(s) in the result files of {folder}:\n" + "\n".join(problems))
    return results


def seed_interval(trials: list[dict], resamples: int = 20_000, z: float = 0.95) -> tuple[float, float] | None:
    """A `z` (95 %) interval of the pooled success rate that counts the training seed as a source of variation:
    a two-stage bootstrap (the training seeds resampled with replacement, then each drawn seed's trials: its
    successes Binomial(n, its rate)), percentile bounds; fixed random state, so the same trials give the same
    interval. None with fewer than two training seeds (then `wilson` is the interval)."""
    import numpy as np

    seeds = sorted({t["training_seed"] for t in trials})
    if len(seeds) < 2:
        return None
    counts = np.array([sum(t["training_seed"] == s for t in trials) for s in seeds])
    rates = np.array([sum(t["success"] for t in trials if t["training_seed"] == s) for s in seeds]) / counts
    rng = np.random.default_rng(0)
    picks = rng.integers(len(seeds), size=(resamples, len(seeds)))
    pooled = rng.binomial(counts[picks], rates[picks]).sum(axis=1) / counts[picks].sum(axis=1)
    lo, hi = np.quantile(pooled, [(1 - z) / 2, (1 + z) / 2])
    return float(lo), float(hi)


def group_trials(trials: list[dict]) -> dict[tuple[str, str, str], list[dict]]:
    """Trials by (task, policy, execution), in order of first appearance; a missing execution is 'chunk'."""
    groups = defaultdict(list)
    for trial in trials:
        groups[_group_key(trial)].append(trial)
    return dict(groups)


def survival(trials: list[dict], times_s: list[float]) -> list[float]:
    """The empirical survival curve: at each of `times_s` (s), the fraction of `trials` not finished by then (a
    success finishes at its completion_s, a failure never: right-censored at its cap)."""
    if not trials:
        raise ValueError("survival of no trials")
    done = [t["completion_s"] for t in trials if t["success"]]
    return [1 - sum(c <= time for c in done) / len(trials) for time in times_s]


def median_completion(trials: list[dict]) -> float | None:
    """The median of the survival curve (s): the sample median of the completion times with every failure as
    never finishing; when exactly half failed, the time by which half finished; None when more than half failed."""
    times = sorted(t["completion_s"] if t["success"] else math.inf for t in trials)
    lower, upper = times[(len(times) - 1) // 2], times[len(times) // 2]
    if math.isinf(lower):
        return None
    return lower if math.isinf(upper) else (lower + upper) / 2


@dataclass(frozen=True)
class Row:
    """One (task, policy, execution): `n` trials and their `successes`, the 95 % Wilson interval (`wilson_lo`,
    `wilson_hi`), per distinct training seed (ascending `seeds`) its `seed_successes` of `seed_trials` and, with
    two seeds or more, the interval across them (`seed_lo`, `seed_hi`: `seed_interval`); completion
    over successes (`mean_s`, sample `sd_s`; s), the survival curve's `median_s` (failures never finish), the
    mean with every failure at its cap (`capped_mean_s`, s: the area under the survival curve up to the cap, the
    restricted mean time, defined however many fail), and `ratio_mean` / `ratio_capped`: this row's mean /
    capped mean over the Raw row's of the same task and execution. None: undefined (no success, fewer than two
    for the SD, more than half failed for the median)."""

    task: str
    policy: str
    execution: str
    n: int
    successes: int
    wilson_lo: float
    wilson_hi: float
    seeds: tuple[int, ...]
    seed_successes: tuple[int, ...]
    seed_trials: tuple[int, ...]
    mean_s: float | None
    sd_s: float | None
    median_s: float | None
    capped_mean_s: float
    seed_lo: float | None = None
    seed_hi: float | None = None
    ratio_mean: float | None = None
    ratio_capped: float | None = None


def _row(key: tuple[str, str, str], trials: list[dict]) -> Row:
    times = [t["completion_s"] for t in trials if t["success"]]
    seeds = sorted({t["training_seed"] for t in trials})
    by_seed = [[t["success"] for t in trials if t["training_seed"] == seed] for seed in seeds]
    lo, hi = wilson(len(times), len(trials))
    seed_lo, seed_hi = seed_interval(trials) or (None, None)
    return Row(
        *key,
        n=len(trials),
        successes=len(times),
        wilson_lo=lo,
        wilson_hi=hi,
        seeds=tuple(seeds),
        seed_successes=tuple(sum(s) for s in by_seed),
        seed_trials=tuple(len(s) for s in by_seed),
        mean_s=statistics.mean(times) if times else None,
        sd_s=statistics.stdev(times) if len(times) > 1 else None,
        median_s=median_completion(trials),
        capped_mean_s=statistics.mean(t["completion_s"] if t["success"] else t["cap_s"] for t in trials),
        seed_lo=seed_lo,
        seed_hi=seed_hi,
    )


def _ratio(value: float | None, reference: float | None) -> float | None:
    return None if value is None or reference is None else value / reference


def summarise(trials: list[dict]) -> list[Row]:
    """One Row per (task, policy, execution) of `trials`, in order of first appearance; the ratios take the
    policy 'raw' of the same task and execution as reference (None without one)."""
    rows = [_row(key, group) for key, group in group_trials(trials).items()]
    raw = {(r.task, r.execution): r for r in rows if r.policy == "raw"}
    out = []
    for row in rows:
        reference = raw.get((row.task, row.execution))
        means = _ratio(row.mean_s, reference and reference.mean_s)
        capped = _ratio(row.capped_mean_s, reference and reference.capped_mean_s)
        out.append(replace(row, ratio_mean=means, ratio_capped=capped))
    return out


def _policy_rank(policy: str) -> tuple[int, str]:
    """raw, dats, dats_equal_steps, gap, knn_raw, knn_dats, then any other alphabetically."""
    return (POLICY_ORDER.index(policy), "") if policy in POLICY_ORDER else (len(POLICY_ORDER), policy)


def _ordered(items: list, task, policy, execution=None) -> list:
    """`items` by task (first appearance), policy (`_policy_rank`), then execution ('chunk' first, then by name);
    `task`, `policy` and `execution` (None: all 'chunk') read them from an item."""
    execution = execution or (lambda item: "chunk")
    tasks = list(dict.fromkeys(task(item) for item in items))
    return sorted(
        items,
        key=lambda i: (tasks.index(task(i)), _policy_rank(policy(i)), execution(i) != "chunk", execution(i)),
    )


def _number(value: float | None, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def markdown_table(rows: list[Row]) -> str:
    """A GitHub markdown table of `rows` (from `summarise`), ordered by task (first appearance), policy (raw, dats,
    dats_equal_steps, gap, knn_raw, knn_dats, others alphabetically), then execution (chunk first); '-': None."""
    lines = [
        "| task | policy | execution | success (k/n) | 95 % Wilson | per training seed | 95 % across seeds "
        "| time over successes (mean ± SD s) | median time, failures never finish (s) "
        "| mean time, failures at cap (s) | ratio to Raw (means over successes) | ratio to Raw (failures at cap) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in _ordered(rows, lambda r: r.task, lambda r: r.policy, lambda r: r.execution):
        per_seed = ", ".join(f"{k}/{n}" for k, n in zip(r.seed_successes, r.seed_trials, strict=True))
        across = "-" if r.seed_lo is None else f"[{r.seed_lo:.2f}, {r.seed_hi:.2f}]"
        time = "-" if r.mean_s is None else f"{r.mean_s:.2f} ± {_number(r.sd_s)}"
        lines.append(
            f"| {r.task} | {r.policy} | {r.execution} | {r.successes}/{r.n} "
            f"| [{r.wilson_lo:.2f}, {r.wilson_hi:.2f}] | {per_seed} | {across} | {time} | {_number(r.median_s)} "
            f"| {r.capped_mean_s:.2f} | {_number(r.ratio_mean)} | {_number(r.ratio_capped)} |"
        )
    return "\n".join(lines)


def config_table(results: list[dict]) -> str:
    """A markdown table (task | policy | frames | batch | steps | epochs) of the results' merged `config` entries
    (from `load_results`); ValueError naming both files when two disagree on a task and policy."""
    merged, source = {}, {}
    for result in results:
        for task, policies in result["config"].items():
            for policy, entry in policies.items():
                key = task, policy
                if key in merged and merged[key] != entry:
                    raise ValueError(
                        f"{source[key]} and {result['file']} disagree on the config of {task}/{policy}: "
                        f"{merged[key]} vs {entry}; rerun one of them or remove the stale file"
                    )
                merged[key], source[key] = entry, source.get(key, result["file"])
    lines = ["| task | policy | frames | batch | steps | epochs |", "|---|---|---:|---:|---:|---:|"]
    for task, policy in _ordered(list(merged), lambda key: key[0], lambda key: key[1]):
        c = merged[task, policy]
        lines.append(f"| {task} | {policy} | {c['frames']} | {c['batch_size']} | {c['steps']} | {c['epochs']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", default=str(DEFAULT_FOLDER), help="the result files' folder")
    args = parser.parse_args(argv)
    results = load_results(args.folder)
    print(markdown_table(summarise([trial for result in results for trial in result["trials"]])))
    print()
    print(config_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
