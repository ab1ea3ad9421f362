"""``train(cfg) -> run dir``: one SB3 training run on a MeshMimic env (or any Dict-observation env).

The run dir gets ``config.json`` (the resolved :class:`~meshmimic_envs.train.config.TrainCfg`,
written first), ``model.zip`` and ``vecnormalize.pkl`` (the final policy and its per-key observation
statistics), ``checkpoints/``, ``monitor.csv`` (every episode's return and length), ``progress.csv``
and ``tb/`` (TensorBoard: SB3's losses plus the mean of every ``info["reward_<term>"]`` and tracking
error), and at the end ``eval.json``/``eval.md`` (and ``eval.mp4``) from
:func:`~meshmimic_envs.train.evaluate.evaluate`.

Training stays thin: SB3's VecEnv, VecMonitor, VecNormalize (one running mean/std per observation
key), CheckpointCallback and logger; the only additions are the asymmetric policies and multi-clip
sampling. This module builds the model and runs ``learn``; the env is ``train/vec.py``, the
callbacks and logger ``train/callbacks.py``, the run dir's files ``train/rundir.py``, the
KL-adaptive rate ``train/kl_adaptive.py`` (all re-exported here).
"""

from __future__ import annotations

import os
import pickle
import time
from pathlib import Path

import numpy as np

from meshmimic_envs.errors import InvalidConfig, MeshMimicError
from meshmimic_envs.train.callbacks import LOGGED_INFO_PREFIXES, _callbacks, _logger
from meshmimic_envs.train.config import (
    ON_POLICY,
    TrainCfg,
    cfg_to_dict,
    env_record,
    load_train_cfg,
)
from meshmimic_envs.train.evaluate import evaluate
from meshmimic_envs.train.kl_adaptive import KLAdaptiveHook, KLAdaptiveLR
from meshmimic_envs.train.make_env import algo_class
from meshmimic_envs.train.rundir import (
    CHECKPOINT_PREFIX,
    last_checkpoint,
    read_run_record,
    resume_cfg,
    save_checkpoint,
    save_run,
    write_json,
)
from meshmimic_envs.train.vec import _batched_env, _EnvFactory, batched_vec_env, make_vec_env

__all__ = [  # the names this module had before issue 22 split it (imported from here)
    "CHECKPOINT_PREFIX",
    "LOGGED_INFO_PREFIXES",
    "KLAdaptiveHook",
    "KLAdaptiveLR",
    "TrainingInterrupted",
    "batched_vec_env",
    "build_model",
    "inherit_init_layout",
    "last_checkpoint",
    "load_init",
    "make_vec_env",
    "read_run_record",
    "resolve_init",
    "resume_cfg",
    "save_checkpoint",
    "save_run",
    "train",
    "write_json",
    "_EnvFactory",
    "_batched_env",
    "_callbacks",
    "_fused_adam_available",
    "_logger",
]


def _fused_adam_available() -> bool:
    """Whether this torch has a fused Adam for the CPU (torch >= 2.4)."""
    import torch

    try:
        torch.optim.Adam([torch.zeros(1, requires_grad=True)], fused=True)
    except (RuntimeError, TypeError, ValueError):
        return False
    return True


def inherit_init_layout(cfg: TrainCfg) -> None:
    """A fine-tune (``cfg.init``) builds the networks its weights were trained in: the source
    run's ``critic_obs`` (``policy+critic`` for runs recorded before the field), in place."""
    if cfg.init is None:
        return
    run = resolve_init(cfg.init)
    if (run / "config.json").is_file():
        cfg.critic_obs = load_train_cfg(run).critic_obs


