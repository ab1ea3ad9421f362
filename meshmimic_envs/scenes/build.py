"""``build_scene``: run the pipeline (human motion -> terrain -> MeshRetarget -> clip) into
``datasets/<Scene>/``.

Deterministic: every random choice is seeded by the recipe, so ``meshmimic build-scene <Scene>``
rebuilds the committed scene byte for byte (with the same library versions): the clip is written
with fixed zip dates (:func:`meshmimic_envs.npz.savez_deterministic`), the card holds no timings
(they are printed) and no machine's paths (files under the asset cache or the CMU folder are
written as ``$MESHMIMIC_CACHE/...`` and ``$MESHMIMIC_CMU_DIR/...``).
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.scenes.recipes import MotionSource, SceneRecipe, TerrainSource, scene_recipe


def _window(motion, seconds):
    if seconds is None:
        return motion
    start, stop = (int(round(s * motion.fps)) for s in seconds)
    return motion.slice(start, min(stop + 1, motion.num_frames))


def _load_file_motion(path: str):
    from meshmimic_envs.human.files import load_motion_file

    return load_motion_file(path)


def source_motion_and_terrain(recipe: SceneRecipe, work_dir: Path | None = None):
    """The human motion and the (un-augmented) terrain of a recipe, plus a report dict."""
    from meshmimic_envs.terrain import Box, Terrain

    m, t = recipe.motion, recipe.terrain
    report: dict = {}
    terrain = None
    if m.kind == "climb":
        from meshmimic_envs.human import load_climb

        motion = _window(load_climb(m.sequence), m.seconds)
    elif m.kind == "bvh":
        from meshmimic_envs.assets import cmu_dir
        from meshmimic_envs.human.bvh import load_bvh

        motion = _window(load_bvh(cmu_dir() / m.file), m.seconds)
    elif m.kind == "file":
        motion = _window(_load_file_motion(m.file), m.seconds)
    elif m.kind == "authored":
        from meshmimic_envs.human import authored

        motion, plan = getattr(authored, m.authored)(**m.params)
        terrain = Terrain.from_boxes([_terrain_box(b) for b in plan.boxes], name=recipe.name)
        report["contact_plan"] = plan_summary(plan)
    elif m.kind == "capture":
        motion, terrain, report = _reconstructed(recipe, work_dir)
    else:
        raise InvalidConfig(f"recipe {recipe.name}: unknown motion kind {m.kind!r}")
    if m.loop_seconds is not None:
        from meshmimic_envs.human.loop import loop_motion

        # Loop at 120 Hz so the cycle length is not rounded to a 30 fps frame.
        motion, cycle = loop_motion(motion.resample(max(motion.fps, 120.0)), m.loop_seconds)
        report["loop"] = {
            "cycle_start_frame": cycle.start,
            "cycle_frames": cycle.length,
            "cycle_s": cycle.length / motion.fps,
            "cycle_displacement_m": [round(float(x), 4) for x in cycle.displacement],
            "seam_mismatch_m": round(cycle.mismatch, 4),
        }

    if t.kind == "climb":
        from meshmimic_envs.assets import climb_box_files

        terrain = Terrain.from_mesh_files(climb_box_files(t.sequence), name=recipe.name)
    elif t.kind == "flat":
        terrain = Terrain.flat(name=recipe.name)
    elif t.kind == "boxes":
        terrain = Terrain.from_boxes(
            [
                Box(
                    center=(b.center_xy[0], b.center_xy[1], b.height / 2),
                    half_extents=(b.size_xy[0] / 2, b.size_xy[1] / 2, b.height / 2),
                    yaw=b.yaw,
                )
                for b in t.boxes
            ],
            name=recipe.name,
        )
    elif t.kind == "file":
        terrain = Terrain.from_mesh_files([t.file], name=recipe.name)
    elif t.kind in ("authored", "reconstructed"):
        if terrain is None:
            raise InvalidConfig(
                f"recipe {recipe.name}: terrain kind {t.kind!r} needs a motion that brings one"
            )
    else:
        raise InvalidConfig(f"recipe {recipe.name}: unknown terrain kind {t.kind!r}")
    if m.kind == "climb" and m.params:
        motion, report["motion_edits"] = _edit_climb(recipe, motion, terrain)
    return motion, terrain, report


def _edit_climb(recipe: SceneRecipe, motion, terrain):
    """The edits a climbing recipe names in ``motion.params`` (``free_arm_edit``,
    ``prepend_jump``: see :func:`meshmimic_envs.human.splice.edit_capture`), on the capture's own
    (un-augmented) terrain."""
    from meshmimic_envs.human.splice import edit_capture

    m = recipe.motion
    unknown = sorted(set(m.params) - {"free_arm_edit", "prepend_jump"})
    if unknown:
        raise InvalidConfig(
            f"recipe {recipe.name}: unknown climb edits {unknown}; valid: free_arm_edit, "
            "prepend_jump"
        )
    clock_start = m.seconds[0] if m.seconds is not None else 0.0
    return edit_capture(motion, terrain, clock_start=clock_start, **m.params)


def _terrain_box(box):
    """A terrain :class:`Box` from an authored plan's axis-aligned box (min and max corners)."""
    from meshmimic_envs.terrain import Box

    lo, hi = np.asarray(box.min_corner, float), np.asarray(box.max_corner, float)
    return Box(center=tuple((lo + hi) / 2), half_extents=tuple((hi - lo) / 2))


