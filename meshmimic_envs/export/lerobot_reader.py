"""Read a LeRobot v3.0 dataset from disk with pyarrow alone (never the hub): :func:`load_lerobot`.

Unlike the official loader, a missing ``meta/tasks.parquet`` or episodes file is an error here, not
a silent download: :class:`InvalidDataset` names the file.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from meshmimic_envs.errors import InvalidDataset
from meshmimic_envs.export.features import Feature

SUPPORTED_VERSIONS = ("v3.0",)


@dataclass(frozen=True, eq=False, kw_only=True)
class LeRobotData:
    """A LeRobot v3.0 dataset on disk: metadata in memory, frames as one pyarrow table."""

    root: Path
    info: dict
    """``meta/info.json`` as written."""
    features: dict[str, Feature]
    tasks: tuple[str, ...]
    """Task strings in ``task_index`` order."""
    episodes: pa.Table
    """``meta/episodes``, one row per episode in ``episode_index`` order, with the ``stats/...``
    columns."""
    frames: pa.Table
    """All data files concatenated in ``index`` order."""
    stats: dict[str, dict[str, np.ndarray]]
    """``meta/stats.json`` as numpy arrays (empty when the file is absent)."""

    @property
    def fps(self) -> int:
        return int(self.info["fps"])

    @property
    def num_episodes(self) -> int:
        return self.episodes.num_rows

    @property
    def num_frames(self) -> int:
        return self.frames.num_rows

    @property
    def video_keys(self) -> tuple[str, ...]:
        return tuple(k for k, f in self.features.items() if f.is_video)

    @cached_property
    def _episode_rows(self) -> list[dict]:
        cols = [c for c in self.episodes.column_names if not c.startswith("stats/")]
        return self.episodes.select(cols).to_pylist()

    def episode_info(self, episode_index: int) -> dict:
        """The episodes-file row of one episode, without its stats columns."""
        if not 0 <= episode_index < self.num_episodes:
            raise InvalidDataset(
                f"{self.root}: episode {episode_index} out of range 0..{self.num_episodes - 1}"
            )
        return self._episode_rows[episode_index]

    def column(self, key: str, table: pa.Table | None = None) -> np.ndarray:
        """One non-video feature of ``table`` (default: all frames) as ``(T, *shape)`` numpy."""
        if key not in self.features or self.features[key].is_video:
            raise InvalidDataset(
                f"{self.root}: no data feature {key!r}; features: "
                f"{[k for k, f in self.features.items() if not f.is_video]}"
            )
        feat = self.features[key]
        col = (table if table is not None else self.frames).column(key).combine_chunks()
        if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
            values = col.flatten().to_numpy(zero_copy_only=False)
            return values.reshape(len(col), *feat.shape)
        return col.to_numpy(zero_copy_only=False).reshape(len(col), 1)

    def episode(self, episode_index: int) -> dict[str, np.ndarray]:
        """Every non-video feature of one episode, ``key -> (T, *shape)``."""
        row = self.episode_info(episode_index)
        start, stop = row["dataset_from_index"], row["dataset_to_index"]
        table = self.frames.slice(start, stop - start)
        return {k: self.column(k, table) for k, f in self.features.items() if not f.is_video}

    def task(self, episode_index: int) -> str:
        return self.episode_info(episode_index)["tasks"][0]

    def video_frames(self, episode_index: int, key: str) -> np.ndarray:
        """The ``(T, H, W, 3)`` uint8 frames of one episode's video ``key``, decoded with
        imageio-ffmpeg."""
        import imageio.v2 as iio

        if key not in self.video_keys:
            raise InvalidDataset(
                f"{self.root}: no video feature {key!r}; videos: {list(self.video_keys)}"
            )
        row = self.episode_info(episode_index)
        path = self.root / self.info["video_path"].format(
            video_key=key,
            chunk_index=row[f"videos/{key}/chunk_index"],
            file_index=row[f"videos/{key}/file_index"],
        )
        first = round(row[f"videos/{key}/from_timestamp"] * self.fps)
        count = round(row[f"videos/{key}/to_timestamp"] * self.fps) - first
        with iio.get_reader(path, format="ffmpeg") as reader:
            frames = [frame for i, frame in enumerate(reader) if first <= i < first + count]
        if len(frames) != count:
            raise InvalidDataset(
                f"{path}: has {len(frames)} frames for episode {episode_index}, expected {count}"
            )
        return np.stack(frames)


def _read_parquets(folder: Path, what: str) -> pa.Table:
    paths = sorted(folder.glob("chunk-*/file-*.parquet"))
    if not paths:
        raise InvalidDataset(
            f"{folder}: no {what} files (chunk-*/file-*.parquet); the official loader would "
            "fall back to the hub here"
        )
    try:
        tables = [pq.read_table(p, memory_map=True) for p in paths]
        return pa.concat_tables(tables, promote_options="default")
    except (pa.ArrowInvalid, OSError) as exc:
        raise InvalidDataset(f"{folder}: unreadable {what} parquet: {exc}") from exc


def read_tasks(path: Path) -> tuple[str, ...]:
    """Task strings from ``meta/tasks.parquet``, through its pandas index metadata, in
    ``task_index`` order."""
    if not path.is_file():
        raise InvalidDataset(f"{path}: missing; the official loader would fall back to the hub")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InvalidDataset(f"{path}: unreadable tasks parquet: {exc}") from exc
    meta = json.loads((table.schema.metadata or {}).get(b"pandas", b"{}"))
    index_cols = [c for c in meta.get("index_columns", []) if isinstance(c, str)]
    name = next(
        (c for c in index_cols + ["task", "__index_level_0__"] if c in table.column_names), None
    )
    if name is None or "task_index" not in table.column_names:
        raise InvalidDataset(
            f"{path}: has no task strings (columns {table.column_names}, pandas index "
            f"{meta.get('index_columns')}); write it with its pandas index metadata"
        )
    order = np.argsort(table.column("task_index").to_numpy())
    tasks = np.asarray(table.column(name).to_pylist(), dtype=object)[order]
    if not np.array_equal(np.sort(table.column("task_index").to_numpy()), np.arange(len(tasks))):
        raise InvalidDataset(f"{path}: task_index is not 0..{len(tasks) - 1}")
    return tuple(str(t) for t in tasks)


def load_lerobot(root: str | os.PathLike) -> LeRobotData:
    """Open a LeRobot v3.0 dataset folder and check that it is consistent.

    Checks: ``codebase_version`` is v3.0; the tasks and episodes files exist; episode indices are
        0..N-1 with contiguous ``[dataset_from_index, dataset_to_index)`` ranges whose lengths match
        ``length``; the frames' ``index`` is 0..total_frames-1 and their ``episode_index`` matches
        those ranges; the totals in info.json.

    Raises:
        InvalidDataset: naming the file and what is wrong.
    """
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise InvalidDataset(f"{root}: not a LeRobot dataset (no meta/info.json)")
    try:
        info = json.loads(info_path.read_text())
    except ValueError as exc:  # JSON or UTF-8 decoding
        raise InvalidDataset(f"{info_path}: not valid JSON: {exc}") from exc
    if not isinstance(info, dict) or not isinstance(info.get("features", {}), dict):
        raise InvalidDataset(f"{info_path}: expected a JSON object with a 'features' object")
    version = info.get("codebase_version")
    if version not in SUPPORTED_VERSIONS:
        raise InvalidDataset(
            f"{info_path}: codebase_version {version!r} is not supported; valid choices: "
            f"{', '.join(SUPPORTED_VERSIONS)}"
        )
    for key in ("fps", "features", "data_path", "total_episodes", "total_frames"):
        if key not in info:
            raise InvalidDataset(f"{info_path}: field {key!r} is missing")
    fps = info["fps"]
    if isinstance(fps, bool) or not isinstance(fps, int) or fps <= 0:
        raise InvalidDataset(f"{info_path}: fps is {fps!r}, expected a positive integer")
    features = {k: Feature.from_info(k, v) for k, v in info["features"].items()}
    tasks = read_tasks(root / "meta" / "tasks.parquet")
    episodes = _read_parquets(root / "meta" / "episodes", "episodes")
    episodes = episodes.sort_by("episode_index")
    frames = _read_parquets(root / "data", "data").sort_by("index")

    ep_index = episodes.column("episode_index").to_numpy()
    if not np.array_equal(ep_index, np.arange(len(ep_index))):
        raise InvalidDataset(f"{root}/meta/episodes: episode_index is not 0..{len(ep_index) - 1}")
    start = episodes.column("dataset_from_index").to_numpy()
    stop = episodes.column("dataset_to_index").to_numpy()
    length = episodes.column("length").to_numpy()
    if len(start) and (
        start[0] != 0 or np.any(start[1:] != stop[:-1]) or np.any(stop - start != length)
    ):
        raise InvalidDataset(
            f"{root}/meta/episodes: dataset_from_index/dataset_to_index are not contiguous "
            "or disagree with length"
        )
    total = int(stop[-1]) if len(stop) else 0
    if (
        info["total_episodes"] != len(ep_index)
        or info["total_frames"] != total
        or frames.num_rows != total
    ):
        raise InvalidDataset(
            f"{info_path}: totals ({info['total_episodes']} episodes, {info['total_frames']} "
            f"frames) disagree with the files ({len(ep_index)} episodes, {frames.num_rows} "
            "frames)"
        )
    if not np.array_equal(frames.column("index").to_numpy(), np.arange(total)):
        raise InvalidDataset(f"{root}/data: index is not 0..{total - 1}")
    expected_ep = np.repeat(ep_index, length)
    if not np.array_equal(frames.column("episode_index").to_numpy(), expected_ep):
        raise InvalidDataset(
            f"{root}/data: episode_index of the frames disagrees with meta/episodes"
        )
    if "timestamp" in frames.column_names and "frame_index" in frames.column_names:
        stamp = frames.column("timestamp").to_numpy().astype(np.float64)
        expected = frames.column("frame_index").to_numpy() / fps
        if len(stamp) and np.max(np.abs(stamp - expected)) > 1e-3:
            raise InvalidDataset(
                f"{root}/data: timestamps are not frame_index / fps ({fps} in {info_path})"
            )
    task_index = frames.column("task_index").to_numpy()
    if len(task_index) and (task_index.min() < 0 or task_index.max() >= len(tasks)):
        raise InvalidDataset(f"{root}/data: task_index outside 0..{len(tasks) - 1}")
    stats_path = root / "meta" / "stats.json"
    stats = {}
    if stats_path.is_file():
        stats = {
            k: {s: np.asarray(v) for s, v in d.items()}
            for k, d in json.loads(stats_path.read_text()).items()
        }
    return LeRobotData(
        root=root,
        info=info,
        features=features,
        tasks=tasks,
        episodes=episodes,
        frames=frames,
        stats=stats,
    )
