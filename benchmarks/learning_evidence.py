"""The documented evidence-of-learning run: asymmetric PPO on one scene for a fixed wall time on the
CPU, against the zero-action baseline (the servos holding the default stance).

``python benchmarks/learning_evidence.py --scene Walk1 --minutes 28 --out runs/evidence`` measures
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

from meshmimic_envs.envs.registration import register_scene
from meshmimic_envs.envs.testing import make_test_scene
from meshmimic_envs.train.cli import _apply_overrides
from meshmimic_envs.train.config import TrainCfg, cfg_to_dict
from meshmimic_envs.train.curves import plot_run, read_monitor
from meshmimic_envs.train.evaluate import zero_action_baseline
from meshmimic_envs.train.train import train, write_json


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
        # the env tests' 2 s squat, repeated (flat ground, a 0.3 m box 1 m ahead)
        repeats = max(1, int(round(args.squat_scene / 2.0)))
        make_test_scene(root / args.scene, motion="squat", repeats=repeats, name=args.scene)
        os.environ["MESHMIMIC_DATASETS"] = str(root.resolve())  # env workers register it by name
        register_scene(scene_dir=root / args.scene, name=args.scene)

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
