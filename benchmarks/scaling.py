"""What the scaling benchmarks share: stage timers patched into a command's modules, the fresh process each size
runs in, and the fit of how a cost grows with the episode count."""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from unittest.mock import patch

import numpy as np


class StageClock:
    """Seconds per stage, exclusive of the timed stages called inside it, in this process and in the processes it
    forks: every timed call appends `{"stage", "s", "pid", "peak_rss_mib"}` to `log` (a worker's timings outlive
    it)."""

    def __init__(self, log: Path, fresh: bool = True):
        self.log = log
        if fresh:
            self.log.unlink(missing_ok=True)
        self.stack: list[list[float]] = []  # per open exclusive call: [its nested seconds]

    def record(self, stage: str, seconds: float) -> None:
        row = {"stage": stage, "s": seconds, "pid": os.getpid(), "peak_rss_mib": peak_rss_mib()}
        with self.log.open("a") as f:
            f.write(json.dumps(row) + "\n")

    def wrap(self, stage: str, function: Callable, exclusive: bool = True) -> Callable:
        """`function`, timed as `stage`; a stage that yields counts the time to produce each item. A span
        (`exclusive=False`) counts everything inside it and hides nothing from the stages around it."""

        def timed(call):
            began = time.perf_counter()
            if exclusive:
                self.stack.append([0.0])
            try:
                return call()
            finally:
                took = time.perf_counter() - began
                if exclusive:
                    nested = self.stack.pop()[0]
                    if self.stack:
                        self.stack[-1][0] += took
                    took -= nested
                self.record(stage, took)

        def run(*args, **kwargs):
            result = timed(lambda: function(*args, **kwargs))
            return items(result) if isinstance(result, Iterator) else result

        def items(source):
            while True:
                try:
                    yield timed(lambda: next(source))
                except StopIteration:
                    return

        return run

    def patches(self, stages: dict[str, tuple[object, str]], spans: dict[str, tuple[object, str]] | None = None):
        """Started patches: `stages` and `spans` map a stage to the (module, attribute) that is timed as it."""
        out = []
        for table, exclusive in ((stages, True), (spans or {}, False)):
            for stage, (module, name) in table.items():
                out.append(patch.object(module, name, self.wrap(stage, getattr(module, name), exclusive)))
                out[-1].start()
        return out

    def totals(self) -> tuple[dict[str, float], dict[str, float]]:
        """Per stage: seconds summed over every process, and the most any one process spent (the wall time of a
        stage that workers share evenly)."""
        summed, per_process = defaultdict(float), defaultdict(float)
        for row in self.rows():
            summed[row["stage"]] += row["s"]
            per_process[row["stage"], row["pid"]] += row["s"]
        busiest = defaultdict(float)
        for (stage, _), s in per_process.items():
            busiest[stage] = max(busiest[stage], s)
        return dict(summed), dict(busiest)

    def rows(self) -> list[dict]:
        return [json.loads(line) for line in self.log.read_text().splitlines()]

    def peak_rss_mib(self, exclude_pid: int) -> float:
        """The largest peak RSS (MiB) any other process that ran a timed stage had by then (0: none ran one)."""
        return max((r["peak_rss_mib"] for r in self.rows() if r["pid"] != exclude_pid), default=0.0)


class MemorySampler:
    """The largest anonymous and file-backed resident memory (MiB) of this process, sampled every `period_s` on a
    thread: file-backed pages (memory-mapped Arrow tables, say) are the kernel's to reclaim, anonymous ones are
    the program's own."""

    def __init__(self, period_s: float = 0.02):
        self.peak = {"RssAnon": 0.0, "RssFile": 0.0}
        self.period_s, self._stop = period_s, threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "MemorySampler":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while True:
            for line in Path("/proc/self/status").read_text().splitlines():
                key = line.split(":")[0]
                if key in self.peak:
                    self.peak[key] = max(self.peak[key], int(line.split()[1]) / 1024)
            if self._stop.wait(self.period_s):
                return


def peak_rss_mib() -> float:
    """This process's peak resident set (MiB) since it started its program: the kernel's VmHWM. (getrusage's
    ru_maxrss survives exec, so a child started from a large parent would report the parent's size.)"""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def code_key(*sources: Path | str) -> str:
    """A digest of generator code (files, or source text): a cached dataset is reused only while it is the same."""
    blobs = [s.read_bytes() if isinstance(s, Path) else s.encode() for s in sources]
    return hashlib.sha256(b"".join(blobs)).hexdigest()[:12]


def cached(workdir: Path, name: str, write: Callable[[Path], None], *code: Path | str) -> Path:
    """`workdir/<name>-<key>`, written by `write(folder)` if missing: beside its place, then moved there, so a
    folder that exists is complete. The key digests `code` (the files or source of whatever shapes the dataset),
    so a changed generator never reuses an old dataset."""
    root = workdir / f"{name}-{code_key(*code)}"
    if not root.is_dir():
        partial = root.with_name(f"{root.name}.partial")
        shutil.rmtree(partial, ignore_errors=True)
        began = time.perf_counter()
        print(f"generating {root} ...", flush=True)
        write(partial)
        partial.rename(root)
        print(f"generated {root} in {time.perf_counter() - began:.0f} s", flush=True)
    return root


def copies(source: Path, root: Path, episodes: int, repo_id: str) -> None:
    """`episodes` episodes at `root`: copies of the dataset at `source` (its episode count must divide
    `episodes`), merged by LeRobot's `aggregate_datasets`; an annotation sidecar, where the source has one, whose
    line k is the source's line k % (its episodes) renumbered."""
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    from lerobot_triman.processors.dats.source import SIDECAR_RELPATH

    per_copy = LeRobotDatasetMetadata(repo_id, root=source).total_episodes
    n = episodes // per_copy
    aggregate_datasets([repo_id] * n, repo_id, roots=[source] * n, aggr_root=root)
    if (source / SIDECAR_RELPATH).is_file():
        lines = [json.loads(line) for line in (source / SIDECAR_RELPATH).read_text().splitlines()]
        out = [json.dumps(lines[k % per_copy] | {"episode_index": k}) for k in range(episodes)]
        (root / SIDECAR_RELPATH).parent.mkdir(parents=True, exist_ok=True)
        (root / SIDECAR_RELPATH).write_text("\n".join(out) + "\n")


def in_fresh_process(script: str, *args: str) -> dict:
    """Run `script --measure ARGS` in a new Python process; the JSON its last line prints."""
    child = subprocess.run([sys.executable, script, "--measure", *args], capture_output=True, text=True)
    if child.returncode != 0:
        raise RuntimeError(f"{script} --measure {' '.join(args)} failed:\n{child.stderr[-3000:]}")
    return json.loads(child.stdout.strip().splitlines()[-1])


def growth(sizes: list[int], values: list[float]) -> dict:
    """Cost per episode (least squares) and the exponent between the two largest sizes (1: linear)."""
    slope, intercept = np.polyfit(sizes, values, 1)
    a, b = sizes[-2:], values[-2:]
    exponent = float(np.log(b[1] / b[0]) / np.log(a[1] / a[0])) if min(b) > 0 else float("nan")
    return {"per_episode": float(slope), "fixed": float(intercept), "exponent": exponent}
