"""``meshmimic clip info|resample|to-mjlab|from-mjlab``."""

from __future__ import annotations

import json

import numpy as np

from meshmimic_envs.argtypes import number, out_path
from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.clips.mjlab_motion import export_mjlab_motion, import_mjlab_motion
from meshmimic_envs.clips.resample import resample_clip
from meshmimic_envs.robots import g1

FPS = number(float, low=0.0, low_open=True, high=1000.0)
"""A clip frame rate, Hz: (0, 1000]."""


def clip_summary(clip) -> dict:
    """A JSON-able summary of a clip: frames, duration, names, ranges and contact fractions."""

    root = clip.body_pos_w[:, 0]
    out = {
        "frames": clip.num_frames,
        "fps": clip.fps,
        "duration_s": round(clip.duration, 4),
        "joints": len(clip.joint_names),
        "bodies": len(clip.body_names),
        "terrain_id": clip.terrain_id,
        "source": clip.source,
        "schema_version": clip.schema_version,
        "root_start_w": np.round(root[0], 4).tolist(),
        "root_end_w": np.round(root[-1], 4).tolist(),
        "root_height_range_m": [
            round(float(root[:, 2].min()), 4),
            round(float(root[:, 2].max()), 4),
        ],
        "max_joint_speed_rad_s": round(float(np.abs(clip.joint_vel).max()), 3),
        "contact_fraction": {
            n: round(float(clip.contacts[:, i].mean()), 3) for i, n in enumerate(clip.contact_names)
        },
        "extras": sorted(clip.extras),
    }
    if tuple(clip.joint_names) == g1.JOINT_NAMES:
        lim = g1.joint_limits()
        out["joint_limit_violations"] = int(
            np.sum((clip.joint_pos < lim[:, 0] - 1e-3) | (clip.joint_pos > lim[:, 1] + 1e-3))
        )
    return out


def _info(args) -> int:
    print(json.dumps(clip_summary(Clip.load(args.file)), indent=2))
    return 0


def _resample(args) -> int:

    resample_clip(Clip.load(args.file), args.fps).save(args.out)
    print(args.out)
    return 0


def _to_mjlab(args) -> int:

    print(export_mjlab_motion(Clip.load(args.file), args.out))
    return 0


def _from_mjlab(args) -> int:
    print(import_mjlab_motion(args.file).save(args.out))
    return 0


def register(sub) -> None:
    p = sub.add_parser("clip", help="inspect and convert reference clips (.npz)")
    s = p.add_subparsers(dest="clip_command", metavar="ACTION", required=True)
    i = s.add_parser("info", help="print a JSON summary of a clip")
    i.add_argument("file")
    i.set_defaults(func=_info)
    r = s.add_parser("resample", help="resample a clip to another frame rate (slerp for rotations)")
    r.add_argument("file")
    r.add_argument("--fps", type=FPS, default=50.0, help="target frame rate, Hz, in (0, 1000]")
    r.add_argument("--out", required=True, type=out_path(), help="clip .npz to write")
    r.set_defaults(func=_resample)
    t = s.add_parser("to-mjlab", help="export to an mjlab/BeyondMimic motion.npz")
    t.add_argument("file")
    t.add_argument("--out", required=True, type=out_path(), help="motion .npz to write")
    t.set_defaults(func=_to_mjlab)
    f = s.add_parser("from-mjlab", help="import an mjlab/BeyondMimic motion.npz of the G1")
    f.add_argument("file")
    f.add_argument("--out", required=True, type=out_path(), help="clip .npz to write")
    f.set_defaults(func=_from_mjlab)
