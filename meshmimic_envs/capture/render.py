"""The virtual hand-held camera of a synthetic capture (a smoothed look-at of the pelvis from a
slowly orbiting position, plus shake) and MuJoCo's offscreen depth + segmentation renderer of the
terrain and the body proxy (``MUJOCO_GL=egl``; pixels at the far plane get depth 0)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d


@dataclass(kw_only=True)
class CameraCfg:
    """The virtual hand-held camera."""

    width: int = 320
    """Image width, pixels."""
    height: int = 240
    """Image height, pixels."""
    fovy_deg: float = 60.0
    """Vertical field of view, degrees."""
    distance: float = 3.5
    """Horizontal distance from the (smoothed) pelvis, m."""
    cam_height: float = 1.6
    """Camera height above the ground, m."""
    orbit_amplitude_deg: float = 12.0
    """Amplitude of the slow orbit about the person, degrees."""
    orbit_period: float = 8.0
    """Period of the orbit, s."""
    follow_smoothing: float = 0.5
    """Gaussian smoothing of the followed pelvis trajectory, s."""
    shake_pos: float = 0.01
    """Hand-held shake of the camera position (true motion, not an error), m."""
    shake_rot_deg: float = 0.3
    """Hand-held shake of the camera orientation, degrees."""
    far: float = 30.0
    """Far clipping distance, m (pixels there get no depth)."""


def camera_intrinsics(cam: CameraCfg) -> np.ndarray:
    """``(3, 3)`` K of square pixels with the principal point at the image centre (pixel centres
    integer)."""
    fy = 0.5 * cam.height / np.tan(np.radians(cam.fovy_deg) / 2)
    return np.array([[fy, 0, (cam.width - 1) / 2], [0, fy, (cam.height - 1) / 2], [0, 0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` OpenCV camera-to-world rotations (x right, y down, z forward) looking at
    target."""
    z = target - eye
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def _rotvec_matrix(rv: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(rv.shape[:-1] + (3, 3))


def camera_path(
    pelvis_w: np.ndarray, fps: float, cam: CameraCfg, terrain, rng: np.random.Generator
) -> np.ndarray:
    """``(T, 4, 4)`` true camera-to-world poses following ``pelvis_w (T, 3)``, metres.

    The orbit's mean azimuth is the one of 16 candidates whose camera path keeps the most clearance
    from the terrain solids (ties broken by ``rng``).
    """
    t = np.arange(len(pelvis_w)) / fps
    target = gaussian_filter1d(pelvis_w, cam.follow_smoothing * fps, axis=0, mode="nearest")
    target[:, 2] = np.clip(target[:, 2], 0.6, 1.6)
    orbit = np.radians(cam.orbit_amplitude_deg) * np.sin(2 * np.pi * t / cam.orbit_period)
    best, best_clear = None, -np.inf
    for az0 in rng.permutation(np.linspace(0, 2 * np.pi, 16, endpoint=False)):
        az = az0 + orbit
        eye = target + cam.distance * np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=1)
        eye[:, 2] = cam.cam_height
        # clearance of the camera and of the midpoint of its line of sight to the pelvis
        probe = np.concatenate([eye, 0.5 * (eye + target), 0.25 * eye + 0.75 * target])
        dist, _ = terrain.sdf(probe)
        clear = float(dist.min())
        if clear > best_clear + 1e-6:
            best, best_clear = eye, clear
    eye = best
    shake = gaussian_filter1d(rng.normal(size=(len(t), 6)), 0.15 * fps, axis=0, mode="nearest")
    shake /= max(shake.std(), 1e-9)
    eye = eye + cam.shake_pos * shake[:, :3]
    rot = look_at(eye, target) @ _rotvec_matrix(np.radians(cam.shake_rot_deg) * shake[:, 3:])
    pose = np.tile(np.eye(4), (len(t), 1, 1))
    pose[:, :3, :3], pose[:, :3, 3] = rot, eye
    return pose


