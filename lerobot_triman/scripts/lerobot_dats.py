"""lerobot-dats: retime pairwise-teleoperated LeRobotDatasets with DATS, audit them and push them to the Hub.

    lerobot-dats --repo-id me/raw [--root DIR]               # write me/raw_dats, audited
    lerobot-dats --repo-id me/raw --dry-run                  # validate, schedule and audit only
    lerobot-dats --demo                                      # the built-in example, end to end, offline
    lerobot-dats --repo-id me/raw --num-workers 4            # 4 local datatrove tasks, merged at the end
    lerobot-dats --repo-id me/raw --executor slurm --slurm-partition cpu --num-workers 64

Cameras stored as video are copied packet by packet where the stream allows it (--video-mode auto): copied and
held keyframe frames decode bit-identically to their source frames; only the frames from a cut at a non-key frame
to the next keyframe, and held non-key frames, are re-encoded.

Exit codes: 0 done, 2 bad input (every problem is printed; nothing is written).
"""

import argparse
import json
import sys
from pathlib import Path

from lerobot_triman.encoder_logs import quiet_svt_av1
from lerobot_triman.processors.dats.arm_map import DEFAULT_ARM_MAP, ArmMap
from lerobot_triman.processors.dats.choices import EXECUTORS, VIDEO_MODES

EXIT_BAD_INPUT = 2


class UsageError(Exception):
    pass


def doc_parser(prog: str, doc: str) -> argparse.ArgumentParser:
    """A parser whose description is the docstring's first paragraph and whose epilog is the rest."""
    return argparse.ArgumentParser(
        prog=prog,
        description=doc.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n\n".join(doc.split("\n\n")[1:]),
    )


def build_parser() -> argparse.ArgumentParser:
    p = doc_parser("lerobot-dats", __doc__)
    p.add_argument("--repo-id", help="source LeRobotDataset repo id")
    p.add_argument("--root", type=Path, help="local dataset root (default: resolve the repo id like LeRobot)")
    p.add_argument("--annotations", type=Path, help="sidecar JSONL (default: <root>/meta/dats/annotations.jsonl)")
    p.add_argument("--arm-map", help="JSON file, or ARM=PREFIX,... (default: L=left_,R=right_,O=aux_)")
    p.add_argument("--output-repo-id", help="repo id of the new dataset (default: <REPO>_dats, or <REPO>_gap)")
    p.add_argument("--output-root", type=Path, help="folder of the new dataset (default: LeRobot's for its id)")
    p.add_argument("--timeline", choices=("dats", "gap"), default="dats", help="write DATS (default) or Gap")
    p.add_argument("--horizon", type=int, default=100, help="co-window horizon H in samples (default: 100)")
    p.add_argument("--episodes", help="source episodes to process, e.g. 0,2,5 (default: all)")
    p.add_argument("--num-workers", type=int, default=1, help="tasks the episodes are sharded over (default: 1)")
    p.add_argument("--executor", choices=EXECUTORS, default="local", help="run the tasks here or on SLURM")
    p.add_argument("--slurm-partition", help="with --executor slurm: the partition (required)")
    p.add_argument("--slurm-time", default="04:00:00", help="with --executor slurm: time limit per job")
    p.add_argument("--slurm-cpus-per-task", type=int, default=2, help="with --executor slurm (default: 2)")
    p.add_argument(
        "--video-mode",
        choices=VIDEO_MODES,
        default="auto",
        help="copy video packets where possible (auto, default), only copy (else exit 2), or re-encode all",
    )
    p.add_argument(
        "--plots",
        choices=("selected", "all", "none"),
        default="selected",
        help="Gantt charts for the first and the most shortened episodes (selected, default), all, or no plots",
    )
    p.add_argument("--time-limit", type=float, default=30.0, help="CP-SAT limit per episode, s (default: 30)")
    p.add_argument("--drop-features", default="", help="features left out of the output, e.g. observation.images.top")
    p.add_argument("--skip-unannotated", action="store_true", help="leave selected unannotated episodes out")
    p.add_argument(
        "--accept-proposed",
        action="store_true",
        help="schedule lines a tool proposed (status 'proposed') that no person has reviewed yet",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing output dataset")
    p.add_argument("--push-to-hub", action="store_true", help="upload the new dataset with LeRobot's push_to_hub")
    p.add_argument("--private", action="store_true", help="with --push-to-hub: a private repository")
    p.add_argument("--dry-run", action="store_true", help="validate, schedule and audit; write no dataset")
    p.add_argument("--report", type=Path, help="also write the audit as JSON to this file")
    p.add_argument("--demo", action="store_true", help="build the LidEraser example and run the pipeline on it")
    return p


def load_arm_map(value: str | None) -> ArmMap:
    if value is None:
        return DEFAULT_ARM_MAP
    try:
        path = Path(value)
        if path.is_file():
            return ArmMap.from_json(json.loads(path.read_text(encoding="utf-8")))
        return ArmMap.from_spec(value)
    except (ValueError, json.JSONDecodeError) as exc:
        raise UsageError(f"--arm-map {value}: {exc}") from exc


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    quiet_svt_av1()
    # Imported once the arguments are parsed: `--help` and argument errors do not wait for torch and LeRobot.
    from lerobot_triman.processors.dats.rewrite import RewriteError
    from lerobot_triman.processors.dats.source import SourceError
    from lerobot_triman.scripts.dats_pipeline import run

    try:
        if args.demo:
            from lerobot_triman.scripts.dats_demo import run_demo

            return run_demo(args, run)
        return run(args)
    except (UsageError, SourceError, RewriteError) as exc:
        print(f"lerobot-dats: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
