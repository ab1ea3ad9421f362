"""The files of a LeRobot v3.0 dataset, one helper each: the Arrow schema and columns of the data
files, the tasks parquet (with the pandas metadata the official loader needs), the episodes table,
the JSON of ``meta/``, the mp4 video streams and the chunk/file numbering. Used by
:mod:`meshmimic_envs.export.lerobot_writer`."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from meshmimic_envs.export.features import Feature
from meshmimic_envs.export.layout import VIDEO_CODEC


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _column(feature: Feature, arr: np.ndarray) -> pa.Array:
    if feature.is_scalar:
        return pa.array(arr[:, 0])
    return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), feature.shape[0])


def _arrow_type(feature: Feature) -> pa.DataType:
    value = pa.from_numpy_dtype(np.dtype(feature.dtype))
    return value if feature.is_scalar else pa.list_(value, feature.shape[0])


def data_schema(features: dict[str, Feature]) -> pa.Schema:
    """Arrow schema of the data files: the five index columns, then every non-video feature."""
    return pa.schema([(k, _arrow_type(f)) for k, f in features.items() if not f.is_video])


def pandas_tasks_metadata(index_name: str = "task") -> bytes:
    """The ``pandas`` schema metadata of a frame with a string index ``index_name`` and an int64
    column ``task_index``, so that ``pandas.read_parquet`` restores the task strings as the index
    (the official loader reads a task as ``tasks.iloc[task_index].name``)."""
    meta = {
        "index_columns": [index_name],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": index_name,
                "field_name": index_name,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    return json.dumps(meta).encode()


def tasks_table(tasks: list[str]) -> pa.Table:
    """The tasks table built with pyarrow alone, carrying the pandas metadata pandas would write."""
    table = pa.table(
        {
            "task_index": pa.array(np.arange(len(tasks), dtype=np.int64)),
            "task": pa.array(tasks, type=pa.string()),
        }
    )
    return table.replace_schema_metadata({b"pandas": pandas_tasks_metadata("task")})


def write_tasks(tasks: list[str], path: Path, *, use_pandas: bool | None = None) -> None:
    """``meta/tasks.parquet``: the task strings as a pandas index named ``task``, column
    ``task_index``.

    Written through pandas where it is installed (``use_pandas=None``), else with
    :func:`tasks_table`; both load as the same DataFrame.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    if use_pandas is None:
        use_pandas = importlib.util.find_spec("pandas") is not None
    if not use_pandas:
        pq.write_table(tasks_table(tasks), path)
        return
    import pandas as pd

    frame = pd.DataFrame(
        {"task_index": np.arange(len(tasks), dtype=np.int64)},
        index=pd.Index(tasks, name="task", dtype=object),
    )
    frame.to_parquet(path)


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _write_json(data: dict, path: Path) -> None:
    """Pretty down to the second level; each value below on one line.

    ``json.dumps(indent=...)`` falls back to the pure-Python encoder, which took 0.3 s for the
    stats of a MeshMimic rollout dataset; values below the second level go through the C encoder.
    """

    def compact(value) -> str:
        return json.dumps(value, ensure_ascii=False, default=_json_default)

    def block(obj: dict, pad: str, depth: int) -> str:
        if not obj:
            return "{}"
        rows = []
        for key, value in obj.items():
            text = (
                block(value, pad + "    ", depth + 1)
                if isinstance(value, dict) and depth < 2
                else compact(value)
            )
            rows.append(f"{pad}    {compact(key)}: {text}")
        return "{\n" + ",\n".join(rows) + f"\n{pad}}}"

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(block(data, "", 1) + "\n")


def _file_slot(number: int, chunks_size: int) -> tuple[int, int]:
    """Chunk and file index of the ``number``-th file (``chunks_size`` files per chunk)."""
    return number // chunks_size, number % chunks_size


class _VideoStream:
    """Append RGB frames of consecutive episodes to one mp4 (h264, yuv420p) through
    imageio-ffmpeg."""

    def __init__(self, path: Path, fps: int, slot: tuple[int, int]):
        import imageio.v2 as iio

        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.slot, self.frames_written = path, slot, 0
        # keyframe every 2 frames, as LeRobot encodes, so that decoders can seek to any timestamp
        self._writer = iio.get_writer(
            path,
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
            ffmpeg_log_level="error",
            ffmpeg_params=["-g", "2", "-crf", "23"],
        )

    def append(self, frames: np.ndarray) -> None:
        for frame in frames:
            self._writer.append_data(frame)
        self.frames_written += len(frames)

    def close(self) -> None:
        self._writer.close()


def _mk(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _file_number(chunk: int, file: int, chunks_size: int) -> int:
    return int(chunk) * chunks_size + int(file)


def _video_info(feature: Feature, fps: int) -> dict:
    height, width, channels = feature.shape
    return {
        "video.height": height,
        "video.width": width,
        "video.codec": VIDEO_CODEC,
        "video.pix_fmt": "yuv420p",
        "video.is_depth_map": False,
        "video.fps": fps,
        "video.channels": channels,
        "has_audio": False,
    }


def _episodes_table(rows: list[dict]) -> pa.Table:
    """The episodes file; columns in first-seen order, float stats as list<double>, counts as
    list<int64>."""
    keys: list[str] = []
    for row in rows:
        keys.extend(k for k in row if k not in keys)
    return pa.Table.from_pylist([{k: row.get(k) for k in keys} for row in rows])
