"""LeRobot's language columns read from a source episode and written into a new dataset's parquet files, around
the pure rules of `language` (as stock `lerobot-annotate`'s writer stores them: the episode's persistent rows on
every frame, each frame's event rows on it, both declared in `meta/info.json`)."""

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from lerobot.datasets.io_utils import load_info, write_info, write_table_one_row_group_per_episode
from lerobot.datasets.language import LANGUAGE_COLUMNS, LANGUAGE_EVENTS, LANGUAGE_PERSISTENT, language_feature_info
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from .language import RetimedLanguage


def episode_language(src: LeRobotDataset, episode: int) -> tuple[list[dict], dict[int, list[dict]]]:
    """The source episode's persistent rows (its first frame's list: the same on every frame) and its event rows
    by sample; none where the dataset has no language columns."""
    present = [c for c in LANGUAGE_COLUMNS if c in src.meta.features]
    if not present:
        return [], {}
    row = src.meta.episodes[episode]
    rows = src.hf_dataset.select(range(int(row["dataset_from_index"]), int(row["dataset_to_index"])))
    columns = rows.select_columns(present).with_format(None)[:]
    persistent = list(columns[LANGUAGE_PERSISTENT][0] or []) if LANGUAGE_PERSISTENT in columns else []
    events = {i: list(e) for i, e in enumerate(columns.get(LANGUAGE_EVENTS, [])) if e}
    return persistent, events


def write_language_columns(root: Path, episodes: list[RetimedLanguage], tools: list[dict] | None) -> None:
    """Add both columns to every data file of the dataset at `root` (`episodes[i]`: its episode i's rows) and
    declare them, with the source's `tools`, in its info.json."""
    for path in sorted((root / "data").glob("*/*.parquet")):
        table = pq.read_table(path)
        episode = table.column("episode_index").to_pylist()
        frame = table.column("frame_index").to_pylist()
        persistent = [episodes[e].persistent for e in episode]
        events = [episodes[e].events.get(k, []) for e, k in zip(episode, frame, strict=True)]
        table = table.append_column(LANGUAGE_PERSISTENT, pa.array(persistent))
        table = table.append_column(LANGUAGE_EVENTS, pa.array(events))
        partial = path.with_suffix(".parquet.partial")
        write_table_one_row_group_per_episode(table, partial)
        partial.replace(path)
    info = load_info(root)
    info.features = {**info.features, **language_feature_info()}
    if tools:
        info.tools = tools
    write_info(info, root)


def carry_tools(shard: Path, merged: Path) -> None:
    """`aggregate_datasets` writes a new info.json without `tools`: give the merged dataset its shards' (the
    source's)."""
    if tools := load_info(shard).tools:
        info = load_info(merged)
        info.tools = tools
        write_info(info, merged)
