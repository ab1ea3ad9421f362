"""Residual actions: ``gym.make(id, action_offset="reference")``.

The action is relative to the reference pose instead of the default pose
(:attr:`~meshmimic_envs.envs.config.TrackingCfg.action_offset` ``= "reference"``): the PD target
is ``q^ref_t + scale * a``, so the zero action replays the clip and the policy learns only the
corrections that keep the robot balanced on it. This is the usual parameterisation of mocap
trackers trained with few samples (DeepMimic's successors); BeyondMimic, with thousands of GPU
environments, learns the whole target instead. Observations, rewards and terminations are the
default MDP's (the env observes the equivalent default-relative action), and ``meshmimic
export-policy`` bakes ``(q^ref_t - q0) / scale``, read from the observation's reference joint
term, into the ONNX graph, so a residual bundle runs on the usual controller. The run's recorded
env config (``config.json``'s ``env``) tells the export that its actions are residual.

Train with ``meshmimic train --scene Walk1 --set env_kwargs.action_offset=reference --set
env_kwargs.gentle=true``. Importing this module registers nothing (``--import
meshmimic_envs.train.residual`` is no longer needed and stays harmless).
"""

from __future__ import annotations


def residual_env(
    *,
    scene: str,
    state_estimation: bool = True,
    play: bool = False,
    gentle: bool = False,
    action_offset: str = "reference",
    **kw,
):
    """``MeshMimicEnv(scene=scene, action_offset="reference", ...)`` (``gentle``: the gentle
    distribution)."""
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    return MeshMimicEnv(
        scene=scene,
        state_estimation=state_estimation,
        play=play,
        gentle=gentle,
        action_offset=action_offset,
        **kw,
    )


__all__ = ["residual_env"]