def build_model(cfg: TrainCfg, venv):
    """The SB3 model of ``cfg`` on ``venv`` (asymmetric unless ``cfg.asymmetric`` is False)."""
    from meshmimic_envs.train import policy as pol

    cls = algo_class(cfg.algo)
    arch = list(cfg.net_arch)
    keys = {
        "actor_keys": pol.ACTOR_KEYS,
        "critic_keys": pol.CRITIC_OBS[cfg.critic_obs] if cfg.asymmetric else pol.ACTOR_KEYS,
    }
    # torch's fused Adam: one pass over the 1.6 M parameters instead of about ten (2.8 against
    # 17.5 ms a step here, 0.14 ms a transition at 20 steps per 2048 transitions)
    fused = {"fused": True} if _fused_adam_available() else {}
    act = pol.ACTIVATIONS[cfg.activation]
    common = dict(seed=cfg.seed, device=cfg.device, verbose=0, tensorboard_log=None)
    if cfg.algo in ON_POLICY:
        p = cfg.ppo
        lr = (
            p.learning_rate if p.desired_kl is None else KLAdaptiveLR(p.learning_rate, p.desired_kl)
        )
        hp = dict(
            learning_rate=lr,
            n_steps=p.n_steps,
            batch_size=p.batch_size,
            n_epochs=p.n_epochs,
            gamma=p.gamma,
            gae_lambda=p.gae_lambda,
            clip_range=p.clip_range,
            ent_coef=p.ent_coef,
            vf_coef=p.vf_coef,
            max_grad_norm=p.max_grad_norm,
            target_kl=p.target_kl,
        )
        if cfg.algo == "ppo":
            kw = dict(
                net_arch=dict(pi=arch, vf=arch),
                activation_fn=act,
                log_std_init=p.log_std_init,
                optimizer_kwargs={"eps": 1e-5, **fused},  # eps: SB3's own default for PPO
                **keys,
            )
            return cls(pol.AsymmetricActorCriticPolicy, venv, policy_kwargs=kw, **hp, **common)
        # RecurrentPPO: sb3-contrib's LSTM policy, both networks on the actor's keys (its critic
        # LSTM
        # takes the actor's features width, so it cannot read the privileged terms)
        kw = dict(
            net_arch=dict(pi=arch, vf=arch),
            activation_fn=act,
            log_std_init=p.log_std_init,
            features_extractor_class=pol.KeySelectExtractor,
            features_extractor_kwargs={"keys": pol.ACTOR_KEYS},
        )
        return cls("MultiInputLstmPolicy", venv, policy_kwargs=kw, **hp, **common)
    o = cfg.off_policy
    hp = dict(
        learning_rate=o.learning_rate,
        buffer_size=o.buffer_size,
        learning_starts=o.learning_starts,
        batch_size=o.batch_size,
        gamma=o.gamma,
        tau=o.tau,
        train_freq=o.train_freq,
        gradient_steps=o.gradient_steps,
    )
    kw = dict(net_arch=dict(pi=arch, qf=arch), activation_fn=act, optimizer_kwargs=fused, **keys)
    if cfg.algo == "sac":
        return cls(pol.AsymmetricSACPolicy, venv, policy_kwargs=kw, **hp, **common)
    if cfg.algo == "td3":
        from stable_baselines3.common.noise import NormalActionNoise

        n = venv.action_space.shape[0]
        scale = o.action_noise_std * (venv.action_space.high - venv.action_space.low) / 2
        noise = NormalActionNoise(np.zeros(n), scale)
        return cls(
            pol.AsymmetricTD3Policy, venv, policy_kwargs=kw, action_noise=noise, **hp, **common
        )
    if pol.AsymmetricTQCPolicy is None:
        raise MeshMimicError("algorithm 'tqc' needs sb3-contrib: pip install sb3-contrib")
    return cls(pol.AsymmetricTQCPolicy, venv, policy_kwargs=kw, **hp, **common)


def resolve_init(init: str | os.PathLike) -> Path:
    """The run dir of ``--init`` (a run dir or its ``model.zip``); it must hold ``model.zip``."""
    path = Path(init)
    run = path.parent if path.suffix == ".zip" else path
    if not (run / "model.zip").is_file():
        raise InvalidConfig(f"--init {init}: no model.zip in {run}")
    return run


def load_init(model, venv, cfg: TrainCfg) -> None:
    """Start ``model`` from the weights of ``cfg.init`` and ``venv`` from its observation
    statistics."""
    run = resolve_init(cfg.init)
    src_cfg = load_train_cfg(run) if (run / "config.json").is_file() else None
    if src_cfg is not None and src_cfg.algo != cfg.algo:
        raise InvalidConfig(
            f"--init {run}: trained with {src_cfg.algo!r}, cannot fine-tune with {cfg.algo!r}"
        )
    try:
        model.set_parameters(str(run / "model.zip"), exact_match=True, device=cfg.device)
    except (RuntimeError, ValueError) as exc:
        raise InvalidConfig(
            f"--init {run}: its networks do not fit this env's spaces ({exc})"
        ) from exc
    stats = run / "vecnormalize.pkl"
    if stats.is_file():
        with open(stats, "rb") as f:
            src = pickle.load(f)
        if set(src.obs_rms) != set(venv.obs_rms):
            raise InvalidConfig(
                f"{stats}: observation keys {sorted(src.obs_rms)} != {sorted(venv.obs_rms)}"
            )
        venv.obs_rms, venv.ret_rms = src.obs_rms, src.ret_rms


class TrainingInterrupted(MeshMimicError):
    """A run stopped by SIGINT or SIGTERM; its run dir records ``interrupted`` and a checkpoint to
    resume from."""

    exit_code = 130


def _raise_interrupt(signum, frame):  # SIGTERM (a scheduler's stop) ends the run like Ctrl-C
    raise KeyboardInterrupt(f"signal {signum}")


