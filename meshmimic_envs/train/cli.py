"""``meshmimic train | pretrain | eval | bench``: training, evaluation and the RL benchmark.

Every option maps to a field of :class:`~meshmimic_envs.train.config.TrainCfg` (``--set
FIELD=VALUE`` reaches any other one, nested ones as ``ppo.n_steps=2048``); each command writes its
resolved config as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
from types import UnionType
from typing import Any

from meshmimic_envs.argtypes import SEED, nonneg_int, positive_int
from meshmimic_envs.errors import InvalidConfig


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
        help="parallel envs (default: 2; bench: 1)",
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
    from meshmimic_envs.errors import NameNotFound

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

    from meshmimic_envs.argtypes import check_name
    from meshmimic_envs.errors import NameNotFound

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
    from meshmimic_envs.envs.registration import env_id as scene_env_id
    from meshmimic_envs.scenes.scene import CANONICAL_SCENES, scene_folder

    for scene in cfg.scenes:
        if "/" not in scene and os.sep not in scene:
            check_name(scene, "--scene")
        env_id = scene_env_id(scene, state_estimation=cfg.state_estimation)
        if scene in CANONICAL_SCENES or env_id not in gym.registry:
            scene_folder(scene)  # not built or unknown: the message lists the choices


def _progress_bar_default() -> bool:
    """SB3's progress bar on a terminal, off in CI or when piped
    (:func:`meshmimic_envs.progress.progress_default`); it needs ``rich`` (the train extra)."""
    from meshmimic_envs.progress import progress_default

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


def _train(args) -> int:
    from meshmimic_envs.train.train import resume_cfg, train

    if args.resume is not None:
        if args.scene or args.env_id or args.init or args.init_bundle or args.overrides:
            raise InvalidConfig(
                "--resume DIR continues that run with its own config.json; give no --scene, "
                "--env-id, --init or --set"
            )
        cfg = resume_cfg(args.resume)[0]
        check_targets(cfg)
        run = train(cfg, resume=True)
        print(run)
        return 0
    if not args.out:
        raise InvalidConfig("meshmimic train needs --out DIR (or --resume DIR)")
    if not args.scene and not args.env_id:
        raise InvalidConfig("meshmimic train needs --scene NAME (or --env-id ID)")
    if args.init and args.init_bundle:
        raise InvalidConfig("meshmimic train: give --init or --init-bundle, not both")
    fixed: dict[str, Any] = {"out": args.out, "init": args.init}
    if args.env_id:
        fixed["env_id"] = args.env_id
    else:
        fixed["scenes"] = args.scene
    cfg = _train_cfg(args, **fixed)
    check_targets(cfg)
    if args.init_bundle:
        from pathlib import Path

        from meshmimic_envs.train.warmstart import init_from_bundle

        cfg.init = str(init_from_bundle(args.init_bundle, cfg, Path(cfg.out) / "warm_start"))
    if cfg.init is not None:
        import zipfile

        from meshmimic_envs.train.train import resolve_init

        model = resolve_init(cfg.init) / "model.zip"
        if not zipfile.is_zipfile(model):
            raise InvalidConfig(f"--init {cfg.init}: {model} is not a stable-baselines3 .zip")
    run = train(cfg)
    print(run)
    if (run / "eval.md").is_file():
        print((run / "eval.md").read_text())
    return 0


def _pretrain(args) -> int:
    from meshmimic_envs.train.config import PretrainCfg
    from meshmimic_envs.train.pretrain import pretrain, summary_table

    base = _train_cfg(args, scenes=args.scenes)
    check_targets(base)
    summary = pretrain(
        PretrainCfg(
            scenes=args.scenes,
            generic_timesteps=args.generic_timesteps,
            finetune_timesteps=args.finetune_timesteps,
            base=base,
            out=args.out,
        )
    )
    print(summary_table(summary))
    return 0


def _check_run(run: str, what: str) -> None:
    """A run dir that ``what`` can read: its config.json and model.zip, checked before anything is
    written."""
    import zipfile
    from pathlib import Path

    from meshmimic_envs.train.config import train_cfg_from_dict
    from meshmimic_envs.train.train import read_run_record

    record = read_run_record(run)
    train_cfg_from_dict(record["train"], where=str(Path(run) / "config.json"))
    model = Path(run) / "model.zip"
    if not model.is_file():
        raise InvalidConfig(f"{what} {run}: no model.zip (the run has not finished training)")
    if not zipfile.is_zipfile(model):
        raise InvalidConfig(f"{what} {run}: {model} is not a stable-baselines3 .zip")


def _eval(args) -> int:
    from meshmimic_envs.train.evaluate import evaluate, evaluate_bundle, markdown_table

    if args.episodes is None:
        args.episodes = 1 if args.bundle is not None else 5
    if (args.run is None) == (args.bundle is None):
        raise InvalidConfig("meshmimic eval needs a run directory or --bundle DIR (one of them)")
    if args.bundle is not None:
        for flag, value in (("--scene", args.scene), ("--stochastic", args.stochastic or None)):
            if value is not None:
                raise InvalidConfig(f"meshmimic eval --bundle: {flag} is not available")
        result = evaluate_bundle(
            args.bundle,
            episodes=args.episodes,
            seed=args.seed,
            out=args.out,
            start_frames=list(args.start_frames) if args.start_frames else None,
            random_starts=args.random_starts,
            video=args.video,
            video_stride=args.video_stride or 2,
            progress=_progress_bar_default(),
        )
        title = str(args.bundle)
    else:
        _check_run(args.run, "eval")
        if args.scene is not None:
            from meshmimic_envs.scenes.scene import scene_folder

            scene_folder(args.scene)
        result = evaluate(
            args.run,
            episodes=args.episodes,
            video=args.video,
            scene=args.scene,
            deterministic=not args.stochastic,
            video_stride=args.video_stride,
            out=args.out,
            seed=args.seed,
            start_frames=list(args.start_frames) if args.start_frames else None,
            random_starts=args.random_starts,
            progress=_progress_bar_default(),
        )
        title = str(args.run)
    print(json.dumps({k: v for k, v in result.items() if k != "per_episode"}, indent=2))
    print(markdown_table(result, title=title))
    return 0


def _drop_state_est(args) -> int:
    from meshmimic_envs.train.warmstart import drop_state_estimation

    _check_run(args.run, "drop-state-est")
    out = drop_state_estimation(args.run, args.out)
    env_id = json.loads((out / "config.json").read_text())["train"].get("env_id")
    target = env_id or "a -NoStateEst env"
    print(f"{out}: fine-tune with `meshmimic train --init {out}` on {target}")
    return 0


def _bench(args) -> int:
    from meshmimic_envs.train.bench import bench, results_table
    from meshmimic_envs.train.config import BenchCfg

    base = _train_cfg(
        args,
        scenes=args.scenes[:1],
        num_envs=args.num_envs or 1,
        vec_env="dummy",
        video=False,
        eval_episodes=1 if args.eval_episodes is None else args.eval_episodes,
        checkpoint_every=0,
    )
    from meshmimic_envs.train.config import ALGOS

    for algo in args.algos:
        if algo not in ALGOS:
            raise InvalidConfig(f"--algos: unknown {algo!r}; valid choices: {', '.join(ALGOS)}")
    if not args.algos or not args.seeds or not args.scenes:
        raise InvalidConfig("--scenes, --algos and --seeds must each name at least one")
    check_targets(dataclasses.replace(base, scenes=tuple(args.scenes)))
    cfg = BenchCfg(
        scenes=args.scenes,
        algos=args.algos,
        seeds=args.seeds,
        timesteps=args.timesteps,
        base=base,
        backend=args.backend,
        workers=args.workers,
        ray_address=args.ray_address,
        out=args.out,
    )
    result = bench(cfg)
    print(results_table(result["trials"]))
    for path in result["plots"]:
        print(path)
    failed = [t for t in result["trials"] if t.get("error")]
    if failed:
        first = failed[0]
        raise BenchTrialsFailed(
            f"{len(failed)} of {len(result['trials'])} trials failed: "
            + ", ".join(f"{t['scene']}/{t['algo']}/seed{t['seed']}" for t in failed[:10])
            + (" ..." if len(failed) > 10 else "")
            + f"; first error: {first['error'][:300]} (see {cfg.out}/results.json)"
        )
    return 0


class BenchTrialsFailed(InvalidConfig):
    """Some trials of a benchmark failed (exit code 1: the results are written, but incomplete)."""

    exit_code = 1


def register(sub) -> None:
    p = sub.add_parser("train", help="train a tracking policy (SB3) on a scene")
    p.add_argument(
        "--scene",
        type=_csv(),
        default=(),
        help="scene name(s); several: one generic tracker sampling a scene per episode",
    )
    p.add_argument("--env-id", default=None, help="a Gymnasium id instead of a scene")
    p.add_argument("--out", default=None, help="run directory (required unless --resume)")
    p.add_argument(
        "--init", default=None, help="fine-tune from this run's weights (a run dir or model.zip)"
    )
    p.add_argument(
        "--init-bundle",
        default=None,
        metavar="BUNDLE",
        help="start the actor (and its observation statistics) from an exported PPO policy "
        "bundle; the critic starts fresh (written to OUT/warm_start/)",
    )
    p.add_argument(
        "--resume",
        default=None,
        metavar="DIR",
        help="continue an interrupted or failed run from its newest checkpoint (with its "
        "VecNormalize statistics) up to its --timesteps",
    )
    _add_train_options(p)
    p.set_defaults(func=_train)

    p = sub.add_parser("pretrain", help="generic tracker on all scenes, then a fine-tune per scene")
    p.add_argument("--scenes", type=_csv(), required=True, help="comma-separated scene names")
    p.add_argument(
        "--generic-timesteps",
        type=positive_int(),
        required=True,
        help="control steps of the generic run",
    )
    p.add_argument(
        "--finetune-timesteps",
        type=positive_int(),
        required=True,
        help="control steps of each fine-tune",
    )
    p.add_argument("--out", required=True, help="output folder")
    _add_train_options(p)
    p.set_defaults(func=_pretrain)

    p = sub.add_parser("eval", help="evaluate a trained run or a policy bundle (randomisation off)")
    p.add_argument("run", nargs="?", default=None, help="run directory of `meshmimic train`")
    p.add_argument(
        "--bundle", default=None, help="evaluate a policy bundle folder instead of a run"
    )
    p.add_argument(
        "--episodes",
        type=positive_int(10_000),
        default=None,
        help="episodes per start frame (default: 5 for a run, 1 for a bundle; the deterministic "
        "policy in play mode repeats one result)",
    )
    p.add_argument(
        "--start-frames",
        type=_csv(nonneg_int(10**7)),
        default=None,
        help="comma-separated start frames (default: 0, the whole clip)",
    )
    p.add_argument(
        "--random-starts",
        type=nonneg_int(10_000),
        default=0,
        metavar="K",
        help="also K distinct random start frames in [1, T-2] (seeded by --seed), one episode each",
    )
    p.add_argument("--seed", type=SEED, default=0, help="seed of the random starts (default: 0)")
    p.add_argument("--video", action="store_true", help="record the first episode to eval.mp4")
    p.add_argument("--video-stride", type=positive_int(), default=None, help="render every N steps")
    p.add_argument("--scene", default=None, help="evaluate on this scene instead of the run's")
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of the mean")
    p.add_argument("--out", default=None, help="output folder (default: the run directory)")
    p.set_defaults(func=_eval)

    p = sub.add_parser(
        "drop-state-est",
        help="an --init folder for a -NoStateEst fine-tune of a state-estimation PPO run",
    )
    p.add_argument("run", help="run directory of `meshmimic train` (with state estimation)")
    p.add_argument("--out", required=True, help="folder to write (model.zip, config.json, ...)")
    p.set_defaults(func=_drop_state_est)

    p = sub.add_parser("bench", help="RL benchmark: algorithms x scenes x seeds, one job per trial")
    p.add_argument("--scenes", type=_csv(), required=True, help="comma-separated scene names")
    p.add_argument(
        "--algos", type=_csv(), default=("ppo", "sac", "td3"), help="default: ppo,sac,td3"
    )
    p.add_argument("--seeds", type=_csv(SEED), default=(0, 1, 2), help="default: 0,1,2")
    p.add_argument(
        "--timesteps", type=positive_int(), required=True, help="control steps per trial"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="default: local")
    p.add_argument(
        "--workers", type=positive_int(256), default=2, help="concurrent local trials (default: 2)"
    )
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: local Ray)")
    _add_train_options(p, per_trial=False)
    p.set_defaults(func=_bench)
