"""Resampling clips in time (linear for positions, slerp for rotations)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.clips.kinematics import clip_from_qpos, g1_body_names, qpos_from_clip
from meshmimic_envs.errors import InvalidClip


def _time_grid(num_frames: int, fps_in: float, fps_out: float) -> tuple[np.ndarray, np.ndarray]:
    t_in = np.arange(num_frames) / fps_in
    n_out = int(np.floor(t_in[-1] * fps_out + 1e-9)) + 1
    return t_in, np.arange(n_out) / fps_out


def interpolate_quat(t_in: np.ndarray, quat: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Slerp of wxyz quaternions (T, 4) sampled at ``t_in`` onto ``t_out``."""
    if len(t_in) == 1:
        return np.repeat(quat[:1], len(t_out), axis=0)
    slerp = Slerp(t_in, Rotation.from_quat(quat, scalar_first=True))
    return slerp(np.clip(t_out, t_in[0], t_in[-1])).as_quat(scalar_first=True)


def resample_qpos(qpos: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """G1 ``qpos`` (T, 36) resampled: root position and joints linearly, root orientation by
    slerp."""
    t_in, t_out = _time_grid(len(qpos), fps_in, fps_out)
    lin = np.stack([np.interp(t_out, t_in, qpos[:, k]) for k in range(qpos.shape[1])], axis=1)
    lin[:, 3:7] = interpolate_quat(t_in, qpos[:, 3:7], t_out)
    return lin


def resample_clip(clip: Clip, fps: float) -> Clip:
    """The clip at ``fps``: a G1 clip through its qpos and forward kinematics (exact body
    consistency); velocities recomputed by finite differences; contacts take the nearest earlier
    frame's label.

    Raises:
        InvalidClip: ``fps`` <= 0 or the clip is not a full G1 clip.
    """
    if not fps > 0:
        raise InvalidClip(f"resample_clip: fps must be > 0, got {fps}")

    if tuple(clip.body_names) != g1_body_names():
        raise InvalidClip(
            "resample_clip needs a clip with every G1 body (body_names in model order)"
        )
    qpos = resample_qpos(qpos_from_clip(clip), clip.fps, fps)
    t_in, t_out = _time_grid(clip.num_frames, clip.fps, fps)
    nearest = np.clip(np.round(t_out * clip.fps).astype(int), 0, clip.num_frames - 1)
    extras = {
        k: v for k, v in clip.extras.items() if not (np.ndim(v) and len(v) == clip.num_frames)
    }
    return clip_from_qpos(
        qpos,
        fps,
        contacts=clip.contacts[nearest],
        contact_names=clip.contact_names,
        terrain_id=clip.terrain_id,
        source=clip.source,
        extras=extras,
    )
