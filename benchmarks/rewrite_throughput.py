"""Throughput and fidelity of `lerobot-dats` rewriting a dataset: re-encoding its video, copying its packets,
against decoding and against copying the same source.

Generates (once, cached in --workdir) a LidEraser-shaped dataset of 30 s episodes at 50 fps with three 640x480
wrist cameras in LeRobot's default encoding, then prints in one process, for `--video-mode reencode` and `copy`:
- output camera-frames per second of the whole command, and of the rewrite stage alone (writing the shard
  datasets and merging them, beyond start-up, scheduling and audit);
- the share of output frames bit-identical to the source frame the sampling rules choose, and the PSNR of others;
and, for reference, decoding every source frame with PyAV and copying the source dataset's files.

    python benchmarks/rewrite_throughput.py [--episodes 3] [--workdir /tmp/dats-bench] [--num-workers 1]
        [--plots selected|all|none] [--results FILE]
"""

import argparse
import json
import shutil
import time
from pathlib import Path
from unittest.mock import patch

import av
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from provenance import git_revision
from synthetic_dataset import ARMS, FPS, cached, write_synthetic_dataset

from lerobot_triman.processors.dats import executor
from lerobot_triman.processors.dats.arm_map import DEFAULT_ARM_MAP
from lerobot_triman.processors.dats.construct import retime_episode
from lerobot_triman.processors.dats.source import SIDECAR_RELPATH, open_source, read_annotations
from lerobot_triman.scripts.lerobot_dats import main as lerobot_dats


def decode_all(root: Path) -> tuple[int, float]:
    began, frames = time.perf_counter(), 0
    for path in sorted((root / "videos").rglob("*.mp4")):
        with av.open(str(path)) as container:
            for frame in container.decode(container.streams.video[0]):
                frame.to_ndarray(format="rgb24")
                frames += 1
    return frames, time.perf_counter() - began


def camera_frames(path: Path):
    """Every frame of one video file, decoded with PyAV, as RGB arrays."""
    with av.open(str(path)) as container:
        for frame in container.decode(container.streams.video[0]):
            yield frame.to_ndarray(format="rgb24")


def chosen_sources(source: Path, out: Path) -> dict[str, list[np.ndarray]]:
    """Per camera, per output episode: the source frame the sampling rules choose for every output frame."""
    src = open_source("bench/raw", source)
    annotated, _ = read_annotations(source / SIDECAR_RELPATH, src, DEFAULT_ARM_MAP.arms)
    graphs = {a.graph.episode_index: a.graph for a in annotated}
    report = json.loads((out / "meta/dats/report.json").read_text())
    chosen = {f"observation.images.{prefix}wrist": [] for prefix in ARMS.values()}
    for episode in report["episodes"]:
        index = episode["source_episode_index"]
        num_out = open_source("bench/out", out).facts[episode["episode_index"]].num_samples
        starts = {seg["id"]: seg["start_tick"] for seg in episode["segments"]}
        groups = retime_episode(
            graphs[index],
            starts,
            timeline="dats",
            arms=DEFAULT_ARM_MAP.arms,
            fps=FPS,
            raw_len=src.facts[index].num_samples,
            num_out=num_out,
        )
        for arm, prefix in ARMS.items():
            chosen[f"observation.images.{prefix}wrist"].append((index, groups[arm].nearest))
    return chosen


def fidelity(source: Path, out: Path) -> tuple[float, list[float]]:
    """Share of output camera frames bit-identical to their chosen source frames, and the PSNR (dB) of the others.
    Both datasets hold one video file per camera here, episodes in source order; source frames are decoded once,
    in order, and kept only until their last use."""
    src_meta, out_meta = (LeRobotDataset(r, root=root).meta for r, root in (("bench/raw", source), ("bench/out", out)))
    identical, total, psnrs = 0, 0, []
    for key, episodes in chosen_sources(source, out).items():
        frames = camera_frames(out / out_meta.get_video_file_path(0, key))
        raw = camera_frames(source / src_meta.get_video_file_path(0, key))
        for index, nearest in episodes:
            last_use = {int(i): k for k, i in enumerate(nearest)}
            cache, decoded = {}, 0
            for k, i in enumerate(nearest.tolist()):
                while i not in cache:
                    frame = next(raw)
                    if decoded in last_use:
                        cache[decoded] = frame
                    decoded += 1
                got, want = next(frames), cache[i]
                total += 1
                if np.array_equal(got, want):
                    identical += 1
                else:
                    psnrs.append(10 * np.log10(255**2 / np.mean((got.astype(np.float64) - want) ** 2)))
                if last_use[i] == k:
                    del cache[i]
            for _ in range(decoded, int(src_meta.episodes[index]["length"])):
                next(raw)
    return identical / total, psnrs


def dry_run(source: Path) -> float:
    """Seconds of `lerobot-dats --dry-run` (start-up, reading, scheduling, audit: what every mode shares)."""
    began = time.perf_counter()
    assert lerobot_dats(["--repo-id", "bench/raw", "--root", str(source), "--dry-run"]) == 0
    return time.perf_counter() - began


