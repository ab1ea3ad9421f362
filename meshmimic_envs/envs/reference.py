"""The reference motion as the env reads it: per-frame tables cut from a
:class:`~meshmimic_envs.clips.clip.Clip` once, so that a control step only indexes them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.envs.frames import quat_to_mat
from meshmimic_envs.envs.readout import ERROR_BLOCKS
from meshmimic_envs.errors import InvalidClip
from meshmimic_envs.robots import g1


@dataclass(frozen=True, eq=False, kw_only=True)
class ReferenceTables:
    """Arrays over the clip's ``T`` frames for the ``B`` tracked bodies (world frame, quaternions
    wxyz)."""

    fps: float
    joint_pos: np.ndarray  # (T, 29) rad, JOINT_NAMES order
    joint_vel: np.ndarray  # (T, 29) rad/s
    joint_pos_horizon: np.ndarray  # (T, H*29) float32: frames t-history..t+future, clamped
    joint_vel_horizon: np.ndarray  # (T, H*29) float32
    body_pos_w: np.ndarray  # (T, B, 3) m
    body_quat_w: np.ndarray  # (T, B, 4) wxyz
    body_lin_vel_w: np.ndarray  # (T, B, 3) m/s
    body_ang_vel_w: np.ndarray  # (T, B, 3) rad/s
    body_offset_w: np.ndarray  # (T, B, 3) m, p^ref_b - p^ref_anchor
    body_offset_h: np.ndarray  # (T, B, 4) (p^ref_b - p^ref_anchor, 1): homogeneous rows
    body_quat_yaw_basis: np.ndarray  # (T, B*8) per body q^ref_b, then k q^ref_b (k = (0, 0, 0, 1))
    anchor_mat: np.ndarray  # (T, 3, 3) reference torso rotation
    anchor_mat_cols: np.ndarray  # (T, 3, 2) its first two columns (contiguous)
    error_ref: np.ndarray  # (T, 2*29 + 9B) the reference side of the error vector (see below)
    qpos: np.ndarray  # (T, 36) root xyz, root quat wxyz, joints: the clip as a MuJoCo state
    qvel: np.ndarray  # (T, 35) root linear (world), root angular (pelvis frame), joints

    """``error_ref`` holds, in :data:`~meshmimic_envs.envs.readout.ERROR_BLOCKS` order, the joint
    positions and velocities, zeros where the re-anchored body positions go (they depend on the
    robot's torso, so the env adds them each step), and the body linear and angular velocities."""

    @property
    def num_frames(self) -> int:
        return self.joint_pos.shape[0]


def build_reference(
    clip: Clip,
    *,
    tracked_bodies: tuple[str, ...],
    anchor_body: str,
    history_steps: int,
    future_steps: int,
    where: str = "clip",
) -> ReferenceTables:
    """Cut the tables the env needs from ``clip`` (any joint order; bodies found by name).

    Raises:
        InvalidClip: a G1 joint, a tracked body or the pelvis is missing from the clip."""
    missing = [j for j in g1.JOINT_NAMES if j not in clip.joint_names]
    if missing:
        raise InvalidClip(f"{where}: joint_names lacks the G1 joints {missing}")
    jidx = np.array([clip.joint_names.index(j) for j in g1.JOINT_NAMES])
    for name in (*tracked_bodies, anchor_body, g1.ROOT_BODY):
        if name not in clip.body_names:
            raise InvalidClip(f"{where}: body_names lacks {name!r} (has {list(clip.body_names)})")
    bidx = clip.body_indices(tracked_bodies)
    anchor = clip.body_index(anchor_body)
    joint_pos, joint_vel = clip.joint_pos[:, jidx], clip.joint_vel[:, jidx]
    t = clip.num_frames
    offsets = np.arange(-history_steps, future_steps + 1)
    frames = np.clip(np.arange(t)[:, None] + offsets[None, :], 0, t - 1)  # (T, H)
    root = clip.body_index(g1.ROOT_BODY)
    root_quat = clip.body_quat_w[:, root]
    root_mat = quat_to_mat(root_quat)  # (T, 3, 3)
    root_ang_vel_b = np.einsum("tji,tj->ti", root_mat, clip.body_ang_vel_w[:, root])
    body_pos_w = np.ascontiguousarray(clip.body_pos_w[:, bidx])
    body_quat_w = np.ascontiguousarray(clip.body_quat_w[:, bidx])
    body_offset_w = np.ascontiguousarray(body_pos_w - clip.body_pos_w[:, [anchor]])
    w, x, y, z = np.moveaxis(body_quat_w, -1, 0)
    k_quat = np.stack([-z, -y, x, w], axis=-1)  # (0, 0, 0, 1) * q (Hamilton product), wxyz
    anchor_mat = quat_to_mat(clip.body_quat_w[:, anchor])
    error_parts = {
        "joint_pos": joint_pos,
        "joint_vel": joint_vel,
        "body_pos_w": np.zeros((t, 3 * len(bidx))),
        "body_lin_vel_w": clip.body_lin_vel_w[:, bidx].reshape(t, -1),
        "body_ang_vel_w": clip.body_ang_vel_w[:, bidx].reshape(t, -1),
    }
    return ReferenceTables(
        fps=clip.fps,
        joint_pos=joint_pos,
        joint_vel=joint_vel,
        joint_pos_horizon=joint_pos[frames].reshape(t, -1).astype(np.float32),
        joint_vel_horizon=joint_vel[frames].reshape(t, -1).astype(np.float32),
        body_pos_w=body_pos_w,
        body_quat_w=body_quat_w,
        body_lin_vel_w=np.ascontiguousarray(clip.body_lin_vel_w[:, bidx]),
        body_ang_vel_w=np.ascontiguousarray(clip.body_ang_vel_w[:, bidx]),
        body_offset_w=body_offset_w,
        body_offset_h=np.concatenate([body_offset_w, np.ones((t, len(bidx), 1))], axis=2),
        body_quat_yaw_basis=np.stack([body_quat_w, k_quat], axis=2).reshape(t, -1),
        anchor_mat=anchor_mat,
        anchor_mat_cols=np.ascontiguousarray(anchor_mat[:, :, :2]),
        error_ref=np.concatenate([error_parts[b] for b in ERROR_BLOCKS], axis=1),
        qpos=np.concatenate([clip.body_pos_w[:, root], root_quat, joint_pos], axis=1),
        qvel=np.concatenate([clip.body_lin_vel_w[:, root], root_ang_vel_b, joint_vel], axis=1),
    )
