"""The training options of ``meshmimic train | pretrain | bench`` and the ``TrainCfg`` they make:
``--set FIELD=VALUE`` overrides, value-range checks, the scenes' checks. Moved out of
``train/cli.py`` (issue 22), which re-exports them."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from types import UnionType
from typing import Any

from meshmimic_envs.argtypes import SEED, check_name, nonneg_int, positive_int
from meshmimic_envs.envs.registration import env_id as scene_env_id
from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.progress import progress_default
from meshmimic_envs.scenes.scene import CANONICAL_SCENES, scene_folder


def _csv(kind=str):
    def parse(text: str):
        values = tuple(kind(x.strip()) for x in text.split(",") if x.strip())
        if not values:
            raise argparse.ArgumentTypeError(f"must be a comma-separated list, got {text!r}")
        return values

    parse.__name__ = "list"
    return parse


def _add_train_options(p: argparse.ArgumentParser, *, per_trial: bool = True) -> None:
    if per_trial:
        p.add_argument(
            "--algo", default="ppo", help="ppo, sac, td3, tqc, recurrentppo (default: ppo)"
        )
        p.add_argument(
            "--timesteps",
            type=positive_int(),
            default=1_000_000,
            help="control steps (default: 1e6)",
        )
        p.add_argument("--seed", type=SEED, default=0)
    p.add_argument(
        "--num-envs",
        type=positive_int(256),
        default=None,
        help="parallel envs (default: 16, one batched env; bench: 1)",
    )
    p.add_argument("--no-state-est", action="store_true", help="the -NoStateEst env variant")
    p.add_argument(
        "--symmetric", action="store_true", help="critic reads only 'policy' (no privileged terms)"
    )
    p.add_argument(
        "--net-arch", type=_csv(int), default=None, help="hidden widths (default: 512,256,128)"
    )
    p.add_argument(
        "--eval-episodes",
        type=nonneg_int(10_000),
        default=None,
        help="evaluation episodes at the end",
    )
    p.add_argument("--no-video", action="store_true", help="no evaluation video")
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard event files")
    p.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=[],
        help="a module to import first in every env process (registers custom env ids; the "
        "MeshMimic presets need none: --set env_kwargs.gentle=true)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="any TrainCfg field (JSON value), e.g. --set ppo.n_steps=2048; env presets as "
        "--set env_kwargs.gentle=true --set env_kwargs.action_offset=reference",
    )


def _parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _apply_overrides(cfg, overrides: list[str]):

    for item in overrides:
        if "=" not in item:
            raise InvalidConfig(f"--set {item!r}: expected FIELD=VALUE")
        name, text = item.split("=", 1)
        value = _parse_value(text)
        value = tuple(value) if isinstance(value, list) else value
        *parents, leaf = name.split(".")
        target = cfg
        if parents == ["env_kwargs"]:  # a dict field: gym.make's keyword arguments
            cfg.env_kwargs = {**cfg.env_kwargs, leaf: value}
            continue
        for part in parents:
            if not hasattr(target, part):
                raise NameNotFound(
                    "config field", name, [f.name for f in dataclasses.fields(target)], "--set"
                )
            target = getattr(target, part)
        if leaf not in {f.name for f in dataclasses.fields(target)}:
            raise NameNotFound(
                "config field", name, [f.name for f in dataclasses.fields(target)], "--set"
            )
        setattr(target, leaf, value)
    return cfg


# (low, high, low_open) of the numeric fields, by dotted name: checked before any env is built
_RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "timesteps": (1, None, False),
    "num_envs": (1, 256, False),
    "seed": (0, 2**32 - 1, False),
    "clip_obs": (0, None, True),
    "checkpoint_every": (0, None, False),
    "eval_episodes": (0, 10_000, False),
    "video_stride": (1, None, False),
    "time_limit_min": (0, None, True),
    "torch_threads": (1, 1024, False),
    "ppo.learning_rate": (0, 1, True),
    "ppo.n_steps": (1, None, False),
    "ppo.batch_size": (1, None, False),
    "ppo.n_epochs": (1, 10_000, False),
    "ppo.gamma": (0, 1, False),
    "ppo.gae_lambda": (0, 1, False),
    "ppo.clip_range": (0, None, True),
    "ppo.ent_coef": (0, None, False),
    "ppo.vf_coef": (0, None, False),
    "ppo.max_grad_norm": (0, None, True),
    "ppo.target_kl": (0, None, True),
    "ppo.desired_kl": (0, None, True),
    "ppo.log_std_init": (-20, 5, False),
    "off_policy.learning_rate": (0, 1, True),
    "off_policy.buffer_size": (1, None, False),
    "off_policy.learning_starts": (0, None, False),
    "off_policy.batch_size": (1, None, False),
    "off_policy.gamma": (0, 1, False),
    "off_policy.tau": (0, 1, True),
    "off_policy.train_freq": (1, None, False),
    "off_policy.gradient_steps": (1, None, False),
    "off_policy.action_noise_std": (0, None, False),
}


def check_cfg_values(cfg, prefix: str = "") -> None:
    """Raise :class:`InvalidConfig` naming the field when a value of ``cfg`` (a TrainCfg or one of
    its nested configs) has the wrong type or is outside its range (``_RANGES``); runs before any
    env process starts, so a bad ``--set`` is one line, not a worker's traceback."""
    import math
    import typing

    hints = typing.get_type_hints(type(cfg))
    for f in dataclasses.fields(cfg):
        key, value, hint = f"{prefix}{f.name}", getattr(cfg, f.name), hints[f.name]
        if dataclasses.is_dataclass(value):
            check_cfg_values(value, f"{key}.")
            continue
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            raise InvalidConfig(
                f"TrainCfg.{key} is a group of settings; set its fields ({key}.FIELD=VALUE)"
            )
        union = typing.get_origin(hint) in (typing.Union, UnionType)
        allowed = typing.get_args(hint) if union else (hint,)
        optional = type(None) in allowed
        if value is None:
            if not optional:
                raise InvalidConfig(f"TrainCfg.{key} must not be null")
            continue
        base = next((a for a in allowed if a is not type(None)), hint)
        origin = typing.get_origin(base) or base
        if origin is bool and not isinstance(value, bool):
            raise InvalidConfig(f"TrainCfg.{key} must be true or false, got {value!r}")
        if origin is int and (isinstance(value, bool) or not isinstance(value, int)):
            raise InvalidConfig(f"TrainCfg.{key} must be an integer, got {value!r}")
        if origin is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InvalidConfig(f"TrainCfg.{key} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise InvalidConfig(f"TrainCfg.{key} must be finite, got {value!r}")
        if origin is str and not isinstance(value, str):
            raise InvalidConfig(f"TrainCfg.{key} must be a string, got {value!r}")
        if origin is tuple and not isinstance(value, tuple):
            raise InvalidConfig(f"TrainCfg.{key} must be a list, got {value!r}")
        if origin is dict and not isinstance(value, dict):
            raise InvalidConfig(f"TrainCfg.{key} must be a JSON object, got {value!r}")
        if origin is typing.Literal and value not in typing.get_args(base):
            raise InvalidConfig(
                f"TrainCfg.{key}: {value!r}; valid choices: "
                + ", ".join(map(str, typing.get_args(base)))
            )
        if key in _RANGES:
            low, high, low_open = _RANGES[key]
            bad = (low is not None and (value <= low if low_open else value < low)) or (
                high is not None and value > high
            )
            if bad:
                span = f"{'(' if low_open else '['}{low}, {'inf' if high is None else high}" + (
                    ")" if high is None else "]"
                )
                raise InvalidConfig(f"TrainCfg.{key} must be in {span}, got {value!r}")
    if prefix == "":
        if any(not isinstance(w, int) or isinstance(w, bool) for w in cfg.net_arch):
            raise InvalidConfig(f"TrainCfg.net_arch must be positive integers, got {cfg.net_arch}")
        if not cfg.device.startswith(("cpu", "cuda", "mps", "auto")):
            raise InvalidConfig(f"TrainCfg.device: {cfg.device!r}; valid: cpu, cuda[:N], mps, auto")


def check_targets(cfg) -> None:
    """The scenes (or env id) of ``cfg`` exist, checked in this process before any worker starts."""
    import importlib

    import gymnasium as gym

    for module in cfg.imports:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise InvalidConfig(f"--import {module}: cannot import it: {exc}") from exc
    if cfg.env_id:
        import meshmimic_envs  # noqa: F401  (registers the MeshMimic ids)

        if ":" not in cfg.env_id and cfg.env_id not in gym.registry:
            choices = sorted(k for k in gym.registry if k.startswith("MeshMimic"))
            raise NameNotFound("env id", cfg.env_id, choices, "--env-id (gymnasium registry)")
        return
    import meshmimic_envs  # noqa: F401  (registers the MeshMimic ids)

    for scene in cfg.scenes:
        if "/" not in scene and os.sep not in scene:
            check_name(scene, "--scene")
        env_id = scene_env_id(scene, state_estimation=cfg.state_estimation)
        if scene in CANONICAL_SCENES or env_id not in gym.registry:
            scene_folder(scene)  # not built or unknown: the message lists the choices


def _progress_bar_default() -> bool:
    """SB3's progress bar on a terminal, off in CI or when piped
    (:func:`meshmimic_envs.progress.progress_default`); it needs ``rich`` (the train extra)."""

    if not progress_default():
        return False
    import importlib.util

    return importlib.util.find_spec("rich") is not None


def _train_cfg(args, **fixed):
    from meshmimic_envs.train.config import TrainCfg, validate_train_cfg

    kw: dict[str, Any] = dict(fixed)
    if getattr(args, "algo", None) is not None and "algo" not in kw:
        kw.update(algo=args.algo, timesteps=args.timesteps, seed=args.seed)
    if args.num_envs is not None:
        kw["num_envs"] = args.num_envs
    if args.net_arch:
        kw["net_arch"] = args.net_arch
    if args.eval_episodes is not None:
        kw["eval_episodes"] = args.eval_episodes
    kw.update(
        state_estimation=not args.no_state_est,
        asymmetric=not args.symmetric,
        tensorboard=not args.no_tensorboard,
        imports=tuple(args.imports),
    )
    if args.no_video:
        kw["video"] = False
    kw["progress_bar"] = _progress_bar_default()  # --set progress_bar=... still wins
    cfg = _apply_overrides(TrainCfg(**kw), args.overrides)
    check_cfg_values(cfg)
    validate_train_cfg(cfg)
    return cfg
