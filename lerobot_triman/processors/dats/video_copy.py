"""Copying a camera's compressed packets into a retimed dataset instead of re-encoding them (PyAV).

`video_plan.plan_packets` says which packet shows each output frame; this module reads the source packets, makes
the re-encoded ones (decoded from the source, encoded with the source's codec and settings, keyframe first) and
writes LeRobot v3 video files: `videos/<key>/chunk-XXX/file-YYY.mp4`, a new file once the next episode would pass
the dataset's size limit, frame k of a file at exactly k / fps, `from_timestamp`/`to_timestamp` from frame counts.
Re-encoded packets must share the source track: the encoder's sequence header (extradata) must equal the source's.
"""

import dataclasses
import io
import itertools
import logging
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from lerobot.configs.video import RGBEncoderConfig
from lerobot.datasets.compute_stats import aggregate_stats
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.datasets.io_utils import load_info, load_stats, write_info, write_stats
from lerobot.datasets.utils import DEFAULT_VIDEO_PATH, update_chunk_file_indices
from lerobot.utils.utils import flatten_dict

from .video_plan import COPIED, PacketPlan

NEAR_LOSSLESS_CRF = 4  # tried first for re-encoded frames; the source's crf where that changes the sequence header
PROBE_PACKETS = 64  # packets read from a camera's first file to check decode order and the time base
FORCED_IDR = {"libx264": {"forced-idr": "1"}, "h264": {"forced-idr": "1"}}  # forced keyframes are IDR frames


class VideoCopyError(Exception):
    """A camera's packets cannot be copied into the output; the message says why."""


@dataclass(frozen=True)
class EpisodePackets:
    """One source episode of one camera: its packets in presentation order and which are keyframes."""

    packets: list[av.Packet]  # as demuxed: their data is copied only for the frames an output shows
    keyframes: np.ndarray  # bool (length,)


@dataclass(frozen=True)
class CopySettings:
    """How a camera is copied: the encoder for its re-encoded frames (None if the stream is all keyframes)."""

    encoder: RGBEncoderConfig | None


class SourceCamera:
    """The packets of one camera of a source dataset, read episode by episode. One file is open at a time (the
    current episode's): an open MP4 holds its whole packet index in memory, and a large dataset has thousands."""

    def __init__(self, meta: LeRobotDatasetMetadata, key: str):
        self.meta, self.key = meta, key
        self._path: Path | None = None
        self._open: av.container.InputContainer | None = None

    def container(self, episode: int) -> av.container.InputContainer:
        path = self.meta.root / self.meta.get_video_file_path(episode, self.key)
        if path != self._path:
            self.close()
            self._path, self._open = path, av.open(str(path))
        return self._open

    def episode(self, episode: int) -> EpisodePackets:
        """Packets of frames 0..length-1 of `episode`, found by their timestamps (from_timestamp + i / fps)."""
        container = self.container(episode)
        stream = container.streams.video[0]
        row = self.meta.episodes[episode]
        length, tick = int(row["length"]), float(stream.time_base)
        origin, frame_ticks = float(row[f"videos/{self.key}/from_timestamp"]) / tick, 1 / (self.meta.fps * tick)
        container.seek(int(origin), stream=stream, backward=True)
        packets: list[av.Packet | None] = [None] * length
        keyframes = np.zeros(length, dtype=bool)
        for packet in container.demux(stream):
            if packet.pts is None:
                continue
            index = round((packet.pts - origin) / frame_ticks)
            if index >= length:
                break
            if index >= 0:
                packets[index], keyframes[index] = packet, packet.is_keyframe
        if missing := [i for i, p in enumerate(packets) if p is None]:
            raise VideoCopyError(
                f"{self.key}, episode {episode}: no packet at frame(s) {missing[:5]} (timestamps not on k / fps)"
            )
        return EpisodePackets(packets, keyframes)

    def close(self) -> None:
        if self._open is not None:
            self._open.close()
        self._path = self._open = None


def _encode(frames: list[av.VideoFrame], config: RGBEncoderConfig, fps: int, keys: set[int]):
    """Encode `frames` into an in-memory MP4 (so packets take the track's format, e.g. length-prefixed H.264),
    forcing a keyframe at every index in `keys`. Returns the packets and the track's extradata."""
    logging.getLogger("libav").setLevel(logging.WARNING)  # encoders log their settings at INFO
    buffer = io.BytesIO()
    options = {**config.get_codec_options(as_strings=True), **FORCED_IDR.get(config.vcodec, {})}
    with av.open(buffer, "w", format="mp4") as out:
        stream = out.add_stream(config.vcodec, rate=fps, options=options)
        stream.width, stream.height, stream.pix_fmt = frames[0].width, frames[0].height, config.pix_fmt
        for i, frame in enumerate(frames):
            frame.pts, frame.time_base = i, Fraction(1, fps)
            frame.pict_type = av.video.frame.PictureType.I if i in keys else av.video.frame.PictureType.NONE
            out.mux(stream.encode(frame))
        out.mux(stream.encode())
    buffer.seek(0)
    with av.open(buffer) as encoded:
        stream = encoded.streams.video[0]
        packets = [(bytes(p), p.is_keyframe) for p in encoded.demux(stream) if p.size]
        return packets, stream.codec_context.extradata


