"""The MeshMimic tracking environment: ``MeshMimicEnv``, its config and terms, and the registration.

``MeshMimicEnv`` is imported lazily so that ``import meshmimic_envs`` (which registers the ids)
stays cheap."""

from meshmimic_envs.envs.registration import (
    env_id,
    env_ids,
    parse_env_id,
    register_envs,
    register_scene,
)

__all__ = [
    "MeshMimicEnv",
    "TrackingCfg",
    "env_id",
    "env_ids",
    "parse_env_id",
    "register_envs",
    "register_scene",
    "tracking_cfg",
]


def __getattr__(name: str):
    if name == "MeshMimicEnv":
        from meshmimic_envs.envs.tracking import MeshMimicEnv

        return MeshMimicEnv
    if name in ("TrackingCfg", "tracking_cfg"):
        from meshmimic_envs.envs import config

        return getattr(config, name)
    raise AttributeError(name)
