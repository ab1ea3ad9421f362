"""Small scenes for tests, benchmarks and smoke runs without built datasets.

The clips come from :func:`meshmimic_envs.clips.kinematics.clip_from_qpos`: the default stance held
still, or a squat made by interpolating joint angles, with the pelvis height chosen every frame so
that the lowest foot collision point touches the ground (z = 0)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from meshmimic_envs.clips.kinematics import clip_from_qpos
from meshmimic_envs.robots import g1
from meshmimic_envs.scenes.scene import Scene, save_scene
from meshmimic_envs.terrain import Box, Terrain

SQUAT_POSE = {
    "left_hip_pitch_joint": -0.9,
    "right_hip_pitch_joint": -0.9,
    "left_knee_joint": 1.6,
    "right_knee_joint": 1.6,
    "left_ankle_pitch_joint": -0.75,
    "right_ankle_pitch_joint": -0.75,
    "left_shoulder_pitch_joint": -0.6,
    "right_shoulder_pitch_joint": -0.6,
    "left_elbow_joint": 0.2,
    "right_elbow_joint": 0.2,
    "waist_pitch_joint": 0.2,
}
"""Joint targets (rad) of the squat motion; the other joints keep the default stance."""


def foot_clearance(qpos: np.ndarray) -> np.ndarray:
    """Height (m) of the lowest foot collision point (capsules and spheres) for each row of ``qpos
    (T, 36)``."""
    model = g1.g1_model(actuators=False)
    data = mujoco.MjData(model)
    feet = [
        i
        for i in range(model.ngeom)
        if "_foot" in model.geom(i).name and model.geom(i).name.endswith("_collision")
    ]
    out = np.empty(len(qpos))
    for t, q in enumerate(np.atleast_2d(qpos)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        low = np.inf
        for g in feet:
            radius, half = model.geom_size[g, 0], model.geom_size[g, 1]
            axis_z = abs(data.geom_xmat[g, 8])  # z component of the geom's local z axis
            extent = radius + (
                half * axis_z if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0
            )
            low = min(low, data.geom_xpos[g, 2] - extent)
        out[t] = low
    return out


def motion_qpos(
    motion: Literal["stand", "squat"] = "stand",
    *,
    seconds: float = 2.0,
    fps: float = 50.0,
    xy: tuple[float, float] = (0.0, 0.0),
    yaw: float = 0.0,
) -> np.ndarray:
    """``qpos (T, 36)`` of a motion with the feet on the ground (root quat wxyz, rotated by ``yaw``
    rad)."""
    t = np.arange(int(round(seconds * fps)) + 1) / fps
    q = np.tile(g1.default_qpos(), (len(t), 1))
    q[:, :2] = xy
    q[:, 3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    if motion == "squat":
        target = g1.DEFAULT_JOINT_POS.copy()
        for name, value in SQUAT_POSE.items():
            target[g1.joint_index(name)] = value
        phase = 0.5 - 0.5 * np.cos(2 * np.pi * t / seconds)  # 0 -> 1 -> 0, smooth
        q[:, 7:] = g1.DEFAULT_JOINT_POS + phase[:, None] * (target - g1.DEFAULT_JOINT_POS)
    elif motion != "stand":
        raise ValueError(f"unknown motion {motion!r}; valid choices: stand, squat")
    q[:, 2] -= foot_clearance(q)
    return q


def make_test_scene(
    folder: str | os.PathLike,
    *,
    motion: Literal["stand", "squat"] = "stand",
    seconds: float = 2.0,
    box: bool = True,
    name: str | None = None,
    repeats: int = 1,
) -> Path:
    """Write a scene folder: flat ground (plus a 0.3 m box, 0.5 m x 1.2 m, centred 1 m ahead, if
    ``box``) and a 50 Hz G1 clip of ``motion`` (``seconds`` long) played ``repeats`` times."""

    folder = Path(folder)
    name = name or folder.name
    terrain = (
        Terrain.from_boxes(
            [Box(center=(1.0, 0.0, 0.15), half_extents=(0.25, 0.6, 0.15))], name=name
        )
        if box
        else Terrain.flat(name=name)
    )
    one = motion_qpos(motion, seconds=seconds)  # first and last frames are the stance
    qpos = np.concatenate([one[:-1]] * repeats + [one[-1:]])
    clip = clip_from_qpos(
        qpos,
        50.0,
        terrain_id=name,
        source=f"synthetic {motion} (meshmimic_envs.envs.testing)",
        contacts=np.tile([True, True, False, False], (len(qpos), 1)),
    )
    card = {
        "description": f"test scene: the G1 {motion}s"
        + (f" {repeats} times ({seconds:g} s each)" if repeats > 1 else "")
        + " on flat ground"
        + (" beside a 0.3 m box" if box else ""),
        "source": "synthetic, authored, not captured",
        "licence": "Apache-2.0",
        "build": {
            "command": f"meshmimic_envs.envs.testing.make_test_scene(folder, motion={motion!r})"
        },
    }
    return save_scene(Scene(name=name, terrain=terrain, clip=clip, card=card), folder)
