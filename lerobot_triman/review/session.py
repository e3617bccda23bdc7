"""What the review editor does to a dataset and its sidecar, without HTTP: read, check, preview, save.

Viewing never writes. Every write (save an episode, apply a template) names the sidecar version it was based on,
the SHA-256 of the file's bytes as read ("absent" when there is none); if the file changed since (another tab, an
editor, lerobot-dats-annotate), the write is refused with `Conflict` and nothing is written. Writes go through
`sidecar_file.write_lines`: atomic, the previous file kept as a timestamped backup. The dataset's data and videos
are only ever read.
"""

import dataclasses
import hashlib
import json
import re
import threading
from pathlib import Path

from lerobot.datasets.language import LANGUAGE_PERSISTENT

from lerobot_triman.files import write_text_atomic
from lerobot_triman.processors.annotate.propose import EpisodeData, Settings, propose
from lerobot_triman.processors.annotate.recordings import read_episodes
from lerobot_triman.processors.annotate.sidecar_file import Line, plan, read_lines, write_lines
from lerobot_triman.processors.annotate.subtask_labels import subtask_spans
from lerobot_triman.processors.annotate.templates import parse_template, template_from_episode, template_json
from lerobot_triman.processors.dats.annotations import (
    AnnotatedEpisode,
    Problem,
    check_against_dataset,
    errors,
    fingerprint_problem,
    parse_sidecar,
)
from lerobot_triman.processors.dats.arm_map import ArmMap
from lerobot_triman.processors.dats.audit import audit_episode
from lerobot_triman.processors.dats.language_columns import episode_language
from lerobot_triman.processors.dats.report import episode_record
from lerobot_triman.processors.dats.schedule import schedule
from lerobot_triman.processors.dats.source import TEMPLATES_RELPATH, Source, source_dataset

ABSENT = "absent"
TEMPLATE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class ReviewError(ValueError):
    """A request the editor cannot carry out; the message says why (HTTP 400/404)."""


class NotFound(ReviewError):
    pass


class Conflict(ReviewError):
    """The sidecar (or template) changed on disk since the client read it: nothing was written (HTTP 409)."""


@dataclasses.dataclass(frozen=True)
class Check:
    """An edited line's problems (lerobot-dats' messages) and, when it has no error, its DATS preview."""

    problems: list[Problem]
    preview: dict | None
    episode: AnnotatedEpisode | None  # the parsed line, when it has no error


