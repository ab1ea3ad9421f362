"""The checks a LeRobot export makes before and after it writes: the output folder for the mode
(create, overwrite, append), an appended-to dataset's compatibility, the terrain mesh it ships, and
the written dataset read back before it is published."""

from __future__ import annotations

import os
from pathlib import Path

from meshmimic_envs.errors import InvalidDataset, InvalidTerrain
from meshmimic_envs.export.features import Feature
from meshmimic_envs.export.layout import TERRAIN_PATH
from meshmimic_envs.export.lerobot_reader import load_lerobot
from meshmimic_envs.terrain.readers import load_mesh_file


class DatasetExists(InvalidDataset):
    """The output folder already holds something and neither overwrite nor append was asked for."""


def _check_compatible(
    info: dict, features: dict[str, Feature], fps: int, robot_type: str, root: Path
) -> None:
    if info.get("fps") != fps:
        raise InvalidDataset(
            f"{root}: cannot append {fps} fps episodes to a {info.get('fps')} fps dataset"
        )
    if info.get("robot_type") != robot_type:
        raise InvalidDataset(
            f"{root}: cannot append {robot_type!r} episodes to a {info.get('robot_type')!r} dataset"
        )
    old = {k: Feature.from_info(k, v) for k, v in info["features"].items()}
    for key in sorted(set(old) | set(features)):
        a, b = old.get(key), features.get(key)
        if a is None or b is None or (a.dtype, a.shape, a.names) != (b.dtype, b.shape, b.names):
            raise InvalidDataset(
                f"{root}: cannot append: feature {key!r} differs (dataset has "
                f"{a.to_info() if a else None}, new episodes have {b.to_info() if b else None})"
            )


def check_terrain_mesh(path: str | os.PathLike) -> Path:
    """The terrain mesh a dataset ships as ``meta/terrain/terrain.obj``: an existing ``.obj`` that
    reads as triangles with finite vertices (or holds only comments: no solids), else
    :class:`InvalidDataset` naming it."""

    path = Path(path)
    if path.suffix.lower() != ".obj":
        raise InvalidDataset(
            f"terrain mesh {path}: must be an .obj file (it is shipped as {TERRAIN_PATH})"
        )
    if path.is_file() and path.stat().st_size and _comments_only(path):
        return path  # the empty terrain of a flat-ground scene (Terrain.save writes it so)
    try:
        load_mesh_file(path)
    except InvalidTerrain as exc:
        raise InvalidDataset(f"terrain mesh {exc}") from exc
    return path


def check_output(root: str | os.PathLike, mode: str) -> None:
    """The checks that protect what is at ``root`` before a write in ``mode`` (raises
    :class:`DatasetExists`); cheap, so that commands can run them before any work."""
    root = Path(root)
    if mode not in ("create", "overwrite", "append"):
        raise InvalidDataset(f"unknown mode {mode!r}; valid choices: create, overwrite, append")
    if root.exists() and not root.is_dir():
        raise DatasetExists(f"{root} is a file, not a dataset folder")
    _existing_dataset(root, mode, {}, 0, "", load=False)


def _comments_only(path: Path) -> bool:
    try:
        lines = path.read_text().splitlines()
    except (OSError, ValueError):
        return False
    return all(not line.strip() or line.lstrip().startswith("#") for line in lines)


def _existing_dataset(
    root: Path, mode: str, features, fps: int, robot_type: str, *, load: bool = True
):
    """The dataset at ``root`` that ``mode`` extends (None for a new one), after the checks that
    protect what is there; ``load=False``: only those checks (reading a dataset is consistent only
    under :func:`folder_lock`, a writer may be swapping it in)."""

    exists = root.exists() and (not root.is_dir() or any(root.iterdir()))
    if exists and mode == "create":
        raise DatasetExists(
            f"{root} already exists; pass overwrite (--overwrite) to replace it or append "
            "(--append) to add episodes"
        )
    if exists and mode in ("overwrite", "append") and not (root / "meta" / "info.json").is_file():
        # --overwrite / --append pointed at the wrong folder must not touch it
        raise DatasetExists(
            f"refusing to {mode} {root}: it is not a LeRobot dataset (no meta/info.json)"
        )
    if not (exists and mode == "append") or not load:
        return None
    existing = load_lerobot(root)
    _check_compatible(existing.info, features, fps, robot_type, root)
    return existing


def _verify(tmp: Path, root: Path, episodes: int) -> None:
    """Read the written dataset back before it is published: the episode count and contiguous
    episode and frame indices (:func:`load_lerobot`'s checks)."""

    try:
        data = load_lerobot(tmp)
    except InvalidDataset as exc:
        raise InvalidDataset(
            f"{root}: the written dataset fails its check, not published: {exc}"
        ) from exc
    if data.num_episodes != episodes:
        raise InvalidDataset(
            f"{root}: wrote {data.num_episodes} episodes, expected {episodes}; not published"
        )
