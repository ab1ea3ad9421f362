"""The MeshMimic scenes as ``dm_env.Environment`` s, for dm_control and Acme code.

:class:`DmEnv` wraps one Gymnasium env (the same ``MeshMimicEnv`` that ``gymnasium.make`` gives) and
translates its API; nothing of the MDP is written twice:

- ``reset()`` -> ``TimeStep(FIRST, reward=None, discount=None, observation)``;
- ``step(a)`` -> ``MID`` with discount 1; ``LAST`` with discount 0 when Gymnasium says
  ``terminated`` (a failure term), ``LAST`` with discount 1 when it says ``truncated`` (the clip's
  end), as ``dm_env.termination`` / ``dm_env.truncation`` define; a ``step`` after a ``LAST`` (or
  on a fresh env) resets, as the dm_env contract asks;
- ``observation_spec()``: the Gymnasium observation space as specs, a dict ``{"policy", "critic"}``
  of ``specs.Array`` (float32, unbounded) or ``specs.BoundedArray`` for bounded boxes;
- ``action_spec()``: ``specs.BoundedArray`` of the action box (float32, +-``action_limit``);
- ``reward_spec()`` float64 scalar, ``discount_spec()`` in [0, 1] (dm_env's defaults);
- ``physics``: a ``dm_control.mujoco.Physics`` over the env's live ``MjData`` (named indexing,
  ``physics.named.data.qpos["robot/left_knee_joint"]``, ``physics.render()``), with dm-control
  installed.

Install with ``pip install "meshmimic-envs[dm]"`` (``dm-env``, ``dm-tree``, ``dm-control``)::

    from meshmimic_envs.envs.dm_env_adapter import make_dm_env
    env = make_dm_env("CB2")                      # or an id: "MeshMimic-CB2-NoStateEst-v0"
    ts = env.reset()
    while not ts.last():
        ts = env.step(policy(ts.observation["policy"]))
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from meshmimic_envs.envs.registration import env_id as scene_env_id
from meshmimic_envs.errors import InvalidConfig

DM_INSTALL = 'pip install "meshmimic-envs[dm]"'

try:
    import dm_env
    from dm_env import specs
except ImportError as exc:  # an optional extra
    raise ImportError(f"meshmimic_envs.envs.dm_env_adapter needs dm-env: {DM_INSTALL}") from exc


def space_to_spec(space: gym.Space, name: str = ""):
    """A ``dm_env.specs`` spec of a Gymnasium space: ``Box`` -> ``BoundedArray`` (finite bounds)
    or ``Array`` (unbounded), ``Dict`` -> a dict of specs, ``Discrete`` -> ``DiscreteArray``.

    Raises:
        InvalidConfig: another kind of space.
    """
    if isinstance(space, gym.spaces.Dict):
        return {key: space_to_spec(sub, key) for key, sub in space.spaces.items()}
    if isinstance(space, gym.spaces.Box):
        if np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)):
            return specs.BoundedArray(
                space.shape, space.dtype, minimum=space.low, maximum=space.high, name=name
            )
        return specs.Array(space.shape, space.dtype, name=name)
    if isinstance(space, gym.spaces.Discrete) and int(space.start) == 0:
        return specs.DiscreteArray(int(space.n), dtype=space.dtype, name=name)
    raise InvalidConfig(
        f"space {name or ''} {space} has no dm_env spec here; valid kinds: Box, Dict, Discrete"
    )


class DmEnv(dm_env.Environment):
    """A ``dm_env.Environment`` over a Gymnasium env (see the module docstring).

    Args:
        env: the Gymnasium env (closed by :meth:`close`).
        seed: seed of the first reset (later resets continue the env's random stream).
        reset_options: ``options`` of every ``env.reset`` (for example ``{"frame": 50}``).
    """

    def __init__(self, env: gym.Env, *, seed: int | None = None, reset_options: dict | None = None):
        self.gym_env = env
        self._seed = seed
        self._reset_options = reset_options
        self._reset_next_step = True
        self._observation_spec = space_to_spec(env.observation_space, "observation")
        self._action_spec = space_to_spec(env.action_space, "action")
        self._reward_spec = specs.Array((), np.float64, name="reward")
        self._physics = None

    # ---------------------------------------------------------------- dm_env.Environment
    def reset(self):
        obs, _ = self.gym_env.reset(seed=self._seed, options=self._reset_options)
        self._seed = None
        self._reset_next_step = False
        return dm_env.restart(self._observation(obs))

    def step(self, action):
        if self._reset_next_step:
            return self.reset()
        action = np.asarray(action, dtype=self._action_spec.dtype)
        obs, reward, terminated, truncated, _ = self.gym_env.step(action)
        obs, reward = self._observation(obs), np.float64(reward)
        if terminated or truncated:
            self._reset_next_step = True
            end = dm_env.termination if terminated else dm_env.truncation
            return end(reward, obs)
        return dm_env.transition(reward, obs)

    def observation_spec(self):
        return self._observation_spec

    def action_spec(self):
        return self._action_spec

    def reward_spec(self):
        return self._reward_spec

    def close(self):
        self.gym_env.close()

    # ---------------------------------------------------------------- extras
    def _observation(self, obs: Any):
        if isinstance(obs, dict):
            return {k: np.asarray(v, dtype=self._observation_spec[k].dtype) for k, v in obs.items()}
        return np.asarray(obs, dtype=self._observation_spec.dtype)

    @property
    def physics(self):
        """``dm_control.mujoco.Physics`` over the env's live ``MjData`` (not a copy).

        Raises:
            ImportError: dm-control is not installed (with the install command).
        """
        if self._physics is None:
            try:
                from dm_control import mujoco as dm_mujoco
                from dm_control.mujoco import wrapper
            except ImportError as exc:
                raise ImportError(f"DmEnv.physics needs dm-control: {DM_INSTALL}") from exc
            # wrapper.MjData over a mujoco.MjData shares it (no copy)
            self._physics = dm_mujoco.Physics(wrapper.MjData(self.gym_env.unwrapped.data))
        return self._physics


def make_dm_env(
    scene_or_id: str,
    *,
    seed: int | None = None,
    reset_options: dict | None = None,
    **make_kwargs,
) -> DmEnv:
    """A scene as a ``dm_env.Environment``: ``scene_or_id`` is a scene name (``"CB2"`` ->
    ``MeshMimic-CB2-v0``) or any registered id; ``make_kwargs`` go to ``gymnasium.make`` (for
    example ``play=True``, ``render_mode="rgb_array"``).

    Raises:
        NameNotFound: an unknown id (the message lists the MeshMimic ids).
    """
    from meshmimic_envs.export.rollouts import make_env

    env_id = scene_or_id if scene_or_id.startswith("MeshMimic-") else scene_env_id(scene_or_id)
    return DmEnv(make_env(env_id, **make_kwargs), seed=seed, reset_options=reset_options)
