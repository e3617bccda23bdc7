"""Writing retimed episodes into a new LeRobotDataset (the I/O around `construct`).

Every output frame takes each arm's streams from the raw frame `construct.retime_episode` chose: vector entries
and cameras by the arm map, observations by the nearest rule and actions by the latest rule. Vectors, image
cameras and re-encoded video cameras go through LeRobot's writer; copied video cameras (`video_copy`) have their
packets written beside it and are attached to the dataset once LeRobot's writer has finalized it.
"""

import dataclasses
import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lerobot.configs.video import RGBEncoderConfig
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.datasets.video_utils import decode_video_frames
from tqdm import tqdm

from .arm_map import BOOKKEEPING, LANGUAGE_DTYPE, FeatureArms
from .construct import ALL_STREAMS, Resampling, retime_episode
from .graph import EpisodeGraph
from .language import Clock, retime_language
from .language_columns import episode_language, write_language_columns
from .source import actions_fingerprint
from .vector_writer import VectorWriter
from .video_copy import (
    CameraFiles,
    CopySettings,
    SourceCamera,
    VideoCopyError,
    attach_cameras,
    camera_stats,
    decode_runs,
    encode_runs,
    episode_packets,
    probe_copy,
)
from .video_plan import plan_packets

logger = logging.getLogger(__name__)

# Per-frame features no timeline can carry: the teleoperation mode trace says which pair the operator drove at a
# raw time, which means nothing once the arms are moved apart. Always dropped, and said so.
NEVER_RETIMED = frozenset({"teleop.mode"})
DECODE_SPAN = 48  # frames decoded per call: bounds memory while reading a camera in output order
ENCODER_QUEUE = 64  # frames buffered per camera in LeRobot's streaming encoder


class RewriteError(Exception):
    """The rewrite cannot start; `problems` lists every reason and how to fix it."""

    def __init__(self, problems: list[str]):
        super().__init__("\n".join(problems))
        self.problems = problems


@dataclass(frozen=True)
class StreamPlan:
    """Which stream group fills each output feature: per entry for vectors, one per camera."""

    vectors: dict[str, list[str]]
    cameras: dict[str, str]
    dropped: list[str]


def plan_streams(features: dict[str, dict], arms: FeatureArms, *, timeline: str, drop: list[str]) -> StreamPlan:
    """Check the features against the timeline and `--drop-features`; raise RewriteError with every problem."""
    problems = [f"--drop-features: '{k}' is not a feature of the dataset" for k in drop if k not in features]
    dropped = sorted(set(drop) | (NEVER_RETIMED & set(features)))
    vectors, cameras = {}, {}
    unmapped: list[str] = []
    for key, groups in arms.vectors.items():
        if key in dropped:
            continue
        if timeline == "gap":
            vectors[key] = [ALL_STREAMS] * len(groups)
        elif None in groups:
            unmapped += [u for u in arms.unmapped if u == key or u.startswith(f"{key}[")]
        else:
            vectors[key] = list(groups)
    for key, group in arms.cameras.items():
        if key in dropped:
            continue
        if timeline == "gap":
            cameras[key] = ALL_STREAMS
        elif group is None:
            unmapped.append(key)
        else:
            cameras[key] = group
    if unmapped:
        keys = sorted({u.split("[")[0] for u in unmapped})
        problems.append(
            f"features that belong to no arm cannot be retimed: {', '.join(unmapped)}. Fix: map them to an arm "
            f"with --arm-map, or leave them out with --drop-features {','.join(keys)}"
        )
    if problems:
        raise RewriteError(problems)
    return StreamPlan(vectors, cameras, dropped)


@dataclass(frozen=True)
class VideoChoice:
    """How one video camera is written: its packets copied (`copy` set) or re-encoded, and why."""

    copy: CopySettings | None
    reason: str

    @property
    def mode(self) -> str:
        return "reencode" if self.copy is None else "copy"


