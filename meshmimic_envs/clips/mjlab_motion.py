"""The mjlab/BeyondMimic ``motion.npz``: export a clip to it and import one back.

That file holds ``fps`` (a 1-element array), ``joint_pos (T, 29)``, ``joint_vel``, ``body_pos_w (T,
B, 3)``, ``body_quat_w (T, B, 4)`` (wxyz), ``body_lin_vel_w`` and ``body_ang_vel_w``, with joints
and bodies in the MuJoCo model order of the robot (mjlab) and no names. Our clip carries the same
arrays plus names, contacts and provenance, so export drops those and import restores names from the
G1 model.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from meshmimic_envs.atomic import atomic_path
from meshmimic_envs.clips.clip import MOTION_ARRAYS, Clip
from meshmimic_envs.clips.kinematics import g1_body_names
from meshmimic_envs.errors import InvalidClip, MeshMimicError
from meshmimic_envs.npio import check_npz
from meshmimic_envs.robots import g1

MJLAB_KEYS = MOTION_ARRAYS
"""The arrays of an mjlab ``motion.npz`` besides ``fps`` (float32 there, float64 in a Clip)."""


def export_mjlab_motion(clip: Clip, path: str | os.PathLike) -> Path:
    """Write ``clip`` as an mjlab/BeyondMimic ``motion.npz`` (atomic)."""
    path = Path(path)
    clip.validate(where=str(path))
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(
            tmp,
            fps=np.array([clip.fps]),
            **{k: getattr(clip, k).astype(np.float32) for k in MJLAB_KEYS},
        )
    return path


def import_mjlab_motion(path: str | os.PathLike, *, terrain_id: str = "", source: str = "") -> Clip:
    """Read an mjlab/BeyondMimic ``motion.npz`` of the G1 (29 joints, 30 bodies in model order) as a
    Clip.

    Contacts are unknown in that format and come back all False.

    Raises:
        InvalidClip: missing keys, a corrupt file, or joint/body counts that are not the G1's.
    """

    path = check_npz(path, InvalidClip, "motion")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in ("fps",) + MJLAB_KEYS if k not in z.files]
            if missing:
                raise InvalidClip(
                    f"{path}: field {missing[0]!r} is missing (has {sorted(z.files)})"
                )
            arrays = {k: z[k].astype(np.float64) for k in MJLAB_KEYS}
            fps = float(np.ravel(z["fps"])[0])
    except MeshMimicError:
        raise
    except Exception as exc:
        raise InvalidClip(
            f"{path}: not a readable motion .npz: {type(exc).__name__}: {exc}"
        ) from exc
    bodies = g1_body_names()
    if arrays["joint_pos"].ndim != 2 or arrays["joint_pos"].shape[1] != len(g1.JOINT_NAMES):
        raise InvalidClip(
            f"{path}: joint_pos has shape {arrays['joint_pos'].shape}, expected (T, 29) for the G1"
        )
    if arrays["body_pos_w"].ndim != 3 or arrays["body_pos_w"].shape[1] != len(bodies):
        raise InvalidClip(
            f"{path}: body_pos_w has shape {arrays['body_pos_w'].shape}, expected "
            f"(T, {len(bodies)}, 3) for the G1 bodies in model order"
        )
    t_len = len(arrays["joint_pos"])
    quat = arrays["body_quat_w"]
    arrays["body_quat_w"] = quat / np.linalg.norm(
        quat, axis=-1, keepdims=True
    )  # float32 round trip
    clip = Clip(
        fps=fps,
        **arrays,
        joint_names=g1.JOINT_NAMES,
        body_names=bodies,
        contacts=np.zeros((t_len, len(g1.CONTACT_NAMES)), dtype=bool),
        contact_names=g1.CONTACT_NAMES,
        terrain_id=terrain_id,
        source=source or f"imported from {path.name} (mjlab motion.npz)",
    )
    return clip.validate(where=str(path))
