"""One reader for every human-motion file format the commands take (``build-scene --motion``,
``retarget --motion``)."""

from __future__ import annotations

import os
from pathlib import Path

from meshmimic_envs.errors import InvalidMotion
from meshmimic_envs.human.bvh import load_bvh
from meshmimic_envs.human.mocap import load_mocap_npy
from meshmimic_envs.human.motion import HumanMotion

MOTION_FORMATS = {
    ".bvh": "BVH mocap (CMU and similar skeletons)",
    ".npy": "53-joint mocap positions (T, 53, 3), 120 Hz (the climbing captures)",
    ".npz": "HumanMotion.save (meshmimic reconstruct's motion.npz)",
}
"""Suffix -> what such a file holds."""


def load_motion_file(path: str | os.PathLike):
    """A :class:`~meshmimic_envs.human.HumanMotion` from a ``.bvh``, a 53-joint mocap ``.npy`` or
    a ``HumanMotion`` ``.npz``, chosen by suffix.

    Raises:
        InvalidMotion: an unknown suffix (naming the valid ones), or a file its reader rejects.
    """

    suffix = Path(path).suffix.lower()
    if suffix == ".bvh":
        return load_bvh(path)
    if suffix == ".npy":
        return load_mocap_npy(path)
    if suffix == ".npz":
        return HumanMotion.load(path)
    valid = ", ".join(f"{s} ({what})" for s, what in MOTION_FORMATS.items())
    raise InvalidMotion(f"{path}: unknown motion format {suffix!r}; valid: {valid}")
