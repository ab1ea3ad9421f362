"""Configurations of training, pre-training and benchmarking (``@dataclass(kw_only=True)``, units in
place).

The PPO defaults follow BeyondMimic (Liao et al. 2025; rsl_rl's PPO): gamma 0.99, GAE lambda 0.95,
clip 0.2, entropy 0.005, 5 epochs, value-loss weight 1, gradient-norm clip 1, ELU MLPs of
512-256-128 for the actor and the critic, initial action std 1. rsl_rl collects 24 steps x 4096 envs
per update; with the few envs of one CPU machine a rollout of ``n_steps`` per env is longer instead,
and the learning rate is SB3's fixed one (rsl_rl's KL-adaptive schedule is replaced by ``target_kl``
early stopping).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from meshmimic_envs.envs.config import TrackingCfg, resolve_cfg
from meshmimic_envs.envs.registration import ENTRY_POINT, parse_env_id
from meshmimic_envs.envs.registration import env_id as scene_env_id
from meshmimic_envs.errors import InvalidConfig

Algo = Literal["ppo", "sac", "td3", "tqc", "recurrentppo"]
ALGOS: tuple[str, ...] = ("ppo", "sac", "td3", "tqc", "recurrentppo")
ON_POLICY: tuple[str, ...] = ("ppo", "recurrentppo")


@dataclass(kw_only=True)
class PPOCfg:
    """PPO (and RecurrentPPO) hyper-parameters."""

    learning_rate: float = 3e-4
    """Adam step size (unitless)."""
    n_steps: int = 128
    """Control steps collected per env before each update (steps; 128 x the default 16 envs =
    2048 transitions an update)."""
    batch_size: int = 512
    """Minibatch size (transitions)."""
    n_epochs: int = 5
    """Passes over each rollout (count)."""
    gamma: float = 0.99
    """Discount per control step (unitless; horizon about 100 steps = 2 s at 50 Hz)."""
    gae_lambda: float = 0.95
    """GAE lambda (unitless)."""
    clip_range: float = 0.2
    """PPO ratio clip (unitless)."""
    ent_coef: float = 0.005
    """Entropy bonus weight (unitless)."""
    vf_coef: float = 1.0
    """Value-loss weight (unitless)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip (unitless)."""
    target_kl: float | None = 0.02
    """Stop an update's epochs when the approximate KL exceeds 1.5 x this (nats; None: never)."""
    desired_kl: float | None = None
    """KL-adaptive learning rate (rsl_rl's rule, BeyondMimic uses 0.01): after each update
    ``lr /= 1.5`` when the approximate KL exceeds twice this, ``lr *= 1.5`` below half of it,
    within [1e-5, 1e-2] (nats; None: fixed ``learning_rate``)."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian actions (in action units; 0: std 1 as
    BeyondMimic)."""


@dataclass(kw_only=True)
class OffPolicyCfg:
    """SAC, TD3 and TQC hyper-parameters (SB3 defaults unless stated)."""

    learning_rate: float = 3e-4
    """Adam step size (unitless)."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (transitions)."""
    learning_starts: int = 5_000
    """Random-action steps before the first update (steps, all envs together)."""
    batch_size: int = 256
    """Minibatch size (transitions)."""
    gamma: float = 0.99
    """Discount per control step (unitless)."""
    tau: float = 0.005
    """Polyak averaging factor of the target networks (unitless)."""
    train_freq: int = 1
    """Env steps (per env) between gradient phases (steps)."""
    gradient_steps: int = 1
    """Gradient steps per phase (count)."""
    action_noise_std: float = 0.1
    """TD3's Gaussian exploration noise, in action units."""