def plan_summary(plan) -> dict:
    try:
        return json.loads(json.dumps(asdict(plan), default=lambda o: np.asarray(o).tolist()))
    except TypeError:
        return {"plan": str(plan)}


def _reconstructed(recipe: SceneRecipe, work_dir: Path | None):
    """Synthesise a monocular capture of a climbing sequence, then reconstruct motion and terrain
    from it.

    The reconstruction sees only the bundle (depth of unknown scale, camera, keypoints, body in the
    camera frame); the truth is used for the report's metrics alone.
    """
    from meshmimic_envs.capture.synthetic import climb_capture
    from meshmimic_envs.reconstruct import ReconstructCfg, reconstruct

    m = recipe.motion
    frames = None
    if m.seconds is not None:
        frames = (int(round(m.seconds[0] * 120)), int(round(m.seconds[1] * 120)))
    bundle, _, _, _ = climb_capture(
        m.sequence,
        frames=frames,
        fps=float(m.params.get("fps", 30.0)),
        noise=m.params.get("noise", "medium"),
        seed=int(m.params.get("seed", 0)),
    )
    from meshmimic_envs.progress import progress_default

    motion, terrain, report = reconstruct(bundle, ReconstructCfg(), progress=progress_default())
    return motion, replace(terrain, name=recipe.name), {"reconstruction": report}


def retarget_recipe(recipe: SceneRecipe, motion, terrain):
    """Retarget ``motion`` onto the recipe's terrain (augmented when the recipe resizes a box).

    Returns the :class:`RetargetResult`, the terrain the robot moves on, and the resolved config.
    """
    from meshmimic_envs.progress import progress_default
    from meshmimic_envs.retarget import RetargetCfg, retarget_detailed

    # Scenes solve at the 50 Hz control rate, so the shipped clip is the solved one (no interpolated
    # frames that cut a box edge); the 30 Hz solve rate is the peer benchmark's setting.
    cfg = RetargetCfg(**{"progress": progress_default(), "solve_fps": 50.0, **recipe.retarget})
    if len(recipe.terrain.resize) == 1:
        from meshmimic_envs.retarget.augment import retarget_augmented

        ((index, height),) = recipe.terrain.resize
        result, target = retarget_augmented(motion, terrain, cfg, box_index=index, height=height)
        return result, target, cfg
    if recipe.terrain.resize:
        from functools import partial

        target = terrain
        for index, height in recipe.terrain.resize:
            target = target.resized(index, height=height)
        deform = partial(deform_each_box, terrain_old=terrain, terrain_new=target)
        result = retarget_detailed(motion, target, cfg, human_terrain=terrain, deform_points=deform)
        return result, target, cfg
    return retarget_detailed(motion, terrain, cfg), terrain, cfg


