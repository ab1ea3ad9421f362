"""A built scene: the terrain, the reference clip and the scene card, read from
``datasets/<Scene>/``.

Folder layout (DESIGN.md)::

    <Scene>/
        terrain.obj       visual mesh of the terrain solids (Terrain.save / Terrain.load)
        primitives.json   the terrain's primitives (boxes, planes)
        collision/        convex collision pieces (written by compose_scene(collision_dir=...))
        clip.npz          the reference clip (Clip.save / Clip.load)
        scene.json        the card: name, description, source and licence, build command, metrics

The environment reads only this folder; it never imports reconstruction or retargeting code.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import meshmimic_envs
from meshmimic_envs.argtypes import check_name
from meshmimic_envs.atomic import atomic_dir
from meshmimic_envs.errors import InvalidDataset, NameNotFound

if TYPE_CHECKING:  # imported where used: registration (on ``import meshmimic_envs``) only lists
    from meshmimic_envs.clips.clip import Clip
    from meshmimic_envs.terrain import Terrain

CANONICAL_SCENES: tuple[str, ...] = ("Walk1", "JB1", "JB2", "CB1", "CB2", "SV1", "SV2", "JCD1")
"""The eight MeshMimic scenes; registered as environments even before they are built."""

CARD_FILE, CLIP_FILE, COLLISION_DIR = "scene.json", "clip.npz", "collision"
DATASETS_ENV = "MESHMIMIC_DATASETS"
"""Environment variable that overrides :func:`datasets_root`."""


class SceneNotBuilt(InvalidDataset):
    """A known scene name whose folder does not exist yet; the message gives the build command."""


@dataclass(frozen=True, eq=False, kw_only=True)
class Scene:
    """A terrain with the G1 clip that moves on it, and its card."""

    name: str
    """Scene name, also the env id part: ``MeshMimic-<name>-v0``."""
    terrain: Terrain
    """The terrain solids (boxes, meshes) and the ground plane, metres."""
    clip: Clip
    """The reference motion (50 Hz, all G1 bodies)."""
    card: dict = field(default_factory=dict)
    """The contents of ``scene.json`` (description, source, licence, build command and metrics)."""
    folder: Path | None = None
    """Where the scene was loaded from (None for a scene built in memory)."""

    @property
    def collision_dir(self) -> Path | None:
        """The folder of convex collision pieces (None for an in-memory scene)."""
        return None if self.folder is None else self.folder / COLLISION_DIR


def datasets_root() -> Path:
    """Folder that holds the built scenes.

    Order: ``$MESHMIMIC_DATASETS``; the repository's top-level ``datasets/`` (an editable install);
    an installed copy at ``meshmimic_envs/_datasets``. The first that is set (or exists) wins;
    without any, the repository path is returned (it may not exist yet)."""
    if os.environ.get(DATASETS_ENV):
        return Path(os.environ[DATASETS_ENV]).expanduser()

    package = Path(meshmimic_envs.__file__).resolve().parent
    repo, installed = package.parent / "datasets", package / "_datasets"
    # site-packages/datasets is Hugging Face's `datasets` (LeRobot installs it): the top-level
    # folder is ours only in a source checkout
    checkout = (package.parent / "pyproject.toml").is_file()
    if (not checkout or not repo.is_dir()) and installed.is_dir():
        return installed
    return repo


def is_scene_folder(folder: str | os.PathLike) -> bool:
    """True if ``folder`` holds a ``scene.json`` and a ``clip.npz`` (a directory listing, no
    parsing)."""
    folder = Path(folder)
    return (folder / CARD_FILE).is_file() and (folder / CLIP_FILE).is_file()


def list_scenes(root: str | os.PathLike | None = None) -> list[str]:
    """Names of the built scene folders under ``root`` (default :func:`datasets_root`), sorted."""
    root = Path(root) if root is not None else datasets_root()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if p.is_dir() and is_scene_folder(p))


def scene_folder(name_or_path: str | os.PathLike) -> Path:
    """The folder of a scene given by name (under :func:`datasets_root`) or by path.

    Raises:
        SceneNotBuilt: a canonical scene (or a name) whose folder is missing, with the build
        command.
        NameNotFound: an unknown scene name, listing the built and canonical scenes."""
    text = str(name_or_path)
    bare = os.sep not in text and "/" not in text
    if bare and is_scene_folder(datasets_root() / text):  # a bare name: datasets_root() first
        return datasets_root() / text
    path = Path(text).expanduser()
    if bare and is_scene_folder(path):  # a scene folder in the working directory
        return path
    if not bare:
        if not is_scene_folder(path):
            raise InvalidDataset(f"{path}: not a scene folder (needs {CARD_FILE} and {CLIP_FILE})")
        return path
    folder = datasets_root() / text
    if text in CANONICAL_SCENES:
        raise SceneNotBuilt(
            f"scene {text!r} is not built: no scene folder {folder} (with {CARD_FILE} and "
            f"{CLIP_FILE}); build it with `meshmimic build-scene {text}` or set "
            f"${DATASETS_ENV} to a folder that holds it"
        )
    choices = sorted(set(CANONICAL_SCENES) | set(list_scenes()))
    raise NameNotFound("scene", text, choices, str(datasets_root()))


def load_scene(name_or_path: str | os.PathLike) -> Scene:
    """Read a scene folder (by name under :func:`datasets_root`, or by path).

    Raises:
        SceneNotBuilt, NameNotFound: see :func:`scene_folder`.
        InvalidDataset: ``scene.json`` is not a JSON object.
        InvalidClip, InvalidTerrain: from the clip and terrain loaders."""
    from meshmimic_envs.clips.clip import Clip
    from meshmimic_envs.terrain import Terrain

    folder = scene_folder(name_or_path)
    try:
        card = json.loads((folder / CARD_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise InvalidDataset(f"{folder / CARD_FILE}: not readable JSON: {exc}") from exc
    if not isinstance(card, dict):
        raise InvalidDataset(
            f"{folder / CARD_FILE}: expected a JSON object, got {type(card).__name__}"
        )
    clip = Clip.load(folder / CLIP_FILE)
    terrain = Terrain.load(folder)
    return Scene(
        name=str(card.get("name", folder.name)),
        terrain=terrain,
        clip=clip,
        card=card,
        folder=folder,
    )


def save_scene(scene: Scene, folder: str | os.PathLike) -> Path:
    """Write ``scene`` into ``folder`` atomically (:func:`meshmimic_envs.atomic.atomic_dir`).

    Everything, the convex collision pieces (``collision/``) included, is written into a hidden
    temporary folder beside ``folder`` that then replaces it in one rename: a reader (or a kill at
    any point) sees the old scene or the complete new one, never a scene without its collision
    meshes. The collision pieces are copied from the scene's own folder when it has them, else
    computed from the terrain (:func:`~meshmimic_envs.terrain.compose_scene`). The card is written
    with ``name`` set to ``scene.name``, which must be a valid scene name
    (:func:`meshmimic_envs.argtypes.check_name`).

    Raises:
        InvalidConfig: ``scene.name`` is not a valid name."""

    check_name(scene.name, "scene name")
    folder = Path(folder)
    with atomic_dir(folder) as tmp:
        scene.terrain.save(tmp)
        collision = tmp / COLLISION_DIR
        collision.mkdir(exist_ok=True)
        if scene.folder is not None and (scene.folder / COLLISION_DIR).is_dir():
            shutil.copytree(scene.folder / COLLISION_DIR, collision, dirs_exist_ok=True)
        else:
            from meshmimic_envs.terrain import compose_scene

            compose_scene(scene.terrain, robot=False, collision_dir=collision)
        scene.clip.save(tmp / CLIP_FILE)
        card = {**scene.card, "name": scene.name}
        (tmp / CARD_FILE).write_text(json.dumps(card, indent=2, sort_keys=True, default=str) + "\n")
    return folder