def choose_video_modes(meta: LeRobotDatasetMetadata, plan: StreamPlan, mode: str) -> dict[str, VideoChoice]:
    """`--video-mode` for every retimed video camera. "auto" copies where the stream allows it and re-encodes
    where not; "copy" raises RewriteError naming every camera that cannot be copied."""
    choices, problems = {}, []
    for key in plan.cameras:
        if meta.features[key]["dtype"] != "video":
            continue
        if mode == "reencode":
            choices[key] = VideoChoice(None, "--video-mode reencode")
            continue
        try:
            choices[key] = VideoChoice(probe_copy(meta, key), "packets copied")
        except VideoCopyError as exc:
            choices[key] = VideoChoice(None, f"cannot copy: {exc}")
            problems.append(f"--video-mode copy: {exc}. Fix: use --video-mode auto (re-encodes it) or reencode")
    if mode == "copy" and problems:
        raise RewriteError(problems)
    return choices


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to rewrite: its graph, its placement on the output timeline and its output length."""

    source_index: int
    graph: EpisodeGraph
    starts: dict[str, int]
    num_out: int


def output_features(features: dict[str, dict], plan: StreamPlan) -> dict[str, dict]:
    """The source features minus dropped ones and LeRobot's bookkeeping; video encoder info is rewritten."""
    out = {}
    for key, spec in features.items():
        if key in BOOKKEEPING or key in plan.dropped or spec["dtype"] == LANGUAGE_DTYPE:  # language: added after
            continue
        out[key] = {k: v for k, v in spec.items() if k != "info"}
    return out


def source_encoder(features: dict[str, dict]) -> RGBEncoderConfig | None:
    """The first video's encoder settings, so the output is encoded the way the source was."""
    for spec in features.values():
        if spec.get("dtype") == "video":
            return RGBEncoderConfig.from_video_info(spec.get("info"))
    return None


def camera_frames(dataset: LeRobotDataset, episode: int, key: str, indices: np.ndarray) -> Iterator[np.ndarray]:
    """Frames (H, W, C uint8) of one camera of a raw episode, in the order `indices` asks for them, decoded a
    bounded span at a time with LeRobot's PyAV decoder."""
    fps = dataset.meta.fps
    path = dataset.root / dataset.meta.get_video_file_path(episode, key)
    origin = float(dataset.meta.episodes[episode][f"videos/{key}/from_timestamp"])
    begin = 0
    while begin < len(indices):
        end = begin + 1
        while (
            end < len(indices) and 0 <= indices[end] - indices[begin] < DECODE_SPAN and indices[end] >= indices[end - 1]
        ):
            end += 1
        wanted = np.unique(indices[begin:end])
        frames = decode_video_frames(
            path, [origin + int(i) / fps for i in wanted], dataset.tolerance_s, backend="pyav", return_uint8=True
        )
        lookup = {int(i): frames[n].permute(1, 2, 0).numpy() for n, i in enumerate(wanted)}
        for i in indices[begin:end]:
            yield lookup[int(i)]
        begin = end


def wait_for_encoder_room(dataset: LeRobotDataset) -> None:
    """LeRobot's streaming encoder drops a frame (with a warning only) when a camera's queue stays full for 0.1 s.
    An offline rewriter makes frames faster than they encode, so it waits for room instead; `verify_frame_counts`
    checks afterwards that every frame arrived."""
    encoder = getattr(getattr(dataset, "writer", None), "_streaming_encoder", None)
    queues = getattr(encoder, "_frame_queues", {})
    threads = getattr(encoder, "_threads", {})
    while any(q.full() and threads[k].is_alive() for k, q in queues.items()):
        time.sleep(0.002)


def retimed_vectors(
    src: LeRobotDataset, raw: dict[str, np.ndarray], job: EpisodeJob, plan: StreamPlan, groups: dict[str, Resampling]
) -> dict[str, np.ndarray]:
    """Every retimed vector feature (num_out, *shape): each entry from its group's raw frames, actions by the
    latest rule, everything else by the nearest."""
    arrays = {}
    for key, entry_groups in plan.vectors.items():
        rule = "latest" if key == "action" or key.startswith("action.") else "nearest"
        shape = tuple(src.meta.features[key]["shape"])
        values = raw[key].reshape(len(raw[key]), -1)
        result = np.empty((job.num_out, values.shape[1]), dtype=values.dtype)
        for group in set(entry_groups):
            cols = [i for i, g in enumerate(entry_groups) if g == group]
            result[:, cols] = values[getattr(groups[group], rule)][:, cols]
        arrays[key] = result.reshape(job.num_out, *shape).astype(src.meta.features[key]["dtype"])
    return arrays


def retimed_tasks(src: LeRobotDataset, raw: dict[str, np.ndarray], groups: dict[str, Resampling]) -> list[str]:
    """Each output frame's task: its first group's raw task."""
    task_of = {int(i): task for task, i in zip(src.meta.tasks.index, src.meta.tasks["task_index"], strict=True)}
    return [task_of[int(i)] for i in raw["task_index"][next(iter(groups.values())).nearest]]


