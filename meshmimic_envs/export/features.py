"""LeRobot v3.0 features: what one column of a dataset holds (dtype, per-frame shape, element
names), and its stats.

A feature is the ``info.json`` entry ``{"dtype": ..., "shape": [...], "names": ...}``. Shape
``(1,)`` features are stored as scalar parquet columns, 1-D features as fixed-size lists, as the
official loader's ``get_hf_features_from_features`` expects. Video features (``dtype == "video"``,
shape ``(H, W, 3)``) live in mp4 files, not in the parquet data.

Stats follow LeRobot's ``compute_episode_stats``: per element ``min``, ``max``, ``mean``, ``std``
(population), ``count`` (frames) and the quantiles ``q01, q10, q50, q90, q99``; video stats are per
channel, shape ``(3, 1, 1)``, of pixels scaled to [0, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from meshmimic_envs.errors import InvalidDataset

Dtype = Literal["float32", "float64", "int64", "bool", "video"]

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS = ("min", "max", "mean", "std", "count") + QUANTILE_KEYS


@dataclass(frozen=True, kw_only=True)
class Feature:
    """One LeRobot feature (column)."""

    dtype: Dtype
    """Element type: float32/float64/int64/bool, or ``video`` (uint8 RGB frames in an mp4)."""
    shape: tuple[int, ...]
    """Per-frame shape: ``(1,)`` for a scalar, ``(N,)`` for a vector, ``(H, W, 3)`` for a video."""
    names: tuple[str, ...] | None = None
    """One name per element of a vector (for example ``left_knee_joint.pos``), or the axis names of
    a video."""
    info: dict | None = None
    """Video info (``video.fps``, ``video.codec``, ...), filled by the writer; None for other
    features."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))
        if self.names is not None:
            object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        if self.dtype == "video":
            if len(self.shape) != 3 or self.shape[2] != 3:
                raise InvalidDataset(
                    f"a video feature has shape (height, width, 3), got {self.shape}"
                )
        elif len(self.shape) != 1:
            raise InvalidDataset(f"a {self.dtype} feature has shape (N,), got {self.shape}")
        if self.names is not None and self.dtype != "video" and len(self.names) != self.shape[0]:
            raise InvalidDataset(f"feature has {len(self.names)} names for shape {self.shape}")

    @property
    def is_video(self) -> bool:
        return self.dtype == "video"

    @property
    def is_scalar(self) -> bool:
        return self.dtype != "video" and self.shape == (1,)

    def to_info(self) -> dict:
        """The ``info.json`` entry."""
        entry = {
            "dtype": self.dtype,
            "shape": list(self.shape),
            "names": list(self.names) if self.names is not None else None,
        }
        if self.info is not None:
            entry["info"] = dict(self.info)
        return entry

    @staticmethod
    def from_info(key: str, entry: dict) -> Feature:
        """Parse an ``info.json`` entry. Raises :class:`InvalidDataset` naming ``key`` if it is
        malformed."""
        try:
            names = entry.get("names")
            if isinstance(names, dict):  # LeRobot also allows {"axes": [...]} / {"motors": [...]}
                names = next(iter(names.values()), None)
            return Feature(
                dtype=entry["dtype"],
                shape=tuple(entry["shape"]),
                names=names,
                info=entry.get("info"),
            )
        except (KeyError, TypeError, InvalidDataset) as exc:
            raise InvalidDataset(
                f"info.json feature {key!r} is malformed ({exc}): {entry}"
            ) from exc

    def check_array(self, key: str, values: np.ndarray, num_frames: int, where: str) -> np.ndarray:
        """``values`` as the stored numpy dtype, shaped ``(T, *shape)``; a ``(T,)`` array is
        accepted for a scalar feature.

        Raises:
            InvalidDataset: wrong shape, or non-finite floats, naming ``where`` and ``key``.
        """
        arr = np.asarray(values)
        if self.is_video:
            expected = (num_frames, *self.shape)
            if arr.shape != expected or arr.dtype != np.uint8:
                raise InvalidDataset(
                    f"{where}: {key} has shape {arr.shape} dtype {arr.dtype}, "
                    f"expected {expected} uint8"
                )
            return arr
        if self.is_scalar and arr.ndim == 1:
            arr = arr[:, None]
        expected = (num_frames, *self.shape)
        if arr.shape != expected:
            raise InvalidDataset(f"{where}: {key} has shape {arr.shape}, expected {expected}")
        arr = arr.astype(np.dtype(self.dtype), copy=False)
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            frame = int(np.argwhere(~np.isfinite(arr))[0][0])
            raise InvalidDataset(f"{where}: {key} has non-finite values (first at frame {frame})")
        return arr