def train(cfg: TrainCfg, *, resume: bool = False) -> Path:
    """Train ``cfg.algo`` on ``cfg``'s env(s) for ``cfg.timesteps`` control steps; returns the run
    dir.

    ``config.json`` records the run's ``status``: ``running`` while it trains, then ``trained``,
    ``failed`` (with ``error``: the exception's one line) or ``interrupted`` (SIGINT/SIGTERM; a
    checkpoint of the moment is saved so that the run can be resumed). With ``resume``, ``cfg.out``
    is a run to continue: the newest checkpoint's weights, optimiser state and VecNormalize
    statistics are loaded, and training goes on to ``cfg.timesteps`` samples in all (the sample
    count continues; SB3's logs append).

    Raises :class:`InvalidConfig` on bad settings or a non-matching ``--init`` or ``--resume``,
    :class:`~meshmimic_envs.errors.NameNotFound` for a scene that is not registered and
    :class:`TrainingInterrupted` when stopped by a signal.
    """
    import signal
    import threading

    import torch

    torch.set_num_threads(cfg.torch_threads)
    # the argument checks of torch.distributions cost about 5 % of a PPO step here, for no gain
    torch.distributions.Distribution.set_default_validate_args(False)
    run_dir = Path(cfg.out)
    checkpoint = None
    if resume:
        cfg, ckpt, stats, done_steps = resume_cfg(run_dir)
        checkpoint = (ckpt, stats, done_steps)
        record = read_run_record(run_dir)
        record.update(status="running", resumed_from=str(ckpt), resumed_unix=time.time())
        record.pop("error", None)
    else:
        inherit_init_layout(cfg)
        run_dir.mkdir(parents=True, exist_ok=True)
        record = {
            "train": cfg_to_dict(cfg),
            "env": env_record(cfg),  # the resolved env config(s): eval and export rebuild from it
            "status": "running",
            "started_unix": time.time(),
        }
    write_json(run_dir / "config.json", record)
    main_thread = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _raise_interrupt) if main_thread else None
    model = venv = None
    try:
        venv = make_vec_env(cfg, run_dir)
        if checkpoint is not None:
            model = _load_checkpoint(cfg, venv, *checkpoint)
        else:
            model = build_model(cfg, venv)
            if cfg.init is not None:
                load_init(model, venv, cfg)
        model.set_logger(_logger(run_dir, cfg.tensorboard))
        t0 = time.perf_counter()
        remaining = cfg.timesteps - (checkpoint[2] if checkpoint else 0)
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=_callbacks(cfg, run_dir),
                progress_bar=cfg.progress_bar,
                log_interval=1,
                reset_num_timesteps=checkpoint is None,
            )
        wall = time.perf_counter() - t0
        save_run(model, venv, run_dir)
    except KeyboardInterrupt as exc:
        saved = None
        if model is not None and venv is not None and model.num_timesteps > 0:
            saved = save_checkpoint(model, venv, run_dir)
        reason = f"interrupted ({exc.args[0] if exc.args else 'SIGINT'})"
        record.update(
            status="interrupted",
            error=reason,
            num_timesteps=int(model.num_timesteps) if model is not None else 0,
            checkpoint=str(saved) if saved else None,
            stopped_unix=time.time(),
        )
        write_json(run_dir / "config.json", record)
        hint = f"; resume with `meshmimic train --resume {run_dir}`" if saved else ""
        raise TrainingInterrupted(f"{run_dir}: {reason}{hint}") from None
    except BaseException as exc:
        one_line = " ".join(f"{type(exc).__name__}: {exc}".split())
        record.update(status="failed", error=one_line[:2000], stopped_unix=time.time())
        write_json(run_dir / "config.json", record)
        raise
    finally:
        if venv is not None:
            try:
                venv.close()
            except Exception:  # a worker that died already; its error is the one to report
                pass
        if main_thread:
            signal.signal(signal.SIGTERM, old_term)
    record.update(
        status="trained",
        wall_s=wall,
        steps_per_s=(model.num_timesteps - (checkpoint[2] if checkpoint else 0)) / max(wall, 1e-9),
        num_timesteps=int(model.num_timesteps),
        policy=f"{type(model.policy).__module__}.{type(model.policy).__name__}",
    )
    write_json(run_dir / "config.json", record)
    if cfg.eval_episodes:
        evaluate(run_dir, episodes=cfg.eval_episodes, video=cfg.video)
    return run_dir


def _load_checkpoint(cfg: TrainCfg, venv, ckpt: Path, stats: Path | None, steps: int):
    """The model of checkpoint ``ckpt`` on ``venv`` (whose statistics become ``stats``')."""
    try:
        model = algo_class(cfg.algo).load(str(ckpt), env=venv, device=cfg.device)
    except (RuntimeError, ValueError, KeyError, OSError) as exc:
        raise InvalidConfig(f"--resume: cannot load {ckpt}: {type(exc).__name__}: {exc}") from exc
    if stats is not None:
        with open(stats, "rb") as f:
            src = pickle.load(f)
        venv.obs_rms, venv.ret_rms = src.obs_rms, src.ret_rms
    if int(model.num_timesteps) != steps:
        model.num_timesteps = steps
    return model
