"""The retargeter's inputs: checks of the motion and the terrain, and the motion at the solve
rate."""

from __future__ import annotations

import numpy as np

from meshmimic_envs.errors import InvalidMotion, InvalidTerrain
from meshmimic_envs.human import HumanMotion


def check_terrain(terrain) -> None:
    """Raise :class:`InvalidTerrain` unless ``terrain`` offers ``sdf`` and ``surface_points``."""
    if terrain is None:
        raise InvalidTerrain(
            "retarget needs a terrain, got None (use Terrain.flat() for flat ground)"
        )
    for attr in ("sdf", "surface_points"):
        if not callable(getattr(terrain, attr, None)):
            raise InvalidTerrain(
                f"retarget needs a Terrain with .{attr}(), got {type(terrain).__name__}"
            )


def check_motion(motion) -> None:
    """Raise :class:`InvalidMotion` unless ``motion`` is a finite :class:`HumanMotion`."""
    if not isinstance(motion, HumanMotion):
        raise InvalidMotion(f"retarget needs a HumanMotion, got {type(motion).__name__}")
    bad = np.argwhere(~np.isfinite(motion.positions))
    if len(bad):
        raise InvalidMotion(
            f"{motion.source or 'HumanMotion'}: positions has non-finite values (first at frame "
            f"{bad[0][0]}, joint {motion.joint_names[bad[0][1]]!r})"
        )


def to_solve_rate(motion: HumanMotion, fps: float) -> HumanMotion:
    """``motion`` at ``fps``: every k-th frame when ``motion.fps / fps`` is an integer k, else
    interpolated."""
    ratio = motion.fps / fps
    if abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1:
        return motion.slice(0, None, int(round(ratio)))
    return motion.resample(fps)