def default_features() -> dict[str, Feature]:
    """The five index columns every LeRobot frame has."""
    return {
        "timestamp": Feature(dtype="float32", shape=(1,)),
        "frame_index": Feature(dtype="int64", shape=(1,)),
        "episode_index": Feature(dtype="int64", shape=(1,)),
        "index": Feature(dtype="int64", shape=(1,)),
        "task_index": Feature(dtype="int64", shape=(1,)),
    }


DEFAULT_FEATURE_KEYS = tuple(default_features())


def feature_stats(values: np.ndarray, *, video: bool = False) -> dict[str, np.ndarray]:
    """LeRobot stats of one episode's values.

    Args:
        values: ``(T, N)`` for a vector feature, or ``(T, H, W, 3)`` uint8 frames when ``video``.
        video: per-channel stats of pixels / 255, each of shape ``(3, 1, 1)``.

    Returns:
        ``{"min", "max", "mean", "std", "count", "q01", ..., "q99"}``, float64 arrays of shape
        ``(N,)`` (``count`` has shape ``(1,)``, the number of frames).
    """
    if video:
        flat = np.asarray(values, dtype=np.float64).reshape(-1, 3) / 255.0
    else:
        flat = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    # one sort gives min, max and every quantile (linear interpolation, numpy's default method)
    ranked = np.sort(flat, axis=0)
    n = len(ranked)
    mean = flat.mean(axis=0)
    stats = {
        "min": ranked[0],
        "max": ranked[-1],
        "mean": mean,
        "std": np.sqrt(np.mean((flat - mean) ** 2, axis=0)),
        "count": np.array([len(values)], dtype=np.int64),
    }
    for key, q in zip(QUANTILE_KEYS, QUANTILES, strict=True):
        pos = q * (n - 1)
        lo = int(np.floor(pos))
        hi = min(lo + 1, n - 1)
        stats[key] = ranked[lo] + (pos - lo) * (ranked[hi] - ranked[lo])
    if video:
        stats = {k: (v if k == "count" else v.reshape(3, 1, 1)) for k, v in stats.items()}
    return stats


def aggregate_stats(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Dataset stats from episode stats, as LeRobot's ``aggregate_stats`` does.

    min/max are the extremes; mean is the count-weighted mean; std is pooled,
    ``sqrt(sum_i n_i (std_i^2 + (mean_i - mean)^2) / n)``; quantiles are count-weighted means of the
    episode quantiles (an approximation; exact quantiles would need every frame).
    """
    if not per_episode:
        raise InvalidDataset("no episode stats to aggregate")
    counts = np.array([s["count"][0] for s in per_episode], dtype=np.float64)
    w = counts / counts.sum()

    def wsum(key: str) -> np.ndarray:
        return np.tensordot(
            w, np.stack([np.asarray(s[key], dtype=np.float64) for s in per_episode]), axes=1
        )

    mean = wsum("mean")
    var = sum(
        wi * (np.asarray(s["std"]) ** 2 + (np.asarray(s["mean"]) - mean) ** 2)
        for wi, s in zip(w, per_episode, strict=True)
    )
    out = {
        "min": np.min(np.stack([s["min"] for s in per_episode]), axis=0),
        "max": np.max(np.stack([s["max"] for s in per_episode]), axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([int(counts.sum())], dtype=np.int64),
    }
    out.update({k: wsum(k) for k in QUANTILE_KEYS if all(k in s for s in per_episode)})
    return out
