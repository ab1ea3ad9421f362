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


def __getattr__(name: str):
    # the recipes and the builder import the whole pipeline: load them only when asked for, so that
    # ``import meshmimic_envs`` (which registers the envs through this package) stays cheap
    if name in ("SCENES", "scene_recipe"):
        from meshmimic_envs.scenes import recipes

        return getattr(recipes, name)
    if name in ("build_scene", "recipe_from_files"):
        from meshmimic_envs.scenes import build

        return getattr(build, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
