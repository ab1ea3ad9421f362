"""Building a recipe's sources: one function for each kind of motion source and terrain source.

:func:`build_motion` and :func:`build_terrain` dispatch on the source's dataclass
(:func:`functools.singledispatch`), so a new kind of source is a dataclass in
:mod:`meshmimic_envs.scenes.recipes` plus one ``@build_motion.register`` function here.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from functools import singledispatch
from typing import NamedTuple

import numpy as np

from meshmimic_envs.assets import climb_box_files, cmu_dir
from meshmimic_envs.capture.synthetic import climb_capture
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human.bvh import load_bvh
from meshmimic_envs.human.files import load_motion_file
from meshmimic_envs.human.mocap import load_climb
from meshmimic_envs.human.motion import HumanMotion
from meshmimic_envs.motions.edit import edit_capture
from meshmimic_envs.motions.jump import author_jump_onto_box
from meshmimic_envs.motions.loop import loop_motion
from meshmimic_envs.motions.plan import AuthoredMotion
from meshmimic_envs.motions.vault import author_safety_vault
from meshmimic_envs.progress import progress_default
from meshmimic_envs.reconstruct import LEGACY_SETTINGS, ReconstructCfg, reconstruct
from meshmimic_envs.scenes.card import jsonable
from meshmimic_envs.scenes.recipes import (
    AuthoredJump,
    AuthoredVault,
    ClimbBoxes,
    ClimbCapture,
    CmuBvh,
    FlatGround,
    GivenBoxes,
    MeshFile,
    MotionFile,
    PlanBoxes,
    ReconstructedTerrain,
    SceneRecipe,
    Seconds,
    SyntheticCapture,
)
from meshmimic_envs.terrain import Box, Terrain


class SourceMotion(NamedTuple):
    """A motion source built: the human motion, the terrain it brings (an authored plan's boxes,
    a reconstruction; else None) and a report for the scene card."""

    motion: HumanMotion
    terrain: Terrain | None
    report: dict


def _window(motion: HumanMotion, seconds: Seconds | None) -> HumanMotion:
    if seconds is None:
        return motion
    start, stop = (int(round(s * motion.fps)) for s in seconds)
    return motion.slice(start, min(stop + 1, motion.num_frames))


def _unknown(kind: str, source: object, registry) -> InvalidConfig:
    valid = ", ".join(sorted(t.__name__ for t in registry if t is not object))
    return InvalidConfig(f"unknown {kind} source {type(source).__name__}; valid: {valid}")


@singledispatch
def build_motion(source: object, name: str) -> SourceMotion:
    """The human motion of a motion source (``name``: the scene's, for the terrain it brings)."""
    raise _unknown("motion", source, build_motion.registry)


@build_motion.register
def _climb(source: ClimbCapture, name: str) -> SourceMotion:
    # edits need the terrain: source_motion_and_terrain applies them (edit_source)
    return SourceMotion(_window(load_climb(source.sequence), source.seconds), None, {})


@build_motion.register
def _bvh(source: CmuBvh, name: str) -> SourceMotion:
    motion = _window(load_bvh(cmu_dir() / source.file), source.seconds)
    if source.loop_seconds is None:
        return SourceMotion(motion, None, {})
    # Loop at 120 Hz so the cycle length is not rounded to a 30 fps frame.
    motion, cycle = loop_motion(motion.resample(max(motion.fps, 120.0)), source.loop_seconds)
    loop = {
        "cycle_start_frame": cycle.start,
        "cycle_frames": cycle.length,
        "cycle_s": cycle.length / motion.fps,
        "cycle_displacement_m": [round(float(x), 4) for x in cycle.displacement],
        "seam_mismatch_m": round(cycle.mismatch, 4),
    }
    return SourceMotion(motion, None, {"loop": loop})


@build_motion.register
def _file(source: MotionFile, name: str) -> SourceMotion:
    return SourceMotion(_window(load_motion_file(source.file), source.seconds), None, {})


@singledispatch
def author(source: object) -> AuthoredMotion:
    """The authored motion (and its contact plan) of an authored recipe source."""
    raise _unknown("authored motion", source, author.registry)


@author.register
def _jump(source: AuthoredJump) -> AuthoredMotion:
    return author_jump_onto_box(**source.arguments())


@author.register
def _vault(source: AuthoredVault) -> AuthoredMotion:
    return author_safety_vault(**source.arguments())


def _authored(source: AuthoredJump | AuthoredVault, name: str) -> SourceMotion:
    motion, plan = author(source)
    terrain = Terrain.from_boxes([_terrain_box(b) for b in plan.boxes], name=name)
    return SourceMotion(motion, terrain, {"contact_plan": jsonable(asdict(plan))})


build_motion.register(AuthoredJump, _authored)
build_motion.register(AuthoredVault, _authored)


@build_motion.register
def _reconstructed(source: SyntheticCapture, name: str) -> SourceMotion:
    """Synthesise a monocular capture of a climbing sequence, then reconstruct motion and terrain
    from it.

    The reconstruction sees only the bundle (depth of unknown scale, camera, keypoints, body in the
    camera frame); the truth is used for the report's metrics alone.
    """
    frames = None
    if source.seconds is not None:
        frames = (int(round(source.seconds[0] * 120)), int(round(source.seconds[1] * 120)))
    bundle, _, _, _ = climb_capture(
        source.sequence, frames=frames, fps=source.fps, noise=source.noise, seed=source.seed
    )
    # the settings CB1 was built with (issue 20 changed the defaults; rebuild to adopt them)
    cfg = ReconstructCfg(**LEGACY_SETTINGS)
    motion, terrain, report = reconstruct(bundle, cfg, progress=progress_default())
    return SourceMotion(motion, replace(terrain, name=name), {"reconstruction": report})


def _terrain_box(box) -> Box:
    """A terrain :class:`Box` from an authored plan's axis-aligned box (min and max corners)."""
    lo, hi = np.asarray(box.min_corner, float), np.asarray(box.max_corner, float)
    return Box(center=tuple((lo + hi) / 2), half_extents=tuple((hi - lo) / 2))


@singledispatch
def build_terrain(source: object, name: str, brought: Terrain | None) -> Terrain:
    """The (un-augmented) terrain of a terrain source; ``brought`` is the terrain the motion
    source brought (:class:`SourceMotion`), which :class:`PlanBoxes` and
    :class:`ReconstructedTerrain` take."""
    raise _unknown("terrain", source, build_terrain.registry)


@build_terrain.register
def _climb_boxes(source: ClimbBoxes, name: str, brought: Terrain | None) -> Terrain:
    return Terrain.from_mesh_files(climb_box_files(source.sequence), name=name)


@build_terrain.register
def _flat(source: FlatGround, name: str, brought: Terrain | None) -> Terrain:
    return Terrain.flat(name=name)


@build_terrain.register
def _given_boxes(source: GivenBoxes, name: str, brought: Terrain | None) -> Terrain:
    boxes = [
        Box(
            center=(b.center_xy[0], b.center_xy[1], b.height / 2),
            half_extents=(b.size_xy[0] / 2, b.size_xy[1] / 2, b.height / 2),
            yaw=b.yaw,
        )
        for b in source.boxes
    ]
    return Terrain.from_boxes(boxes, name=name)


@build_terrain.register
def _mesh_file(source: MeshFile, name: str, brought: Terrain | None) -> Terrain:
    return Terrain.from_mesh_files([source.file], name=name)


def _brought(source: PlanBoxes | ReconstructedTerrain, name: str, brought: Terrain | None):
    if brought is None:  # SceneRecipe pairs these with a motion that brings one
        raise InvalidConfig(f"recipe {name}: {type(source).__name__} needs a motion that brings it")
    return brought


build_terrain.register(PlanBoxes, _brought)
build_terrain.register(ReconstructedTerrain, _brought)


def source_motion_and_terrain(recipe: SceneRecipe) -> tuple[HumanMotion, Terrain, dict]:
    """The human motion and the (un-augmented) terrain of a recipe, plus a report dict.

    A :class:`ClimbCapture`'s edits run last, on the capture's own (un-augmented) terrain.
    """
    motion, brought, report = build_motion(recipe.motion, recipe.name)
    terrain = build_terrain(recipe.terrain, recipe.name, brought)
    edits = recipe.motion.edits if isinstance(recipe.motion, ClimbCapture) else None
    if edits is not None:
        seconds = recipe.motion.seconds
        motion, report["motion_edits"] = edit_capture(
            motion,
            terrain,
            clock_start=seconds[0] if seconds is not None else 0.0,
            free_arm_edit=edits.free_arm_edit,
            prepend_jump=edits.prepend_jump,
        )
    return motion, terrain, dict(report)
