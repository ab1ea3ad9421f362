"""``train(cfg) -> run dir``: one SB3 training run on a MeshMimic env (or any Dict-observation env).

The run dir gets ``config.json`` (the resolved :class:`~meshmimic_envs.train.config.TrainCfg`,
written first), ``model.zip`` and ``vecnormalize.pkl`` (the final policy and its per-key observation
statistics), ``checkpoints/``, ``monitor.csv`` (every episode's return and length), ``progress.csv``
and ``tb/`` (TensorBoard: SB3's losses plus the mean of every ``info["reward_<term>"]`` and tracking
error), and at the end ``eval.json``/``eval.md`` (and ``eval.mp4``) from
:func:`~meshmimic_envs.train.evaluate.evaluate`.

Training stays thin: SB3's VecEnv, VecMonitor, VecNormalize (one running mean/std per observation
key), CheckpointCallback and logger; the only additions are the asymmetric policies and multi-clip
sampling.
"""

from __future__ import annotations

import json
import os
import pickle
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from meshmimic_envs.envs.registration import env_id as scene_env_id
from meshmimic_envs.errors import InvalidConfig, MeshMimicError
from meshmimic_envs.train.config import (
    ON_POLICY,
    TrainCfg,
    cfg_to_dict,
    env_record,
    load_train_cfg,
)
from meshmimic_envs.train.evaluate import evaluate, tracking_reward
from meshmimic_envs.train.kl_adaptive import KLAdaptiveHook, KLAdaptiveLR
from meshmimic_envs.train.make_env import algo_class, ensure_registered, make_single_env

LOGGED_INFO_PREFIXES = ("reward_", "error_")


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
            for i, final in enumerate(finals):
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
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


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON atomically (temp file, then ``os.replace``)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    os.replace(tmp, path)


def save_run(model, venv, run_dir: Path) -> None:
    """``model.zip`` and ``vecnormalize.pkl``, each written to a temp path first."""
    tmp = run_dir / "model.tmp.zip"
    model.save(str(tmp))
    os.replace(tmp, run_dir / "model.zip")
    tmp = run_dir / "vecnormalize.tmp.pkl"
    venv.save(str(tmp))
    os.replace(tmp, run_dir / "vecnormalize.pkl")


class TrainingInterrupted(MeshMimicError):
    """A run stopped by SIGINT or SIGTERM; its run dir records ``interrupted`` and a checkpoint to
    resume from."""

    exit_code = 130


def _raise_interrupt(signum, frame):  # SIGTERM (a scheduler's stop) ends the run like Ctrl-C
    raise KeyboardInterrupt(f"signal {signum}")


CHECKPOINT_PREFIX = "model"


def last_checkpoint(run_dir: str | os.PathLike) -> tuple[Path, Path | None, int] | None:
    """The newest ``checkpoints/model_<N>_steps.zip`` of a run with its VecNormalize statistics
    (``model_vecnormalize_<N>_steps.pkl``, None if absent) and N; None if the run has none."""
    import re

    folder = Path(run_dir) / "checkpoints"
    found = []
    for path in folder.glob(f"{CHECKPOINT_PREFIX}_*_steps.zip") if folder.is_dir() else ():
        m = re.fullmatch(rf"{CHECKPOINT_PREFIX}_(\d+)_steps\.zip", path.name)
        if m:
            found.append((int(m[1]), path))
    if not found:
        return None
    steps, path = max(found)
    stats = folder / f"{CHECKPOINT_PREFIX}_vecnormalize_{steps}_steps.pkl"
    return path, (stats if stats.is_file() else None), steps


def save_checkpoint(model, venv, run_dir: Path) -> Path:
    """``checkpoints/model_<N>_steps.zip`` and its VecNormalize statistics now (N: the model's
    sample count), named as SB3's CheckpointCallback names them."""
    folder = run_dir / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    n = int(model.num_timesteps)
    path = folder / f"{CHECKPOINT_PREFIX}_{n}_steps.zip"
    tmp = folder / f".{CHECKPOINT_PREFIX}_{n}_steps.tmp.zip"
    model.save(str(tmp))
    os.replace(tmp, path)
    tmp = folder / f".{CHECKPOINT_PREFIX}_vecnormalize_{n}_steps.tmp.pkl"
    venv.save(str(tmp))
    os.replace(tmp, folder / f"{CHECKPOINT_PREFIX}_vecnormalize_{n}_steps.pkl")
    return path


def read_run_record(run_dir: str | os.PathLike) -> dict:
    """``<run_dir>/config.json`` as a dict, or :class:`InvalidConfig` naming what is wrong."""
    path = Path(run_dir) / "config.json"
    if not Path(run_dir).is_dir():
        raise InvalidConfig(f"{run_dir}: not a run directory (no such folder)")
    if not path.is_file():
        raise InvalidConfig(f"{path}: no config.json (is {run_dir} a `meshmimic train` run dir?)")
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InvalidConfig(f"{path}: not readable JSON: {exc}") from exc
    if not isinstance(record, dict) or not isinstance(record.get("train"), dict):
        raise InvalidConfig(f"{path}: expected a JSON object with a 'train' object")
    return record


def resume_cfg(run_dir: str | os.PathLike) -> tuple[TrainCfg, Path, Path | None, int]:
    """The config of a run to resume, its newest checkpoint, the checkpoint's VecNormalize
    statistics and its sample count.

    Raises:
        InvalidConfig: not a run dir, a run that has finished, or one without a checkpoint.
    """
    from meshmimic_envs.train.config import train_cfg_from_dict

    record = read_run_record(run_dir)
    cfg = train_cfg_from_dict(record["train"], where=str(Path(run_dir) / "config.json"))
    cfg.out = str(run_dir)
    if record.get("status") == "trained":
        raise InvalidConfig(f"--resume {run_dir}: the run has finished (status 'trained')")
    found = last_checkpoint(run_dir)
    if found is None:
        raise InvalidConfig(
            f"--resume {run_dir}: no checkpoint in {Path(run_dir) / 'checkpoints'} to resume from"
        )
    return (cfg, *found)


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
