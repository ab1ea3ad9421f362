"""``meshmimic train | pretrain | eval | bench``: training, evaluation and the RL benchmark.

Every option maps to a field of :class:`~meshmimic_envs.train.config.TrainCfg` (``--set
FIELD=VALUE`` reaches any other one, nested ones as ``ppo.n_steps=2048``); each command writes its
resolved config as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

from meshmimic_envs.errors import InvalidConfig


def _csv(kind=str):
    def parse(text: str):
        return tuple(kind(x) for x in text.split(",") if x)

    return parse


def _add_train_options(p: argparse.ArgumentParser, *, per_trial: bool = True) -> None:
    if per_trial:
        p.add_argument(
            "--algo", default="ppo", help="ppo, sac, td3, tqc, recurrentppo (default: ppo)"
        )
        p.add_argument(
            "--timesteps", type=int, default=1_000_000, help="control steps (default: 1e6)"
        )
        p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--num-envs", type=int, default=None, help="parallel envs (default: 2; bench: 1)"
    )
    p.add_argument("--no-state-est", action="store_true", help="the -NoStateEst env variant")
    p.add_argument(
        "--symmetric", action="store_true", help="critic reads only 'policy' (no privileged terms)"
    )
    p.add_argument(
        "--net-arch", type=_csv(int), default=None, help="hidden widths (default: 512,256,128)"
    )
    p.add_argument("--eval-episodes", type=int, default=None, help="evaluation episodes at the end")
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
    validate_train_cfg(cfg)
    return cfg


def _train(args) -> int:
    from meshmimic_envs.train.train import train

    if not args.scene and not args.env_id:
        raise InvalidConfig("meshmimic train needs --scene NAME (or --env-id ID)")
    fixed: dict[str, Any] = {"out": args.out, "init": args.init}
    if args.env_id:
        fixed["env_id"] = args.env_id
    else:
        fixed["scenes"] = args.scene
    run = train(_train_cfg(args, **fixed))
    print(run)
    if (run / "eval.md").is_file():
        print((run / "eval.md").read_text())
    return 0


def _pretrain(args) -> int:
    from meshmimic_envs.train.config import PretrainCfg
    from meshmimic_envs.train.pretrain import pretrain, summary_table

    base = _train_cfg(args, scenes=args.scenes)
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


def _eval(args) -> int:
    from meshmimic_envs.train.evaluate import evaluate, markdown_table

    result = evaluate(
        args.run,
        episodes=args.episodes,
        video=args.video,
        scene=args.scene,
        deterministic=not args.stochastic,
        video_stride=args.video_stride,
        out=args.out,
    )
    print(json.dumps({k: v for k, v in result.items() if k != "per_episode"}, indent=2))
    print(markdown_table(result, title=str(args.run)))
    return 0


def _drop_state_est(args) -> int:
    from meshmimic_envs.train.warmstart import drop_state_estimation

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
    return 0


def register(sub) -> None:
    p = sub.add_parser("train", help="train a tracking policy (SB3) on a scene")
    p.add_argument(
        "--scene",
        type=_csv(),
        default=(),
        help="scene name(s); several: one generic tracker sampling a scene per episode",
    )
    p.add_argument("--env-id", default=None, help="a Gymnasium id instead of a scene")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument(
        "--init", default=None, help="fine-tune from this run's weights (a run dir or model.zip)"
    )
    _add_train_options(p)
    p.set_defaults(func=_train)

    p = sub.add_parser("pretrain", help="generic tracker on all scenes, then a fine-tune per scene")
    p.add_argument("--scenes", type=_csv(), required=True, help="comma-separated scene names")
    p.add_argument(
        "--generic-timesteps", type=int, required=True, help="control steps of the generic run"
    )
    p.add_argument(
        "--finetune-timesteps", type=int, required=True, help="control steps of each fine-tune"
    )
    p.add_argument("--out", required=True, help="output folder")
    _add_train_options(p)
    p.set_defaults(func=_pretrain)

    p = sub.add_parser("eval", help="evaluate a trained run (randomisation off)")
    p.add_argument("run", help="run directory of `meshmimic train`")
    p.add_argument("--episodes", type=int, default=5, help="episodes (default: 5)")
    p.add_argument("--video", action="store_true", help="record the first episode to eval.mp4")
    p.add_argument("--video-stride", type=int, default=None, help="render every N steps")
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
    p.add_argument("--seeds", type=_csv(int), default=(0, 1, 2), help="default: 0,1,2")
    p.add_argument("--timesteps", type=int, required=True, help="control steps per trial")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--backend", choices=("local", "ray"), default="local", help="default: local")
    p.add_argument("--workers", type=int, default=2, help="concurrent local trials (default: 2)")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: local Ray)")
    _add_train_options(p, per_trial=False)
    p.set_defaults(func=_bench)
