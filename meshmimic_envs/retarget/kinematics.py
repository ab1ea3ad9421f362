"""G1 kinematics for the retargeter: keypoints, collision points and their MuJoCo Jacobians.

Collision points: every ``*_collision`` geom of the G1 as spheres: a sphere geom is one sphere; a
capsule of half-length ``h`` and radius ``r`` is spheres of radius ``r`` at ``-h, 0, +h`` along its
axis (5 points when ``h > 0.05`` m). A point ``p`` with radius ``r`` is clear of the terrain when
``sdf(p) - r >= 0``. Jacobians are ``(3, nv)`` with respect to MuJoCo's generalised velocity (root
linear velocity in the world frame, root angular velocity in the body frame, then the 29 joints), so
steps are applied with ``mj_integratePos``.

The spheres leave a capsule's surface uncovered between them: a box edge can enter a capsule by up
to ``r - sqrt(r^2 - (s/2)^2)`` at sphere spacing ``s`` (the whole 1 cm radius of the foot capsules,
6.7 mm of the hands'). :meth:`G1Kinematics.capsule_closest_points` gives, per capsule, the point of
its axis nearest the terrain, for the non-penetration rows and the correction that need the capsule
itself.
"""

from __future__ import annotations

import mujoco
import numpy as np

from meshmimic_envs.retarget.mapping import KEYPOINT_MAP, KEYPOINT_PARTS
from meshmimic_envs.robots import g1


