"""Multi-clip sampling for a generic tracker: one env that draws a scene (clip) at every reset.

The env ids are single-scene (``MeshMimic-<Scene>-v0``); :class:`MultiClipEnv` holds one env per
scene and delegates each episode to one of them, drawn with probability ``p_i ∝ w_i`` (uniform by
default). All the scenes' envs must have the same observation and action spaces (same observation
terms and horizons), since one policy reads them all. ``info["clip_index"]`` names the scene of the
step.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

import meshmimic_envs  # noqa: F401  (registers the MeshMimic ids)
from meshmimic_envs.envs.registration import VECTOR_ENTRY_POINT
from meshmimic_envs.envs.registration import env_id as env_id_for
from meshmimic_envs.errors import InvalidConfig


def _same_space(a: gym.Space, b: gym.Space) -> bool:
    if isinstance(a, gym.spaces.Dict) and isinstance(b, gym.spaces.Dict):
        return a.spaces.keys() == b.spaces.keys() and all(_same_space(a[k], b[k]) for k in a.spaces)
    return type(a) is type(b) and a.shape == b.shape


class MultiClipEnv(gym.Env):
    """Episodes drawn over ``envs`` (one per clip/scene) with ``weights`` (default uniform)."""

    def __init__(
        self,
        envs: Sequence[gym.Env],
        *,
        names: Sequence[str] | None = None,
        weights: Sequence[float] | None = None,
    ):
        if not envs:
            raise InvalidConfig("MultiClipEnv needs at least one env")
        self.envs = list(envs)
        self.names = list(names) if names is not None else [str(i) for i in range(len(envs))]
        first = self.envs[0]
        for name, env in zip(self.names, self.envs, strict=True):
            if not (
                _same_space(env.observation_space, first.observation_space)
                and _same_space(env.action_space, first.action_space)
            ):
                raise InvalidConfig(
                    f"MultiClipEnv: the spaces of {name!r} ({env.observation_space}, "
                    f"{env.action_space}) differ from those of {self.names[0]!r} "
                    f"({first.observation_space}, {first.action_space})"
                )
        w = np.ones(len(envs)) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (len(envs),) or np.any(w < 0) or w.sum() <= 0:
            raise InvalidConfig(
                f"MultiClipEnv.weights must be {len(envs)} non-negative numbers, got {weights}"
            )
        self.weights = w / w.sum()
        self.observation_space, self.action_space = first.observation_space, first.action_space
        self.metadata = first.metadata
        self.render_mode = first.render_mode
        self.current = 0

    @property
    def active(self) -> gym.Env:
        """The env of the current episode."""
        return self.envs[self.current]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.current = int(self.np_random.choice(len(self.envs), p=self.weights))
        sub_seed = int(self.np_random.integers(2**31))
        obs, info = self.active.reset(seed=sub_seed, options=options)
        info["clip_index"] = self.current
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.active.step(action)
        info["clip_index"] = self.current
        return obs, reward, terminated, truncated, info

    def render(self):
        return self.active.render()

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def __getattr__(self, name: str):
        # evaluation reads the tracked-body arrays of the active scene's env
        if name.startswith("_") or name in ("envs", "current"):
            raise AttributeError(name)
        return getattr(self.envs[self.current].unwrapped, name)


def multi_scene_vector_env(
    env_kwargs: Sequence[dict], num_envs: int, *, threads: int | None = None
):
    """A batched env whose robot ``i`` tracks the scene of ``env_kwargs[i % len(env_kwargs)]``
    (each a :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` keyword set): the generic tracker
    on the batched path (``envs/vector.py``: one process, the robots' physics on a thread pool).

    The robots are dealt to the scenes in turn, so every scene gets ``num_envs / len(env_kwargs)``
    robots and the same share of the samples (a :class:`MultiClipEnv` per worker instead draws a
    scene per episode, and holds every scene's env in every worker: 8 scenes x 16 workers were
    128 envs, about 10 GB). All scenes must have the same spaces (checked).

    Raises:
        InvalidConfig: no scenes, fewer robots than scenes, or differing spaces.
    """
    from meshmimic_envs.envs.vector import MeshMimicVectorEnv, default_threads, make_robots

    if not env_kwargs:
        raise InvalidConfig("multi_scene_vector_env needs at least one scene")
    if num_envs < len(env_kwargs):
        raise InvalidConfig(
            f"num_envs ({num_envs}) must be >= the number of scenes ({len(env_kwargs)}), so "
            "that every scene gets a robot"
        )

    class MultiSceneVectorEnv(MeshMimicVectorEnv):
        """``MeshMimicVectorEnv`` over robots of several scenes (robot ``i``: scene ``i % S``)."""

        def __init__(self):
            from gymnasium.vector import AutoresetMode

            self.num_envs = int(num_envs)
            self.threads = default_threads(self.num_envs) if threads is None else int(threads)
            self.autoreset_mode = AutoresetMode.NEXT_STEP
            self.max_episode_steps = None
            self._env_kwargs = {"scenes": [dict(k) for k in env_kwargs]}
            self.envs = make_robots(  # one compiled model per scene and worker
                [env_kwargs[i % len(env_kwargs)] for i in range(self.num_envs)], self.threads
            )
            first = self.envs[0]
            for env in self.envs[1 : len(env_kwargs)]:
                if not (
                    _same_space(env.observation_space, first.observation_space)
                    and _same_space(env.action_space, first.action_space)
                ):
                    raise InvalidConfig(
                        f"multi_scene_vector_env: the spaces of scene {env.cfg.scene!r} differ "
                        f"from those of {first.cfg.scene!r}"
                    )
            self._setup()

    return MultiSceneVectorEnv()


def batched_multi_scene_env(cfg, extra_kwargs: dict | None = None):
    """The :func:`multi_scene_vector_env` of a multi-scene ``TrainCfg`` (each scene's registered
    id's keyword arguments plus ``cfg.env_kwargs``), or None when a scene's id has no vector entry
    point (a custom registration: ``make_vec_env`` then falls back to ``MultiClipEnv`` workers)."""
    import gymnasium as gym

    kwargs = []
    for scene in cfg.scenes:
        spec = gym.registry.get(env_id_for(scene, state_estimation=cfg.state_estimation))
        if spec is None or spec.vector_entry_point != VECTOR_ENTRY_POINT:
            return None
        kwargs.append({**spec.kwargs, **cfg.env_kwargs, **(extra_kwargs or {})})
    if cfg.num_envs < len(kwargs):
        return None
    return multi_scene_vector_env(kwargs, cfg.num_envs)
