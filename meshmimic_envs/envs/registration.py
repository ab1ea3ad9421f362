"""Gymnasium registration of ``MeshMimic-<Scene>-v0`` and ``MeshMimic-<Scene>-NoStateEst-v0``.

Called on ``import meshmimic_envs``. Cheap by design: it lists the scene folders under
``datasets_root()`` (a directory listing, no file reads) and registers the eight canonical scenes
whether built or not; making an env of an unbuilt scene raises
:class:`~meshmimic_envs.scenes.SceneNotBuilt` with the build command."""

from __future__ import annotations

import warnings

import gymnasium as gym

from meshmimic_envs.scenes.scene import CANONICAL_SCENES, list_scenes

ENTRY_POINT = "meshmimic_envs.envs.tracking:MeshMimicEnv"
VECTOR_ENTRY_POINT = "meshmimic_envs.envs.vector:MeshMimicVectorEnv"


def env_ids(scene: str) -> tuple[str, str]:
    """The two ids of a scene: ``MeshMimic-<scene>-v0`` and ``MeshMimic-<scene>-NoStateEst-v0``."""
    return f"MeshMimic-{scene}-v0", f"MeshMimic-{scene}-NoStateEst-v0"


def register_scene(
    scene: str | None = None, *, scene_dir=None, name: str | None = None
) -> tuple[str, str]:
    """Register both ids of one scene (by name under ``datasets_root()`` or by folder); returns the
    ids.

    Re-registering an id replaces it (so a test or a user can point a name at a new folder).
    """
    name = name or scene
    if name is None:
        raise ValueError("register_scene needs a scene name or name= with scene_dir=")
    kwargs = {"scene": scene} if scene_dir is None else {"scene_dir": str(scene_dir)}
    ids = env_ids(name)
    for env_id, state_estimation in zip(ids, (True, False), strict=True):
        gym.registry.pop(env_id, None)
        gym.register(
            id=env_id,
            entry_point=ENTRY_POINT,
            vector_entry_point=VECTOR_ENTRY_POINT,
            kwargs={**kwargs, "state_estimation": state_estimation},
            disable_env_checker=False,
        )
    return ids


def register_envs() -> list[str]:
    """Register the canonical scenes and every built scene folder; returns the registered ids."""
    ids: list[str] = []
    for scene in dict.fromkeys((*CANONICAL_SCENES, *list_scenes())):
        try:
            ids.extend(register_scene(scene))
        except gym.error.Error as exc:  # a folder name that is no valid id must not break imports
            msg = f"meshmimic_envs: scene folder {scene!r} not registered: {exc}"
            warnings.warn(msg, stacklevel=2)
    return ids
