"""What an evaluation plays: a run's SB3 model and its frozen statistics on play-mode envs, a
policy bundle's ONNX actor, the zero action. Moved out of ``train/evaluate.py`` (issue 22), which
re-exports them."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.config import load_train_cfg, run_env_cfgs
from meshmimic_envs.train.eval_metrics import TrackingErrorsWrapper
from meshmimic_envs.train.eval_starts import StartFramesWrapper
from meshmimic_envs.train.make_env import algo_class, make_single_env
from meshmimic_envs.train.multiclip import MultiClipEnv


def _base_env(venv) -> gym.Env:
    """The single env inside a one-env DummyVecEnv (under a VecNormalize)."""
    while not hasattr(venv, "envs"):
        venv = venv.venv
    return venv.envs[0]


class BundleActor:
    """A policy bundle's ONNX actor with the ``predict`` of an SB3 model (raw observations: the
    normalisation is in the graph)."""

    def __init__(self, bundle):
        self.bundle = bundle

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        x = np.asarray(obs["policy"], dtype=np.float32).reshape(1, -1)
        meta = self.bundle.metadata
        (out,) = self.bundle.session.run([meta.onnx_output], {meta.onnx_input: x})
        return np.asarray(out, dtype=np.float32), None


class ZeroActor:
    """``a = 0`` with the ``predict`` of an SB3 model: in a residual env
    (``action_offset="reference"``) the open-loop replay of the reference, in the default env the
    servos holding the default pose."""

    def __init__(self, num_joints: int = 29):
        self.num_joints = num_joints

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros((1, self.num_joints), dtype=np.float32), None


class _PlayEnvFactory:
    """The play env of a run: ``MeshMimicEnv(cfg=<recorded env config>, play=True)`` for each of
    ``env_cfgs`` (a ``MultiClipEnv`` over several), with no registry lookup; ``make_single_env``
    of the train config for a run on another env (``env_cfgs`` None)."""

    def __init__(self, cfg, render: bool, size: tuple[int, int] | None = None, env_cfgs=None):
        self.cfg, self.render, self.size, self.env_cfgs = cfg, render, size, env_cfgs

    def __call__(self) -> gym.Env:
        extra: dict[str, Any] = {"play": True}
        if self.render:
            extra["render_mode"] = "rgb_array"
            if self.size is not None:
                extra["width"], extra["height"] = self.size
        if self.env_cfgs is None:
            return StartFramesWrapper(
                TrackingErrorsWrapper(make_single_env(self.cfg, extra_kwargs=extra))
            )
        from meshmimic_envs.envs.tracking import MeshMimicEnv

        envs = [MeshMimicEnv(cfg=c, **extra) for c in self.env_cfgs]
        if len(envs) == 1:
            return StartFramesWrapper(TrackingErrorsWrapper(envs[0]))

        # several clips: an episode's clip is drawn at reset, so start frames stay at 0
        return TrackingErrorsWrapper(MultiClipEnv(envs, names=[c.scene for c in self.env_cfgs]))


def run_play_env_cfgs(run_dir: str | os.PathLike, scene: str | None = None):
    """The env configs :func:`evaluate` plays a run on: the run's recorded ``env`` (or an old run's,
    migrated: :func:`~meshmimic_envs.train.config.run_env_cfgs`); with ``scene``, the first of them
    on that scene. None for a run on a non-MeshMimic env."""
    import json

    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise InvalidConfig(f"{path}: no config.json (is {run_dir} a `meshmimic train` run dir?)")
    cfgs = run_env_cfgs(json.loads(path.read_text()), where=str(path))
    if cfgs is None or scene is None:
        return cfgs
    first = cfgs[0].copy()
    first.scene, first.scene_dir = scene, None
    return [first]


def load_policy(
    run_dir: str | os.PathLike,
    *,
    video: bool = False,
    scene: str | None = None,
    video_size: tuple[int, int] | None = None,
):
    """``(model, venv, cfg)``: a run's model and a one-env play VecEnv with its frozen obs
    statistics.

    ``scene`` evaluates on that scene instead of the run's own (a generic tracker on one of its
    clips).
    """
    import dataclasses

    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    run = Path(run_dir)
    cfg = load_train_cfg(run)
    if scene is not None:
        cfg = dataclasses.replace(cfg, scenes=(scene,), env_id=None)
    if not (run / "model.zip").is_file():
        raise InvalidConfig(f"{run}: no model.zip (has the training finished?)")
    env_cfgs = run_play_env_cfgs(run, scene)
    venv = DummyVecEnv([_PlayEnvFactory(cfg, video, video_size or cfg.video_size, env_cfgs)])
    if (run / "vecnormalize.pkl").is_file():
        venv = VecNormalize.load(str(run / "vecnormalize.pkl"), venv)
        venv.training, venv.norm_reward = False, False
    model = algo_class(cfg.algo).load(str(run / "model.zip"), device="cpu")
    return model, venv, cfg
