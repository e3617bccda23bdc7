"""Reading a LeRobotDataset and its annotation sidecar for DATS (the I/O around the pure core)."""

import hashlib
import json
from dataclasses import dataclass
from itertools import chain
from pathlib import Path

import numpy as np
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from .annotations import (
    AnnotatedEpisode,
    EpisodeFacts,
    Problem,
    check_against_dataset,
    fingerprint_problem,
    idle_arm_problem,
    parse_sidecar,
)
from .arm_map import FeatureArms, entry_names

SIDECAR_RELPATH = Path("meta/dats/annotations.jsonl")
TEMPLATES_RELPATH = Path("meta/dats/templates")  # task templates of lerobot-dats-annotate, one JSON file per task


class SourceError(Exception):
    """The dataset or sidecar cannot be read; the message says what to do."""


@dataclass(frozen=True)
class Source:
    meta: LeRobotDatasetMetadata
    facts: dict[int, EpisodeFacts]
    tasks: dict[int, str]  # episode index -> its task string(s), joined with " | "

    @property
    def fps(self) -> int:
        return int(self.meta.fps)


def open_source(repo_id: str, root: str | Path | None) -> Source:
    """Load a dataset's metadata: from `root`, else the way LeRobot resolves a repo id (local cache, then Hub)."""
    if root is not None and not (Path(root) / "meta" / "info.json").is_file():
        raise SourceError(f"{root} is not a LeRobotDataset root (no meta/info.json): check --root")
    try:
        meta = LeRobotDatasetMetadata(repo_id, root=root)
    except Exception as exc:  # LeRobot raises several types for a missing or unreachable dataset
        raise SourceError(f"cannot load dataset '{repo_id}': {exc}. Give --root DIR for a local dataset") from exc
    facts, tasks = {}, {}
    for row in meta.episodes or []:
        index = int(row["episode_index"])
        facts[index] = EpisodeFacts(num_samples=int(row["length"]), fps=int(meta.fps))
        tasks[index] = " | ".join(row["tasks"])
    return Source(meta, facts, tasks)


def default_sidecar(source: Source) -> Path:
    return Path(source.meta.root) / SIDECAR_RELPATH


def read_annotations(path: Path, source: Source, arms: tuple[str, ...]) -> tuple[list[AnnotatedEpisode], list[Problem]]:
    """Parse and validate a sidecar against the dataset: every problem at once, errors and warnings."""
    if not path.is_file():
        raise SourceError(
            f"no annotation sidecar at {path}: write one (format in the README) or give --annotations FILE"
        )
    with path.open(encoding="utf-8") as f:
        episodes, problems = parse_sidecar(f, str(path), arms)
    problems += check_against_dataset(episodes, source.facts, str(path))
    fingerprinted = [a for a in episodes if a.graph.fingerprint and a.graph.episode_index in source.facts]
    if fingerprinted:
        dataset = source_dataset(source)
        for ann in fingerprinted:
            if problem := fingerprint_problem(ann, episode_fingerprint(dataset, ann.graph.episode_index), str(path)):
                problems.append(problem)
    return episodes, sorted(problems, key=lambda p: (p.line or 0, p.severity != "error"))


def episode_fingerprint(dataset: LeRobotDataset, episode_index: int) -> dict[str, object]:
    """`num_samples` and the SHA-256 of the episode's actions as little-endian float32 (row-major)."""
    return actions_fingerprint(np.asarray(episode_rows(dataset, episode_index)["action"]))


def source_dataset(source: Source) -> LeRobotDataset:
    """The dataset's per-frame columns, videos not downloaded; PyAV decodes, as everywhere in lerobot-dats."""
    return LeRobotDataset(
        source.meta.repo_id, root=source.meta.root, episodes=None, download_videos=False, video_backend="pyav"
    )


def episode_rows(dataset: LeRobotDataset, episode_index: int) -> dict[str, np.ndarray]:
    """The episode's per-frame columns (not its videos), as NumPy arrays."""
    row = dataset.meta.episodes[episode_index]
    return dataset.hf_dataset.with_format("numpy")[int(row["dataset_from_index"]) : int(row["dataset_to_index"])]


def actions_fingerprint(actions: np.ndarray) -> dict[str, object]:
    data = np.ascontiguousarray(actions, dtype="<f4")
    return {"num_samples": int(data.shape[0]), "action_sha256": hashlib.sha256(data.tobytes()).hexdigest()}


def append_sidecar_line(root: str | Path, line: dict, actions: np.ndarray) -> None:
    """Append an episode's annotation line, with the fingerprint of its actions, to the dataset's sidecar."""
    path = Path(root) / SIDECAR_RELPATH
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", encoding="utf-8") as f:
        f.write(json.dumps({**line, "fingerprint": actions_fingerprint(actions)}) + "\n")


def idle_arm_warnings(
    source: Source, annotated: list[AnnotatedEpisode], arms: FeatureArms, sidecar: str
) -> list[Problem]:
    """`idle_arm_problem` for every episode and arm with recorded streams but no segment in it, with how far the
    arm's vector entries moved from the episode's first frame (the largest |x_k - x_0|)."""
    with_streams = dict.fromkeys(a for a in (*arms.cameras.values(), *chain(*arms.vectors.values())) if a)
    idle = [(ann, [a for a in with_streams if all(a not in s.arms for s in ann.graph.segments)]) for ann in annotated]
    if not any(idle_arms for _, idle_arms in idle):
        return []
    dataset = source_dataset(source)
    problems = []
    for ann, idle_arms in idle:
        rows = episode_rows(dataset, ann.graph.episode_index)
        for arm in idle_arms:
            reach: dict[str, float] = {}
            for key, groups in arms.vectors.items():
                if arm in groups:
                    values = np.asarray(rows[key], dtype=np.float64).reshape(len(rows[key]), -1)
                    far = np.abs(values - values[:1]).max(axis=0)
                    names = entry_names(source.meta.features[key]) or [str(i) for i in range(len(groups))]
                    reach |= {f"{key}[{names[i]}]": float(far[i]) for i, g in enumerate(groups) if g == arm}
            moved = max(reach.items(), key=lambda item: item[1], default=None)
            problems.append(idle_arm_problem(ann, arm, moved, sidecar))
    return problems
