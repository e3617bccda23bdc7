"""Writing retimed episodes whose cameras are all copied: whole arrays straight to LeRobot v3 parquet.

LeRobot's writer takes one frame at a time and, saving an episode, maps over every row to embed images (about
1 s per 1,000 frames here, with no image to embed). Once every camera's packets are copied (`video_copy`), an
episode is only vectors, so this writer stores each episode as one table, with LeRobot's own schema
(`get_hf_features_from_features`), statistics (`compute_episode_stats`) and metadata writer
(`LeRobotDatasetMetadata`: episodes, tasks, info, stats). Data files roll over at the dataset's size limit,
counting their tables' uncompressed size, so a file never exceeds it.
"""

from pathlib import Path

import datasets
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from lerobot.datasets.compute_stats import compute_episode_stats
from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
from lerobot.datasets.feature_utils import get_hf_features_from_features
from lerobot.datasets.utils import update_chunk_file_indices


class VectorWriter:
    """A new dataset at `root` holding `features` (no camera), written an episode at a time."""

    def __init__(self, root: Path, fps: int, features: dict[str, dict], robot_type: str | None):
        self.meta = LeRobotDatasetMetadata.create("local/dats-part", fps, features, robot_type, root, use_videos=False)
        self.hf_features = get_hf_features_from_features(self.meta.features)
        self._writer: pq.ParquetWriter | None = None
        self._chunk, self._file, self._file_bytes = 0, -1, 0

    def add_episode(self, columns: dict[str, np.ndarray], tasks: list[str]) -> None:
        """Append one episode: `columns` holds every vector feature (num_frames, *shape); `tasks[k]` is frame k's."""
        meta, num = self.meta, len(tasks)
        episode, first = meta.total_episodes, meta.total_frames
        episode_tasks = list(dict.fromkeys(tasks))
        meta.save_episode_tasks(episode_tasks)
        task_index = {t: meta.get_task_index(t) for t in episode_tasks}
        frame_index = np.arange(num)
        data = {
            **columns,
            "timestamp": frame_index / meta.fps,
            "frame_index": frame_index,
            "episode_index": np.full(num, episode),
            "index": first + frame_index,
            "task_index": np.array([task_index[t] for t in tasks]),
        }
        stats = compute_episode_stats(data, meta.features)
        self._write(arrow_table(data, self.hf_features))
        location = {
            "data/chunk_index": self._chunk,
            "data/file_index": self._file,
            "dataset_from_index": first,
            "dataset_to_index": first + num,
        }
        meta.save_episode(episode, num, episode_tasks, stats, location)

    def _write(self, table) -> None:
        limit = self.meta.data_files_size_in_mb * 1024**2
        if self._writer is None or self._file_bytes + table.nbytes > limit:
            self._close_file()
            if self._file < 0:
                self._file = 0
            else:
                self._chunk, self._file = update_chunk_file_indices(self._chunk, self._file, self.meta.chunks_size)
            path = self.meta.root / self.meta.data_path.format(chunk_index=self._chunk, file_index=self._file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = pq.ParquetWriter(path, schema=table.schema, compression="snappy", use_dictionary=True)
            self._file_bytes = 0
        self._writer.write_table(table)
        self._file_bytes += table.nbytes

    def _close_file(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def finalize(self) -> None:
        """Close the data file and flush the episodes' metadata (idempotent)."""
        self._close_file()
        self.meta.finalize()


def arrow_table(data: dict[str, np.ndarray], features: datasets.Features) -> pa.Table:
    """`data`'s columns as the table `datasets` would build for `features` (its schema and metadata): numbers and
    fixed-length vectors straight from the arrays, anything else through `datasets` (slower, row by row)."""
    schema = features.arrow_schema
    if not all(_direct(field.type) for field in schema):
        return datasets.Dataset.from_dict({k: data[k] for k in features}, features=features).with_format("arrow")[:]
    return pa.Table.from_arrays([_column(np.asarray(data[f.name]), f.type) for f in schema], schema=schema)


def _direct(kind: pa.DataType) -> bool:
    """A number, or a fixed-length vector of numbers (LeRobot's `(n,)` features)."""
    if pa.types.is_fixed_size_list(kind):
        kind = kind.value_type
    return pa.types.is_integer(kind) or pa.types.is_floating(kind) or pa.types.is_boolean(kind)


def _column(values: np.ndarray, kind: pa.DataType) -> pa.Array:
    if pa.types.is_fixed_size_list(kind):
        return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), type=kind.value_type), kind.list_size)
    return pa.array(values.reshape(-1), type=kind)