class G1Kinematics:
    """Forward kinematics and Jacobians of the G1 (no actuators) at one configuration at a time."""

    def __init__(self, model: mujoco.MjModel | None = None):
        self.model = model or g1.g1_model(actuators=False)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.nq, self.nv = m.nq, m.nv
        self.keypoint_body = np.array([m.body(KEYPOINT_MAP[p][0]).id for p in KEYPOINT_PARTS])
        self.keypoint_offset = np.array([KEYPOINT_MAP[p][1] for p in KEYPOINT_PARTS], dtype=float)
        geoms, offsets, radii, names = [], [], [], []
        for i in range(m.ngeom):
            name = m.geom(i).name
            if not name.endswith("_collision"):
                continue
            r, h = float(m.geom_size[i, 0]), float(m.geom_size[i, 1])
            if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_SPHERE:
                zs = [0.0]
            elif m.geom_type[i] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                zs = list(np.linspace(-h, h, 5 if h > 0.05 else 3))
            else:
                continue
            for z in zs:
                geoms.append(i)
                offsets.append(z)
                radii.append(r)
                names.append(name)
        self.point_geom = np.array(geoms)
        # capsules: (geom, half-length, radius) and the widest gap their spheres leave, m
        caps = [
            i
            for i in dict.fromkeys(geoms)
            if m.geom_type[i] == mujoco.mjtGeom.mjGEOM_CAPSULE and m.geom_size[i, 1] > 0
        ]
        self.capsule_geom = np.array(caps, dtype=int)
        self.capsule_half = m.geom_size[self.capsule_geom, 1].copy()
        self.capsule_radius = m.geom_size[self.capsule_geom, 0].copy()
        self.capsule_body = m.geom_bodyid[self.capsule_geom].copy()
        self.capsule_names = tuple(m.geom(int(i)).name for i in caps)
        self.capsule_points = tuple(np.flatnonzero(np.array(geoms) == i) for i in caps)
        spacing = np.array(
            [
                2 * h / (len(ix) - 1)
                for h, ix in zip(self.capsule_half, self.capsule_points, strict=True)
            ]
        )
        r = self.capsule_radius
        self.capsule_gap = r - np.sqrt(np.maximum(r**2 - (spacing / 2) ** 2, 0.0))
        self.point_offset = np.array(offsets)
        self.point_radius = np.array(radii)
        self.point_body = m.geom_bodyid[self.point_geom]
        self.point_names = tuple(names)
        self.foot_bodies = tuple(m.body(b).id for b in g1.FEET)
        self.hand_bodies = tuple(m.body(b).id for b in g1.HANDS)
        self.foot_points = tuple(np.flatnonzero(self.point_body == b) for b in self.foot_bodies)
        self.hand_points = tuple(
            np.flatnonzero(
                [
                    n.endswith("_hand_collision") and m.body(int(bb)).id == b
                    for n, bb in zip(names, self.point_body, strict=True)
                ]
            )
            for b in self.hand_bodies
        )
        self.joint_limits = g1.joint_limits(m)  # (29, 2) rad
        self.velocity_limits = g1.VELOCITY_LIMIT.copy()  # (29,) rad/s
        self._jacp = np.zeros((3, self.nv))
        self._jacr = np.zeros((3, self.nv))

    # --- state ---------------------------------------------------------------------------------
    def set(self, qpos: np.ndarray) -> None:
        """Set ``qpos`` (36,) and update positions, orientations and the quantities Jacobians
        need."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)

    def integrate(self, qpos: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``qpos (+) dq`` on the configuration manifold (unit root quaternion kept)."""
        out = np.array(qpos, dtype=float, copy=True)
        mujoco.mj_integratePos(self.model, out, dq, 1.0)
        return out

    def difference(self, qpos1: np.ndarray, qpos0: np.ndarray) -> np.ndarray:
        """``(nv,)`` velocity taking ``qpos0`` to ``qpos1`` in unit time."""
        out = np.zeros(self.nv)
        mujoco.mj_differentiatePos(self.model, out, 1.0, qpos0, qpos1)
        return out

    # --- points --------------------------------------------------------------------------------
    def keypoints(self) -> np.ndarray:
        """``(K, 3)`` world positions of the keypoints (:data:`KEYPOINT_PARTS` order), m."""
        xmat = self.data.xmat[self.keypoint_body].reshape(-1, 3, 3)
        return self.data.xpos[self.keypoint_body] + np.einsum(
            "kij,kj->ki", xmat, self.keypoint_offset
        )

    def point_jacobian(self, point: np.ndarray, body: int) -> np.ndarray:
        """``(3, nv)`` Jacobian of world point ``point`` fixed on ``body``."""
        mujoco.mj_jac(self.model, self.data, self._jacp, None, point, int(body))
        return self._jacp.copy()

    def keypoint_jacobian(self, keypoints: np.ndarray | None = None) -> np.ndarray:
        """``(3K, nv)`` Jacobian of the stacked keypoints (row ``3k + a`` = coordinate ``a`` of
        keypoint ``k``)."""
        kp = self.keypoints() if keypoints is None else keypoints
        return np.concatenate(
            [self.point_jacobian(p, b) for p, b in zip(kp, self.keypoint_body, strict=True)]
        )

    def collision_points(self) -> np.ndarray:
        """``(N, 3)`` world centres of the collision spheres, m (radii in :attr:`point_radius`)."""
        xmat = self.data.geom_xmat[self.point_geom].reshape(-1, 3, 3)
        return self.data.geom_xpos[self.point_geom] + xmat[:, :, 2] * self.point_offset[:, None]

    def capsule_closest_points(
        self, sdf, capsules: np.ndarray, *, samples: int = 17, refine: int = 9
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each capsule index in ``capsules`` (into :attr:`capsule_geom`), the point of its
        axis segment with the smallest terrain distance ``sdf(p)`` at the current configuration:
        ``samples`` evenly spaced points, then ``refine`` points over one coarse step either side
        of the best (with the defaults a spacing of ``h / 32``: 2.9 mm on the longest foot
        capsule, a depth error of about 0.1 mm at its 1 cm radius). Returns (points (C, 3), dist
        (C,), grad (C, 3)); a point's clearance is ``dist - capsule_radius[capsules]``."""
        caps = np.asarray(capsules, dtype=int)
        if not len(caps):
            return np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3))
        geom = self.capsule_geom[caps]
        centre = self.data.geom_xpos[geom]  # (C, 3)
        axis = self.data.geom_xmat[geom].reshape(-1, 3, 3)[:, :, 2] * self.capsule_half[caps, None]
        rows = np.arange(len(caps))

        def nearest(u: np.ndarray):  # u (C, S) in [-1, 1] along each axis
            pts = centre[:, None] + u[..., None] * axis[:, None]  # (C, S, 3)
            dist, grad = sdf(pts.reshape(-1, 3))
            dist = np.asarray(dist).reshape(u.shape)
            j = np.argmin(dist, axis=1)
            return (
                u[rows, j],
                pts[rows, j],
                dist[rows, j],
                np.asarray(grad).reshape(*u.shape, 3)[rows, j],
            )

        best, *_ = nearest(np.linspace(-1.0, 1.0, samples)[None].repeat(len(caps), 0))
        step = 2.0 / (samples - 1)
        u = np.clip(best[:, None] + np.linspace(-step, step, refine)[None], -1.0, 1.0)
        _, pts, dist, grad = nearest(u)
        return pts, dist, grad

    def body_pose_jacobian(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """``(3, nv)`` translational and rotational (world) Jacobians of ``body``'s origin."""
        mujoco.mj_jacBody(self.model, self.data, self._jacp, self._jacr, int(body))
        return self._jacp.copy(), self._jacr.copy()

    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and rotation matrix (3, 3) of ``body``."""
        return self.data.xpos[body].copy(), self.data.xmat[body].reshape(3, 3).copy()

    def collision_points_trajectory(self, qpos: np.ndarray) -> np.ndarray:
        """``(T, N, 3)`` collision sphere centres for each row of ``qpos`` (T, 36)."""
        out = np.empty((len(qpos), len(self.point_geom), 3))
        for t, q in enumerate(qpos):
            self.data.qpos[:] = q
            mujoco.mj_kinematics(self.model, self.data)
            out[t] = self.collision_points()
        return out

    def keypoints_trajectory(self, qpos: np.ndarray) -> np.ndarray:
        """``(T, K, 3)`` keypoints for each row of ``qpos``."""
        out = np.empty((len(qpos), len(self.keypoint_body), 3))
        for t, q in enumerate(qpos):
            self.data.qpos[:] = q
            mujoco.mj_kinematics(self.model, self.data)
            out[t] = self.keypoints()
        return out
