"""Reading a LeRobotDataset and its annotation sidecar for DATS (the I/O around the pure core)."""

import hashlib
from dataclasses import dataclass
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
    parse_sidecar,
)

SIDECAR_RELPATH = Path("meta/dats/annotations.jsonl")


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
        dataset = LeRobotDataset(source.meta.repo_id, root=source.meta.root, episodes=None, download_videos=False)
        for ann in fingerprinted:
            if problem := fingerprint_problem(ann, episode_fingerprint(dataset, ann.graph.episode_index), str(path)):
                problems.append(problem)
    return episodes, sorted(problems, key=lambda p: (p.line or 0, p.severity != "error"))


def episode_fingerprint(dataset: LeRobotDataset, episode_index: int) -> dict[str, object]:
    """`num_samples` and the SHA-256 of the episode's actions as little-endian float32 (row-major)."""
    row = dataset.meta.episodes[episode_index]
    actions = dataset.hf_dataset.with_format("numpy")[int(row["dataset_from_index"]) : int(row["dataset_to_index"])][
        "action"
    ]
    return actions_fingerprint(np.asarray(actions))


def actions_fingerprint(actions: np.ndarray) -> dict[str, object]:
    data = np.ascontiguousarray(actions, dtype="<f4")
    return {"num_samples": int(data.shape[0]), "action_sha256": hashlib.sha256(data.tobytes()).hexdigest()}
