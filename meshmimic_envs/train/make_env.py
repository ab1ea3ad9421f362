"""The env and the algorithm class of a :class:`~meshmimic_envs.train.config.TrainCfg`: what
training (:mod:`.train`) and evaluation (:mod:`.evaluate`) both build, kept here so that neither
imports the other's module for it."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from meshmimic_envs.errors import InvalidConfig, MeshMimicError, NameNotFound
from meshmimic_envs.train.config import TrainCfg, env_ids_of
from meshmimic_envs.train.multiclip import MultiClipEnv


def algo_class(algo: str):
    """The SB3 / sb3-contrib class of ``algo`` (raises with the install command when sb3-contrib is
    missing)."""
    import stable_baselines3 as sb3

    if algo in ("ppo", "sac", "td3"):
        return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[algo]
    try:
        import sb3_contrib
    except ImportError as exc:
        raise MeshMimicError(
            f"algorithm {algo!r} needs sb3-contrib: pip install sb3-contrib"
        ) from exc
    if algo == "tqc":
        return sb3_contrib.TQC
    if algo == "recurrentppo":
        return sb3_contrib.RecurrentPPO
    raise InvalidConfig(f"unknown algorithm {algo!r}")


def ensure_registered(env_id: str) -> None:
    """Import the package (which registers the ``MeshMimic-*`` ids) when ``env_id`` is one."""
    if env_id.startswith("MeshMimic-") and env_id not in gym.registry:
        import meshmimic_envs  # noqa: F401  (registers the MeshMimic ids)


def make_single_env(cfg: TrainCfg, *, extra_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """One env of ``cfg``: ``gymnasium.make`` of its id, or a ``MultiClipEnv`` over its scenes."""
    kwargs = {**cfg.env_kwargs, **(extra_kwargs or {})}
    envs = []
    for env_id in env_ids_of(cfg):
        ensure_registered(env_id)
        if env_id.split(":")[-1] not in gym.registry and ":" not in env_id:
            choices = [k for k in gym.registry if k.startswith("MeshMimic")]
            raise NameNotFound(
                "env id", env_id, choices, "gymnasium.registry (is the scene built?)"
            )
        envs.append(gym.make(env_id, **kwargs))
    if len(envs) == 1:
        return envs[0]
    return MultiClipEnv(envs, names=list(cfg.scenes))
