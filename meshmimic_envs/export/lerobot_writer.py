"""Write LeRobot v3.0 datasets with pyarrow alone: no Hugging Face hub client, nothing leaves the
machine.

Layout (the one the official ``LeRobotDataset(repo_id, root=path)`` of lerobot 0.4 reads)::

    meta/info.json                              codebase_version "v3.0", fps, features, totals,
                                                path templates
    meta/tasks.parquet                          task strings as the pandas index, column task_index
    meta/episodes/chunk-000/file-000.parquet    one row per episode: tasks, length, file indices,
                                                stats/<feature>/<stat>
    meta/stats.json                             dataset stats per feature
    meta/terrain/terrain.obj                    the scene's terrain mesh (when given)
    data/chunk-CCC/file-FFF.parquet             frames: timestamp, frame_index, episode_index,
                                                index, task_index, then the features
    videos/<key>/chunk-CCC/file-FFF.mp4         optional, observation.images.* (h264, yuv420p)
    README.md                                   dataset card

Safety: everything is written into a temporary sibling folder (``.<name>.partial-*``) which is
read back and checked (episode count, contiguous indices) and then replaces ``root`` by rename, so
an export that fails half-way (bad shape, non-finite value, full disk, Ctrl-C) leaves an existing
dataset as it was; the partial folder of a killed export is removed by the next write. Writers hold
an inter-process lock on the folder (:func:`meshmimic_envs.atomic.folder_lock`) from reading the
old dataset to publishing the new one, so concurrent appends are serialised and none loses another's
episodes. Appending hard-links the existing data and video files (they are never modified in
place), writes the new episodes into new data files and rewrites the small ``meta/``
files. The official loader silently falls back to the hub when ``meta/tasks.parquet`` or the
episodes file is missing, so the writer always writes both.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from meshmimic_envs.atomic import atomic_dir, folder_lock
from meshmimic_envs.errors import InvalidDataset
from meshmimic_envs.export.card import DatasetCard, dataset_card_markdown
from meshmimic_envs.export.features import (
    DEFAULT_FEATURE_KEYS,
    STAT_KEYS,
    Feature,
    aggregate_stats,
    default_features,
    feature_stats,
)
from meshmimic_envs.export.layout import (
    CODEBASE_VERSION,
    DATA_PATH,
    EPISODES_PATH,
    ROBOT_TYPE,
    TASKS_PATH,
    TERRAIN_PATH,
    VIDEO_PATH,
)
from meshmimic_envs.export.lerobot_checks import (
    DatasetExists,
    _existing_dataset,
    _verify,
    check_output,
    check_terrain_mesh,
)
from meshmimic_envs.export.lerobot_files import (
    _column,
    _episodes_table,
    _file_number,
    _file_slot,
    _link_or_copy,
    _mk,
    _video_info,
    _VideoStream,
    _write_json,
    data_schema,
    pandas_tasks_metadata,
    tasks_table,
    write_tasks,
)

__all__ = [
    "DatasetCard",
    "DatasetExists",
    "EpisodeData",
    "Mode",
    "check_output",
    "check_terrain_mesh",
    "data_schema",
    "export_lerobot",
    "pandas_tasks_metadata",
    "tasks_table",
    "write_tasks",
]

Mode = Literal["create", "overwrite", "append"]


@dataclass(kw_only=True)
class EpisodeData:
    """One episode to write: per-frame arrays by feature key, the task it shows and per-episode
    metadata."""

    task: str
    """Natural-language task; episodes with the same string share a ``task_index``."""
    frames: dict[str, np.ndarray]
    """Feature key -> ``(T, *shape)`` array (``(T,)`` accepted for scalar features; videos ``(T, H,
    W, 3)`` uint8)."""
    metadata: dict[str, str | int | float | bool] = field(default_factory=dict)
    """Extra per-episode values, stored in the episodes file as columns ``meshmimic/<name>``."""

    @property
    def num_frames(self) -> int:
        return len(next(iter(self.frames.values()))) if self.frames else 0


def export_lerobot(
    root: str | os.PathLike,
    episodes: Iterable[EpisodeData],
    *,
    features: dict[str, Feature],
    fps: int,
    card: DatasetCard | None = None,
    terrain_mesh: str | os.PathLike | None = None,
    robot_type: str = ROBOT_TYPE,
    mode: Mode = "create",
    data_files_size_in_mb: int = 100,
    video_files_size_in_mb: int = 200,
    chunks_size: int = 1000,
    progress: bool = False,
) -> Path:
    """Write (or extend) a LeRobot v3.0 dataset at ``root``, atomically.

    Args:
        root: dataset folder.
        episodes: the episodes, consumed one at a time (a generator of rollouts is fine).
        features: feature key -> :class:`Feature`, without the five index columns (the writer adds
            them).
        fps: frames per second, an integer (LeRobot checks ``timestamp = frame_index / fps``).
        card: the dataset card; on append, None keeps the existing README.md.
        terrain_mesh: an ``.obj`` copied to ``meta/terrain/terrain.obj``.
        mode: ``create`` refuses an existing ``root``; ``overwrite`` replaces it; ``append`` adds
            episodes to it (same fps, robot type and features).
        data_files_size_in_mb: a data file is closed once it holds about this much; the next one
            starts.
        video_files_size_in_mb: the same for mp4 files (recorded in info.json; one mp4 per call
            here).
        chunks_size: files per ``chunk-CCC`` folder.
        progress: show a tqdm bar over episodes.

    Returns:
        ``root``.

    Raises:
        DatasetExists: ``root`` exists and ``mode`` is ``create``, or ``mode`` is ``overwrite`` and
            ``root`` is a non-empty folder that is not a LeRobot dataset.
        InvalidDataset: no episodes; an episode lacks a feature, has one that is not declared, a
            wrong shape or non-finite values; ``append`` onto an incompatible or broken dataset. The
            existing dataset is left untouched in every case.
    """
    root = Path(root)
    if mode not in ("create", "overwrite", "append"):
        raise InvalidDataset(f"unknown mode {mode!r}; valid choices: create, overwrite, append")
    if int(fps) != fps or fps <= 0:
        raise InvalidDataset(f"fps must be a positive integer for LeRobot, got {fps}")
    fps = int(fps)
    clash = [k for k in features if k in DEFAULT_FEATURE_KEYS or "/" in k]
    if clash:
        raise InvalidDataset(f"feature names {clash} are reserved index columns or contain '/'")
    if terrain_mesh is not None:
        check_terrain_mesh(terrain_mesh)
    if root.exists() and not root.is_dir():
        raise DatasetExists(f"{root} is a file, not a dataset folder")
    all_features = {**default_features(), **features}
    video_keys = [k for k, f in features.items() if f.is_video]
    # checked once before taking the lock (a bad --out fails without touching anything) and again
    # under it (another writer may have changed the folder meanwhile)
    _existing_dataset(root, mode, all_features, fps, robot_type, load=False)
    with folder_lock(root):
        existing = _existing_dataset(root, mode, all_features, fps, robot_type)
        if existing is not None:
            chunks_size = int(existing.info.get("chunks_size", chunks_size))
        with atomic_dir(root) as tmp:
            added = _write_all(
                tmp,
                root,
                existing,
                episodes,
                all_features,
                video_keys,
                fps,
                card,
                terrain_mesh,
                robot_type,
                data_files_size_in_mb,
                video_files_size_in_mb,
                chunks_size,
                progress,
            )
            _verify(tmp, root, (existing.num_episodes if existing else 0) + added)
    return root


def _write_all(
    tmp,
    root,
    existing,
    episodes,
    features,
    video_keys,
    fps,
    card,
    terrain_mesh,
    robot_type,
    data_mb,
    video_mb,
    chunks_size,
    progress,
) -> int:
    if existing is not None:
        for sub in ("data", "videos"):
            if (root / sub).is_dir():
                shutil.copytree(root / sub, tmp / sub, copy_function=_link_or_copy)
        if terrain_mesh is None and (root / TERRAIN_PATH).is_file():
            (tmp / TERRAIN_PATH).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / TERRAIN_PATH, tmp / TERRAIN_PATH)
        if card is None and (root / "README.md").is_file():
            shutil.copy2(root / "README.md", tmp / "README.md")
        tasks = list(existing.tasks)
        episode_rows = existing.episodes.to_pylist()
        next_episode, next_index = len(episode_rows), existing.num_frames
        data_number = (
            max(
                (
                    _file_number(r["data/chunk_index"], r["data/file_index"], chunks_size)
                    for r in episode_rows
                ),
                default=-1,
            )
            + 1
        )
        video_number = {
            k: max(
                (
                    _file_number(
                        r[f"videos/{k}/chunk_index"], r[f"videos/{k}/file_index"], chunks_size
                    )
                    for r in episode_rows
                ),
                default=-1,
            )
            + 1
            for k in video_keys
        }
    else:
        tasks, episode_rows, next_episode, next_index, data_number = [], [], 0, 0, 0
        video_number = dict.fromkeys(video_keys, 0)

    schema = data_schema(features)
    writer: pq.ParquetWriter | None = None
    written_bytes = 0
    videos: dict[str, _VideoStream] = {}
    new_episodes = 0
    try:
        for ep in tqdm(episodes, desc="episodes", unit="ep", disable=not progress):
            where = f"episode {next_episode}"
            missing = [k for k in features if k not in DEFAULT_FEATURE_KEYS and k not in ep.frames]
            extra = [k for k in ep.frames if k not in features]
            if missing or extra:
                raise InvalidDataset(
                    f"{where}: features missing {missing}, undeclared {extra}; declared: "
                    f"{[k for k in features if k not in DEFAULT_FEATURE_KEYS]}"
                )
            t_len = ep.num_frames
            if t_len < 1:
                raise InvalidDataset(f"{where}: has no frames")
            arrays = {k: features[k].check_array(k, v, t_len, where) for k, v in ep.frames.items()}
            if ep.task not in tasks:
                tasks.append(ep.task)
            task_index = tasks.index(ep.task)
            frame_index = np.arange(t_len, dtype=np.int64)
            arrays.update(
                timestamp=(frame_index / fps).astype(np.float32)[:, None],
                frame_index=frame_index[:, None],
                episode_index=np.full((t_len, 1), next_episode, dtype=np.int64),
                index=(next_index + frame_index)[:, None],
                task_index=np.full((t_len, 1), task_index, dtype=np.int64),
            )
            table = pa.table(
                {k: _column(f, arrays[k]) for k, f in features.items() if not f.is_video},
                schema=schema,
            )
            if writer is not None and written_bytes >= data_mb * 1024**2:
                writer.close()
                writer, written_bytes = None, 0
                data_number += 1
            chunk, file = _file_slot(data_number, chunks_size)
            if writer is None:
                path = tmp / DATA_PATH.format(chunk_index=chunk, file_index=file)
                path.parent.mkdir(parents=True, exist_ok=True)
                # dictionary encoding of float columns costs 6x the write time and enlarges the file
                writer = pq.ParquetWriter(
                    path,
                    schema,
                    compression="snappy",
                    use_dictionary=["episode_index", "task_index"],
                )
            writer.write_table(table)
            written_bytes += table.nbytes

            row = {
                "episode_index": next_episode,
                "tasks": [ep.task],
                "length": t_len,
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": next_index,
                "dataset_to_index": next_index + t_len,
            }
            for key in video_keys:
                if key not in videos:
                    vchunk, vfile = _file_slot(video_number[key], chunks_size)
                    videos[key] = _VideoStream(
                        tmp
                        / VIDEO_PATH.format(video_key=key, chunk_index=vchunk, file_index=vfile),
                        fps,
                        (vchunk, vfile),
                    )
                stream = videos[key]
                row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"] = stream.slot
                row[f"videos/{key}/from_timestamp"] = stream.frames_written / fps
                row[f"videos/{key}/to_timestamp"] = (stream.frames_written + t_len) / fps
                stream.append(arrays[key])
            row["meta/episodes/chunk_index"], row["meta/episodes/file_index"] = 0, 0
            for key, feat in features.items():
                for stat, value in feature_stats(arrays[key], video=feat.is_video).items():
                    row[f"stats/{key}/{stat}"] = (
                        value.tolist()
                        if stat == "count"
                        else np.asarray(value, dtype=np.float64).tolist()
                    )
            for name, value in ep.metadata.items():
                row[f"meshmimic/{name}"] = value
            episode_rows.append(row)
            next_episode, next_index, new_episodes = (
                next_episode + 1,
                next_index + t_len,
                new_episodes + 1,
            )
    finally:
        if writer is not None:
            writer.close()
        for stream in videos.values():
            stream.close()
    if new_episodes == 0:
        raise InvalidDataset("no episodes to write")

    for key in videos:
        features[key] = Feature(
            dtype="video",
            shape=features[key].shape,
            names=("height", "width", "channels"),
            info=_video_info(features[key], fps),
        )
    pq.write_table(_episodes_table(episode_rows), _mk(tmp / EPISODES_PATH), compression="snappy")
    write_tasks(tasks, tmp / TASKS_PATH)
    stats = {}
    for key in features:
        # episodes appended to a dataset written elsewhere may lack some stats: use those all have
        have = [
            s for s in STAT_KEYS if all(r.get(f"stats/{key}/{s}") is not None for r in episode_rows)
        ]
        if not {"min", "max", "mean", "std", "count"} <= set(have):
            continue
        per_episode = [{s: np.asarray(r[f"stats/{key}/{s}"]) for s in have} for r in episode_rows]
        stats[key] = aggregate_stats(per_episode)
    _write_json(stats, tmp / "meta" / "stats.json")
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": len(episode_rows),
        "total_frames": next_index,
        "total_tasks": len(tasks),
        "chunks_size": chunks_size,
        "data_files_size_in_mb": data_mb,
        "video_files_size_in_mb": video_mb,
        "fps": fps,
        "splits": {"train": f"0:{len(episode_rows)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if video_keys else None,
        "features": {k: f.to_info() for k, f in features.items()},
    }
    _write_json(info, tmp / "meta" / "info.json")
    if terrain_mesh is not None:
        terrain_mesh = Path(terrain_mesh)
        if not terrain_mesh.is_file():
            raise InvalidDataset(f"terrain mesh {terrain_mesh} does not exist")
        shutil.copy2(terrain_mesh, _mk(tmp / TERRAIN_PATH))
    if card is not None:
        (tmp / "README.md").write_text(dataset_card_markdown(card, info, tmp))
    return new_episodes