@dataclass(kw_only=True)
class TrainCfg:
    """One training run on one scene (or several, for a generic tracker)."""

    scenes: tuple[str, ...] = ("Walk1",)
    """Scene names (``datasets/<Scene>/``); several: one env samples a scene per episode
    (multi-clip)."""
    env_id: str | None = None
    """A Gymnasium id to train on instead of the scenes' ``MeshMimic-*`` ids (tests, custom envs).
    """
    state_estimation: bool = True
    """False: the ``-NoStateEst`` variant (no torso position or base linear velocity in ``policy``).
    """
    imports: tuple[str, ...] = ()
    """Modules every env process imports first (they register custom env ids or scenes)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Extra keyword arguments of ``gymnasium.make`` (the env's own options and presets:
    ``gentle``, ``action_offset``, ``cfg``; see ``MeshMimicEnv``)."""
    algo: Algo = "ppo"
    """The SB3 algorithm: ppo, sac, td3; with sb3-contrib also tqc and recurrentppo."""
    timesteps: int = 1_000_000
    """Training budget, control steps over all envs (steps; 50 per simulated second)."""
    num_envs: int = 16
    """Parallel envs (robots of one batched env, or one process each when ``vec_env ==
    "subproc"``)."""
    vec_env: Literal["batched", "dummy", "subproc"] = "batched"
    """SB3 VecEnv kind: ``batched`` (one process, the robots' physics on a thread pool:
    ``envs/vector.py``), ``dummy`` (SB3's in-process loop) or ``subproc`` (one worker process
    per env)."""
    seed: int = 0
    """Seed of the envs, the networks and the action sampling."""
    net_arch: tuple[int, ...] = (512, 256, 128)
    """Hidden layer widths of the actor and of the critic (units)."""
    activation: Literal["elu", "relu", "tanh"] = "elu"
    """Hidden activation."""
    asymmetric: bool = True
    """True: the critic reads the privileged observations (``critic_obs``); False: both read
    ``policy``."""
    critic_obs: Literal["critic", "policy+critic"] = "critic"
    """What an asymmetric critic reads: ``critic`` (the env's critic group alone, as BeyondMimic;
    a MeshMimic critic group repeats every policy term without noise) or ``policy+critic`` (also
    the noisy policy group: 1730 inputs instead of 990, a quarter more update work; the layout of
    runs recorded before this field existed, which load with it)."""
    norm_obs: bool = True
    """Running mean/std normalisation of each observation key (``VecNormalize``)."""
    norm_reward: bool = False
    """Scale rewards by a running return std (``VecNormalize``); BeyondMimic does not."""
    clip_obs: float = 10.0
    """Bound of the normalised observations (standard deviations)."""
    ppo: PPOCfg = field(default_factory=PPOCfg)
    """PPO hyper-parameters (``algo`` ppo or recurrentppo)."""
    off_policy: OffPolicyCfg = field(default_factory=OffPolicyCfg)
    """SAC/TD3/TQC hyper-parameters."""
    init: str | None = None
    """A run dir (or its ``model.zip``) whose weights and normalisation statistics start this run
    (fine-tune)."""
    checkpoint_every: int = 100_000
    """Checkpoint period, control steps over all envs (steps; 0: only the final model)."""
    eval_episodes: int = 2
    """Evaluation episodes at the end of training (count; 0: no evaluation)."""
    video: bool = True
    """Record the first evaluation episode to ``eval.mp4``."""
    video_stride: int = 2
    """Render every this many control steps (the video plays at 50 / stride frames/s)."""
    video_size: tuple[int, int] = (320, 240)
    """Video width and height, pixels."""
    time_limit_min: float | None = None
    """Stop training after this wall time, then save and evaluate as at the end (minutes; None)."""
    torch_threads: int = 1
    """Torch intra-op threads of the PPO update (count; one thread while collecting). On 2 shared
    cores 2 threads did not help (0.82-1.24x with OpenMP's passive waiting, which ``import
    meshmimic_envs`` sets; 0.68x spinning): docs/training.md."""
    device: str = "cpu"
    """Torch device of the learner."""
    tensorboard: bool = True
    """Write TensorBoard event files under ``tb/`` (needs the ``tensorboard`` package)."""
    progress_bar: bool = False
    """Show SB3's progress bar (needs ``rich``)."""
    out: str = "runs/train"
    """Run directory (created; an existing ``model.zip`` there is overwritten)."""

    def __post_init__(self) -> None:
        migrate_env_id(self)
        validate_train_cfg(self)


@dataclass(kw_only=True)
class PretrainCfg:
    """The paper's recipe: a generic tracker on all clips, then one fine-tune per scene from its
    weights."""

    scenes: tuple[str, ...]
    """Scenes of the generic tracker (multi-clip) and of the fine-tunes."""
    generic_timesteps: int
    """Budget of the generic tracker (control steps)."""
    finetune_timesteps: int
    """Budget of each per-scene fine-tune (control steps)."""
    base: TrainCfg = field(default_factory=TrainCfg)
    """Everything else of each run (algo, envs, networks, seeds); its ``scenes``, ``timesteps``,
    ``init`` and ``out`` are overridden."""
    out: str = "runs/pretrain"
    """Output folder: ``generic/``, ``finetune/<Scene>/``, ``summary.json``."""


