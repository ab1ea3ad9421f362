"""Start frames of evaluation episodes: seeded random starts and the wrapper that starts an
episode at a named frame. Moved out of ``train/evaluate.py`` (issue 22), which re-exports them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from meshmimic_envs.errors import InvalidConfig


class StartFramesWrapper(gym.Wrapper):
    """Starts episode ``k`` at reference frame ``frames[k % len(frames)]``
    (``reset(options={"frame": f})``); :meth:`set_frames` replaces the list and starts over."""

    def __init__(self, env: gym.Env, frames: list[int] | None = None):
        super().__init__(env)
        self.frames, self.index = (list(frames) if frames else None), 0

    def set_frames(self, frames: list[int]) -> None:
        self.frames, self.index = [int(f) for f in frames], 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if not self.frames:  # no start frames set: the env's own start (play mode: frame 0)
            return self.env.reset(seed=seed, options=options)
        frame = self.frames[self.index % len(self.frames)]
        self.index += 1
        return self.env.reset(seed=seed, options={**(options or {}), "frame": frame})


def random_start_frames(num_frames: int, k: int, seed: int = 0) -> list[int]:
    """``k`` distinct start frames drawn uniformly from ``[1, num_frames - 2]`` (every frame a
    reset accepts but 0), sorted; all of them when the clip has fewer."""
    if k < 0:
        raise InvalidConfig(f"random_starts must be >= 0, got {k}")
    pool = np.arange(1, max(num_frames - 1, 1))
    if k == 0 or pool.size == 0:
        return []
    rng = np.random.default_rng(seed)
    return sorted(int(f) for f in rng.choice(pool, size=min(k, pool.size), replace=False))


def check_start_frames(frames, num_frames: int) -> list[int]:
    """``frames`` as ints inside ``[0, num_frames - 2]`` (what ``reset`` accepts), or
    :class:`InvalidConfig` naming the first bad one."""
    out = []
    for f in frames:
        if isinstance(f, bool) or int(f) != f or not 0 <= int(f) <= num_frames - 2:
            raise InvalidConfig(
                f"start frame {f!r} is outside [0, {num_frames - 2}] (the clip has {num_frames} "
                "frames; the last one cannot start an episode)"
            )
        out.append(int(f))
    return out