def rewrite(source: Path, out: Path, mode: str, num_workers: int, plots: str) -> tuple[float, float, int]:
    """Run lerobot-dats; returns the command's seconds, the rewrite stage's seconds and output camera-frames. The
    stage is every shard's `write_part` (opening the source, writing the episodes, finalizing the shard) and the
    merge of shards (`aggregate_datasets`); shards written in worker processes count their episodes' write times
    over the number of workers."""
    stage = []

    def timed(function):
        def run(*args, **kwargs):
            began = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                stage.append(time.perf_counter() - began)

        return run

    began = time.perf_counter()
    merge = patch.object(executor, "aggregate_datasets", timed(executor.aggregate_datasets))
    with merge, patch.object(executor, "write_part", timed(executor.write_part)):
        code = lerobot_dats(
            [
                *("--repo-id", "bench/raw", "--root", str(source), "--output-root", str(out), "--overwrite"),
                *("--num-workers", str(num_workers), "--video-mode", mode, "--plots", plots),
            ]
        )
    total_s = time.perf_counter() - began
    assert code == 0
    if num_workers > 1:  # shards are written in worker processes: their own per-episode write times
        report = json.loads((out / "meta/dats/report.json").read_text())
        stage.append(sum(e["write_time_s"] for e in report["episodes"]) / num_workers)
    written = open_source("bench/out", out)
    return total_s, sum(stage), sum(f.num_samples for f in written.facts.values()) * len(written.meta.video_keys)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/dats-bench"))
    parser.add_argument("--num-workers", type=int, default=1)
    parser.add_argument(
        "--camera-noise", type=float, default=0.0, help="sensor noise SD (8-bit levels); 0: clean drawings"
    )
    parser.add_argument("--plots", default="selected", help="lerobot-dats --plots (selected, all, none)")
    parser.add_argument("--results", type=Path, help="also store the figures as JSON here")
    args = parser.parse_args()
    name = f"raw-{args.episodes}" + (f"-noise{args.camera_noise:g}" if args.camera_noise else "")
    source = cached(
        args.workdir,
        name,
        lambda root: write_synthetic_dataset(
            root, "bench/raw", episodes=args.episodes, image=(480, 640, 3), stretch=1.5, noise=args.camera_noise
        ),
    )

    frames, decode_s = decode_all(source)
    began = time.perf_counter()
    shutil.copytree(source, args.workdir / "copy", dirs_exist_ok=False)
    copy_s = time.perf_counter() - began
    shutil.rmtree(args.workdir / "copy")

    dry_s = dry_run(source)
    rows = {}
    for mode in ("reencode", "copy"):
        out = args.workdir / f"out-{mode}"
        total_s, stage_s, out_frames = rewrite(source, out, mode, args.num_workers, args.plots)
        share, psnrs = fidelity(source, out)
        rows[mode] = (total_s, stage_s, out_frames, share, psnrs)

    print()
    video_mb = sum(p.stat().st_size for p in (source / "videos").rglob("*.mp4")) / 1e6
    print(
        f"source: {frames} camera-frames ({video_mb / frames * 1e3:.1f} kB each); output: {out_frames} camera-frames "
        f"({args.num_workers} worker(s))"
    )
    print(f"{'':26}{'command s':>10}{'stage s':>9}{'stage cam-frames/s':>20}{'bit-identical':>15}  PSNR of others (dB)")
    for mode, (total_s, stage_s, n, share, psnrs) in rows.items():
        others = "–" if not psnrs else f"median {np.median(psnrs):.1f}, min {np.min(psnrs):.1f} ({len(psnrs)})"
        name = f"rewrite --video-mode {mode}"
        print(f"{name:26}{total_s:>10.2f}{stage_s:>9.2f}{n / stage_s:>20.1f}{share:>15.1%}  {others}")
    print(f"{'decode source (PyAV)':26}{decode_s:>10.2f}{'':>9}{frames / decode_s:>20.1f}")
    print(f"{'copy source files':26}{copy_s:>10.2f}")
    print(f"{'dry run':26}{dry_s:>10.2f}")
    figures = {args.plots: rows["copy"][0] - dry_s}
    for plots in ("all", "selected", "none"):  # what the figures cost, on the copy path
        if plots not in figures:
            figures[plots] = rewrite(source, args.workdir / f"out-plots-{plots}", "copy", args.num_workers, plots)[0]
            figures[plots] -= dry_s
    print("copy path beyond a dry run, by --plots: " + ", ".join(f"{k} {v:.2f} s" for k, v in figures.items()))
    reencode, copy = rows["reencode"], rows["copy"]
    beyond = {mode: row[0] - dry_s for mode, row in rows.items()}
    print(
        f"copy vs re-encode, stage camera-frames/s: {reencode[1] / copy[1]:.1f}x; whole command: "
        f"{reencode[0] / copy[0]:.1f}x; beyond a dry run ({beyond['reencode']:.2f} s against {beyond['copy']:.2f} s, "
        f"--plots {args.plots}): {beyond['reencode'] / beyond['copy']:.1f}x. Copy stage / file copy: "
        f"{copy[1] / copy_s:.2f}x"
    )
    if args.results:
        stored = {
            "revision": git_revision(),
            "settings": {k: str(v) for k, v in vars(args).items()},
            "source_camera_frames": frames,
            "output_camera_frames": out_frames,
            "dry_run_s": dry_s,
            "copy_files_s": copy_s,
            "decode_s": decode_s,
            "copy_beyond_dry_run_s_by_plots": figures,
            "modes": {
                mode: {"command_s": total, "stage_s": stage, "beyond_dry_run_s": beyond[mode], "bit_identical": share}
                for mode, (total, stage, _, share, _) in rows.items()
            },
        }
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(json.dumps(stored, indent=1) + "\n")
        print(f"stored in {args.results}")


if __name__ == "__main__":
    main()
