"""What lerobot-dats does once its arguments are parsed (`lerobot_dats.py` holds the parser, import-light): read
and check the source and its sidecar, schedule and audit every episode, rewrite them through the executor, report.
"""

import argparse
import functools
import json
import shlex
import shutil
import sys
from pathlib import Path

from lerobot_triman import __version__
from lerobot_triman.files import write_text_atomic
from lerobot_triman.processors.dats.annotations import AnnotatedEpisode, Problem, episode_json, errors
from lerobot_triman.processors.dats.arm_map import assign_arms
from lerobot_triman.processors.dats.audit import EpisodeAudit, audit_episode
from lerobot_triman.processors.dats.executor import SlurmOptions, Submission, run_rewrite
from lerobot_triman.processors.dats.language import language_totals
from lerobot_triman.processors.dats.report import build_report, render_markdown
from lerobot_triman.processors.dats.rewrite import EpisodeJob, PartSpec, choose_video_modes, plan_streams
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.processors.dats.source import (
    SIDECAR_RELPATH,
    Source,
    default_sidecar,
    idle_arm_warnings,
    open_source,
    read_annotations,
)
from lerobot_triman.scripts.lerobot_dats import EXIT_BAD_INPUT, UsageError, load_arm_map


def plan(source: Source, annotated: list[AnnotatedEpisode], *, horizon: int, time_limit_s: float) -> list[EpisodeAudit]:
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


def print_problems(problems: list[Problem]) -> None:
    for problem in problems:
        print(problem, file=sys.stderr)


def parse_episodes(spec: str | None, source: Source) -> list[int]:
    """`--episodes 0,2,5` (default: every episode), checked against the dataset."""
    if not spec:
        return sorted(source.facts)
    try:
        wanted = sorted({int(part) for part in spec.split(",") if part.strip()})
    except ValueError as exc:
        raise UsageError(f"--episodes {spec}: expected comma-separated episode indices") from exc
    if unknown := [i for i in wanted if i not in source.facts]:
        raise UsageError(f"--episodes: {unknown} not in the dataset ({len(source.facts)} episodes)")
    return wanted


def select_episodes(spec: str | None, source: Source, annotated: list[AnnotatedEpisode], skip: bool):
    """The annotated episodes to process: `--episodes` (default all), checked against the dataset."""
    wanted = parse_episodes(spec, source)
    by_index = {a.graph.episode_index: a for a in annotated}
    missing = [i for i in wanted if i not in by_index]
    if missing and not skip:
        raise UsageError(
            f"episodes without annotation: {missing}. Fix: annotate them, choose --episodes, or pass "
            "--skip-unannotated to leave them out"
        )
    return [by_index[i] for i in wanted if i in by_index], missing


def check_reviewed(selected: list[AnnotatedEpisode], sidecar: Path, args: argparse.Namespace) -> None:
    """Refuse proposed (unreviewed) lines unless --accept-proposed; with it, say how many are used. The refusal
    gives the review command for this very dataset and sidecar."""
    proposed = [a.graph.episode_index for a in selected if a.proposed]
    if proposed and not args.accept_proposed:
        review = ["lerobot-dats-review", "--repo-id", args.repo_id]
        review += ["--root", str(args.root)] if args.root else []
        review += ["--annotations", str(args.annotations)] if args.annotations else []
        raise UsageError(
            f"{len(proposed)} of {len(selected)} selected episodes have proposed annotations that no person has "
            f"reviewed (episodes {_ranges(proposed)} in {sidecar}). Fix: review them with `{shlex.join(review)}` "
            "(or check each line's segments, 'after' edges, 'review' notes and 'uncertain_after' by hand and set "
            '"status": "reviewed"), or pass --accept-proposed to schedule them as they are'
        )
    if proposed:
        print(f"note: scheduling {len(proposed)} proposed, unreviewed episode(s): {_ranges(proposed)}", file=sys.stderr)


def _ranges(indices: list[int]) -> str:
    """[0, 1, 2, 5] -> '0-2, 5'."""
    runs: list[list[int]] = []
    for i in sorted(indices):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def output_location(args: argparse.Namespace, source: Source) -> tuple[str, Path]:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    repo_id = args.output_repo_id or f"{args.repo_id}_{args.timeline}"
    root = args.output_root or HF_LEROBOT_HOME / repo_id
    if Path(root).resolve() == Path(source.meta.root).resolve():
        raise UsageError("the output root is the source dataset: choose another --output-root")
    return repo_id, Path(root)


