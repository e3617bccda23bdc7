"""What lerobot-dats-annotate does once its arguments are parsed (`lerobot_dats_annotate.py` holds the parser,
import-light): read the recordings, propose each episode's line (and ask the VLM), merge them into the sidecar.
"""

import argparse
import json
from pathlib import Path

from lerobot.datasets.language import LANGUAGE_PERSISTENT
from tqdm import tqdm

from lerobot_triman.files import write_text_atomic
from lerobot_triman.processors.annotate.activity import Thresholds
from lerobot_triman.processors.annotate.grouping import Coupling
from lerobot_triman.processors.annotate.propose import Proposal, Settings, propose
from lerobot_triman.processors.annotate.recordings import contact_sheets, fingerprints, read_episodes
from lerobot_triman.processors.annotate.sidecar_file import (
    carry,
    merge,
    plan,
    read_lines,
    write_lines,
)
from lerobot_triman.processors.annotate.subtask_labels import label_from_subtasks
from lerobot_triman.processors.annotate.templates import (
    Template,
    TemplateError,
    parse_template,
    template_from_episode,
    template_json,
)
from lerobot_triman.processors.annotate.vlm import VlmSettings, apply_answer, check_answer, make_client, messages
from lerobot_triman.processors.dats.annotations import parse_sidecar
from lerobot_triman.processors.dats.language_columns import episode_language
from lerobot_triman.processors.dats.source import (
    TEMPLATES_RELPATH,
    Source,
    default_sidecar,
    open_source,
    source_dataset,
)
from lerobot_triman.scripts.dats_pipeline import parse_episodes
from lerobot_triman.scripts.lerobot_dats import UsageError, load_arm_map


def settings_from(args: argparse.Namespace) -> Settings:
    names = ("settle_deg", "settle_mm", "min_rest_s", "move_deg_s", "rest_deg_s")
    values = {name: getattr(args, name) for name in names}
    if min([*values.values(), args.couple_tolerance_s]) <= 0 or not 0 < args.couple_overlap <= 1:
        raise UsageError("thresholds must be positive and --couple-overlap in (0, 1]")
    thresholds = Thresholds(**values)
    return Settings(thresholds, Coupling(args.couple_tolerance_s, args.couple_overlap))


def load_template(args, source: Source, sidecar: Path, arms) -> tuple[Template | None, dict[str, Template]]:
    """The template given (--template / --like), and the dataset's own templates by task string."""
    by_task = {}
    folder = Path(source.meta.root) / TEMPLATES_RELPATH
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        template = parse_template(_json(path), str(path), arms)
        if template.task:
            by_task[template.task] = template
    if args.template:
        if not args.template.is_file():
            raise UsageError(f"--template {args.template}: no such file")
        return parse_template(_json(args.template), str(args.template), arms), by_task
    if args.like is None:
        if args.save_template:
            raise UsageError("--save-template needs --like EPISODE")
        return None, by_task
    if not sidecar.is_file():
        raise UsageError(f"--like {args.like}: there is no sidecar at {sidecar} to take the episode from")
    with sidecar.open(encoding="utf-8") as f:
        episodes, _ = parse_sidecar(f, str(sidecar), arms)  # only the chosen episode's line must be valid
    found = next((a for a in episodes if a.graph.episode_index == args.like), None)
    if found is None or found.proposed:
        why = "has no valid line" if found is None else "is only proposed: review it first"
        raise UsageError(f"--like {args.like}: episode {args.like} {why} in {sidecar}")
    template = template_from_episode(found.graph, source.tasks.get(args.like))
    if args.save_template:
        write_text_atomic(args.save_template, json.dumps(template_json(template), indent=2) + "\n")
        print(f"Template written to {args.save_template}")
    return template, by_task


def _json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise TemplateError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from exc


def ask_vlm(client, source: Source, line: dict, args) -> dict:
    """The line with the model's labels and edges, or the proposed line with a note saying why not."""
    if not line["segments"]:
        return line
    sheets = contact_sheets(source, line["episode_index"], args.vlm_fps)
    answer = client.generate_json([messages(source.tasks[line["episode_index"]], line, sheets)])[0]
    found, problems = check_answer(answer, line)
    if problems:
        return {**line, "review": [*line.get("review", []), "VLM answer not used: " + "; ".join(problems)]}
    out, concurrent = apply_answer(line, found)
    notes = [note for note in out.get("review", []) if "recorded order" not in note]
    if concurrent:
        pairs = ", ".join(f"{a}->{b}" for a, b in sorted(concurrent))
        notes.append(f"the VLM dropped orderings the recording had ({pairs}): check that they may overlap")
    out["review"] = notes
    if not notes:
        out.pop("review")
    return out


