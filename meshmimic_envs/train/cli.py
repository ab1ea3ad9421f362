"""``meshmimic train | pretrain | eval | bench``: training, evaluation and the RL benchmark.

Every option maps to a field of :class:`~meshmimic_envs.train.config.TrainCfg` (``--set
FIELD=VALUE`` reaches any other one, nested ones as ``ppo.n_steps=2048``); each command writes its
resolved config as JSON. The options and the config they make are ``train/cli_args.py``.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

from meshmimic_envs.argtypes import SEED, nonneg_int, positive_int
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.cli_args import (
    _RANGES,
    _add_train_options,
    _apply_overrides,
    _csv,
    _parse_value,
    _progress_bar_default,
    _train_cfg,
    check_cfg_values,
    check_targets,
)

__all__ = [  # the names of the options' module (train/cli_args.py) kept importable from here
    "_RANGES",
    "_add_train_options",
    "_apply_overrides",
    "_csv",
    "_parse_value",
    "_progress_bar_default",
    "_train_cfg",
    "check_cfg_values",
    "check_targets",
    "register",
]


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


def _add_state_est(args) -> int:
    from meshmimic_envs.train.warmstart import add_state_estimation

    _check_run(args.run, "add-state-est")
    out = add_state_estimation(args.run, args.out)
    print(f"{out}: fine-tune with `meshmimic train --init {out}` (without --no-state-est)")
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

    p = sub.add_parser(
        "add-state-est",
        help="an --init folder for a state-estimation fine-tune of a -NoStateEst PPO run",
    )
    p.add_argument("run", help="run directory of `meshmimic train --no-state-est`")
    p.add_argument("--out", required=True, help="folder to write (model.zip, config.json, ...)")
    p.set_defaults(func=_add_state_est)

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
