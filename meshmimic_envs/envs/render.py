"""Offscreen RGB frames of a tracking env: the robot, the terrain and a translucent ghost of the reference.

The ghost is the reference pose at the current frame, drawn by adding the robot's geoms a second time
(``mjv_addGeoms`` on a second ``MjData`` holding the reference ``qpos``) with a see-through colour.
Headless: set ``MUJOCO_GL=egl`` (or ``osmesa``) before MuJoCo is imported.
"""

from __future__ import annotations

import mujoco
import numpy as np

GHOST_RGBA = np.array([0.35, 0.65, 1.0, 0.35], dtype=np.float32)
"""Colour of the reference ghost (RGBA)."""


class TrackingRenderer:
    """A ``mujoco.Renderer`` with a camera that follows the robot's pelvis, and the ghost data."""

    def __init__(self, env, *, distance: float = 3.5, azimuth: float = 135.0, elevation: float = -20.0):
        m = env.model
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), env.width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), env.height)
        self.renderer = mujoco.Renderer(m, height=env.height, width=env.width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = env.root_body
        self.camera.distance, self.camera.azimuth, self.camera.elevation = distance, azimuth, elevation
        self.ghost = mujoco.MjData(m)
        self.option = mujoco.MjvOption()
        self.perturb = mujoco.MjvPerturb()

    def render(self, env) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 frame."""
        m, scene = env.model, self.renderer.scene
        self.ghost.qpos[env.qpos_slice] = env.ref.qpos[env.frame]
        mujoco.mj_kinematics(m, self.ghost)
        self.renderer.update_scene(env.data, camera=self.camera)
        first = scene.ngeom
        mujoco.mjv_addGeoms(m, self.ghost, self.option, self.perturb, mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
        for i in range(first, scene.ngeom):
            g = scene.geoms[i]
            robot = g.objtype == mujoco.mjtObj.mjOBJ_GEOM and env._geom_is_robot[g.objid]
            g.rgba[:] = GHOST_RGBA if robot else 0.0
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def render_rgb(env) -> np.ndarray:
    """Render ``env`` (a :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv`), creating its renderer once."""
    if env._renderer is None:
        env._renderer = TrackingRenderer(env)
    return env._renderer.render(env)