@dataclass(kw_only=True)
class BenchCfg:
    """An RL benchmark: every (scene, algorithm, seed) is one independent training run."""

    scenes: tuple[str, ...]
    """Scene names."""
    algos: tuple[str, ...] = ("ppo", "sac", "td3")
    """Algorithms (see ``TrainCfg.algo``)."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Seeds; one trial per seed."""
    timesteps: int = 200_000
    """Budget of each trial (control steps, all envs of the trial)."""
    base: TrainCfg = field(
        default_factory=lambda: TrainCfg(
            num_envs=1, vec_env="dummy", video=False, ppo=PPOCfg(n_steps=1024)
        )
    )
    """Everything else of each trial; its ``scenes``, ``algo``, ``seed``, ``timesteps`` and ``out``
    are set per trial."""
    backend: Literal["local", "ray"] = "local"
    """Where trials run: a local process pool, or an existing Ray cluster
    (``ray.init(address=...)``)."""
    workers: int = 2
    """Concurrent trials of the local pool (processes)."""
    ray_address: str | None = None
    """Ray cluster address (None: ``RAY_ADDRESS`` or a local Ray instance)."""
    cpus_per_trial: float = 1.0
    """CPUs Ray reserves for each trial."""
    out: str = "runs/bench"
    """Output folder: ``<scene>/<algo>/seed<k>/`` runs, ``results.json``, ``results.md``,
    ``curves_*.png``."""

    def __post_init__(self) -> None:
        for a in self.algos:
            if a not in ALGOS:
                raise InvalidConfig(
                    f"BenchCfg.algos: unknown algorithm {a!r}; valid choices: {', '.join(ALGOS)}"
                )
        if not self.scenes:
            raise InvalidConfig("BenchCfg.scenes is empty")
        if self.backend not in ("local", "ray"):
            raise InvalidConfig(f"BenchCfg.backend: {self.backend!r}; valid choices: local, ray")
        if self.workers < 1:
            raise InvalidConfig(f"BenchCfg.workers must be >= 1, got {self.workers}")


def validate_train_cfg(cfg: TrainCfg) -> None:
    """Raise :class:`InvalidConfig` naming the field when a value is out of range."""
    if cfg.algo not in ALGOS:
        raise InvalidConfig(
            f"TrainCfg.algo: unknown algorithm {cfg.algo!r}; valid choices: {', '.join(ALGOS)}"
        )
    if not cfg.scenes and cfg.env_id is None:
        raise InvalidConfig("TrainCfg.scenes is empty and no env_id is given")
    if cfg.env_id is not None and len(cfg.scenes) > 1:
        raise InvalidConfig("TrainCfg: give either env_id or several scenes, not both")
    for name in ("timesteps", "num_envs"):
        if getattr(cfg, name) < 1:
            raise InvalidConfig(f"TrainCfg.{name} must be >= 1, got {getattr(cfg, name)}")
    if cfg.vec_env not in ("batched", "dummy", "subproc"):
        raise InvalidConfig(
            f"TrainCfg.vec_env: {cfg.vec_env!r}; valid choices: batched, dummy, subproc"
        )
    if cfg.critic_obs not in ("critic", "policy+critic"):
        raise InvalidConfig(
            f"TrainCfg.critic_obs: {cfg.critic_obs!r}; valid choices: critic, policy+critic"
        )
    if cfg.activation not in ("elu", "relu", "tanh"):
        raise InvalidConfig(
            f"TrainCfg.activation: {cfg.activation!r}; valid choices: elu, relu, tanh"
        )
    if not cfg.net_arch or min(cfg.net_arch) < 1:
        raise InvalidConfig(f"TrainCfg.net_arch must be positive widths, got {cfg.net_arch}")
    rollout = cfg.ppo.n_steps * cfg.num_envs
    if cfg.algo in ON_POLICY and rollout >= cfg.ppo.batch_size and rollout % cfg.ppo.batch_size:
        # SB3 accepts it but truncates the last minibatch; a silent waste, so refuse it (a
        # rollout smaller than one minibatch is one minibatch: --num-envs 1 with the defaults)
        raise InvalidConfig(
            f"TrainCfg.ppo.batch_size ({cfg.ppo.batch_size}) must divide n_steps * num_envs "
            f"({cfg.ppo.n_steps} * {cfg.num_envs})"
        )
    if cfg.checkpoint_every < 0 or cfg.eval_episodes < 0:
        raise InvalidConfig("TrainCfg.checkpoint_every and eval_episodes must be >= 0")


def migrate_env_id(cfg: TrainCfg) -> None:
    """A legacy variant id (``MeshMimic-Walk1-GentleResidual-NoStateEst-v0``, no longer registered)
    becomes the current id plus its ``env_kwargs`` (``gentle``, ``action_offset``), in place, so
    old runs and commands keep working."""
    if not cfg.env_id or not str(cfg.env_id).removeprefix("meshmimic_envs:").startswith(
        "MeshMimic-"
    ):
        return
    try:
        parsed = parse_env_id(cfg.env_id)
    except InvalidConfig:
        return
    if parsed.legacy:
        cfg.env_id = parsed.env_id
        cfg.env_kwargs = {**parsed.kwargs, **cfg.env_kwargs}


