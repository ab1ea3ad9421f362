"""The documented evidence-of-learning run: asymmetric PPO on one scene for a fixed wall time on the
CPU, against the zero-action baseline (the servos holding the default stance).

``python -m meshmimic_envs.train.evidence --scene Walk1 --minutes 28 --out runs/evidence`` measures
the baseline (training distribution and play mode), trains with ``time_limit_min``, evaluates and
writes ``evidence.json`` and ``learning.png`` (episode length, return and per-step tracking reward
against control steps, the baseline dashed). Without a built scene, ``--squat-scene SECONDS`` writes
a synthetic one first (the env tests' squat, repeated; flat ground, a box 1 m ahead) to train on.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np


def make_squat_scene(folder: Path, *, seconds: float, name: str) -> Path:
    """A scene folder whose clip repeats the env tests' 2 s squat for ``seconds`` (50 Hz)."""
    from meshmimic_envs.clips.kinematics import clip_from_qpos
    from meshmimic_envs.envs.testing import make_test_scene, motion_qpos
    from meshmimic_envs.scenes.scene import Scene, load_scene, save_scene

    one = motion_qpos("squat", seconds=2.0)  # (101, 36); first and last frames are the stance
    reps = max(1, int(round(seconds / 2.0)))
    qpos = np.concatenate([one[:-1]] * reps + [one[-1:]])
    base = load_scene(make_test_scene(folder.parent / f".{name}-base", motion="squat", name=name))
    clip = clip_from_qpos(
        qpos,
        50.0,
        terrain_id=name,
        source=f"synthetic squat x{reps}",
        contacts=np.tile([True, True, False, False], (len(qpos), 1)),
    )
    card = {
        **base.card,
        "description": f"the G1 squats {reps} times (2 s each) on flat ground "
        "beside a 0.3 m box (synthetic, for the evidence-of-learning run)",
    }
    return save_scene(Scene(name=name, terrain=base.terrain, clip=clip, card=card), folder)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--scene", required=True, help="scene name (built, or the name of --squat-scene)"
    )
    p.add_argument(
        "--squat-scene",
        type=float,
        default=None,
        metavar="SECONDS",
        help="write a synthetic squat scene of this length under OUT/scenes and use it",
    )
    p.add_argument("--minutes", type=float, default=28.0, help="training wall time (default: 28)")
    p.add_argument("--num-envs", type=int, default=2)
    p.add_argument("--baseline-episodes", type=int, default=50)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.squat_scene is not None:
        root = out / "scenes"
        make_squat_scene(root / args.scene, seconds=args.squat_scene, name=args.scene)
        os.environ["MESHMIMIC_DATASETS"] = str(root.resolve())  # env workers register it by name
        from meshmimic_envs.envs.registration import register_scene

        register_scene(scene_dir=root / args.scene, name=args.scene)

    from meshmimic_envs.train.cli import _apply_overrides
    from meshmimic_envs.train.config import TrainCfg, cfg_to_dict
    from meshmimic_envs.train.curves import plot_run, read_monitor
    from meshmimic_envs.train.evaluate import zero_action_baseline
    from meshmimic_envs.train.train import train, write_json

    cfg = _apply_overrides(
        TrainCfg(
            scenes=(args.scene,),
            timesteps=10**9,
            num_envs=args.num_envs,
            time_limit_min=args.minutes,
            checkpoint_every=200_000,
            eval_episodes=3,
            out=str(out / "run"),
        ),
        args.overrides,
    )
    t0 = time.perf_counter()
    baseline = {
        "train_distribution": zero_action_baseline(
            cfg, episodes=args.baseline_episodes, play=False
        ),
        "play": zero_action_baseline(cfg, episodes=1, play=True),
    }
    record = {
        "command": " ".join(sys.argv),
        "train": cfg_to_dict(cfg),
        "zero_action": baseline,
        "baseline_s": time.perf_counter() - t0,
    }
    write_json(out / "evidence.json", record)
    run = train(cfg)
    mon = read_monitor(run / "monitor.csv")
    k = max(1, len(mon["length"]) // 10)
    record.update(
        run=str(run),
        config=json.loads((run / "config.json").read_text()),
        training={
            "episodes": len(mon["length"]),
            "first_10pct_episode_length": float(mon["length"][:k].mean()),
            "last_10pct_episode_length": float(mon["length"][-k:].mean()),
            "first_10pct_return": float(mon["return"][:k].mean()),
            "last_10pct_return": float(mon["return"][-k:].mean()),
        },
        eval=json.loads((run / "eval.json").read_text()),
    )
    plot_run(
        run,
        out / "learning.png",
        baseline=baseline["train_distribution"],
        title=f"asymmetric PPO on {args.scene}, {args.minutes:g} min CPU, {args.num_envs} envs",
    )
    write_json(out / "evidence.json", record)
    print(json.dumps({k: record[k] for k in ("zero_action", "training")}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
