"""Built scenes (``datasets/<Scene>/``): a terrain, its reference clip and a scene card."""

from meshmimic_envs.scenes.scene import (
    CANONICAL_SCENES,
    Scene,
    SceneNotBuilt,
    datasets_root,
    list_scenes,
    load_scene,
    save_scene,
    scene_folder,
)

__all__ = [
    "CANONICAL_SCENES",
    "Scene",
    "SceneNotBuilt",
    "datasets_root",
    "list_scenes",
    "load_scene",
    "save_scene",
    "scene_folder",
]