def add_frames(
    out: LeRobotDataset,
    src: LeRobotDataset,
    raw: dict[str, np.ndarray],
    job: EpisodeJob,
    plan: StreamPlan,
    groups: dict[str, Resampling],
    progress: tqdm,
) -> dict[str, np.ndarray]:
    """Add one retimed episode to `out` through LeRobot's per-frame writer (its cameras decoded and re-encoded, or
    stored as images); returns its vectors."""
    arrays = retimed_vectors(src, raw, job, plan, groups)
    tasks = retimed_tasks(src, raw, groups)
    cameras = {}
    for key, group in plan.cameras.items():
        indices = groups[group].nearest
        if src.meta.features[key]["dtype"] == "video":
            cameras[key] = camera_frames(src, job.source_index, key, indices)
        else:
            cameras[key] = (raw[key][i] for i in indices)
    for k in range(job.num_out):
        frame = {key: values[k] for key, values in arrays.items()}
        frame.update({key: next(frames) for key, frames in cameras.items()})
        frame["task"] = tasks[k]
        wait_for_encoder_room(out)
        out.add_frame(frame)
        progress.update(1)
    out.save_episode()
    return arrays


def raw_episode(src: LeRobotDataset, episode: int, keys: list[str]) -> dict[str, np.ndarray]:
    """The per-frame columns of one raw episode as arrays (images as H, W, C uint8)."""
    row = src.meta.episodes[episode]
    rows = src.hf_dataset.select(range(int(row["dataset_from_index"]), int(row["dataset_to_index"])))
    columns = rows.with_format("numpy", columns=keys)[:]
    return {key: np.asarray(columns[key]) for key in keys}


@dataclass(frozen=True)
class PartSpec:
    """What every part of one rewrite shares: the source, the stream plan, the timeline and the video choices."""

    source_repo_id: str
    source_root: str
    plan: StreamPlan
    timeline: str
    arms: tuple[str, ...]
    video: dict[str, VideoChoice]


class CopiedCameras:
    """The copied video cameras of one part: source packets in, LeRobot v3 video files and their columns out."""

    def __init__(self, src: LeRobotDataset, spec: PartSpec, root: Path):
        self.src, self.root = src, root
        self.settings = {key: c.copy for key, c in spec.video.items() if c.copy is not None}
        self.groups = {key: spec.plan.cameras[key] for key in self.settings}
        self.sources = {key: SourceCamera(src.meta, key) for key in self.settings}
        self.source_stats = camera_stats(src.meta.root, list(self.settings)) if self.settings else {}
        self.files: dict[str, CameraFiles] = {}
        self.videos: list[dict] = []
        self.stats: list[dict] = []

    def add_episode(self, job: EpisodeJob, groups: dict[str, Resampling]) -> dict[str, dict]:
        """Write one episode of every copied camera; returns its packet counts per camera."""
        episode = job.source_index
        sources, plans, runs = {}, {}, {}
        for key, camera in self.sources.items():
            sources[key] = camera.episode(episode)
            plans[key] = plan_packets(groups[self.groups[key]].nearest, sources[key].keyframes)
            runs[key] = decode_runs(camera, episode, sources[key], plans[key], self.settings[key])
        encoded = dict(zip(runs, encode_runs(list(runs.values()), self.src.meta.fps), strict=True))
        columns, stats, counts = {}, {}, {}
        for key, camera in self.sources.items():
            if key not in self.files:
                self.files[key] = CameraFiles(self.root, key, self.src.meta)
            packets = episode_packets(sources[key], plans[key], runs[key], encoded[key])
            columns.update(self.files[key].add_episode(packets, camera.container(episode).streams.video[0]))
            stats[key] = self.source_stats[episode][key]
            counts[key] = {"mode": "copy", **plans[key].counts()}
        self.videos.append(columns)
        self.stats.append(stats)
        return counts

    def close(self) -> None:
        for files in self.files.values():
            files.close()
        for camera in self.sources.values():
            camera.close()

    def attach(self, order: list[str]) -> None:
        """Add the copied cameras to the dataset LeRobot's writer finalized at `root`."""
        if self.settings:
            specs = {key: self.src.meta.features[key] for key in self.settings}
            attach_cameras(self.root, specs, order, self.videos, self.stats)


def reencoded_counts(num_out: int) -> dict:
    return {"mode": "reencode", "copied": 0, "repeated": 0, "reencoded": num_out}


