"""``build_scene``: run the pipeline (human motion -> terrain -> MeshRetarget -> clip) into
``datasets/<Scene>/``.

Deterministic: every random choice is seeded by the recipe, so ``meshmimic build-scene <Scene>``
rebuilds the committed scene byte for byte (with the same library versions): the clip is written
with fixed zip dates (:func:`meshmimic_envs.npz.savez_deterministic`), the card holds no timings
(they are printed) and no machine's paths (files under the asset cache or the CMU folder are
written as ``$MESHMIMIC_CACHE/...`` and ``$MESHMIMIC_CMU_DIR/...``).
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

import meshmimic_envs
from meshmimic_envs.envs.registration import register_scene
from meshmimic_envs.progress import progress_default
from meshmimic_envs.retarget import RetargetCfg, retarget_detailed
from meshmimic_envs.retarget.augment import deform_points, retarget_augmented
from meshmimic_envs.retarget.inputs import to_solve_rate
from meshmimic_envs.retarget.mapping import height_ratio, human_keypoints, scale_keypoints
from meshmimic_envs.retarget.metrics import human_standing
from meshmimic_envs.scenes.card import jsonable, portable_paths, without_timings
from meshmimic_envs.scenes.recipes import (
    FlatGround,
    MeshFile,
    MotionFile,
    SceneRecipe,
    card_retarget,
    scene_recipe,
)
from meshmimic_envs.scenes.scene import Scene, datasets_root, save_scene
from meshmimic_envs.scenes.sources import source_motion_and_terrain
from meshmimic_envs.terrain import Terrain
from meshmimic_envs.terrain.sdf import box_sdf


def retarget_recipe(recipe: SceneRecipe, motion, terrain):
    """Retarget ``motion`` onto the recipe's terrain (augmented when the recipe resizes a box).

    Returns the :class:`RetargetResult`, the terrain the robot moves on, and the resolved config.
    """
    # Scenes solve at the 50 Hz control rate, so the shipped clip is the solved one (no interpolated
    # frames that cut a box edge); the 30 Hz solve rate is the peer benchmark's setting.
    cfg = RetargetCfg(**{"progress": progress_default(), "solve_fps": 50.0, **recipe.retarget})
    if len(recipe.terrain.resize) == 1:
        ((index, height),) = recipe.terrain.resize
        result, target = retarget_augmented(motion, terrain, cfg, box_index=index, height=height)
        return result, target, cfg
    if recipe.terrain.resize:
        target = terrain
        for index, height in recipe.terrain.resize:
            target = target.resized(index, height=height)
        deform = partial(deform_each_box, terrain_old=terrain, terrain_new=target)
        result = retarget_detailed(motion, target, cfg, human_terrain=terrain, deform_points=deform)
        return result, target, cfg
    return retarget_detailed(motion, terrain, cfg), terrain, cfg


def recipe_human_standing(recipe: SceneRecipe) -> np.ndarray:
    """``(T, 2)`` bool at the scene's solve rate (its clip's frames): where the recipe's human
    foot stands on the terrain it moved on (:func:`meshmimic_envs.retarget.metrics.
    human_standing`), the human scaled as :func:`retarget_recipe` scales it. For judging a
    committed clip without rebuilding it."""
    motion, terrain, _ = source_motion_and_terrain(recipe)
    cfg = RetargetCfg(**{"solve_fps": 50.0, **recipe.retarget})
    motion = to_solve_rate(motion, cfg.solve_fps)
    scale = (
        cfg.human_scale if cfg.human_scale is not None else height_ratio(motion, cfg.robot_height)
    )
    keypoints = scale_keypoints(human_keypoints(motion), scale, cfg.scale_about, terrain)
    return human_standing(keypoints, motion.fps, terrain)


def deform_each_box(points, *, terrain_old, terrain_new, falloff: float = 0.3) -> np.ndarray:
    """Terrain augmentation of several boxes at once (``points`` (N, 3) -> moved points).

    A point on a box's surface moves with that box's own deformation only; the other points (the
    ground) move with every changed box's deformation in turn
    (:func:`meshmimic_envs.retarget.augment.deform_points`). Boxes that stand side by side (JCD1's
    two) would otherwise drag each other's surfaces within the falloff: the low box's top lowered
    with the tall box, the tall box's edge raised with the low box.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    out = deform_points(pts, terrain_old, terrain_new, falloff=falloff)
    for old, new in zip(terrain_old.boxes, terrain_new.boxes, strict=True):
        on_box = np.abs(box_sdf(pts, old)[0]) < 1e-6
        if old == new:
            out[on_box] = pts[on_box]
        elif np.any(on_box):
            one_old, one_new = Terrain.from_boxes([old]), Terrain.from_boxes([new])
            out[on_box] = deform_points(pts[on_box], one_old, one_new, falloff=falloff)
    return out