class DepthRenderer:
    """MuJoCo offscreen depth + segmentation of a terrain and a capsule body proxy from a moving
    camera."""

    def __init__(self, terrain, radius: np.ndarray, cam: CameraCfg):
        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        self._mj = mujoco
        spec = mujoco.MjSpec()
        spec.visual.global_.offwidth = max(cam.width, 64)
        spec.visual.global_.offheight = max(cam.height, 64)
        spec.stat.extent = 1.0
        spec.visual.map.znear = 0.02
        spec.visual.map.zfar = cam.far
        world = spec.worldbody
        if getattr(terrain, "ground", True):
            world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[50, 50, 0.1])
        for box in terrain.boxes:
            world.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=list(box.center),
                size=list(box.half_extents),
                quat=[np.cos(box.yaw / 2), 0, 0, np.sin(box.yaw / 2)],
            )
        for k, mesh in enumerate(getattr(terrain, "meshes", ()) or ()):
            spec.add_mesh(
                name=f"terrain_mesh{k}",
                uservert=np.asarray(mesh.vertices, float).ravel().tolist(),
                userface=np.asarray(mesh.faces, int).ravel().tolist(),
            )
            world.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"terrain_mesh{k}")
        self._body_geoms = []
        for k, r in enumerate(radius):
            body = world.add_body(name=f"bone{k}", mocap=True)
            body.add_geom(
                name=f"bone{k}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[float(r), 0.1, 0]
            )
        camb = world.add_body(name="camera", mocap=True)
        camb.add_camera(name="cam", fovy=cam.fovy_deg)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._body_geoms = np.array([self.model.geom(f"bone{k}").id for k in range(len(radius))])
        self._bone_mocap = np.array(
            [self.model.body(f"bone{k}").mocapid[0] for k in range(len(radius))]
        )
        self._cam_mocap = self.model.body("camera").mocapid[0]
        self._radius = np.asarray(radius, float)
        self.renderer = mujoco.Renderer(self.model, cam.height, cam.width)
        self.far = cam.far

    def render(
        self, bone_ends: np.ndarray, cam_to_world: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Depth ``(H, W)`` m (0 where nothing is hit) and person mask ``(H, W)`` of one frame."""
        mj, m, d = self._mj, self.model, self.data
        a, b = bone_ends[:, 0], bone_ends[:, 1]
        axis = b - a
        half = 0.5 * np.linalg.norm(axis, axis=1)
        quat = np.zeros(4)
        for k in range(len(half)):
            d.mocap_pos[self._bone_mocap[k]] = 0.5 * (a[k] + b[k])
            mj.mju_quatZ2Vec(quat, axis[k] if half[k] > 1e-9 else np.array([0.0, 0, 1]))
            d.mocap_quat[self._bone_mocap[k]] = quat
            g = self._body_geoms[k]
            m.geom_size[g, 1] = max(half[k], 1e-6)
            m.geom_rbound[g] = half[k] + self._radius[k]
        rot_mj = cam_to_world[:3, :3] * np.array([1.0, -1.0, -1.0])  # OpenCV -> MuJoCo camera axes
        mj.mju_mat2Quat(quat, rot_mj.ravel())
        d.mocap_pos[self._cam_mocap], d.mocap_quat[self._cam_mocap] = cam_to_world[:3, 3], quat
        mj.mj_kinematics(m, d)
        mj.mj_camlight(m, d)
        r = self.renderer
        r.enable_depth_rendering()
        r.update_scene(d, camera="cam")
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        r.update_scene(d, camera="cam")
        seg = r.render()
        r.disable_segmentation_rendering()
        depth[depth >= 0.99 * self.far] = 0.0
        mask = (seg[..., 1] == int(mj.mjtObj.mjOBJ_GEOM)) & np.isin(seg[..., 0], self._body_geoms)
        return depth, mask

    def close(self) -> None:
        self.renderer.close()