def run(args: argparse.Namespace) -> int:
    if args.horizon < 1:
        raise UsageError("--horizon must be at least 1 sample")
    if args.time_limit <= 0 or args.num_workers < 1:
        raise UsageError("--time-limit must be positive and --num-workers at least 1")
    if not args.repo_id:
        raise UsageError("--repo-id is required (or run --demo)")
    if args.executor == "slurm" and not args.slurm_partition:
        raise UsageError("--executor slurm needs --slurm-partition")
    if args.executor == "slurm" and args.push_to_hub:
        raise UsageError(
            "--push-to-hub cannot follow a SLURM run: push the output folder once the merge job is done (e.g. "
            "hf upload --repo-type dataset REPO_ID OUTPUT_ROOT)"
        )
    arm_map = load_arm_map(args.arm_map)
    source = open_source(args.repo_id, args.root)
    sidecar = args.annotations or default_sidecar(source)
    annotated, problems = read_annotations(sidecar, source, arm_map.arms)
    print_problems(problems)
    if errs := errors(problems):
        print(f"lerobot-dats: {len(errs)} error(s) in {sidecar}; nothing was written.", file=sys.stderr)
        return EXIT_BAD_INPUT
    selected, skipped = select_episodes(args.episodes, source, annotated, args.skip_unannotated)
    if not selected:
        raise UsageError(f"no annotated episode selected in {sidecar}; nothing to do")
    if skipped:
        print(f"note: left out {len(skipped)} unannotated episode(s): {skipped}", file=sys.stderr)
    check_reviewed(selected, sidecar, args)

    feature_arms = assign_arms(source.meta.features, arm_map)
    if args.timeline == "dats":
        idle = idle_arm_warnings(source, selected, feature_arms, str(sidecar))
        print_problems(idle)
        problems += idle
    drop = [k.strip() for k in args.drop_features.split(",") if k.strip()]
    if args.dry_run:
        streams = None
        if feature_arms.unmapped:
            print(f"note: features that belong to no arm: {', '.join(feature_arms.unmapped)}", file=sys.stderr)
    else:
        streams = plan_streams(source.meta.features, feature_arms, timeline=args.timeline, drop=drop)
        destination = output_location(args, source)
        video = choose_video_modes(source.meta, streams, args.video_mode)
        for key, choice in video.items():
            if choice.mode == "reencode" and args.video_mode == "auto":
                print(f"note: {key} is re-encoded ({choice.reason})", file=sys.stderr)

    audits = plan(source, selected, horizon=args.horizon, time_limit_s=args.time_limit)
    provenance = {
        "source": {"repo_id": args.repo_id, "root": str(source.meta.root), "revision": source.meta.revision},
        "annotations": str(sidecar),
        "timeline": args.timeline,
        "tool": f"lerobot-triman {__version__}",
        "solver": f"OR-Tools CP-SAT {_ortools_version()}",
    }
    warnings = [p for p in problems if p.severity == "warning"]
    if not args.dry_run:
        provenance["video"] = {key: {"mode": c.mode, "reason": c.reason} for key, c in video.items()}
    report = build_report(audits, fps=source.fps, horizon=args.horizon, warnings=warnings, extra=provenance)
    if args.dry_run:
        print(render_markdown(report))
        if args.report:
            write_text_atomic(args.report, json.dumps(report, indent=2) + "\n")
            print(f"Report written to {args.report}")
        return 0

    repo_id, root = destination
    if streams.dropped:
        print(f"note: not in the output: {', '.join(streams.dropped)}", file=sys.stderr)
    jobs = [
        EpisodeJob(a.episode_index, a.graph, a.timelines[args.timeline].starts, a.timelines[args.timeline].num_samples)
        for a in audits
    ]

    spec = PartSpec(args.repo_id, str(source.meta.root), streams, args.timeline, arm_map.arms, video)
    slurm = (
        SlurmOptions(args.slurm_partition, args.slurm_time, args.slurm_cpus_per_task) if args.slurm_partition else None
    )
    from lerobot_triman.processors.dats.plots import draw_gantts, gantt_episodes

    chosen = gantt_episodes(audits, args.timeline, args.plots)
    report["plots"] = {"gantt": args.plots, "episodes": chosen}
    gantts = {i: audits[i] for i in chosen}
    submitted = run_rewrite(
        spec,
        jobs,
        destination=root,
        overwrite=args.overwrite,
        finish=functools.partial(write_sidecar_files, report=report, audits=audits, timeline=args.timeline),
        draw=functools.partial(
            draw_gantts, audits=gantts, timeline=args.timeline, horizon=args.horizon, fps=source.fps
        ),
        executor=args.executor,
        tasks=args.num_workers,
        slurm=slurm,
    )
    if submitted is not None:
        print(render_markdown(report))
        print(slurm_summary(submitted, root))
        return 0
    report = json.loads((root / "meta/dats/report.json").read_text(encoding="utf-8"))
    print(render_markdown(report))
    print(f"Retimed dataset ({args.timeline}): {repo_id} at {root}")
    plots = f"; plots: {root / 'meta/dats/plots'}" if args.plots != "none" else ""
    print(f"Audit: {root / 'meta/dats/report.md'}{plots}")
    if args.report:
        write_text_atomic(args.report, (root / "meta/dats/report.json").read_text(encoding="utf-8"))
    if args.push_to_hub:
        push(repo_id, root, args)
    return 0