def run(args: argparse.Namespace) -> int:
    arm_map = load_arm_map(args.arm_map)
    settings = settings_from(args)
    source = open_source(args.repo_id, args.root)
    sidecar = args.output or default_sidecar(source)
    existing = read_lines(sidecar)
    episodes = parse_episodes(args.episodes, source)
    template, by_task = load_template(args, source, default_sidecar(source), arm_map.arms)
    carried = None
    if args.carry_from:
        if not args.carry_from.is_file():
            raise UsageError(f"--carry-from {args.carry_from}: no such file")
        carried = carry(read_lines(args.carry_from), fingerprints(source))
        existing = {**carried.lines, **existing}
    client = (
        make_client(VlmSettings(args.vlm_api_base, args.vlm_model_id, args.vlm_api_key)) if args.vlm_api_base else None
    )
    work = plan(existing, episodes, overwrite_proposed=args.overwrite_proposed)
    proposals: dict[int, Proposal] = {}
    lines: dict[int, dict] = {}
    recorded = read_episodes(source, arm_map, work.todo)  # one at a time: memory stays flat
    language = source_dataset(source) if LANGUAGE_PERSISTENT in source.meta.features else None
    for episode in tqdm(recorded, desc="proposing", unit="episode", total=len(work.todo), disable=not work.todo):
        chosen = template or by_task.get(source.tasks[episode.index])
        proposals[episode.index] = propose(episode, settings, chosen)
        line = proposals[episode.index].line
        if language is not None:  # LeRobot's subtask rows name the segments a template left unnamed
            line = label_from_subtasks(line, episode_language(language, episode.index)[0])
        lines[episode.index] = ask_vlm(client, source, line, args) if client else line
    print(summary(proposals, lines, work, carried))
    if not lines and not (carried and carried.lines):
        print(f"Nothing new: {sidecar} is unchanged.")
        return 0
    backup = write_lines(sidecar, merge(existing, lines))
    print(f"Sidecar: {sidecar}" + (f" (previous file kept as {backup.name})" if backup else ""))
    return 0


def look_first_text(line: dict) -> str:
    """The first place a person should look, with what it changes in the DATS timeline ('yes' for a line with
    notes but nothing to point at)."""
    look = line.get("look_first")
    if not look:
        return "yes" if line.get("review") else ""
    item = look[0]
    what = f"{item['segment']} after {item['after']}" if item["at"] == "edge" else f"{item['segment']}'s boundaries"
    return f"{what} ({item['change_s']:+.2f} s)"


def summary(proposals: dict[int, Proposal], lines: dict[int, dict], report, carried) -> str:
    rows = [
        "| episode | line | by | segments L/R/O | low confidence | uncertain edges | DATS s (without them) "
        "| look first |"
    ]
    rows.append("|---|---|---|---|---|---|---|---|")
    fate = {i: "replaced" if i in report.replaced else "added" for i in report.todo}
    for index, p in sorted(proposals.items()):
        line = lines[index]
        per_arm = "/".join(str(sum(arm in s["arms"] for s in line["segments"])) for arm in ("L", "R", "O"))
        rows.append(
            f"| {index} | {fate[index]} | {line['proposed_by']} | {per_arm} | {p.low_confidence} | {p.uncertain} | "
            f"{p.makespan_s:.2f} ({p.makespan_without_uncertain_s:.2f}) | {look_first_text(line)} |"
        )
    flagged = sum(bool(line.get("review")) for line in lines.values())
    out = "\n".join(rows) + f"\n\n{len(lines)} episodes proposed, {flagged} flagged for review."
    if report.kept_proposed:
        out += f" Kept earlier proposals for {report.kept_proposed} (--overwrite-proposed replaces them)."
    if report.kept_reviewed:
        out += f" Reviewed lines left as they are: {report.kept_reviewed}."
    if carried is not None:
        out += (
            f"\nCarried over by fingerprint: {len(carried.same)} in place, moved {carried.moved or 'none'}, gone "
            f"(no longer in the dataset) {carried.gone or 'none'}, without fingerprint (not carried) "
            f"{carried.unfingerprinted or 'none'}; new episodes {carried.new or 'none'}."
        )
    return out