def _decode(stream: av.video.stream.VideoStream, packets: list[av.Packet]) -> list[av.VideoFrame]:
    decoder = av.CodecContext.create(stream.codec_context.codec.name, "r")
    decoder.extradata = stream.codec_context.extradata
    frames = [f for p in packets for f in decoder.decode(p)]
    return frames + list(decoder.decode(None))


def probe_copy(meta: LeRobotDatasetMetadata, key: str) -> CopySettings:
    """Check that `key`'s packets can be copied and re-encoded ones share its track; raise VideoCopyError saying
    why not. Reads the camera's first file: decode order, time base, keyframes, a trial encode of one frame."""
    path = meta.root / meta.get_video_file_path(0, key)
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frame_step = 1 / (Fraction(meta.fps) * stream.time_base)
        if frame_step.denominator != 1:
            raise VideoCopyError(f"{key}: its time base {stream.time_base} cannot hold every k / {meta.fps} s")
        head = [p for _, p in zip(range(PROBE_PACKETS), container.demux(stream), strict=False) if p.pts is not None]
        pts = [p.pts for p in head]
        if any(b <= a for a, b in itertools.pairwise(pts)):
            raise VideoCopyError(f"{key}: frames are stored out of presentation order (B-frames)")
        if all(p.is_keyframe for p in head):
            return CopySettings(None)
        first = next(p for p in head if p.is_keyframe)
        sample = _decode(stream, [first])[0]
        source = RGBEncoderConfig.from_video_info(meta.features[key].get("info"))
        for config in (dataclasses.replace(source, crf=NEAR_LOSSLESS_CRF), source):
            try:
                _, extradata = _encode([sample], config, meta.fps, {0})
            except (av.FFmpegError, ValueError) as exc:
                raise VideoCopyError(f"{key}: its codec cannot be re-encoded here ({config.vcodec}: {exc})") from exc
            if extradata == stream.codec_context.extradata:
                return CopySettings(config)
    raise VideoCopyError(
        f"{key}: frames re-encoded with {source.vcodec} would need another sequence header than the source's"
    )


@dataclass(frozen=True)
class Runs:
    """The frames one camera-episode re-encodes (its plan's runs, decoded) and the track they must fit."""

    name: str  # "camera, episode N", for messages
    frames: list[av.VideoFrame]
    starts: list[int]  # where each run begins in `frames`: a forced keyframe
    encoder: RGBEncoderConfig | None
    extradata: bytes | None


def decode_runs(camera: SourceCamera, episode: int, source: EpisodePackets, plan: PacketPlan, settings: CopySettings):
    """Each run of `plan`, decoded from the source keyframe before it."""
    name = f"{camera.key}, episode {episode}"
    stream = camera.container(episode).streams.video[0]
    if plan.runs and settings.encoder is None:
        raise VideoCopyError(f"{name}: a non-key frame but no encoder was probed")
    frames, starts = [], []
    for run in plan.runs:
        key = int(np.flatnonzero(source.keyframes[: run[0] + 1])[-1])
        starts.append(len(frames))
        frames += _decode(stream, source.packets[key : run[-1] + 1])[run[0] - key :]
    return Runs(name, frames, starts, settings.encoder, stream.codec_context.extradata)


def encode_runs(runs: list[Runs], fps: int) -> list[list[tuple[bytes, bool]]]:
    """The (packet, keyframe) of every frame of each `Runs`. Cameras whose tracks share the encoder settings, the
    frame size and the sequence header are encoded in one session (starting an encoder costs more than encoding a
    frame): every run starts with a keyframe, so no packet refers to a frame of another run."""
    sessions: list[tuple[tuple, list[int]]] = []  # (encoder, extradata, width, height), members
    for i, r in enumerate(runs):
        if r.frames:
            track = (r.encoder, r.extradata, r.frames[0].width, r.frames[0].height)
            members = next((m for t, m in sessions if t == track), None)
            if members is None:
                sessions.append((track, members := []))
            members.append(i)
    encoded: list[list[tuple[bytes, bool]]] = [[] for _ in runs]
    for (encoder, extradata, *_), members in sessions:
        frames, keys, offsets = [], set(), []
        for i in members:
            offsets.append(len(frames))
            keys.update(len(frames) + s for s in runs[i].starts)
            frames += runs[i].frames
        packets, header = _encode(frames, encoder, fps, keys)
        names = ", ".join(runs[i].name for i in members)
        if header != extradata or len(packets) != len(frames):
            raise VideoCopyError(f"{names}: re-encoded frames do not fit the source track")
        if not all(packets[k][1] for k in keys):
            raise VideoCopyError(f"{names}: the encoder ignored a forced keyframe")
        for i, offset in zip(members, offsets, strict=True):
            encoded[i] = packets[offset : offset + len(runs[i].frames)]
    return encoded


