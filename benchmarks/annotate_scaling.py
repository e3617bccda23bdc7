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
import hashlib
import json
import resource
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from unittest.mock import patch

import numpy as np

BENCHMARKS = Path(__file__).parent
STAGES = ("open_source", "read_episodes", "propose", "write_lines")  # names in the command's module
DISTINCT = 20  # distinct episodes, cycled


def generator_key() -> str:
    """A digest of the code the datasets come from (`annotate_accuracy.py`, which holds the generator and the
    writer, and the scripted operator)."""
    import lerobot_triman.teleoperators.triman_pairwise.scripted as scripted

    files = [BENCHMARKS / "annotate_accuracy.py", Path(scripted.__file__)]
    return hashlib.sha256(b"".join(p.read_bytes() for p in files)).hexdigest()[:12]


def dataset(workdir: Path, episodes: int) -> Path:
    """The cached dataset of `episodes` episodes (written if missing)."""
    from annotate_accuracy import write_bench_dataset

    root = workdir / f"annotate-{episodes}-{generator_key()}"
    if not root.is_dir():  # written beside it and moved into place once complete
        partial = root.with_name(f"{root.name}.partial")
        shutil.rmtree(partial, ignore_errors=True)
        began = time.perf_counter()
        write_bench_dataset(partial, episodes, distinct=DISTINCT)
        partial.rename(root)
        print(f"wrote {episodes} episodes in {time.perf_counter() - began:.0f} s: {root}", flush=True)
    return root


def measure(root: Path) -> dict:
    """In this process: run the command on `root` with its stages timed; seconds per stage and peak RSS (MiB)."""
    began = time.perf_counter()
    from lerobot_triman.scripts import lerobot_dats_annotate as command

    spent = {"start_up": time.perf_counter() - began} | dict.fromkeys(STAGES, 0.0)

    def timed(name, function):
        def run(*args, **kwargs):
            start = time.perf_counter()
            try:
                result = function(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - start
            return timed_items(name, result) if isinstance(result, Iterator) else result

        return run

    def timed_items(name, items):  # a stage that yields: the time to produce each item is its own
        while True:
            start = time.perf_counter()
            try:
                item = next(items)
            except StopIteration:
                return
            finally:
                spent[name] += time.perf_counter() - start
            yield item

    patches = [patch.object(command, name, timed(name, getattr(command, name))) for name in STAGES]
    for p in patches:
        p.start()
    began = time.perf_counter()
    code = command.main(["--repo-id", "local/bench", "--root", str(root), "--overwrite-proposed"])
    spent["command"] = time.perf_counter() - began + spent["start_up"]
    assert code == 0
    return {"seconds": spent, "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def growth(sizes: list[int], values: list[float]) -> dict:
    """Cost per episode (least squares, s) and the exponent between the two largest sizes."""
    slope, intercept = np.polyfit(sizes, values, 1)
    a, b = sizes[-2:], values[-2:]
    exponent = float(np.log(b[1] / b[0]) / np.log(a[1] / a[0])) if min(b) > 0 else float("nan")
    return {"per_episode_s": float(slope), "fixed_s": float(intercept), "exponent": exponent}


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

    sizes = [int(s) for s in args.sizes.split(",")]
    runs = {}
    for n in sizes:
        root = dataset(args.workdir, n)
        child = subprocess.run(
            [sys.executable, __file__, "--measure", str(root)], capture_output=True, text=True, check=True
        )
        runs[n] = json.loads(child.stdout.strip().splitlines()[-1])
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
        per = fit["per_episode_s"] * 1000
        print(f"{stage:>14}: {per:8.2f} {unit} per 1,000 episodes, exponent {fit['exponent']:.2f}")
    args.results.parent.mkdir(parents=True, exist_ok=True)
    stored = {"revision": git_revision(), "sizes": sizes, "distinct_episodes": DISTINCT, "runs": runs, "fits": fits}
    args.results.write_text(json.dumps(stored, indent=1) + "\n")
    print(f"stored in {args.results}")


if __name__ == "__main__":
    sys.path.insert(0, str(BENCHMARKS))
    main()
