"""How `lerobot-dats-annotate`'s cost grows with the dataset: 10, 100 and 1,000 episodes, every stage timed.

Datasets of 20 s episodes (actions, state and the `teleop.mode` trace at 50 fps, no cameras, LeRobot's own
writer) are generated once from the scripted operator (`annotate_accuracy.generate`, 20 distinct episodes cycled)
and cached in `--workdir` under a key of the generator's code. For each size the command runs in a fresh process
of its own (`--measure`), which times its stages: start-up (importing the command), opening the dataset, reading
every episode's actions, proposing (summed over episodes), writing the sidecar; and its peak RSS. A least-squares
line per stage gives its cost per episode, and the growth exponent between the two largest sizes says whether
it is linear (1) or worse. Figures go to `benchmarks/results/annotate_scaling.json` with the git revision.

    python benchmarks/annotate_scaling.py [--sizes 10,100,1000] [--workdir /tmp/annotate-scaling]
"""

import argparse
import functools
import inspect
import json
import sys
import tempfile
import time
from pathlib import Path

BENCHMARKS = Path(__file__).parent
STAGES = ("open_source", "read_episodes", "propose", "write_lines")  # names in annotate_pipeline
DISTINCT = 20  # distinct episodes, cycled


def generator_key() -> str:
    """A digest of the code the datasets come from: `annotate_accuracy`'s scripted episodes and writer (not its
    scoring), and the scripted operator."""
    import annotate_accuracy as source
    from scaling import code_key

    import lerobot_triman.teleoperators.triman_pairwise.scripted as scripted

    parts = (source.trapezoid, source.out_and_back, source.via_point, source.generate, source.add_tremor)
    code = [inspect.getsource(f) for f in (*parts, source.write_bench_dataset)] + [repr(list(source.PROFILES))]
    return code_key(Path(scripted.__file__), *code)


def dataset(workdir: Path, episodes: int) -> Path:
    """The cached dataset of `episodes` episodes, written if missing: from 200 episodes on (a multiple of 10), ten
    copies of a tenth, which keep the cycle of `DISTINCT` episodes (writing frame by frame takes a second an
    episode)."""
    from annotate_accuracy import write_bench_dataset
    from scaling import cached, copies

    if episodes >= 10 * DISTINCT and episodes % 10 == 0:
        part = dataset(workdir, episodes // 10)
        write = functools.partial(copies, part, episodes=episodes, repo_id="local/bench")
        return cached(workdir, f"annotate-{episodes}", write, generator_key(), inspect.getsource(copies))
    write = functools.partial(write_bench_dataset, episodes=episodes, distinct=DISTINCT)
    return cached(workdir, f"annotate-{episodes}", write, generator_key())


def measure(root: Path) -> dict:
    """In this process: run the command on `root` with its stages timed; seconds per stage and peak RSS (MiB)."""
    from scaling import StageClock, peak_rss_mib

    began = time.perf_counter()
    from lerobot_triman.scripts import annotate_pipeline, lerobot_dats_annotate

    start_up = time.perf_counter() - began
    with tempfile.TemporaryDirectory() as tmp:
        clock = StageClock(Path(tmp) / "stages.jsonl")
        clock.patches({name: (annotate_pipeline, name) for name in STAGES})
        began = time.perf_counter()
        code = lerobot_dats_annotate.main(["--repo-id", "local/bench", "--root", str(root), "--overwrite-proposed"])
        took = time.perf_counter() - began
        spent = dict.fromkeys(STAGES, 0.0) | clock.totals()[0]
    assert code == 0
    seconds = {"start_up": start_up, **spent, "command": start_up + took}
    return {"seconds": seconds, "peak_rss_mib": peak_rss_mib()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="10,100,1000")
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/annotate-scaling"))
    parser.add_argument("--results", type=Path, default=BENCHMARKS / "results/annotate_scaling.json")
    parser.add_argument("--measure", type=Path, help=argparse.SUPPRESS)  # the child process's own run
    args = parser.parse_args()
    if args.measure:
        print(json.dumps(measure(args.measure)))
        return
    from provenance import git_revision
    from scaling import growth, in_fresh_process

    sizes = [int(s) for s in args.sizes.split(",")]
    runs = {}
    for n in sizes:
        runs[n] = in_fresh_process(__file__, str(dataset(args.workdir, n)))
        s = runs[n]["seconds"]
        print(
            f"{n:>5} episodes: command {s['command']:.1f} s (start-up {s['start_up']:.1f}, open "
            f"{s['open_source']:.2f}, read {s['read_episodes']:.2f}, propose {s['propose']:.1f}, write "
            f"{s['write_lines']:.2f}); peak RSS {runs[n]['peak_rss_mib']:.0f} MiB",
            flush=True,
        )
    fits = {
        stage: growth(sizes, [runs[n]["seconds"][stage] for n in sizes]) for stage in ("command", "start_up", *STAGES)
    }
    fits["peak_rss_mib"] = growth(sizes, [runs[n]["peak_rss_mib"] for n in sizes])
    for stage, fit in fits.items():
        unit = "MiB" if stage == "peak_rss_mib" else "s"
        per = fit["per_episode"] * 1000
        print(f"{stage:>14}: {per:8.2f} {unit} per 1,000 episodes, exponent {fit['exponent']:.2f}")
    args.results.parent.mkdir(parents=True, exist_ok=True)
    stored = {"revision": git_revision(), "sizes": sizes, "distinct_episodes": DISTINCT, "runs": runs, "fits": fits}
    args.results.write_text(json.dumps(stored, indent=1) + "\n")
    print(f"stored in {args.results}")


if __name__ == "__main__":
    sys.path.insert(0, str(BENCHMARKS))
    main()
