"""The policy observation from robot state: the same terms, in the same layout, as the env's
``policy`` group.

The robot gives joint encoders (``q, dq``), the pelvis IMU (orientation wxyz and gyro) and, for
policies with state estimation, the global torso position from an external source (motion capture).
The torso orientation comes from the IMU through the waist joints (MuJoCo forward kinematics of the
G1); the base linear velocity is taken from the state when the source gives it, else differenced
from the motion-capture torso position.

The terms, their order, sizes and which need state estimation are the observation contract,
:mod:`meshmimic_envs.envs.contract` (the env's config imports it too); here is how each is computed
(``_b``: the robot torso frame ``R_a`` unless named otherwise; see ``meshmimic_envs.envs.terms``)::

    ref_joint_pos     q^ref[t+k], k = -history..future (clamped to the clip)       rad
    ref_joint_vel     dq^ref[t+k]                                                   rad/s
    ref_anchor_pos_b  R_a^T (p^ref_a - p_a)                                         m
    ref_anchor_ori_b  6d(R_a^T R^ref_a), first two columns row-major                -
    base_lin_vel_b    R_pelvis^T v_pelvis                                           m/s
    base_ang_vel_b    the gyro (pelvis frame)                                       rad/s
    joint_pos_rel     q - q0                                                        rad
    joint_vel         dq                                                            rad/s
    last_action       a_{t-1}                                                       -
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from meshmimic_envs.clips import qpos_from_clip, resample_clip
from meshmimic_envs.clips.kinematics import qvel_from_clip
from meshmimic_envs.deploy.bundle import BundleMetadata
from meshmimic_envs.envs import contract
from meshmimic_envs.envs.frames import quat_mul, quat_to_mat
from meshmimic_envs.errors import InvalidBundle, InvalidClip, InvalidConfig
from meshmimic_envs.robots import g1


@dataclass(kw_only=True)
class RobotState:
    """One reading of the robot (a LowState plus the external torso position). Quaternions wxyz."""

    joint_pos: np.ndarray  # (29,) rad, JOINT_NAMES order
    """Joint encoder positions, rad."""
    joint_vel: np.ndarray  # (29,) rad/s
    """Joint encoder velocities, rad/s."""
    imu_quat: np.ndarray  # (4,) wxyz
    """Pelvis orientation in the world (IMU), wxyz."""
    imu_gyro: np.ndarray  # (3,) rad/s
    """Pelvis angular velocity in the pelvis frame (gyro), rad/s."""
    stamp: float
    """When the reading arrived, s, on the controller's clock."""
    joint_torque: np.ndarray | None = None  # (29,) N m
    """Estimated joint torques, N m (None if not reported)."""
    torso_pos_w: np.ndarray | None = None  # (3,) m
    """Global torso (``torso_link``) position from motion capture, m (None without one)."""
    base_lin_vel_b: np.ndarray | None = None  # (3,) m/s
    """Pelvis linear velocity in the pelvis frame, m/s, if measured (None: differenced)."""
    torso_stamp: float | None = None
    """When the torso position arrived, s (None: with ``stamp``)."""
    tick: int = 0
    """The robot's message counter."""


def clip_at_rate(clip, control_hz: float):
    """The clip resampled to the policy rate (the env plays clips at 50 Hz)."""
    if abs(clip.fps - control_hz) < 1e-9:
        return clip

    return resample_clip(clip, control_hz)


