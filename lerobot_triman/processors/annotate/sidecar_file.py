"""The sidecar as a file of lines a person may have reviewed: read, merge proposals in, carry over, write safely.

A reviewed line (status "reviewed", or no status as in hand-written v1 files) is never changed: it is copied as
the exact text it was. A proposed line is replaced only when asked (`overwrite_proposed`). Writing is atomic (a
temporary file renamed into place) and the previous file is kept beside it as a timestamped backup.
"""

import json
import shutil
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_triman.files import write_text_atomic


class SidecarFileError(ValueError):
    """An existing sidecar that cannot be merged into safely; the message names the line."""


@dataclass(frozen=True)
class Line:
    text: str  # exactly as it was in the file, without the newline
    episode_index: int
    status: str
    fingerprint: Mapping[str, object] | None


def read_lines(path: Path) -> dict[int, Line]:
    """The file's lines by episode index (none if it does not exist). Every line must be a JSON object with an
    integer episode_index, once: anything else is refused, so nothing a person wrote can be lost by a merge."""
    if not path.is_file():
        return {}
    lines: dict[int, Line] = {}
    problems = []
    for number, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not text.strip():
            continue
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            problems.append(f"{path}:{number}: not valid JSON ({exc.msg})")
            continue
        index = obj.get("episode_index") if isinstance(obj, dict) else None
        if not isinstance(index, int) or isinstance(index, bool):
            problems.append(f"{path}:{number}: no integer 'episode_index'")
        elif index in lines:
            problems.append(f"{path}:{number}: episode {index} is annotated twice")
        else:
            lines[index] = Line(text, index, obj.get("status", "reviewed"), obj.get("fingerprint"))
    if problems:
        raise SidecarFileError(
            "; ".join(problems) + ". Fix these lines first (lerobot-dats validates the whole file); nothing was written"
        )
    return lines


@dataclass
class Plan:
    """Which selected episodes get a new proposal, and which keep their line, by episode index."""

    todo: list[int] = field(default_factory=list)
    kept_reviewed: list[int] = field(default_factory=list)
    kept_proposed: list[int] = field(default_factory=list)
    replaced: list[int] = field(default_factory=list)


def plan(existing: Mapping[int, Line], episodes: list[int], *, overwrite_proposed: bool) -> Plan:
    """Reviewed lines are kept; proposed ones are replaced only with `overwrite_proposed`; the rest is to do."""
    out = Plan()
    for index in episodes:
        old = existing.get(index)
        if old is not None and old.status != "proposed":
            out.kept_reviewed.append(index)
        elif old is not None and not overwrite_proposed:
            out.kept_proposed.append(index)
        else:
            out.todo.append(index)
            if old is not None:
                out.replaced.append(index)
    return out


def merge(existing: Mapping[int, Line], proposed: Mapping[int, dict]) -> dict[int, Line]:
    """The existing lines with `proposed` added or replacing proposed lines; a reviewed line is never replaced."""
    out = dict(existing)
    for index, line in proposed.items():
        if index in existing and existing[index].status != "proposed":
            raise ValueError(f"episode {index}: refusing to replace a reviewed line")
        out[index] = Line(json.dumps(line), index, line.get("status", "reviewed"), line.get("fingerprint"))
    return out


@dataclass
class Carry:
    """Lines carried from a sidecar of the dataset before an edit, by the fingerprint of their episode."""

    lines: dict[int, Line] = field(default_factory=dict)  # new episode index -> line (renumbered)
    same: list[int] = field(default_factory=list)
    moved: list[tuple[int, int]] = field(default_factory=list)  # (old index, new index)
    gone: list[int] = field(default_factory=list)  # old indices whose episode is not in the dataset any more
    unfingerprinted: list[int] = field(default_factory=list)  # old lines without a fingerprint: cannot be matched
    new: list[int] = field(default_factory=list)  # dataset episodes no carried line describes


def carry(old: Mapping[int, Line], episodes: Mapping[int, Mapping[str, object]]) -> Carry:
    """Match `old` lines to the dataset's `episodes` (index -> fingerprint) and renumber them."""
    by_print = {_key(fp): index for index, fp in episodes.items()}
    result = Carry()
    for old_index, line in sorted(old.items()):
        if not line.fingerprint:
            result.unfingerprinted.append(old_index)
            continue
        new_index = by_print.get(_key(line.fingerprint))
        if new_index is None:
            result.gone.append(old_index)
            continue
        obj = json.loads(line.text)
        obj["episode_index"] = new_index
        text = line.text if new_index == old_index else json.dumps(obj)
        result.lines[new_index] = Line(text, new_index, line.status, line.fingerprint)
        (result.same.append(old_index) if new_index == old_index else result.moved.append((old_index, new_index)))
    result.new = sorted(set(episodes) - set(result.lines))
    return result


def _key(fingerprint: Mapping[str, object]) -> tuple:
    return fingerprint.get("num_samples"), fingerprint.get("action_sha256")


def write_lines(path: Path, lines: Mapping[int, Line]) -> Path | None:
    """Write the lines in episode order, atomically; returns the backup of the previous file, if there was one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    backup = None
    if path.is_file():
        stamp, n = time.strftime("%Y%m%dT%H%M%S"), 1
        backup = path.with_name(f"{path.name}.{stamp}.bak")
        while backup.exists():
            n += 1
            backup = path.with_name(f"{path.name}.{stamp}-{n}.bak")
        shutil.copy2(path, backup)
    write_text_atomic(path, "".join(lines[i].text + "\n" for i in sorted(lines)))
    return backup
