"""SB3's logger and the callbacks of a training run: reward terms and tracking errors to the log,
the time limit, the KL-adaptive rate, torch threads, checkpoints. Moved out of ``train/train.py``
(issue 22); ``train.train`` re-exports it."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from meshmimic_envs.errors import MeshMimicError
from meshmimic_envs.train.config import ON_POLICY, TrainCfg
from meshmimic_envs.train.evaluate import tracking_reward
from meshmimic_envs.train.kl_adaptive import KLAdaptiveHook, KLAdaptiveLR

LOGGED_INFO_PREFIXES = ("reward_", "error_")


def _logger(run_dir: Path, tensorboard: bool):
    from stable_baselines3.common.logger import Logger, make_output_format

    formats = [make_output_format("csv", str(run_dir))]
    if tensorboard:
        try:
            formats.append(make_output_format("tensorboard", str(run_dir / "tb")))
        except (ImportError, AssertionError) as exc:  # SB3 asserts when tensorboard is missing
            raise MeshMimicError(
                "TensorBoard logs need tensorboard: pip install tensorboard "
                "(or set tensorboard=False / --no-tensorboard)"
            ) from exc
    return Logger(str(run_dir), formats)


def _callbacks(cfg: TrainCfg, run_dir: Path):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

    class InfoTermsCallback(BaseCallback):
        """Logs the mean of every ``info["reward_*"]`` and ``info["error_*"]`` between two log
        dumps, and ``tracking/episode_tracking_reward``: the sum over an episode of its weighted
        ``*_error_exp`` terms, averaged over the episodes that ended between two dumps."""

        def _on_training_start(self) -> None:
            self.episode_sums = np.zeros(self.training_env.num_envs)

        def _on_step(self) -> bool:
            dones = self.locals.get("dones", ())
            infos = self.locals.get("infos", ())
            if infos:  # one record per key and step: the mean over the envs (equal counts)
                keys = [
                    k
                    for k, v in infos[0].items()
                    if k.startswith(LOGGED_INFO_PREFIXES) and np.isscalar(v)
                ]
                for k in keys:
                    vals = [info[k] for info in infos if k in info]
                    self.logger.record_mean(f"tracking/{k}", float(sum(vals)) / len(vals))
            for i, info in enumerate(infos):
                self.episode_sums[i] += tracking_reward(info)
                if i < len(dones) and dones[i]:
                    self.logger.record_mean(
                        "tracking/episode_tracking_reward", self.episode_sums[i]
                    )
                    self.episode_sums[i] = 0.0
            return True

    class TimeLimitCallback(BaseCallback):
        """Stops ``learn`` once ``limit_s`` seconds have passed since training started."""

        def __init__(self, limit_s: float):
            super().__init__()
            self.limit_s, self.t0 = limit_s, time.perf_counter()

        def _on_step(self) -> bool:
            return time.perf_counter() - self.t0 < self.limit_s

    class KLAdaptiveCallback(BaseCallback):
        """rsl_rl's per-minibatch KL-adaptive rate (:class:`KLAdaptiveHook`) while ``learn``
        runs."""

        def _on_training_start(self) -> None:
            self.hook = None
            if isinstance(self.model.learning_rate, KLAdaptiveLR):
                self.hook = KLAdaptiveHook(self.model)
                self.hook.install()

        def _on_rollout_end(self) -> None:
            if self.hook is not None:
                self.hook.start_update()

        def _on_training_end(self) -> None:
            if self.hook is not None:
                self.hook.uninstall()

        def _on_step(self) -> bool:
            return True

    class TorchThreadsCallback(BaseCallback):
        """One torch thread while collecting (the policy's small batches gain nothing from more,
        and idle OpenMP threads spinning after each call would take the cores from MuJoCo's
        threads), ``threads`` for the update (the env threads wait meanwhile)."""

        def __init__(self, threads: int):
            super().__init__()
            self.threads = threads

        def _on_rollout_start(self) -> None:
            import torch

            torch.set_num_threads(1)

        def _on_rollout_end(self) -> None:
            import torch

            torch.set_num_threads(self.threads)

        def _on_training_end(self) -> None:
            import torch

            torch.set_num_threads(self.threads)

        def _on_step(self) -> bool:
            return True

    cbs = [InfoTermsCallback()]
    if cfg.torch_threads > 1:
        cbs.append(TorchThreadsCallback(cfg.torch_threads))
    if cfg.algo in ON_POLICY and cfg.ppo.desired_kl is not None:
        cbs.append(KLAdaptiveCallback())
    if cfg.time_limit_min is not None:
        cbs.append(TimeLimitCallback(60.0 * cfg.time_limit_min))
    if cfg.checkpoint_every:
        cbs.append(
            CheckpointCallback(
                save_freq=max(cfg.checkpoint_every // cfg.num_envs, 1),
                save_path=str(run_dir / "checkpoints"),
                name_prefix="model",
                save_vecnormalize=True,
            )
        )
    return CallbackList(cbs)
