"""How `lerobot-dats`' cost grows with the dataset: 10, 100 and 1,000 episodes, one and two workers, every stage
timed.

The datasets are `synthetic_dataset`'s LidEraser episodes (20 s at 50 fps, three 96x128 wrist cameras in LeRobot's
default encoding, annotation sidecar with fingerprints): 10 distinct episodes written once, and each larger size
made of ten copies of the size below by LeRobot's `aggregate_datasets` (which copies video packets), cached in
`--workdir` under a key of the generator's code. For each size and worker count the command runs in a fresh process
of its own (`--measure`) with its stages timed, each exclusive of the others and summed over the processes that ran
it: start-up (importing the command), reading (the source's metadata, the sidecar, the idle-arm check), scheduling
(CP-SAT), audit (timelines, the report), plots (Gantt charts in the shard tasks, the scatter), writing (each shard
dataset: `write_part`) and merging (LeRobot's `aggregate_datasets`, the frame-count check and the plugin's own
files). The rewrite stage is writing (the busiest worker's share) plus merging, as in `rewrite_throughput`. A
least-squares line per stage gives its cost per episode and the exponent between the two largest sizes says whether
it grows linearly (1) or worse; peak RSS of the command (with its largest anonymous and file-backed parts, sampled
every 20 ms: the kernel reclaims file-backed pages such as memory-mapped Arrow tables) and of its workers says
whether memory stays flat. Figures go to `benchmarks/results/rewrite_scaling.json` with the git revision.

    python benchmarks/rewrite_scaling.py [--sizes 10,100,1000] [--workers 1,2] [--workdir /tmp/rewrite-scaling]
"""

import argparse
import functools
import inspect
import json
import os
import sys
import tempfile
import time
from pathlib import Path

BENCHMARKS = Path(__file__).parent
DISTINCT = 10  # episodes written; larger datasets are copies of them
STAGES = ("start_up", "read", "schedule", "audit", "plots", "write", "merge")
WORKER_LOG = "REWRITE_SCALING_STAGES"  # where a worker's timed stages go (set for the workers' forkserver)


