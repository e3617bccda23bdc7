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

from lerobot_triman.piper_spec import FEATURES, REST_POSE
from lerobot_triman.processors.dats import executor
from lerobot_triman.processors.dats.arm_map import DEFAULT_ARM_MAP
from lerobot_triman.processors.dats.construct import retime_episode
from lerobot_triman.processors.dats.rewrite import wait_for_encoder_room
from lerobot_triman.processors.dats.source import SIDECAR_RELPATH, actions_fingerprint, open_source, read_annotations
from lerobot_triman.scripts.lerobot_dats import main as lerobot_dats
from lerobot_triman.sim.arm_view import render_arm_view
from lerobot_triman.sim.world import TINTS

# A synthetic LidEraser-shaped dataset, written directly (recording 640x480 cameras in real time would not keep
# 50 Hz on a small machine): smooth per-arm motions on the recorded segments, cameras drawn from the poses.
FPS = 50
IMAGE = (96, 128, 3)
ARMS = {"L": "left_", "R": "right_", "O": "aux_"}
TASK = "Put both erasers in the box and close the lid"
REST = np.array([REST_POSE[f] for f in FEATURES])
# id, arms, raw start / end (s), predecessors, label, pose offset at the segment's middle (deg / mm)
SEGMENTS = [
    ("lid", "O", 0.6, 4.2, [], "O lifts and positions the lid", [25, 45, -40, 10, 30, 0, 50]),
    ("eraser_l", "L", 6.5, 8.6, [], "L picks up its eraser", [-30, 50, -50, 0, 20, 15, 45]),
    ("eraser_r", "R", 8.8, 10.8, [], "R picks up its eraser", [30, 50, -50, 0, 20, -15, 45]),
    ("place_l", "L", 11.1, 12.8, ["lid", "eraser_l"], "L places its eraser in the box", [10, 40, -45, 0, 35, 0, 40]),
    (
        "place_r",
        "R",
        13.1,
        14.9,
        ["lid", "eraser_r", "place_l"],
        "R places its eraser in the box",
        [-10, 40, -45, 0, 35, 0, 40],
    ),
    ("close", "O", 17.1, 19.1, ["place_l", "place_r"], "O closes the lid", [-20, 35, -30, 0, 25, 0, -5]),
]
EPISODE_S = 20.0


def features(image: tuple = IMAGE) -> dict:
    names = [prefix + j for prefix in ARMS.values() for j in FEATURES]
    spec = {
        "observation.state": {"dtype": "float32", "shape": (21,), "names": names},
        "action": {"dtype": "float32", "shape": (21,), "names": names},
    }
    for prefix in ARMS.values():
        spec[f"observation.images.{prefix}wrist"] = {
            "dtype": "video",
            "shape": image,
            "names": ["height", "width", "channels"],
        }
    return spec


def min_jerk(u: np.ndarray) -> np.ndarray:
    return u**3 * (10 - 15 * u + 6 * u**2)


def episode_plan(rng: np.random.Generator, stretch: float = 1.0) -> list[dict]:
    """Segment times (scaled by `stretch`) with operator timing noise: nobody repeats a demonstration exactly."""
    shift, plan = 0.0, []
    for sid, arms, start, end, after, label, _ in SEGMENTS:
        shift += rng.uniform(-0.1, 0.1)
        plan.append(
            {
                "id": sid,
                "arms": list(arms),
                "start": round(start * stretch + shift, 2),
                "end": round(end * stretch + shift + rng.uniform(-0.2, 0.2), 2),
                "after": after,
                "label": label,
            }
        )
    return plan


def trajectories(plan: list[dict], num_frames: int, rng: np.random.Generator) -> np.ndarray:
    """Commanded joints (num_frames, 3 arms, 7): each segment goes out to its pose and back, held in between."""
    t = np.arange(num_frames) / FPS
    command = np.tile(REST, (num_frames, 3, 1))
    for (_, arms, *_, offset), seg in zip(SEGMENTS, plan, strict=True):
        arm = list(ARMS).index(arms)
        phase = np.clip((t - seg["start"]) / (seg["end"] - seg["start"]), 0, 1)
        bump = min_jerk(np.clip(2 * phase, 0, 1)) - min_jerk(np.clip(2 * phase - 1, 0, 1))
        command[:, arm, :] += bump[:, None] * (np.asarray(offset) * rng.uniform(0.85, 1.15))
    return command


def write_synthetic_dataset(
    root: Path,
    repo_id: str,
    episodes: int = 4,
    seed: int = 0,
    image: tuple = IMAGE,
    stretch: float = 1.0,
    noise: float = 0.0,
) -> Path:
    """Write the example dataset and its annotation sidecar (with fingerprints) to `root`. `stretch` lengthens
    the episodes (the benchmarks use 30 s ones); `noise` adds Gaussian sensor noise (SD in 8-bit levels) to every
    camera frame, so the video's bitrate is a real camera's rather than a drawing's."""
    rng = np.random.default_rng(seed)
    # Sensor noise from a bank of frames (drawing it afresh for every frame costs more than encoding it); 97
    # frames, so no camera repeats the pattern of a recent frame.
    bank = np.random.default_rng(seed + 1).normal(0, noise, (97, *image)).astype(np.float32) if noise else None
    dataset = LeRobotDataset.create(
        repo_id,
        FPS,
        features(image),
        root=root,
        robot_type="triman_piper",
        video_backend="pyav",
        streaming_encoding=True,
        encoder_queue_maxsize=64,
    )
    lines = []
    num_frames = int(EPISODE_S * stretch * FPS)
    for episode in range(episodes):
        plan = episode_plan(rng, stretch)
        command = trajectories(plan, num_frames, rng)
        state = np.concatenate([command[:1].repeat(2, axis=0), command[:-2]])  # the arms follow 40 ms behind
        for k in range(num_frames):
            frame = {
                "observation.state": state[k].reshape(-1).astype(np.float32),
                "action": command[k].reshape(-1).astype(np.float32),
                "task": TASK,
            }
            for arm, prefix in enumerate(ARMS.values()):
                view = render_arm_view(state[k, arm, :6], state[k, arm, 6], image[0], image[1], TINTS[prefix[:-1]])
                if bank is not None:
                    view = np.clip(view + bank[(3 * k + arm) % len(bank)], 0, 255).astype(np.uint8)
                frame[f"observation.images.{prefix}wrist"] = view
            wait_for_encoder_room(dataset)
            dataset.add_frame(frame)
        dataset.save_episode()
        fingerprint = actions_fingerprint(command.reshape(num_frames, -1).astype(np.float32))
        lines.append(json.dumps({"episode_index": episode, "segments": plan, "fingerprint": fingerprint}))
    dataset.finalize()
    sidecar = root / SIDECAR_RELPATH
    sidecar.parent.mkdir(parents=True, exist_ok=True)
    sidecar.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return root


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
    source = args.workdir / (f"raw-{args.episodes}" + (f"-noise{args.camera_noise:g}" if args.camera_noise else ""))
    if not (source / "meta/info.json").exists():
        shutil.rmtree(source, ignore_errors=True)
        print(f"generating {args.episodes} x 30 s episodes, 3 cameras 640x480 at 50 fps in {source} ...")
        write_synthetic_dataset(
            source, "bench/raw", episodes=args.episodes, image=(480, 640, 3), stretch=1.5, noise=args.camera_noise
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
