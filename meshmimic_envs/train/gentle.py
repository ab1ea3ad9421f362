"""A gentler training distribution for small CPU budgets: ``MeshMimic-<Scene>-Gentle-v0``.

BeyondMimic's distribution (pushes every 1-3 s, start velocity noise of 0.5 m/s, friction down to
0.3) is made for thousands of GPU environments. With two CPU environments a policy on Walk1 never
gets past about 35 control steps in it (docs/training.md). The gentle variant keeps the MDP (same
observations, rewards and terminations, adaptive start frames, observation noise) and scales the
perturbations down: no pushes, start noise and calibration offsets times ``GENTLE_SCALE``, friction
in ``GENTLE_FRICTION`` (the sim2sim default, 0.8, inside it). ``play=True`` gives the usual play
env, so ``meshmimic eval`` of a gentle run evaluates it like any other.

Train with ``meshmimic train --env-id MeshMimic-Walk1-Gentle-v0 --import
meshmimic_envs.train.gentle``.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym

from meshmimic_envs.envs.config import tracking_cfg

GENTLE_SCALE = 0.3
"""Factor on the start-state noise half-widths and the torso CoM / joint offsets (unitless)."""
GENTLE_FRICTION = (0.6, 1.2)
"""Friction coefficient range of the gentle variant (unitless)."""


def gentle_env(
    *,
    scene: str,
    state_estimation: bool = True,
    play: bool = False,
    action_offset: str = "default",
    **kwargs,
):
    """A ``MeshMimicEnv`` on ``scene`` with the gentle distribution (usual when ``play``);
    ``action_offset`` as :attr:`TrackingCfg.action_offset`."""
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    cfg = tracking_cfg(scene=scene, state_estimation=state_estimation, play=play)
    cfg.action_offset = action_offset
    if not play:
        r, s = cfg.randomization, cfg.sampling
        cfg.randomization = dataclasses.replace(
            r,
            friction_range=GENTLE_FRICTION,
            torso_com_offset=tuple(GENTLE_SCALE * x for x in r.torso_com_offset),
            joint_offset=GENTLE_SCALE * r.joint_offset,
            push_interval_s=(1e9, 1e9),  # never within an episode
        )
        cfg.sampling = dataclasses.replace(
            s,
            root_pos_noise=tuple(GENTLE_SCALE * x for x in s.root_pos_noise),
            root_rot_noise=tuple(GENTLE_SCALE * x for x in s.root_rot_noise),
            root_lin_vel_noise=tuple(GENTLE_SCALE * x for x in s.root_lin_vel_noise),
            root_ang_vel_noise=tuple(GENTLE_SCALE * x for x in s.root_ang_vel_noise),
            joint_pos_noise=GENTLE_SCALE * s.joint_pos_noise,
        )
    return MeshMimicEnv(cfg=cfg, **kwargs)


def register_variant(scene: str, kind: str, entry_point, **kwargs) -> list[str]:
    """Register ``MeshMimic-<scene>-<kind>-v0`` and ``MeshMimic-<scene>-<kind>-NoStateEst-v0``
    with ``entry_point(scene=, state_estimation=, **kwargs)``; returns the two ids."""
    ids = []
    for state_estimation, suffix in ((True, ""), (False, "-NoStateEst")):
        env_id = f"MeshMimic-{scene}-{kind}{suffix}-v0"
        gym.register(
            id=env_id,
            entry_point=entry_point,
            kwargs={"scene": scene, "state_estimation": state_estimation, **kwargs},
            disable_env_checker=True,
        )
        ids.append(env_id)
    return ids


def register_gentle(scene: str) -> list[str]:
    """Register ``MeshMimic-<scene>-Gentle-v0`` and its ``-NoStateEst`` variant; returns the ids."""
    return register_variant(scene, "Gentle", gentle_env)


def _register_all() -> None:
    from meshmimic_envs.scenes.scene import list_scenes

    for scene in list_scenes():
        register_gentle(scene)


_register_all()
