"""``HumanMotion``: joint positions of a person over time, in the world frame (z up, metres)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from meshmimic_envs.atomic import atomic_path
from meshmimic_envs.errors import InvalidMotion, MeshMimicError, NameNotFound

SCHEMA_VERSION = 1

BODY_PARTS: tuple[str, ...] = (
    "pelvis",
    "spine",
    "head",
    "left_shoulder",
    "left_elbow",
    "left_hand",
    "right_shoulder",
    "right_elbow",
    "right_hand",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_toe",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_toe",
)
"""The common body parts every skeleton maps onto (the retargeter's keypoints)."""


@dataclass(frozen=True, eq=False)
class HumanMotion:
    """A human motion as joint positions.

    Attributes:
        joint_names: names of the ``J`` joints, in the order of ``positions``' second axis.
        positions: ``(T, J, 3)`` joint positions, world frame, z up, metres.
        fps: frames per second (> 0).
        parts: common body part (one of :data:`BODY_PARTS`) -> joint name; may cover a subset.
        source: where the motion came from (file, dataset id, licence), free text.
    """

    joint_names: tuple[str, ...]
    positions: np.ndarray  # (T, J, 3) m
    fps: float
    parts: dict[str, str] = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        where = self.source or "HumanMotion"
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise InvalidMotion(f"{where}: positions has shape {pos.shape}, expected (T, J, 3)")
        if pos.shape[0] < 1:
            raise InvalidMotion(f"{where}: positions has no frames")
        if pos.shape[1] != len(self.joint_names):
            raise InvalidMotion(
                f"{where}: positions has {pos.shape[1]} joints but joint_names has "
                f"{len(self.joint_names)}"
            )
        if not np.all(np.isfinite(pos)):
            bad = np.argwhere(~np.isfinite(pos))[0]
            raise InvalidMotion(
                f"{where}: positions has non-finite values (first at frame {bad[0]}, "
                f"joint {self.joint_names[bad[1]]!r})"
            )
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InvalidMotion(f"{where}: fps must be > 0, got {self.fps}")
        for part, joint in self.parts.items():
            if part not in BODY_PARTS:
                raise NameNotFound("body part", part, BODY_PARTS, where)
            if joint not in self.joint_names:
                raise NameNotFound("joint", joint, self.joint_names, where)

    @property
    def num_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def joint(self, name: str) -> np.ndarray:
        """``(T, 3)`` positions of joint ``name``."""
        try:
            return self.positions[:, self.joint_names.index(name)]
        except ValueError:
            raise NameNotFound("joint", name, self.joint_names, self.source) from None

    def part(self, part: str) -> np.ndarray:
        """``(T, 3)`` positions of the common body part ``part`` (see :data:`BODY_PARTS`)."""
        if part not in self.parts:
            raise NameNotFound("body part", part, sorted(self.parts), self.source)
        return self.joint(self.parts[part])

    def part_positions(self, parts: tuple[str, ...] = BODY_PARTS) -> np.ndarray:
        """``(T, P, 3)`` positions of several body parts, in the order given."""
        return np.stack([self.part(p) for p in parts], axis=1)

    def slice(self, start: int, stop: int | None = None, step: int = 1) -> HumanMotion:
        """Frames ``start:stop:step`` (the frame rate is divided by ``step``)."""
        pos = self.positions[start:stop:step]
        if len(pos) == 0:
            raise InvalidMotion(
                f"{self.source}: frames {start}:{stop}:{step} select nothing of {self.num_frames}"
            )
        return HumanMotion(self.joint_names, pos, self.fps / step, dict(self.parts), self.source)

    def resample(self, fps: float) -> HumanMotion:
        """Linear interpolation of the positions to ``fps``."""
        t_old = np.arange(self.num_frames) / self.fps
        n_new = int(np.floor(t_old[-1] * fps + 1e-9)) + 1
        t_new = np.arange(n_new) / fps
        flat = self.positions.reshape(self.num_frames, -1)
        out = np.stack([np.interp(t_new, t_old, flat[:, k]) for k in range(flat.shape[1])], axis=1)
        return HumanMotion(
            self.joint_names, out.reshape(n_new, -1, 3), fps, dict(self.parts), self.source
        )

    def transformed(
        self, rotation: np.ndarray | None = None, translation=(0.0, 0.0, 0.0), scale: float = 1.0
    ) -> HumanMotion:
        """``scale * R p + t`` applied to every position."""
        r = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        pos = scale * self.positions @ r.T + np.asarray(translation, dtype=float)
        return HumanMotion(self.joint_names, pos, self.fps, dict(self.parts), self.source)

    def height(self) -> float:
        """Standing height estimate, m: the 95th percentile over frames of head-top minus lowest
        foot height."""
        z = self.positions[..., 2]
        return float(np.percentile(z.max(axis=1) - z.min(axis=1), 95))

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``positions``, ``joint_names``, ``fps`` (+ parts, source) to an ``.npz``,
        atomically."""
        path = Path(path)
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez(
                tmp,
                positions=self.positions,
                joint_names=np.array(self.joint_names),
                fps=self.fps,
                part_names=np.array(list(self.parts.keys()), dtype=str),
                part_joints=np.array(list(self.parts.values()), dtype=str),
                source=np.array(self.source),
                schema_version=SCHEMA_VERSION,
            )
        return path

    @staticmethod
    def load(path: str | os.PathLike) -> HumanMotion:
        """Read an ``.npz`` written by :meth:`save` (``positions``, ``joint_names``, ``fps``
        required)."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                for key in ("positions", "joint_names", "fps"):
                    if key not in z.files:
                        raise InvalidMotion(
                            f"{path}: field {key!r} is missing (has {sorted(z.files)})"
                        )
                parts = {}
                if "part_names" in z.files:
                    parts = dict(
                        zip(z["part_names"].tolist(), z["part_joints"].tolist(), strict=True)
                    )
                source = str(z["source"]) if "source" in z.files else str(path)
                return HumanMotion(
                    tuple(z["joint_names"].tolist()),
                    z["positions"],
                    float(z["fps"]),
                    parts,
                    source or str(path),
                )
        except MeshMimicError:
            raise
        except Exception as exc:  # zipfile, pickle and OS errors of a corrupt file
            raise InvalidMotion(f"{path}: not a readable motion .npz: {exc}") from exc