def episode_packets(
    source: EpisodePackets, plan: PacketPlan, runs: Runs, encoded: list[tuple[bytes, bool]]
) -> list[tuple[bytes, bool]]:
    """The (packet, keyframe) of every output frame: the source's where the plan copies, else the re-encoded one."""
    out = []
    for s, run, position in zip(plan.source.tolist(), plan.run.tolist(), plan.position.tolist(), strict=True):
        if run == COPIED:
            out.append((bytes(source.packets[s]), bool(source.keyframes[s])))
        else:
            out.append(encoded[runs.starts[run] + position])
    return out


class CameraFiles:
    """The output video files of one camera, appended episode by episode in LeRobot v3's layout."""

    def __init__(self, root: Path, key: str, meta: LeRobotDatasetMetadata):
        self.root, self.key, self.meta = root, key, meta
        self.chunk, self.file = 0, -1
        self.container = None
        self.frames = self.bytes = 0

    def _next_file(self, template: av.video.stream.VideoStream) -> None:
        """Start the next file, its track a copy of `template` (a source track of the camera)."""
        self.close()
        if self.file >= 0:
            self.chunk, self.file = update_chunk_file_indices(self.chunk, self.file, self.meta.chunks_size)
        else:
            self.file = 0
        path = self.root / DEFAULT_VIDEO_PATH.format(video_key=self.key, chunk_index=self.chunk, file_index=self.file)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.container = av.open(str(path), "w", options={"movflags": "faststart"})
        self.stream = self.container.add_stream_from_template(template=template, opaque=True)
        self.stream.time_base = self.time_base = template.time_base
        self.frames = self.bytes = 0

    def add_episode(self, packets: list[tuple[bytes, bool]], template: av.video.stream.VideoStream) -> dict:
        """Append one episode's packets (frame k of the file at k / fps) read from the source track `template`;
        returns its `videos/<key>/` columns."""
        size = sum(len(data) for data, _ in packets)
        if self.container is None or self.bytes + size >= self.meta.video_files_size_in_mb * 1024**2:
            self._next_file(template)
        fps = self.meta.fps
        step = int(1 / (Fraction(fps) * self.time_base))
        first = self.frames
        for data, keyframe in packets:
            packet = av.Packet(data)
            packet.stream, packet.time_base = self.stream, self.time_base
            packet.pts = packet.dts = self.frames * step
            packet.duration, packet.is_keyframe = step, keyframe
            self.container.mux(packet)
            self.frames += 1
        self.bytes += size
        return {
            f"videos/{self.key}/chunk_index": self.chunk,
            f"videos/{self.key}/file_index": self.file,
            f"videos/{self.key}/from_timestamp": first / fps,
            f"videos/{self.key}/to_timestamp": self.frames / fps,
        }

    def close(self) -> None:
        if self.container is not None:
            self.container.close()
            self.container = None


def camera_stats(root: Path, keys: list[str]) -> dict[int, dict[str, dict[str, np.ndarray]]]:
    """Every source episode's statistics of `keys` (the `stats/<key>/*` columns of meta/episodes, which LeRobot's
    loader leaves out): a copied camera shows the same frames, re-timed."""
    stats = {}
    for path in sorted((root / "meta/episodes").rglob("*.parquet")):
        for row in pq.read_table(path).to_pylist():
            stats[row["episode_index"]] = {
                key: {n.rsplit("/", 1)[1]: np.asarray(v) for n, v in row.items() if n.startswith(f"stats/{key}/")}
                for key in keys
            }
    return stats


def attach_cameras(
    root: Path, specs: dict[str, dict], order: list[str], videos: list[dict], stats: list[dict[str, dict]]
) -> None:
    """Add copied cameras to a finalized dataset written without them: their features, ordered like `order` (info.json),
    each episode's `videos/<key>/...` columns `videos[i]` and statistics `stats[i]` (meta/episodes), and the
    aggregated statistics (stats.json)."""
    info = load_info(root)
    features = {**info.features, **specs}
    ordered = [k for k in order if k in features] + [k for k in features if k not in order]
    info.features = {k: features[k] for k in ordered}
    info.video_path = info.video_path or DEFAULT_VIDEO_PATH
    write_info(info, root)
    for path in sorted((root / "meta/episodes").rglob("*.parquet")):
        table = pq.read_table(path)
        episodes = table.column("episode_index").to_pylist()
        rows = [{**videos[e], **flatten_dict({"stats": stats[e]})} for e in episodes]
        for name in rows[0]:
            values = [v.tolist() if isinstance(v, np.ndarray) else v for v in (row[name] for row in rows)]
            table = table.append_column(name, pa.array(values))
        pq.write_table(table, path)
    write_stats({**(load_stats(root) or {}), **aggregate_stats(stats)}, root)