_ENV_ONLY_KWARGS = ("render_mode", "width", "height")


def env_ids_of(cfg: TrainCfg) -> list[str]:
    """The Gymnasium ids ``cfg`` trains on: its ``env_id``, or one per scene; imports
    ``cfg.imports`` first (they may register the ids)."""
    for module in cfg.imports:
        importlib.import_module(module)
    if cfg.env_id:
        return [cfg.env_id]
    return [scene_env_id(s, state_estimation=cfg.state_estimation) for s in cfg.scenes]


def resolved_env_cfgs(cfg: TrainCfg):
    """The resolved :class:`~meshmimic_envs.envs.config.TrackingCfg` of each env of ``cfg`` (one
    per scene; several for multi-clip), exactly as ``gymnasium.make`` of its id and ``env_kwargs``
    builds it; None when ``env_id`` is not a MeshMimic env (a custom test env)."""
    import gymnasium as gym

    out = []
    for id_ in env_ids_of(cfg):
        name = str(id_).removeprefix("meshmimic_envs:")
        if name not in gym.registry:
            if name.startswith("MeshMimic-"):
                from meshmimic_envs.errors import NameNotFound

                choices = [k for k in gym.registry if k.startswith("MeshMimic-")]
                raise NameNotFound(
                    "env id", name, choices, "gymnasium.registry (is the scene built?)"
                )
            return None
        spec = gym.spec(name)
        if spec.entry_point != ENTRY_POINT:
            return None
        kwargs = {**spec.kwargs, **cfg.env_kwargs}
        for name in _ENV_ONLY_KWARGS:
            kwargs.pop(name, None)
        out.append(resolve_cfg(**kwargs))
    return out


def env_record(cfg: TrainCfg) -> list[dict[str, Any]] | None:
    """What a run's ``config.json`` records as ``env``: the ``to_dict()`` of each of
    :func:`resolved_env_cfgs` (None for a non-MeshMimic env)."""
    cfgs = resolved_env_cfgs(cfg)
    return None if cfgs is None else [c.to_dict() for c in cfgs]


def run_env_cfgs(record: dict[str, Any], *, where: str = "config.json"):
    """The env configs a run recorded (``config.json``'s ``env``: one
    :meth:`~meshmimic_envs.envs.config.TrackingCfg.to_dict` per env), or, for a run of an older
    release that recorded none, the configs its ``train`` section resolves to now (legacy ids
    migrated); None for a run on a non-MeshMimic env.

    Raises:
        InvalidConfig: a malformed record.
    """

    if not isinstance(record, dict):
        raise InvalidConfig(f"{where}: expected a run record object")
    envs = record.get("env")
    if envs is not None:
        if isinstance(envs, dict):
            envs = [envs]
        return [TrackingCfg.from_dict(e, where=f"{where}: env[{i}]") for i, e in enumerate(envs)]
    train = record.get("train", record)
    return resolved_env_cfgs(train_cfg_from_dict(_train_fields(train), where=where))


def _train_fields(train: dict[str, Any]) -> dict[str, Any]:
    """A ``train`` section reduced to :class:`TrainCfg` fields (old sections may lack some; a
    partial dict from a test holds only a few)."""
    names = {f.name for f in dataclasses.fields(TrainCfg)}
    data = {k: v for k, v in train.items() if k in names}
    if "scene" in train and "scenes" not in data:
        data["scenes"] = [train["scene"]]
    return data


def cfg_to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def _from_dict(cls: type, data: dict[str, Any], where: str) -> Any:
    if cls is TrainCfg and "critic_obs" not in data:
        # a record written before the field: its critic read policy + critic
        data = {**data, "critic_obs": "policy+critic"}
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        from meshmimic_envs.errors import NameNotFound

        raise NameNotFound(f"{cls.__name__} field", sorted(unknown)[0], fields, where)
    kwargs = {}
    for name, value in data.items():
        sub = {"ppo": PPOCfg, "off_policy": OffPolicyCfg, "base": TrainCfg}.get(name)
        if sub is not None and isinstance(value, dict):
            value = _from_dict(sub, value, where)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def train_cfg_from_dict(data: dict[str, Any], *, where: str = "config") -> TrainCfg:
    """The inverse of :func:`cfg_to_dict` for a :class:`TrainCfg` (``where`` names the source in
    errors)."""
    return _from_dict(TrainCfg, data, where)


def load_train_cfg(run_dir: str | os.PathLike) -> TrainCfg:
    """The resolved :class:`TrainCfg` a run wrote to ``<run_dir>/config.json``."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise InvalidConfig(f"{path}: no config.json (is {run_dir} a `meshmimic train` run dir?)")
    return train_cfg_from_dict(json.loads(path.read_text())["train"], where=str(path))
