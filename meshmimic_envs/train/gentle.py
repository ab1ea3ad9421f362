"""A gentler training distribution for small CPU budgets: ``gym.make(id, gentle=True)``.

BeyondMimic's distribution (pushes every 1-3 s, start velocity noise of 0.5 m/s, friction down to
0.3) is made for thousands of GPU environments. With two CPU environments a policy on Walk1 never
gets past about 35 control steps in it (docs/training.md). The gentle distribution keeps the MDP
(same observations, rewards and terminations, adaptive start frames, observation noise) and scales
the perturbations down: no pushes, start noise and calibration offsets times ``GENTLE_SCALE``,
friction in ``GENTLE_FRICTION`` (the sim2sim default, 0.8, inside it). ``play=True`` gives the usual
play env, so ``meshmimic eval`` of a gentle run evaluates it like any other.

It is a preset of the env config (:func:`meshmimic_envs.envs.config.apply_gentle`), a keyword
argument of ``gym.make`` / ``MeshMimicEnv``, not an env id: train with ``meshmimic train --scene
Walk1 --set env_kwargs.gentle=true``. Importing this module registers nothing.
"""

from __future__ import annotations

from meshmimic_envs.envs.config import GENTLE_FRICTION, GENTLE_SCALE, apply_gentle


def gentle_env(
    *,
    scene: str,
    state_estimation: bool = True,
    play: bool = False,
    action_offset: str = "default",
    **kwargs,
):
    """``MeshMimicEnv(scene=scene, gentle=True, ...)``: the gentle distribution (the usual play env
    when ``play``); ``action_offset`` as :attr:`TrackingCfg.action_offset`."""
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    return MeshMimicEnv(
        scene=scene,
        state_estimation=state_estimation,
        play=play,
        gentle=True,
        action_offset=action_offset,
        **kwargs,
    )


__all__ = ["GENTLE_FRICTION", "GENTLE_SCALE", "apply_gentle", "gentle_env"]
