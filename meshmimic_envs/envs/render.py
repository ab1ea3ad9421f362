"""Offscreen RGB frames of a tracking env: the robot, the terrain and a translucent ghost of the
reference.

The ghost is the reference pose at the current frame, drawn by adding the robot's geoms a second
time (``mjv_addGeoms`` on a second ``MjData`` holding the reference ``qpos``) with a see-through
colour. Headless: set ``MUJOCO_GL=egl`` (or ``osmesa``) before MuJoCo is imported."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from meshmimic_envs.atomic import atomic_path

GHOST_RGBA = np.array([0.35, 0.65, 1.0, 0.35], dtype=np.float32)
"""Colour of the reference ghost (RGBA)."""


class TrackingRenderer:
    """A ``mujoco.Renderer`` with a camera that follows the robot's pelvis, and the ghost data."""

    def __init__(
        self, env, *, distance: float = 3.5, azimuth: float = 135.0, elevation: float = -20.0
    ):
        m = env.model
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), env.width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), env.height)
        self.renderer = mujoco.Renderer(m, height=env.height, width=env.width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = env.root_body
        self.camera.distance, self.camera.azimuth, self.camera.elevation = (
            distance,
            azimuth,
            elevation,
        )
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = (
            False  # 10 ms a frame instead of ~90
        )
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self.ghost = mujoco.MjData(m)
        self.option = mujoco.MjvOption()
        self.perturb = mujoco.MjvPerturb()

    def ghost_qpos(self, env) -> np.ndarray:
        """The robot qpos the ghost is drawn in: the reference at the env's frame."""
        return env.ref.qpos[env.frame]

    def render(self, env) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 frame."""
        m, scene = env.model, self.renderer.scene
        self.ghost.qpos[env.qpos_slice] = self.ghost_qpos(env)
        mujoco.mj_kinematics(m, self.ghost)
        self.renderer.update_scene(env.data, camera=self.camera)
        first = scene.ngeom
        mujoco.mjv_addGeoms(
            m, self.ghost, self.option, self.perturb, mujoco.mjtCatBit.mjCAT_DYNAMIC, scene
        )
        for i in range(first, scene.ngeom):
            g = scene.geoms[i]
            robot = g.objtype == mujoco.mjtObj.mjOBJ_GEOM and env._geom_is_robot[g.objid]
            g.rgba[:] = GHOST_RGBA if robot else 0.0
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def render_rgb(env) -> np.ndarray:
    """Render ``env`` (a :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv`), creating its renderer
    once."""
    if env._renderer is None:
        env._renderer = TrackingRenderer(env)
    return env._renderer.render(env)


def record_video(
    env,
    path: str | os.PathLike,
    *,
    policy: Callable[[dict], np.ndarray] | None = None,
    max_steps: int | None = None,
    seed: int = 0,
) -> Path:
    """Run one episode of ``env`` (``render_mode="rgb_array"``) and write it as an mp4
    (imageio-ffmpeg).

    ``policy(obs) -> action``; the default holds the default pose (zero action). The episode runs
    until it terminates, is truncated or reaches ``max_steps``; the video plays at the control rate
    (50 fps)."""
    import imageio.v2 as imageio

    base = getattr(env, "unwrapped", env)
    if base.render_mode != "rgb_array":
        from meshmimic_envs.errors import InvalidConfig

        raise InvalidConfig(
            f"record_video needs render_mode='rgb_array', the env has {base.render_mode!r}"
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    obs, _ = env.reset(seed=seed)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    frames = [env.render()]
    steps = 0
    while max_steps is None or steps < max_steps:
        obs, _, terminated, truncated, _ = env.step(policy(obs) if policy else zero)
        frames.append(env.render())
        steps += 1
        if terminated or truncated:
            break

    with atomic_path(path) as tmp:
        imageio.mimwrite(tmp, frames, fps=base.metadata["render_fps"], macro_block_size=1)
    return path
