"""Throughput of `lerobot-dats` rewriting a dataset, against decoding and against copying the same source.

Generates (once, cached in --workdir) a LidEraser-shaped dataset of 30 s episodes at 50 fps with three 640x480
wrist cameras in LeRobot's default encoding, then prints in one process:
- the rewrite's output camera-frames per second (all cameras, decode + assemble + encode + verify);
- decoding every frame of the source with PyAV, camera-frames per second;
- copying the source dataset's files;
and the rewrite's time as a ratio to each. This is the baseline a lossless fast path will be measured against.

    python benchmarks/rewrite_throughput.py [--episodes 3] [--workdir /tmp/dats-bench] [--num-workers 1]
"""

import argparse
import shutil
import time
from pathlib import Path

import av

from lerobot_triman.processors.dats.demo import write_demo_dataset
from lerobot_triman.processors.dats.source import open_source
from lerobot_triman.scripts.lerobot_dats import main as lerobot_dats


def decode_all(root: Path) -> tuple[int, float]:
    began, frames = time.perf_counter(), 0
    for path in sorted((root / "videos").rglob("*.mp4")):
        with av.open(str(path)) as container:
            for frame in container.decode(container.streams.video[0]):
                frame.to_ndarray(format="rgb24")
                frames += 1
    return frames, time.perf_counter() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/dats-bench"))
    parser.add_argument("--num-workers", type=int, default=1)
    args = parser.parse_args()
    source = args.workdir / f"raw-{args.episodes}"
    if not (source / "meta/info.json").exists():
        shutil.rmtree(source, ignore_errors=True)
        print(f"generating {args.episodes} x 30 s episodes, 3 cameras 640x480 at 50 fps in {source} ...")
        write_demo_dataset(source, "bench/raw", episodes=args.episodes, image=(480, 640, 3), stretch=1.5)

    frames, decode_s = decode_all(source)
    began = time.perf_counter()
    shutil.copytree(source, args.workdir / "copy", dirs_exist_ok=False)
    copy_s = time.perf_counter() - began
    shutil.rmtree(args.workdir / "copy")

    out = args.workdir / "out"
    began = time.perf_counter()
    code = lerobot_dats(
        [
            "--repo-id",
            "bench/raw",
            "--root",
            str(source),
            "--output-root",
            str(out),
            "--overwrite",
            "--num-workers",
            str(args.num_workers),
        ]
    )
    rewrite_s = time.perf_counter() - began
    assert code == 0
    written = open_source("bench/out", out)
    out_frames = sum(f.num_samples for f in written.facts.values()) * len(written.meta.video_keys)

    print()
    print(f"source: {frames} camera-frames; output: {out_frames} camera-frames ({args.num_workers} worker(s))")
    print(f"{'':24}{'seconds':>10}{'camera-frames/s':>18}{'rewrite / this':>16}")
    print(f"{'rewrite (lerobot-dats)':24}{rewrite_s:>10.2f}{out_frames / rewrite_s:>18.1f}{1.0:>16.2f}")
    print(f"{'decode source (PyAV)':24}{decode_s:>10.2f}{frames / decode_s:>18.1f}{rewrite_s / decode_s:>16.2f}")
    print(f"{'copy source files':24}{copy_s:>10.2f}{'':>18}{rewrite_s / copy_s:>16.2f}")


if __name__ == "__main__":
    main()
