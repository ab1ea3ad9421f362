"""The training env: ``cfg.num_envs`` robots in SB3's ``VecEnv`` (the batched env behind a thin
adapter by default; ``DummyVecEnv``/``SubprocVecEnv`` on request), monitored and normalised per
observation key. Moved out of ``train/train.py`` (issue 22); ``train.train`` re-exports it."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from meshmimic_envs.envs.registration import env_id as scene_env_id
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.config import ON_POLICY, TrainCfg
from meshmimic_envs.train.make_env import ensure_registered, make_single_env


class _EnvFactory:
    """A picklable env constructor for SubprocVecEnv workers."""

    def __init__(self, cfg: TrainCfg, extra_kwargs: dict[str, Any] | None = None):
        self.cfg, self.extra_kwargs = cfg, extra_kwargs

    def __call__(self) -> gym.Env:
        import multiprocessing
        import signal

        os.environ.setdefault("OMP_NUM_THREADS", "1")
        if multiprocessing.parent_process() is not None:
            # Ctrl-C reaches the whole process group: the trainer handles it (records the run as
            # interrupted, saves a checkpoint) and closes its workers; they must not die first
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        return make_single_env(self.cfg, extra_kwargs=self.extra_kwargs)


def _batched_env(cfg: TrainCfg, extra_kwargs: dict[str, Any] | None):
    """The ``MeshMimicVectorEnv`` of ``cfg`` (one scene whose id has a vector entry point), or
    None when ``cfg`` names something else (several scenes, an id without one)."""
    import importlib

    for module in cfg.imports:
        importlib.import_module(module)
    if cfg.env_id is None and len(cfg.scenes) != 1:
        from meshmimic_envs.train.multiclip import batched_multi_scene_env

        return batched_multi_scene_env(cfg, extra_kwargs)  # the generic tracker (issue 16)
    env_id = cfg.env_id or scene_env_id(cfg.scenes[0], state_estimation=cfg.state_estimation)
    ensure_registered(env_id)
    spec = gym.registry.get(env_id)
    if spec is None or spec.vector_entry_point is None or spec.additional_wrappers:
        return None
    kwargs = {**cfg.env_kwargs, **(extra_kwargs or {})}
    return gym.make_vec(
        env_id, num_envs=cfg.num_envs, vectorization_mode="vector_entry_point", **kwargs
    )


def batched_vec_env(core):
    """SB3's ``VecEnv`` over ``core``, a :class:`~meshmimic_envs.envs.vector.MeshMimicVectorEnv`
    (one call per step for all robots), with SB3's rules: a robot whose episode ends is reset in
    the same step, its last observation in ``info["terminal_observation"]``,
    ``info["TimeLimit.truncated"]`` as ``DummyVecEnv`` sets it, seeds ``seed + i`` as SB3 gives
    them. (A class made on first use, so that importing this module does not import SB3.)"""
    from stable_baselines3.common.vec_env import VecEnv

    class BatchedVecEnv(VecEnv):
        """SB3's ``VecEnv`` over a ``MeshMimicVectorEnv`` (see :func:`batched_vec_env`)."""

        def __init__(self, core):
            self.core = core.unwrapped
            super().__init__(
                core.num_envs, self.core.single_observation_space, self.core.single_action_space
            )
            self._actions = None

        def reset(self):
            opts = [o or None for o in self._options]
            if any(opts):  # per-robot options: reset one by one (rare)
                obs = None
                for i, o in enumerate(opts):
                    mask = np.arange(self.num_envs) == i
                    obs, _ = self.core.reset(
                        seed=[self._seeds[i] if m else None for m in mask],
                        options={**(o or {}), "reset_mask": mask},
                    )
            else:
                obs, _ = self.core.reset(seed=list(self._seeds))
            self.reset_infos = [{} for _ in range(self.num_envs)]
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions):
            self._actions = actions

        def step_wait(self):
            obs, rewards, terminated, truncated, infos, finals = self.core.step_robots(
                self._actions, same_step=True
            )
            time_limit = (truncated & ~terminated).tolist()  # Python bools
            for i, final in enumerate(finals):
                infos[i]["TimeLimit.truncated"] = time_limit[i]
                if final is not None:
                    infos[i]["terminal_observation"] = final[0]
            return obs, rewards.astype(np.float32), terminated | truncated, infos

        def close(self):
            self.core.close()

        def _envs(self, indices):
            envs = self.core.envs
            if indices is None:
                return envs
            if isinstance(indices, int):
                indices = [indices]
            return [envs[i] for i in indices]

        def get_attr(self, attr_name, indices=None):
            return [getattr(e, attr_name) for e in self._envs(indices)]

        def set_attr(self, attr_name, value, indices=None):
            for e in self._envs(indices):
                setattr(e, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(e, method_name)(*args, **kwargs) for e in self._envs(indices)]

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False for _ in self._envs(indices)]

    return BatchedVecEnv(core)


def make_vec_env(
    cfg: TrainCfg, run_dir: Path | None = None, *, extra_kwargs: dict[str, Any] | None = None
):
    """``cfg.num_envs`` envs in SB3's VecEnv, monitored (``monitor.csv``) and normalised per
    observation key.

    ``cfg.vec_env``: ``batched`` (the default) runs the robots in one process on a thread pool
    (:class:`~meshmimic_envs.envs.vector.MeshMimicVectorEnv` through :func:`batched_vec_env`;
    for configs it cannot serve, several scenes or an id without a vector entry point, SB3's
    in-process ``DummyVecEnv``); ``subproc`` one worker process per env (SB3's
    ``SubprocVecEnv``); ``dummy`` SB3's ``DummyVecEnv``."""
    from stable_baselines3.common.vec_env import (
        DummyVecEnv,
        SubprocVecEnv,
        VecMonitor,
        VecNormalize,
    )

    core = _batched_env(cfg, extra_kwargs) if cfg.vec_env == "batched" else None
    if core is not None:
        venv = batched_vec_env(core)
    else:
        fns: list[Callable[[], gym.Env]] = [
            _EnvFactory(cfg, extra_kwargs) for _ in range(cfg.num_envs)
        ]
        subproc = cfg.vec_env == "subproc" and cfg.num_envs > 1
        venv = SubprocVecEnv(fns) if subproc else DummyVecEnv(fns)
    if not isinstance(venv.observation_space, gym.spaces.Dict):
        raise InvalidConfig(
            f"the env's observation space is {venv.observation_space}, not a Dict with "
            "'policy' and 'critic'"
        )
    venv = VecMonitor(venv, filename=str(run_dir / "monitor.csv") if run_dir else None)
    keys = list(venv.observation_space.spaces)
    return VecNormalize(
        venv,
        norm_obs=cfg.norm_obs,
        norm_reward=cfg.norm_reward,
        clip_obs=cfg.clip_obs,
        gamma=cfg.ppo.gamma if cfg.algo in ON_POLICY else cfg.off_policy.gamma,
        norm_obs_keys=keys,
    )