class ReviewSession:
    """One dataset and its sidecar, as the editor sees them. Safe to call from several threads."""

    def __init__(
        self,
        source: Source,
        sidecar: Path,
        arm_map: ArmMap,
        *,
        horizon: int = 100,
        time_limit_s: float = 2.0,
    ):
        self.source, self.sidecar, self.arms = source, Path(sidecar), arm_map.arms
        self.root = Path(source.meta.root).resolve()
        self.horizon, self.time_limit_s = horizon, time_limit_s
        self.recordings: dict[int, EpisodeData] = {
            e.index: e for e in read_episodes(source, arm_map, sorted(source.facts))
        }
        self.subtasks = subtasks_by_episode(source)
        self._lock = threading.Lock()
        self._checks: dict[str, Check] = {}  # line text -> its check, for the episode list

    # Reading -----------------------------------------------------------------------------------------------

    def version(self) -> str:
        """SHA-256 of the sidecar's bytes, or "absent"."""
        return hashlib.sha256(self.sidecar.read_bytes()).hexdigest() if self.sidecar.is_file() else ABSENT

    def _lines(self) -> tuple[dict[int, Line], str]:
        data = self.sidecar.read_bytes() if self.sidecar.is_file() else None
        version = hashlib.sha256(data).hexdigest() if data is not None else ABSENT
        return (read_lines(self.sidecar) if data is not None else {}), version

    def episodes(self) -> dict:
        """Every dataset episode with its status (none / proposed / reviewed / invalid) and Raw / DATS seconds."""
        lines, version = self._lines()
        rows = []
        for index in sorted(self.source.facts):
            row = {"episode_index": index, "task": self.source.tasks[index], "status": "none"}
            row["raw_s"] = round(self.source.facts[index].duration_s, 3)
            row["dats_s"] = None
            if index in lines:
                line = lines[index]
                result = self._cached_check(index, line.text)
                row["status"] = "invalid" if errors(result.problems) else line.status
                row["dats_s"] = result.preview["durations_s"]["dats"] if result.preview else None
                row["review"] = bool(json.loads(line.text).get("review"))
            rows.append(row)
        return {"version": version, "episodes": rows}

    def episode(self, index: int) -> dict:
        """One episode for the editor: its line (or none), the checks, the preview, cameras, command traces and
        the dataset's LeRobot subtask rows as spans (none where it has no language columns)."""
        self._known(index)
        lines, version = self._lines()
        line = json.loads(lines[index].text) if index in lines else None
        result = self.check(index, line) if line is not None else None
        recording = self.recordings[index]
        return {
            "episode_index": index,
            "task": self.source.tasks[index],
            "fps": self.source.fps,
            "num_samples": self.source.facts[index].num_samples,
            "arms": list(self.arms),
            "version": version,
            "line": line,
            "problems": [] if result is None else [problem_json(p) for p in result.problems],
            "preview": None if result is None else result.preview,
            "videos": self.videos(index),
            "subtasks": self.subtasks.get(index, []),
            "traces": {
                arm: {"values": stream.command.T.round(3).tolist(), "gripper": stream.is_gripper.tolist()}
                for arm, stream in recording.arms.items()
            },
        }

    def videos(self, index: int) -> list[dict]:
        """Per camera: the file (relative to the dataset root) and the episode's span in it, in seconds."""
        meta, row = self.source.meta, self.source.meta.episodes[index]
        out = []
        for key in meta.video_keys:
            out.append(
                {
                    "key": key,
                    "path": Path(meta.get_video_file_path(index, key)).as_posix(),
                    "from_s": float(row[f"videos/{key}/from_timestamp"]),
                    "to_s": float(row[f"videos/{key}/to_timestamp"]),
                }
            )
        return out

    def media_path(self, relative: str) -> Path:
        """A file under the dataset's videos/ folder; NotFound for anything else (no escaping the dataset)."""
        videos = self.root / "videos"
        path = (self.root / relative).resolve()
        if not path.is_relative_to(videos) or not path.is_file():
            raise NotFound(f"no video file '{relative}' in this dataset")
        return path

    # Checking ----------------------------------------------------------------------------------------------

    def check(self, index: int, line: object) -> Check:
        """Validate an edited line as lerobot-dats would (located at the line the file would give it) and, if
        it has no error, schedule and audit it."""
        self._known(index)
        if not isinstance(line, dict):
            raise ReviewError("'line' must be a sidecar line (a JSON object)")
        if line.get("episode_index") != index:
            raise ReviewError(f"the line's episode_index must be {index}")
        lines, _ = self._lines()
        number = sorted({*lines, index}).index(index) + 1
        parsed, problems = parse_sidecar([json.dumps(line)], str(self.sidecar), self.arms)
        problems = [dataclasses.replace(p, line=number) for p in problems]
        annotated = [dataclasses.replace(a, line=number) for a in parsed]
        problems += check_against_dataset(annotated, self.source.facts, str(self.sidecar))
        for ann in annotated:
            if problem := fingerprint_problem(ann, self.recordings[index].fingerprint, str(self.sidecar)):
                problems.append(problem)
        if errors(problems) or not annotated:
            return Check(problems, None, None)
        return Check(problems, self.preview(annotated[0]), annotated[0])

    def preview(self, ann: AnnotatedEpisode) -> dict:
        """Raw / Gap / DATS of one valid graph: lerobot-dats' per-episode report record."""
        index = ann.graph.episode_index
        audit = audit_episode(
            ann.graph,
            schedule(ann.graph, time_limit_s=self.time_limit_s, num_workers=1),
            task=self.source.tasks[index],
            fps=self.source.fps,
            recorded_samples=self.source.facts[index].num_samples,
            horizon=self.horizon,
        )
        return episode_record(audit)

    def _cached_check(self, index: int, text: str) -> Check:
        if text not in self._checks:
            self._checks[text] = self.check(index, json.loads(text))  # read_lines has checked it is JSON
        return self._checks[text]

    # Writing -----------------------------------------------------------------------------------------------

    def save(self, index: int, line: object, version: str) -> dict:
        """Write the episode's line as reviewed, if it has no error and the sidecar is still `version`."""
        result = self.check(index, line)
        if errs := errors(result.problems):
            raise ReviewError(f"not saved: {len(errs)} error(s); first: {errs[0]}")
        record = {**line, "status": "reviewed"}
        record.pop("review", None)  # the notes were for the reviewer, who has now looked
        record.pop("look_first", None)
        with self._lock:
            lines = self._unchanged(version)
            lines[index] = Line(json.dumps(record), index, "reviewed", record.get("fingerprint"))
            backup = write_lines(self.sidecar, lines)
        return {"version": self.version(), "line": record, "backup": backup.name if backup else None}

    def save_template(self, index: int, line: object, name: str, overwrite: bool = False) -> dict:
        """Write `meta/dats/templates/<name>.json` from a valid line, for the episodes of its task."""
        path = self._template_path(name)
        result = self.check(index, line)
        if result.episode is None:
            raise ReviewError("fix the episode's errors before making a template of it")
        if path.exists() and not overwrite:
            raise Conflict(f"template {path.name} exists; choose another name or overwrite it")
        template = template_json(template_from_episode(result.episode.graph, self.source.tasks[index]))
        write_text_atomic(path, json.dumps(template, indent=2) + "\n")
        return {"path": path.relative_to(self.root).as_posix(), "template": template}

    def apply_template(self, name: str, version: str) -> dict:
        """Propose every unreviewed episode of the template's task (every one, if it names none) from the template:
        matched episodes get a template proposal, the others a line flagged with why. Reviewed lines stay."""
        path = self._template_path(name)
        if not path.is_file():
            raise NotFound(f"no template '{name}' in {TEMPLATES_RELPATH}")
        try:
            template = parse_template(json.loads(path.read_text(encoding="utf-8")), str(path), self.arms)
        except json.JSONDecodeError as exc:
            raise ReviewError(f"{path}: not valid JSON ({exc.msg})") from exc
        with self._lock:
            lines = self._unchanged(version)
            episodes = [i for i in sorted(self.source.facts) if template.task in (None, self.source.tasks[i])]
            work = plan(lines, episodes, overwrite_proposed=True)
            matched, flagged = [], []
            for index in work.todo:
                proposal = propose(self.recordings[index], Settings(), template)
                (matched if proposal.matched else flagged).append(index)
                lines[index] = Line(json.dumps(proposal.line), index, "proposed", proposal.line.get("fingerprint"))
            backup = write_lines(self.sidecar, lines) if work.todo else None
        return {
            "version": self.version(),
            "matched": matched,
            "flagged": flagged,
            "kept_reviewed": work.kept_reviewed,
            "backup": backup.name if backup else None,
        }

    def _unchanged(self, version: str) -> dict[int, Line]:
        lines, current = self._lines()
        if version != current:
            raise Conflict(
                f"{self.sidecar} changed since this page read it (another tab or program wrote it); nothing was "
                "written. Reload the episode to see the file as it is now, then redo the edit"
            )
        return lines

    def _template_path(self, name: object) -> Path:
        if not isinstance(name, str) or not TEMPLATE_NAME.fullmatch(name) or ".." in name:
            raise ReviewError(f"template name {name!r}: use letters, digits, '_', '-' or '.' (at most 64)")
        return self.root / TEMPLATES_RELPATH / f"{name.removesuffix('.json')}.json"

    def templates(self) -> list[str]:
        """The dataset's template names (meta/dats/templates/*.json)."""
        folder = self.root / TEMPLATES_RELPATH
        return sorted(p.stem for p in folder.glob("*.json")) if folder.is_dir() else []

    def _known(self, index: int) -> None:
        if index not in self.source.facts:
            raise NotFound(f"episode {index} is not in the dataset ({len(self.source.facts)} episodes)")


def problem_json(problem: Problem) -> dict:
    return {**dataclasses.asdict(problem), "text": str(problem)}


def subtasks_by_episode(source: Source) -> dict[int, list[dict]]:
    """Each episode's LeRobot subtask spans (`subtask_spans`), where the dataset has language columns."""
    if LANGUAGE_PERSISTENT not in source.meta.features:
        return {}
    dataset = source_dataset(source)
    return {i: subtask_spans(episode_language(dataset, i)[0], facts.duration_s) for i, facts in source.facts.items()}