def deform_each_box(points, *, terrain_old, terrain_new, falloff: float = 0.3) -> np.ndarray:
    """Terrain augmentation of several boxes at once (``points`` (N, 3) -> moved points).

    A point on a box's surface moves with that box's own deformation only; the other points (the
    ground) move with every changed box's deformation in turn
    (:func:`meshmimic_envs.retarget.augment.deform_points`). Boxes that stand side by side (JCD1's
    two) would otherwise drag each other's surfaces within the falloff: the low box's top lowered
    with the tall box, the tall box's edge raised with the low box.
    """
    from meshmimic_envs.retarget.augment import deform_points
    from meshmimic_envs.terrain import Terrain
    from meshmimic_envs.terrain.sdf import box_sdf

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
    from meshmimic_envs.scenes.scene import Scene, datasets_root, save_scene

    recipe = scene_recipe(name_or_recipe) if isinstance(name_or_recipe, str) else name_or_recipe
    root = Path(out_root) if out_root is not None else datasets_root()
    t0 = time.perf_counter()
    motion, terrain, report = source_motion_and_terrain(recipe, work_dir=None)
    result, terrain, cfg = retarget_recipe(recipe, motion, terrain)
    clip = replace(result.clip, terrain_id=recipe.name, source=recipe.source)
    metrics = result.clip_metrics(terrain)
    seconds_per_frame = metrics.pop("seconds_per_frame", None)
    terrain = replace(terrain, metadata=portable_paths(terrain.metadata))
    build_s = time.perf_counter() - t0
    command = (
        f"meshmimic build-scene {recipe.name}"
        if recipe.motion.kind != "file"
        else f"meshmimic build-scene --motion {recipe.motion.file} --terrain {recipe.terrain.file} "
        f"--name {recipe.name}"
    )
    import meshmimic_envs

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
            "recipe": json.loads(json.dumps(asdict(recipe))),
            "retarget_cfg": {k: v for k, v in cfg.to_dict().items() if k != "progress"},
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
        "metrics": _jsonable(metrics),
        "build_report": _without_timings(_jsonable(report)),
    }
    if "motion_edits" in report:  # which seconds of the clip are captured, authored or edited
        card["motion_parts"] = _jsonable(report["motion_edits"]["motion_parts"])
    folder = save_scene(
        Scene(name=recipe.name, terrain=terrain, clip=clip, card=card), root / recipe.name
    )
    from meshmimic_envs.envs.registration import register_scene

    # save_scene wrote the collision pieces (collision/) inside the folder it published
    register_scene(recipe.name, scene_dir=folder)  # gymnasium.make("MeshMimic-X-v0") works at once
    spf = "" if seconds_per_frame is None else f", {seconds_per_frame:.3f} s per retarget frame"
    print(f"built {recipe.name} in {build_s:.1f} s{spf}: {folder}", file=sys.stderr, flush=True)
    return folder


TIMING_KEYS = frozenset({"timings", "seconds_per_frame"})
"""Keys of a build report that hold wall-clock times: left out of the card (a rebuild would
rewrite it)."""


def _without_timings(obj):
    if isinstance(obj, dict):
        return {k: _without_timings(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [_without_timings(v) for v in obj]
    return obj


def portable_paths(obj):
    """``obj`` (JSON-like) with every string path under the asset cache written as
    ``$MESHMIMIC_CACHE/<relative>`` and under the CMU folder as ``$MESHMIMIC_CMU_DIR/<relative>``
    (a committed file names no machine's folders)."""
    import os

    from meshmimic_envs.assets import cache_dir, cmu_dir
    from meshmimic_envs.errors import AssetUnavailable

    named = [(cache_dir(), "$MESHMIMIC_CACHE")]
    try:
        named.append((cmu_dir(), "$MESHMIMIC_CMU_DIR"))
    except AssetUnavailable:
        pass
    roots = [(str(p), n) for folder, n in named for p in dict.fromkeys((folder, folder.resolve()))]

    def fix(value):
        if isinstance(value, dict):
            return {k: fix(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return type(value)(fix(v) for v in value)
        if isinstance(value, str):
            for root, name in roots:
                if value.startswith(root + os.sep):
                    return name + "/" + Path(value).relative_to(root).as_posix()
        return value

    return fix(obj)


def _jsonable(obj):
    return json.loads(json.dumps(obj, default=lambda o: np.asarray(o).tolist()))


def recipe_from_files(*, motion: str, terrain: str | None, name: str, seconds=None) -> SceneRecipe:
    """A recipe for a user's own data: a motion file (.bvh, 53-joint .npy or HumanMotion .npz) and a
    mesh."""
    return SceneRecipe(
        name=name,
        description=f"user scene from {Path(motion).name}",
        motion=MotionSource(kind="file", file=str(motion), seconds=seconds),
        terrain=TerrainSource(kind="file", file=str(terrain))
        if terrain
        else TerrainSource(kind="flat"),
        captured=True,
        licence="as the user's source data",
        source=f"user data: {motion}, {terrain}",
    )