def reference_state(clip, control_hz: float, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """``(qpos (36,), qvel (35,))`` of the clip at ``frame`` of its ``control_hz`` resampling (the
    frames a controller counts): where the sim2sim places the robot for a run from that frame.

    Raises:
        InvalidConfig: ``frame`` is outside the clip.
    """

    clip = clip_at_rate(clip, control_hz)
    if not 0 <= frame < clip.num_frames:
        raise InvalidConfig(
            f"start frame {frame} is outside the clip's frames [0, {clip.num_frames - 1}] at "
            f"{control_hz} Hz"
        )
    return qpos_from_clip(clip)[frame], qvel_from_clip(clip)[frame]


class ObservationBuilder:
    """Builds the policy observation of a bundle from :class:`RobotState` and the reference frame
    index.

    Args:
        metadata: the bundle metadata (layout, default pose, history/future).
        clip: the reference :class:`~meshmimic_envs.clips.Clip` (resampled to ``control_hz`` if
        needed).
    """

    def __init__(self, metadata: BundleMetadata, clip):
        self.meta = metadata
        clip = clip_at_rate(clip, metadata.control_hz)
        if tuple(clip.joint_names) != g1.JOINT_NAMES:
            missing = [j for j in g1.JOINT_NAMES if j not in clip.joint_names]
            if missing:
                raise InvalidClip(f"clip joint_names lacks the G1 joints {missing}")
        jidx = np.array([clip.joint_names.index(j) for j in g1.JOINT_NAMES])
        self.joint_pos_ref = clip.joint_pos[:, jidx]  # (T, 29)
        self.joint_vel_ref = clip.joint_vel[:, jidx]
        anchor = clip.body_index(metadata.anchor_body)
        self.anchor_pos_ref = clip.body_pos_w[:, anchor]  # (T, 3)
        self.anchor_mat_ref = quat_to_mat(clip.body_quat_w[:, anchor])  # (T, 3, 3)
        self.num_frames = clip.num_frames
        self.clip = clip
        self.offsets = np.array(
            contract.reference_window(metadata.history_steps, metadata.future_steps)
        )
        self.default_joint_pos = metadata.array("default_joint_pos")
        self.model = g1.g1_model(actuators=False)
        self.data = mujoco.MjData(self.model)
        self.anchor_id = self.model.body(metadata.anchor_body).id
        self.pelvis_id = self.model.body(g1.ROOT_BODY).id
        self.layout = {k: slice(*v) for k, v in metadata.observation_terms.items()}
        self.yaw_offset = 0.0
        """Yaw (rad) added to the IMU orientation: the IMU's heading -> the clip's world frame."""
        self.anchor_shift = np.zeros(3)
        """Added to the reference torso position (m, world): the displacement of the gait cycles
        a looped reference has gone back over (:meth:`loop_back`)."""
        self.reset()

    def reset(self) -> None:
        """Forget the previous pelvis position (used to difference the base velocity) and the loop
        shift."""
        self._prev_pelvis_pos: np.ndarray | None = None
        self._prev_stamp: float | None = None
        self.anchor_shift = np.zeros(3)

    def loop_back(self, frame: int, period: int) -> int:
        """The reference goes on at ``frame - period`` instead of ``frame`` (a clip made of repeated
        gait cycles): the torso reference is shifted by the cycle's displacement
        ``p^ref_a[frame] - p^ref_a[frame - period]`` so that it stays continuous. Returns the new
        frame. The cycle's heading change is not undone (Walk1: 0.006 rad a cycle)."""
        frame, period = int(frame), int(period)
        if not 0 < period <= frame < self.num_frames:
            raise InvalidClip(
                f"loop_back: need 0 < period {period} <= frame {frame} < {self.num_frames} frames"
            )
        self.anchor_shift += self.anchor_pos_ref[frame] - self.anchor_pos_ref[frame - period]
        return frame - period

    def align_yaw(self, state: RobotState, frame: int = 0) -> float:
        """Set :attr:`yaw_offset` so that the robot torso's heading equals the reference torso's at
        ``frame``: ``dyaw = yaw(R^ref_a) - yaw(R_a)`` (the IMU's heading is arbitrary; the robot
        stands where the clip starts). Returns ``dyaw`` (rad)."""
        self.yaw_offset = 0.0
        _, torso_mat, _, _ = self.torso_pose(state)
        ref = self.anchor_mat_ref[int(np.clip(frame, 0, self.num_frames - 1))]
        dyaw = np.arctan2(ref[1, 0], ref[0, 0]) - np.arctan2(torso_mat[1, 0], torso_mat[0, 0])
        self.yaw_offset = float(np.arctan2(np.sin(dyaw), np.cos(dyaw)))
        return self.yaw_offset

    def torso_pose(
        self, state: RobotState
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(torso position (3,) or zeros, torso rotation (3, 3), pelvis position (3,), pelvis
        rotation)``.

        Forward kinematics with the root at the origin and the IMU orientation, then shifted so that
        the torso sits at the motion-capture position (when there is one).
        """
        d = self.data
        d.qpos[:3] = 0.0
        quat = np.asarray(state.imu_quat, dtype=np.float64)
        if self.yaw_offset:
            half = 0.5 * self.yaw_offset
            quat = quat_mul(np.array([np.cos(half), 0.0, 0.0, np.sin(half)]), quat)
        d.qpos[3:7] = quat
        d.qpos[7:] = state.joint_pos
        mujoco.mj_kinematics(self.model, d)
        torso_rel = d.xpos[self.anchor_id].copy()
        shift = (
            np.zeros(3) if state.torso_pos_w is None else np.asarray(state.torso_pos_w) - torso_rel
        )
        torso_mat = d.xmat[self.anchor_id].reshape(3, 3).copy()
        pelvis_mat = d.xmat[self.pelvis_id].reshape(3, 3).copy()
        return torso_rel + shift, torso_mat, d.xpos[self.pelvis_id] + shift, pelvis_mat

    def frame_indices(self, frame: int) -> np.ndarray:
        return np.clip(frame + self.offsets, 0, self.num_frames - 1)

    def build(self, state: RobotState, frame: int, last_action: np.ndarray) -> np.ndarray:
        """The policy observation (obs_dim,) float32 at reference frame ``frame`` (clamped to the
        clip).

        Raises:
            InvalidBundle: the layout needs the torso position and the state has none.
        """
        frame = int(np.clip(frame, 0, self.num_frames - 1))
        torso_pos, torso_mat, pelvis_pos, pelvis_mat = self.torso_pose(state)
        terms: dict[str, np.ndarray] = {}
        lay = self.layout
        if "ref_joint_pos" in lay or "ref_joint_vel" in lay:
            idx = self.frame_indices(frame)
            terms["ref_joint_pos"] = self.joint_pos_ref[idx].ravel()
            terms["ref_joint_vel"] = self.joint_vel_ref[idx].ravel()
        needs_pos = any(t in lay for t in contract.STATE_ESTIMATION_TERMS)
        if needs_pos and state.torso_pos_w is None:
            raise InvalidBundle(
                "the policy reads ref_anchor_pos_b/base_lin_vel_b but the robot state has no "
                "torso_pos_w (motion capture); use a -NoStateEst policy or give a mocap source"
            )
        if "ref_anchor_pos_b" in lay:
            ref_pos = self.anchor_pos_ref[frame] + self.anchor_shift
            terms["ref_anchor_pos_b"] = (ref_pos - torso_pos) @ torso_mat
        terms["ref_anchor_ori_b"] = (torso_mat.T @ self.anchor_mat_ref[frame])[:, :2].reshape(6)
        if "base_lin_vel_b" in lay:
            terms["base_lin_vel_b"] = self._base_lin_vel_b(state, pelvis_pos, pelvis_mat)
        terms["base_ang_vel_b"] = np.asarray(state.imu_gyro, dtype=np.float64)
        terms["joint_pos_rel"] = np.asarray(state.joint_pos) - self.default_joint_pos
        terms["joint_vel"] = np.asarray(state.joint_vel)
        terms["last_action"] = np.asarray(last_action)
        obs = np.empty(self.meta.observation_dim, dtype=np.float32)
        for name, sl in lay.items():
            obs[sl] = terms[name]
        return obs

    def _base_lin_vel_b(
        self, state: RobotState, pelvis_pos: np.ndarray, pelvis_mat: np.ndarray
    ) -> np.ndarray:
        """Measured, or ``R_pelvis^T (p_t - p_{t-1}) / dt`` between builds (0 at first)."""
        prev, prev_t = self._prev_pelvis_pos, self._prev_stamp
        self._prev_pelvis_pos, self._prev_stamp = pelvis_pos.copy(), state.stamp
        if state.base_lin_vel_b is not None:
            return np.asarray(state.base_lin_vel_b, dtype=np.float64)
        if prev is None or prev_t is None or state.stamp <= prev_t:
            return np.zeros(3)
        return ((pelvis_pos - prev) / (state.stamp - prev_t)) @ pelvis_mat

    def term(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The slice of term ``name`` of an observation."""
        return obs[self.layout[name]]