def dataset(workdir: Path, episodes: int) -> Path:
    """The cached dataset of `episodes` episodes (a multiple of `DISTINCT`), written if missing: ten copies of a
    tenth where it can (appending to a video file rewrites it, so fewer, larger copies are much faster)."""
    from scaling import copies
    from synthetic_dataset import cached, write_synthetic_dataset

    if episodes % DISTINCT:
        raise SystemExit(f"--sizes: {episodes} is not a multiple of {DISTINCT}")
    if episodes == DISTINCT:
        write = functools.partial(write_synthetic_dataset, repo_id="bench/raw", episodes=DISTINCT)
        return cached(workdir, f"raw-{DISTINCT}", write)
    part = dataset(workdir, episodes // 10 if episodes % (10 * DISTINCT) == 0 else DISTINCT)
    write = functools.partial(copies, part, episodes=episodes, repo_id="bench/raw")
    return cached(workdir, f"raw-{episodes}", write, inspect.getsource(copies))


def timed_stages(clock, worker_stages: bool = True) -> None:
    """Patch the command's stages (module attributes) to be timed by `clock`; without `worker_stages`, not the
    shard tasks' (`write_part`, `draw_gantts`), which workers time themselves (see `measure`)."""
    from lerobot_triman.processors.dats import executor, plots
    from lerobot_triman.scripts import dats_pipeline as command

    stages = {
        "read": [(command, "open_source"), (command, "read_annotations"), (command, "idle_arm_warnings")],
        "schedule": [(command, "schedule")],
        "audit": [(command, "audit_episode"), (command, "build_report")],
        "plots": [(plots, "draw_gantts"), (plots, "duration_coverage_scatter")],
        "write": [(executor, "write_part")],
        "merge": [
            (executor, "aggregate_datasets"),
            (executor, "verify_frame_counts"),
            (command, "write_sidecar_files"),
        ],
    }
    if not worker_stages:
        stages["write"], stages["plots"] = [], [(plots, "duration_coverage_scatter")]
    for stage, targets in stages.items():
        clock.patches({f"{stage}:{name}": (module, name) for module, name in targets})
    clock.patches({}, {"run_rewrite": (command, "run_rewrite")})


def measure(root: Path, workers: int) -> dict:
    """In this process: run lerobot-dats on `root` with its stages timed (seconds summed over processes, and the
    busiest process's), and the peak RSS (MiB) of this process and of its workers (0 with one worker: the shard is
    written in this process). datatrove starts its workers from a forkserver, which imports this module first
    (`set_forkserver_preload`) and so times their stages too; the forkserver then imports LeRobot once, where each
    worker would import it for itself. Every function is timed once in each process: nested timers of separate
    clocks would each count the same seconds."""
    import multiprocess
    from scaling import MemorySampler, StageClock, peak_rss_mib

    began = time.perf_counter()
    from lerobot_triman.scripts import dats_pipeline, lerobot_dats  # noqa: F401 (the pipeline: torch, LeRobot)

    start_up = time.perf_counter() - began
    with tempfile.TemporaryDirectory() as tmp:
        os.environ[WORKER_LOG] = str(Path(tmp) / "stages.jsonl")
        clock = StageClock(Path(os.environ[WORKER_LOG]))
        timed_stages(clock, worker_stages=workers == 1)  # else the shard tasks' functions, pickled to the
        multiprocess.set_forkserver_preload([Path(__file__).stem])  # workers by name, are the workers' own
        args = ["--repo-id", "bench/raw", "--root", str(root), "--output-root", str(Path(tmp) / "out")]
        began = time.perf_counter()
        with MemorySampler() as memory:
            code = lerobot_dats.main([*args, "--num-workers", str(workers)])
        took = time.perf_counter() - began
        assert code == 0
        summed, busiest = clock.totals()
        workers_rss = clock.peak_rss_mib(exclude_pid=os.getpid())
    by_stage = {"start_up": [start_up, start_up]} | {s: [0.0, 0.0] for s in STAGES[1:]}
    for name, s in summed.items():
        stage = name.split(":")[0]
        if stage in by_stage:
            by_stage[stage][0] += s
            by_stage[stage][1] += busiest[name]
    rewrite_s = by_stage["write"][1] + by_stage["merge"][0]
    return {
        "seconds": {stage: v[0] for stage, v in by_stage.items()} | {"command": start_up + took},
        "busiest_worker_s": {stage: v[1] for stage, v in by_stage.items()},
        "run_rewrite_s": summed["run_rewrite"],
        "rewrite_stage_s": rewrite_s,
        "command_over_rewrite_stage": (start_up + took) / rewrite_s,
        "peak_rss_mib": peak_rss_mib(),
        "peak_anon_mib": memory.peak["RssAnon"],
        "peak_file_backed_mib": memory.peak["RssFile"],
        "workers_peak_rss_mib": workers_rss,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="10,100,1000")
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/rewrite-scaling"))
    parser.add_argument("--results", type=Path, default=BENCHMARKS / "results/rewrite_scaling.json")
    parser.add_argument("--measure", nargs=2, help=argparse.SUPPRESS)  # the child process's own run: ROOT WORKERS
    args = parser.parse_args()
    if args.measure:
        print(json.dumps(measure(Path(args.measure[0]), int(args.measure[1]))))
        return
    from provenance import git_revision
    from scaling import growth, in_fresh_process

    sizes, workers = ([int(v) for v in a.split(",")] for a in (args.sizes, args.workers))
    roots = {n: dataset(args.workdir, n) for n in sizes}
    runs, fits = {}, {}
    for w in workers:
        runs[w] = {}
        for n in sizes:
            r = runs[w][n] = in_fresh_process(__file__, str(roots[n]), str(w))
            s = r["seconds"]
            print(
                f"{w} worker(s), {n:>5} episodes: command {s['command']:.1f} s = "
                + ", ".join(f"{stage} {s[stage]:.2f}" for stage in STAGES)
                + f" (summed over processes); rewrite stage {r['rewrite_stage_s']:.1f} s, command / rewrite stage "
                f"{r['command_over_rewrite_stage']:.2f}; peak RSS {r['peak_rss_mib']:.0f} MiB (anonymous "
                f"{r['peak_anon_mib']:.0f}, file-backed {r['peak_file_backed_mib']:.0f}), workers "
                f"{r['workers_peak_rss_mib']:.0f} MiB",
                flush=True,
            )
        table = {stage: [runs[w][n]["seconds"][stage] for n in sizes] for stage in (*STAGES, "command")}
        table["rewrite_stage_s"] = [runs[w][n]["rewrite_stage_s"] for n in sizes]
        for memory in ("peak_rss_mib", "peak_anon_mib", "peak_file_backed_mib"):
            table[memory] = [runs[w][n][memory] for n in sizes]
        table["workers_peak_rss_mib"] = [runs[w][n]["workers_peak_rss_mib"] for n in sizes]
        fits[w] = {name: growth(sizes, values) for name, values in table.items()}
        for name, fit in fits[w].items():
            unit = "MiB" if "mib" in name else "s"
            print(
                f"  {w} worker(s) {name:>21}: {fit['per_episode'] * 1000:9.2f} {unit} per 1,000 episodes, exponent "
                f"{fit['exponent']:.2f}"
            )
    stored = {"revision": git_revision(), "sizes": sizes, "distinct_episodes": DISTINCT, "runs": runs, "fits": fits}
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.results.write_text(json.dumps(stored, indent=1) + "\n")
    print(f"stored in {args.results}")


if __name__ == "__main__":
    sys.path.insert(0, str(BENCHMARKS))
    main()
elif __name__ == Path(__file__).stem and WORKER_LOG in os.environ:
    # Imported by the forkserver datatrove's workers start from (not as __mp_main__, which each worker re-runs):
    # time the workers' stages, once per worker.
    from scaling import StageClock

    timed_stages(StageClock(Path(os.environ[WORKER_LOG]), fresh=False))
