"""lerobot-dats: validate DATS annotations, schedule every annotated episode and audit Raw / Gap / DATS.

    lerobot-dats --repo-id me/raw [--root DIR] [--annotations FILE] --dry-run [--report FILE] [--horizon H]

Exit codes: 0 done, 2 bad input (every problem is printed; nothing is written).
"""

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from lerobot_triman.processors.dats.annotations import Problem, errors
from lerobot_triman.processors.dats.arm_map import DEFAULT_ARM_MAP, ArmMap, assign_arms
from lerobot_triman.processors.dats.audit import EpisodeAudit, audit_episode
from lerobot_triman.processors.dats.report import build_report, render_markdown
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.processors.dats.source import (
    Source,
    SourceError,
    default_sidecar,
    open_source,
    read_annotations,
)

EXIT_BAD_INPUT = 2


class UsageError(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="lerobot-dats", description=__doc__.split("\n\n")[0])
    p.add_argument("--repo-id", required=True, help="source LeRobotDataset repo id")
    p.add_argument("--root", type=Path, help="local dataset root (default: resolve the repo id like LeRobot)")
    p.add_argument("--annotations", type=Path, help="sidecar JSONL (default: <root>/meta/dats/annotations.jsonl)")
    p.add_argument("--arm-map", help="JSON file, or ARM=PREFIX,... (default: L=left_,R=right_,O=aux_)")
    p.add_argument("--horizon", type=int, default=100, help="co-window horizon H in samples (default: 100)")
    p.add_argument("--time-limit", type=float, default=30.0, help="CP-SAT limit per episode, s (default: 30)")
    p.add_argument("--dry-run", action="store_true", help="validate, schedule and audit; write no dataset")
    p.add_argument("--report", type=Path, help="also write the audit as JSON to this file")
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


def plan(source: Source, annotated, *, horizon: int, time_limit_s: float) -> list[EpisodeAudit]:
    """Schedule and audit every annotated episode, in episode order."""
    audits = []
    for ann in sorted(annotated, key=lambda a: a.graph.episode_index):
        index = ann.graph.episode_index
        audits.append(
            audit_episode(
                ann.graph,
                schedule(ann.graph, time_limit_s=time_limit_s),
                task=source.tasks[index],
                fps=source.fps,
                recorded_samples=source.facts[index].num_samples,
                horizon=horizon,
            )
        )
    return audits


def write_text_atomic(path: Path, text: str) -> None:
    """Write a whole file or nothing: a temporary file beside it, renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def print_problems(problems: list[Problem]) -> None:
    for problem in problems:
        print(problem, file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    if args.horizon < 1:
        raise UsageError("--horizon must be at least 1 sample")
    if args.time_limit <= 0:
        raise UsageError("--time-limit must be positive")
    arm_map = load_arm_map(args.arm_map)
    source = open_source(args.repo_id, args.root)
    sidecar = args.annotations or default_sidecar(source)
    annotated, problems = read_annotations(sidecar, source, arm_map.arms)
    print_problems(problems)
    if errs := errors(problems):
        print(f"lerobot-dats: {len(errs)} error(s) in {sidecar}; nothing was written.", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not annotated:
        print(f"lerobot-dats: {sidecar} annotates no episode; nothing to do.", file=sys.stderr)
        return EXIT_BAD_INPUT

    unmapped = assign_arms(source.meta.features, arm_map).unmapped
    if unmapped:
        print(
            f"note: features that belong to no arm (cannot be retimed): {', '.join(unmapped)}",
            file=sys.stderr,
        )
    missing = sorted(set(source.facts) - {a.graph.episode_index for a in annotated})
    if missing:
        print(f"note: {len(missing)} episode(s) have no annotation: {missing}", file=sys.stderr)

    audits = plan(source, annotated, horizon=args.horizon, time_limit_s=args.time_limit)
    report = build_report(
        audits,
        fps=source.fps,
        horizon=args.horizon,
        warnings=[p for p in problems if p.severity == "warning"],
        extra={"source": {"repo_id": args.repo_id, "root": str(source.meta.root), "annotations": str(sidecar)}},
    )
    print(render_markdown(report))
    if args.report:
        write_text_atomic(args.report, json.dumps(report, indent=2) + "\n")
        print(f"Report written to {args.report}")
    if not args.dry_run:
        print(
            "lerobot-dats: writing retimed datasets is not available yet; run with --dry-run.",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (UsageError, SourceError) as exc:
        print(f"lerobot-dats: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