def build_scene(name_or_recipe: str | SceneRecipe, *, out_root: str | Path | None = None) -> Path:
    """Build a scene into ``out_root/<name>`` (default :func:`datasets_root`) and return the folder.

    The folder gets ``terrain.obj`` + ``primitives.json``, ``collision/``, ``clip.npz`` (50 Hz) and
    ``scene.json`` (description, source data and licence, build command and parameters, build
    metrics).
    """
    recipe = scene_recipe(name_or_recipe) if isinstance(name_or_recipe, str) else name_or_recipe
    root = Path(out_root) if out_root is not None else datasets_root()
    t0 = time.perf_counter()
    motion, terrain, report = source_motion_and_terrain(recipe)
    result, terrain, cfg = retarget_recipe(recipe, motion, terrain)
    clip = replace(result.clip, terrain_id=recipe.name, source=recipe.source)
    metrics = result.clip_metrics(terrain)
    seconds_per_frame = metrics.pop("seconds_per_frame", None)
    # the one-frame jump check (retarget.jumps) is printed, not carded, until the committed
    # scenes are rebuilt with it (their cards must rebuild byte-identical meanwhile)
    metrics.pop("clip_jumps", None)
    jump_lines = metrics.pop("jump_warnings", [])
    terrain = replace(terrain, metadata=portable_paths(terrain.metadata))
    build_s = time.perf_counter() - t0
    command = f"meshmimic build-scene {recipe.name}"
    if isinstance(recipe.motion, MotionFile):
        terrain_file = recipe.terrain.file if isinstance(recipe.terrain, MeshFile) else None
        command = (
            f"meshmimic build-scene --motion {recipe.motion.file} --terrain {terrain_file} "
            f"--name {recipe.name}"
        )
    card = {
        "name": recipe.name,
        "description": recipe.description,
        "captured": recipe.captured,
        "motion_origin": "captured" if recipe.captured else "authored, not captured",
        "source": recipe.source,
        "licence": recipe.licence,
        "notes": recipe.notes,
        "build": {
            "command": command,
            "package_version": meshmimic_envs.__version__,
            "recipe": jsonable(recipe.card()),
            "retarget_cfg": card_retarget(
                {k: v for k, v in cfg.to_dict().items() if k != "progress"}
            ),
        },
        "clip": {
            "frames": clip.num_frames,
            "fps": clip.fps,
            "duration_s": round(clip.duration, 3),
            "contact_names": list(clip.contact_names),
            "contact_fraction": np.round(clip.contacts.mean(axis=0), 3).tolist(),
        },
        "terrain": {
            "boxes": len(terrain.boxes),
            "bounds_m": np.round(terrain.bounds(), 3).tolist(),
        },
        "metrics": jsonable(metrics),
        "build_report": without_timings(jsonable(report)),
    }
    if "motion_edits" in report:  # which seconds of the clip are captured, authored or edited
        card["motion_parts"] = jsonable(report["motion_edits"]["motion_parts"])
    folder = save_scene(
        Scene(name=recipe.name, terrain=terrain, clip=clip, card=card), root / recipe.name
    )
    # save_scene wrote the collision pieces (collision/) inside the folder it published
    register_scene(recipe.name, scene_dir=folder)  # gymnasium.make("MeshMimic-X-v0") works at once
    for line in metrics.get("warnings", []) + jump_lines:  # card: metrics.warnings
        print(f"meshmimic build-scene {recipe.name}: WARNING: {line}", file=sys.stderr, flush=True)
    spf = "" if seconds_per_frame is None else f", {seconds_per_frame:.3f} s per retarget frame"
    print(f"built {recipe.name} in {build_s:.1f} s{spf}: {folder}", file=sys.stderr, flush=True)
    return folder


def recipe_from_files(*, motion: str, terrain: str | None, name: str, seconds=None) -> SceneRecipe:
    """A recipe for a user's own data: a motion file (.bvh, 53-joint .npy or HumanMotion .npz) and a
    mesh."""
    return SceneRecipe(
        name=name,
        description=f"user scene from {Path(motion).name}",
        motion=MotionFile(file=str(motion), seconds=seconds),
        terrain=MeshFile(file=str(terrain)) if terrain else FlatGround(),
        captured=True,
        licence="as the user's source data",
        source=f"user data: {motion}, {terrain}",
    )
