"""The viewer's picture drawn by MuJoCo's own offscreen renderer: ``meshmimic view --record``'s
default path.

Without a GPU, MuJoCo's OpenGL renderer (EGL on Mesa's llvmpipe here) draws a 640x480 frame of the
viewer's world 2.3x faster than the browser's WebGL client rendering in a headless Chromium and
sending the frame back (docs/benchmarks.md, "Viewer"). It draws what
the browser view draws, from the same :class:`~meshmimic_envs.view.playback.Playback`: the N
robots side by side, each with its copy of the terrain, the see-through reference ghosts, the
human stick figure and the contact marks; a robot is tinted red from the frame where its episode
terminated. Text labels are left out (MuJoCo's renderer has no text in its 3D scene).
"""

from __future__ import annotations

import mujoco
import numpy as np

from meshmimic_envs.view.app import (
    CONTACT_RGB,
    GHOST_OPACITY,
    GHOST_RGB,
    HUMAN_RGB,
    overview_camera,
    recolour,
)
from meshmimic_envs.view.playback import CONTACT_BODIES, Playback

TERMINATED_RGBA = (0.85, 0.25, 0.2, 1.0)
"""A robot's colour from the frame where its episode terminated."""


class OffscreenView:
    """``OffscreenView(playback, width=640, height=480)``; :meth:`render` ``(frame)`` returns an
    ``(H, W, 3)`` uint8 picture of timeline frame ``frame``. Call :meth:`close` (or use it as a
    context manager) to free the GL context."""

    def __init__(
        self,
        playback: Playback,
        *,
        width: int = 640,
        height: int = 480,
        human_offset=(0.0, 0.0, 0.0),
    ):
        self.pb = pb = playback
        self.model = m = pb.model
        recolour(m)
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
        self.renderer = mujoco.Renderer(m, height=height, width=width, max_geom=20000)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
            self.renderer.scene.flags[flag] = 0
        self.data = mujoco.MjData(m)
        self.opt = mujoco.MjvOption()
        self.pert = mujoco.MjvPerturb()
        self.human_offset = np.asarray(human_offset, float)
        self._xpos, _ = pb.body_poses("robot")
        self._xpos = self._xpos + pb.offsets[:, None, None, :]
        self._root = next(
            b for b in range(1, m.nbody) if m.body_parentid[b] == 0 and m.body_jntnum[b]
        )
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._overview = (
            overview_camera(self._xpos, pb.offsets, self._root) if pb.num_robots > 1 else None
        )
        self._contact_body = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot/" + CONTACT_BODIES.get(c, ""))
            for c in pb.contact_names
        ]

    def _set_camera(self, i: int) -> None:
        cam = self.camera
        if self._overview is not None:
            position, look_at = self._overview
            d = look_at - position
            cam.distance = float(np.linalg.norm(d))
            cam.lookat[:] = look_at
            cam.azimuth = float(np.degrees(np.arctan2(d[1], d[0])))
            cam.elevation = float(np.degrees(np.arcsin(d[2] / cam.distance)))
        else:  # the browser view's tracking camera (mjviser: azimuth 120, elevation 18, 4 m)
            cam.lookat[:] = self._xpos[0, i, self._root]
            cam.distance, cam.azimuth, cam.elevation = 4.0, 120.0, -18.0

    def _add(self, qpos, offset, catmask: int, rgba=None, floor: bool = False) -> None:
        """The geoms of the world posed at ``qpos``, shifted by ``offset``, into the scene
        (the floor plane only with ``floor``)."""
        scn, m, d = self.renderer.scene, self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        start = scn.ngeom
        mujoco.mjv_addGeoms(m, d, self.opt, self.pert, catmask, scn)
        for j in range(start, scn.ngeom):
            g = scn.geoms[j]
            plane = g.objtype == mujoco.mjtObj.mjOBJ_GEOM and (
                m.geom_type[g.objid] == mujoco.mjtGeom.mjGEOM_PLANE
            )
            if plane and not floor:
                g.rgba[3] = 0.0  # one floor is enough
            g.pos[:] = g.pos + offset
            if rgba is not None:
                g.rgba[:] = rgba

    def _add_geom(self, kind, size, pos, rgba, frm=None, to=None) -> None:
        scn = self.renderer.scene
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(
            g,
            kind,
            np.asarray(size, float),
            np.asarray(pos, float),
            np.eye(3).ravel(),
            np.asarray(rgba, np.float32),
        )
        if frm is not None:
            mujoco.mjv_connector(
                g, kind, float(size[0]), np.asarray(frm, float), np.asarray(to, float)
            )
        scn.ngeom += 1

    def render(self, i: int) -> np.ndarray:
        pb, m = self.pb, self.model
        self._set_camera(i)
        d = self.data
        d.qpos[:] = pb.qpos[0, i]
        mujoco.mj_kinematics(m, d)
        self.renderer.update_scene(d, camera=self.camera)  # robot 0 and the terrain
        scn = self.renderer.scene
        scn.ngeom = 0
        dynamic, static = mujoco.mjtCatBit.mjCAT_DYNAMIC, mujoco.mjtCatBit.mjCAT_STATIC
        for k in range(pb.num_robots):
            end = pb.terminal_frame(k)
            tint = TERMINATED_RGBA if end is not None and i >= end else None
            self._add(pb.qpos[k, i], pb.offsets[k], static, floor=k == 0)  # its terrain copy
            self._add(pb.qpos[k, i], pb.offsets[k], dynamic, tint)
            if pb.ghost_qpos is not None:
                ghost = (*(c / 255 for c in GHOST_RGB), GHOST_OPACITY)
                self._add(pb.ghost_qpos[k, i], pb.offsets[k], dynamic, ghost)
        held = pb.contact_state(i)
        xpos = pb.body_poses("ghost" if pb.ghost_qpos is not None else "robot")[0]
        red = (*(c / 255 for c in CONTACT_RGB), 1.0)
        for k in range(pb.num_robots):
            for c in np.flatnonzero(held[k]):
                b = self._contact_body[c]
                if b >= 0:
                    self._add_geom(
                        mujoco.mjtGeom.mjGEOM_SPHERE,
                        (0.045, 0, 0),
                        xpos[k, i, b] + pb.offsets[k],
                        red,
                    )
        h = pb.human
        if h is not None:
            p = h.positions[min(int(pb.ref_frame[0, i]), len(h.positions) - 1)]
            p = p + self.human_offset + pb.offsets[0]
            magenta = (*(c / 255 for c in HUMAN_RGB), 1.0)
            for a, b in h.bones:
                self._add_geom(
                    mujoco.mjtGeom.mjGEOM_CAPSULE, (0.0125, 0, 0), p[a], magenta, p[a], p[b]
                )
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> OffscreenView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
