"""Residual-action training variants: ``MeshMimic-<Scene>-Residual-v0`` and
``MeshMimic-<Scene>-GentleResidual-v0`` (each with a ``-NoStateEst`` twin).

The action is relative to the reference pose instead of the default pose
(:attr:`~meshmimic_envs.envs.config.TrackingCfg.action_offset` ``= "reference"``): the PD target
is ``q^ref_t + scale * a``, so the zero action replays the clip and the policy learns only the
corrections that keep the robot balanced on it. This is the usual parameterisation of mocap
trackers trained with few samples (DeepMimic's successors); BeyondMimic, with thousands of GPU
environments, learns the whole target instead. Observations, rewards and terminations are the
``-v0`` MDP's (the env observes the equivalent default-relative action), and ``meshmimic
export-policy`` bakes ``(q^ref_t - q0) / scale``, read from the observation's reference joint
term, into the ONNX graph, so a residual bundle runs on the usual controller.

Train with ``meshmimic train --env-id MeshMimic-Walk1-GentleResidual-v0 --import
meshmimic_envs.train.residual``.
"""

from __future__ import annotations

from meshmimic_envs.train.gentle import gentle_env, register_variant


def residual_env(
    *,
    scene: str,
    state_estimation: bool = True,
    play: bool = False,
    gentle: bool = False,
    action_offset: str = "reference",
    **kw,
):
    """A residual-action ``MeshMimicEnv`` on ``scene`` (``gentle``: the gentle distribution).

    ``action_offset`` is in the registered kwargs so that a run's env id tells
    :func:`~meshmimic_envs.deploy.export.export_policy` how its actions are meant."""
    if gentle:
        return gentle_env(
            scene=scene,
            state_estimation=state_estimation,
            play=play,
            action_offset=action_offset,
            **kw,
        )
    from meshmimic_envs.envs.config import tracking_cfg
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    cfg = tracking_cfg(scene=scene, state_estimation=state_estimation, play=play)
    cfg.action_offset = action_offset
    return MeshMimicEnv(cfg=cfg, **kw)


def register_residual(scene: str) -> list[str]:
    """Register the four residual ids of ``scene``; returns them."""
    ids = register_variant(scene, "Residual", residual_env, gentle=False, action_offset="reference")
    ids += register_variant(
        scene, "GentleResidual", residual_env, gentle=True, action_offset="reference"
    )
    return ids


def _register_all() -> None:
    from meshmimic_envs.scenes.scene import list_scenes

    for scene in list_scenes():
        register_residual(scene)


_register_all()