def open_writer(src: LeRobotDataset, features: dict[str, dict], plan: StreamPlan, root: Path):
    """LeRobot's per-frame writer where a camera must be encoded or stored as images; otherwise (every camera
    copied, or none) the `VectorWriter`, which writes each episode's arrays at once."""
    if not plan.cameras:
        return VectorWriter(root, src.meta.fps, features, src.meta.robot_type)
    return LeRobotDataset.create(
        "local/dats-part",
        src.meta.fps,
        features,
        root=root,
        robot_type=src.meta.robot_type,
        use_videos=any(src.meta.features[k]["dtype"] == "video" for k in plan.cameras),
        video_backend="pyav",
        rgb_encoder=source_encoder(src.meta.features),
        streaming_encoding=True,
        encoder_queue_maxsize=ENCODER_QUEUE,
    )


def write_part(spec: PartSpec, root: Path, jobs: list[EpisodeJob], show_progress: bool) -> list[dict]:
    """Write `jobs` in order into a new dataset at `root`, with LeRobot's language columns on the new clock.
    Returns per-episode records (write time, seams, video packet counts per camera, fingerprint of the written
    actions, what became of the language rows)."""
    src = LeRobotDataset(spec.source_repo_id, root=spec.source_root, video_backend="pyav")
    copied = CopiedCameras(src, spec, root)
    plan = dataclasses.replace(
        spec.plan, cameras={k: g for k, g in spec.plan.cameras.items() if k not in copied.settings}
    )
    features = output_features(src.meta.features, plan)
    out = open_writer(src, {k: v for k, v in features.items() if k not in copied.settings}, plan, root)
    reencoded = [k for k in plan.cameras if src.meta.features[k]["dtype"] == "video"]
    stored = ["task_index", *plan.vectors, *(c for c in plan.cameras if src.meta.features[c]["dtype"] == "image")]
    records, languages = [], []
    camera_arms = {key: arm for key, arm in spec.plan.cameras.items() if arm != ALL_STREAMS}
    total = sum(j.num_out for j in jobs)
    progress = tqdm(total=total, unit="frame", desc=f"writing {root.name}", disable=not show_progress)
    try:
        for number, job in enumerate(jobs, start=1):
            progress.set_postfix_str(f"episode {number}/{len(jobs)}")
            began = time.perf_counter()
            raw = raw_episode(src, job.source_index, stored)
            raw_len = int(src.meta.episodes[job.source_index]["length"])
            groups = retime_episode(
                job.graph,
                job.starts,
                timeline=spec.timeline,
                arms=spec.arms,
                fps=src.meta.fps,
                raw_len=raw_len,
                num_out=job.num_out,
            )
            video = copied.add_episode(job, groups)
            video.update({k: reencoded_counts(job.num_out) for k in reencoded})
            if isinstance(out, VectorWriter):
                arrays = retimed_vectors(src, raw, job, plan, groups)
                out.add_episode(arrays, retimed_tasks(src, raw, groups))
                progress.update(job.num_out)
            else:
                arrays = add_frames(out, src, raw, job, plan, groups, progress)
            actions = arrays.get("action", np.zeros((job.num_out, 0), dtype=np.float32))
            clock = Clock(job.graph, job.starts, src.meta.fps, job.num_out)
            languages.append(retime_language(clock, spec.arms, *episode_language(src, job.source_index), camera_arms))
            records.append(
                {
                    "source_episode_index": job.source_index,
                    "write_time_s": time.perf_counter() - began,
                    "seams": {g: r.seams for g, r in groups.items()},
                    "video": video,
                    "fingerprint": actions_fingerprint(actions),
                    "language": languages[-1].counts(),
                }
            )
    except BaseException:
        if isinstance(out, LeRobotDataset):
            out.clear_episode_buffer()  # stops the encoder threads of the unfinished episode
        raise
    finally:
        progress.close()
        copied.close()
        out.finalize()  # also on failure: nothing may write into the folder after it is removed
    copied.attach(list(src.meta.features))
    write_language_columns(root, languages, src.meta.info.tools)
    if reencoded:
        verify_frame_counts(root)
    return records


def verify_frame_counts(root: Path) -> None:
    """Every camera of every written episode holds exactly the episode's number of frames."""
    meta = LeRobotDatasetMetadata("local/verify", root=root)
    lost = []
    for row in meta.episodes:
        for key in meta.video_keys:
            frames = round((row[f"videos/{key}/to_timestamp"] - row[f"videos/{key}/from_timestamp"]) * meta.fps)
            if frames != row["length"]:
                lost.append(f"episode {row['episode_index']} {key}: {frames} frames, expected {row['length']}")
    if lost:
        raise RuntimeError("video frames were lost while encoding: " + "; ".join(lost))