def write_sidecar_files(
    built: Path, records: list[dict], figures: Path, *, report: dict, audits: list[EpisodeAudit], timeline: str
) -> None:
    """meta/dats/ of the new dataset: annotations on its own clock, report.json (with the video packet counts per
    camera), report.md and plots/: the Gantt charts the shard tasks drew into `figures`, and the scatter."""
    from lerobot_triman.processors.dats.plots import duration_coverage_scatter

    lines = []
    for out_index, (audit, record, episode) in enumerate(zip(audits, records, report["episodes"], strict=True)):
        tl = audit.timelines[timeline]
        graph_line = episode_json(audit.graph, out_index, tl.starts, tl.ends, record["fingerprint"])
        lines.append(json.dumps(graph_line))
        episode["source_episode_index"] = episode["episode_index"]
        episode["episode_index"] = out_index
        episode["write_time_s"] = round(record["write_time_s"], 3)
        episode["seams"] = record["seams"]
        episode["video"] = record["video"]
        episode["language"] = record["language"]
    report["language"] = language_totals([record["language"] for record in records])
    for key, total in report["video"].items():
        for count in ("copied", "repeated", "reencoded"):
            total[count] = sum(record["video"][key][count] for record in records)
    meta = built / SIDECAR_RELPATH.parent
    write_text_atomic(meta / "annotations.jsonl", "\n".join(lines) + "\n")
    write_text_atomic(meta / "report.json", json.dumps(report, indent=2) + "\n")
    write_text_atomic(meta / "report.md", render_markdown(report))
    if report["plots"]["gantt"] == "none":
        return
    plots = meta / "plots"
    plots.mkdir(exist_ok=True)
    if figures.is_dir():
        shutil.copytree(figures, plots, dirs_exist_ok=True)
    duration_coverage_scatter(audits, plots / "duration_vs_coverage.png")


def push(repo_id: str, root: Path, args: argparse.Namespace) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    dataset = LeRobotDataset(repo_id, root=root)
    dataset.push_to_hub(
        tags=["dats", "triman", "lerobot-triman"],
        private=args.private,
        dataset_description=(
            f"Retimed with DATS (Dependency-Aware Tri-Arm Scheduling, lerobot-triman {__version__}) from "
            f"[{args.repo_id}](https://huggingface.co/datasets/{args.repo_id}), timeline `{args.timeline}`. "
            "Each episode keeps the recorded motion segments and moves them to a schedule that respects the "
            "annotated dependencies and arm exclusivity; the graphs and the audit are in `meta/dats/`."
        ),
    )
    print(f"Pushed to https://huggingface.co/datasets/{repo_id}")


def _ortools_version() -> str:
    import ortools

    return ortools.__version__


def slurm_summary(s: Submission, root: Path) -> str:
    shards = f"SLURM job {s.array_job} writes {s.tasks} shard(s)" if s.array_job else "every shard is already written"
    return (
        f"Submitted: {shards}; merge job {s.merge_job} starts once they all succeed and puts the dataset at {root}"
        f" (check with: squeue -j {s.merge_job}). This command does not wait. Logs: {s.logs}. If a shard fails,"
        " SLURM cancels the merge: rerun the same command, and only the unfinished shards run again."
    )
