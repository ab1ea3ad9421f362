"""A reference :class:`Clip` as a LeRobot episode: joint state, root pose, contacts and the terrain
it belongs to.

Features (float32 unless said)::

    observation.state       (29 + 29 + 7,)  joint_pos (rad), joint_vel (rad/s), root (pelvis)
                                            position (m, world) and orientation (wxyz, world)
    observation.contacts    (C,) bool       end-effector contact with the terrain
                                            (``clip.contact_names``)
    observation.body_pos_w  (3 B,)          every body's world position (m), ``clip.body_names``
                                            order
    action                  (29,)           the reference joint positions: the PD targets a
                                            perfect tracker holds

The terrain id goes into the task string and into the episodes file (``meshmimic/terrain_id``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.errors import InvalidClip, NameNotFound
from meshmimic_envs.export.features import Feature
from meshmimic_envs.export.lerobot_writer import DatasetCard, EpisodeData, Mode, export_lerobot
from meshmimic_envs.robots import g1

_XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")


def clip_state_names(clip: Clip) -> tuple[str, ...]:
    """Element names of ``observation.state`` for ``clip``."""
    return (
        tuple(f"{j}.pos" for j in clip.joint_names)
        + tuple(f"{j}.vel" for j in clip.joint_names)
        + tuple(f"root.pos_w.{a}" for a in _XYZ)
        + tuple(f"root.quat_w.{a}" for a in _WXYZ)
    )


def clip_features(clip: Clip) -> dict[str, Feature]:
    """The LeRobot features of :func:`clip_episode` for a clip of this shape."""
    nj, nb = len(clip.joint_names), len(clip.body_names)
    return {
        "observation.state": Feature(
            dtype="float32", shape=(2 * nj + 7,), names=clip_state_names(clip)
        ),
        "observation.contacts": Feature(
            dtype="bool", shape=(len(clip.contact_names),), names=clip.contact_names
        ),
        "observation.body_pos_w": Feature(
            dtype="float32",
            shape=(3 * nb,),
            names=tuple(f"{b}.{a}" for b in clip.body_names for a in _XYZ),
        ),
        "action": Feature(dtype="float32", shape=(nj,), names=clip.joint_names),
    }


def clip_task(clip: Clip, scene: str = "") -> str:
    """The task string: what the episode shows and on which terrain."""
    motion = f"{scene} reference motion" if scene else "reference motion"
    where = f" on terrain {clip.terrain_id}" if clip.terrain_id else ""
    return f"Track the {motion}{where} with the Unitree G1"


def clip_episode(clip: Clip, *, scene: str = "", task: str | None = None) -> EpisodeData:
    """One LeRobot episode holding the whole clip (see the module docstring for the features).

    The root pose is the ``pelvis`` body's world pose (the G1's free joint), quaternion wxyz.

    Raises:
        InvalidClip: the clip fails validation or has no ``pelvis`` body.
    """
    clip.validate()
    try:
        root = clip.body_index(g1.ROOT_BODY)
    except NameNotFound as exc:
        raise InvalidClip(f"clip has no root body {g1.ROOT_BODY!r}: {exc}") from None
    state = np.concatenate(
        [clip.joint_pos, clip.joint_vel, clip.body_pos_w[:, root], clip.body_quat_w[:, root]],
        axis=1,
    )
    return EpisodeData(
        task=task or clip_task(clip, scene),
        frames={
            "observation.state": state,
            "observation.contacts": clip.contacts,
            "observation.body_pos_w": clip.body_pos_w.reshape(clip.num_frames, -1),
            "action": clip.joint_pos,
        },
        metadata={
            "kind": "reference_clip",
            "terrain_id": clip.terrain_id,
            "source": clip.source,
            "scene": scene,
        },
    )


def integer_fps(fps: float, what: str) -> int:
    """``fps`` as an int, or :class:`InvalidClip` pointing at resampling (LeRobot needs whole frame
    rates)."""
    if abs(fps - round(fps)) > 1e-6 or round(fps) <= 0:
        raise InvalidClip(
            f"{what}: fps {fps} is not a whole number; LeRobot stores integer fps: resample it "
            "first (meshmimic_envs.clips.resample_clip(clip, 50))"
        )
    return int(round(fps))


def export_clip(
    clip: Clip,
    root: str | os.PathLike,
    *,
    scene: str = "",
    card: DatasetCard | None = None,
    terrain_mesh: str | os.PathLike | None = None,
    mode: Mode = "create",
) -> Path:
    """Write ``clip`` as a one-episode LeRobot dataset (or append it as an episode) at ``root``.

    Raises:
        InvalidClip: the clip is invalid or its fps is not a whole number.
        DatasetExists, InvalidDataset: see :func:`export_lerobot`.
    """
    fps = integer_fps(clip.fps, "clip")
    if card is None and mode != "append":
        card = DatasetCard(
            title=f"MeshMimic {scene or clip.terrain_id or 'G1'} reference clip",
            scene=scene,
            terrain_id=clip.terrain_id,
            source=clip.source,
            description="The reference G1 motion of the scene, one frame per clip frame.",
        )
    return export_lerobot(
        root,
        [clip_episode(clip, scene=scene)],
        features=clip_features(clip),
        fps=fps,
        card=card,
        terrain_mesh=terrain_mesh,
        mode=mode,
    )


def scene_card(
    scene_dir: Path, *, title: str, description: str, command: str = "", terrain_id: str = ""
) -> DatasetCard:
    """A card from ``scene_dir/scene.json`` (name, description, source data, licence), where it
    exists."""
    meta = {}
    if (scene_dir / "scene.json").is_file():
        meta = json.loads((scene_dir / "scene.json").read_text())

    def text(*keys: str) -> str:
        for k in keys:
            v = meta.get(k)
            if isinstance(v, dict):  # e.g. {"source": {"data": ..., "licence": ...}}
                v = "; ".join(f"{a}: {b}" for a, b in v.items())
            if v:
                return str(v)
        return ""

    return DatasetCard(
        title=title,
        scene=text("name") or scene_dir.name,
        description=" ".join(x for x in (description, text("description")) if x),
        source=text("source", "source_data"),
        licence=text("licence_id", "license_id", "spdx") or "other",
        licence_note=text("licence", "license"),
        terrain_id=terrain_id or text("terrain_id") or scene_dir.name,
        command=command,
    )


def export_scene_clip(
    scene_dir: str | os.PathLike,
    root: str | os.PathLike,
    *,
    mode: Mode = "create",
    command: str = "",
) -> Path:
    """The reference clip of a built scene (``datasets/<Scene>/clip.npz``) with its terrain mesh and
    card."""
    scene_dir = Path(scene_dir)
    clip = Clip.load(scene_dir / "clip.npz")
    terrain = scene_dir / "terrain.obj"
    card = scene_card(
        scene_dir,
        title=f"MeshMimic {scene_dir.name}: reference clip",
        description="The scene's reference G1 motion (retargeted human motion).",
        command=command,
        terrain_id=clip.terrain_id,
    )
    return export_clip(
        clip,
        root,
        scene=scene_dir.name,
        card=card,
        terrain_mesh=terrain if terrain.is_file() else None,
        mode=mode,
    )
