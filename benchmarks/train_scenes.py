"""How far a policy gets on each scene: play mode, deterministic, from frame 0 over the whole clip
and from K seeded random start frames (``meshmimic eval``'s metrics, issue 16).

The policy is a ``meshmimic train`` run dir (a generic tracker is evaluated on each scene), a
policy bundle folder (its own MDP with the scene swapped), or ``replay`` (the zero residual: the
open-loop replay of the reference, the floor every residual policy starts from)::

    OMP_NUM_THREADS=1 python benchmarks/train_scenes.py --policy runs/generic1 \\
        --scenes Walk1,JB1,CB2 --random-starts 10 --out runs/evals/generic1.json

Prints one Markdown row per scene (the clip's sha256 prefix names the clip version used) and
writes the per-scene results (with every episode) as JSON.
"""

from __future__ import annotations

import argparse
from pathlib import Path

SCENES = ("Walk1", "JB1", "JB2", "CB1", "CB2", "SV1", "SV2", "JCD1")


def evaluate_on(policy: str, scene: str, random_starts: int, seed: int) -> dict:
    """The evaluation of ``policy`` (run dir, bundle folder or ``replay``) on ``scene``."""
    from meshmimic_envs.train.evaluate import (
        BundleActor,
        ZeroActor,
        evaluate,
        evaluate_actor,
        run_play_env_cfgs,
    )

    path = Path(policy)
    if policy == "replay" or (path / "metadata.json").is_file():
        if policy == "replay":
            from meshmimic_envs.envs.config import resolve_cfg

            actor = ZeroActor()
            cfg = resolve_cfg(scene=scene, state_estimation=False, action_offset="reference")
        else:
            from meshmimic_envs.deploy.bundle import load_bundle
            from meshmimic_envs.envs.config import TrackingCfg

            bundle = load_bundle(path)
            actor = BundleActor(bundle)
            cfg = TrackingCfg.from_dict(bundle.metadata.env_config)
            if cfg.scene != scene:
                cfg.scene, cfg.scene_dir = scene, None
        result = evaluate_actor(actor, cfg, random_starts=random_starts, seed=seed)
        result["policy"] = policy
        return result
    own = run_play_env_cfgs(path)
    one = own is not None and len(own) == 1 and own[0].scene == scene
    result = evaluate(
        path,
        episodes=1,
        scene=None if one else scene,
        random_starts=random_starts,
        seed=seed,
        out=path / "eval_scenes" / scene,
    )
    result["policy"] = policy
    return result


def row(scene: str, r: dict) -> str:
    f0, rs = r.get("frame0", {}), r.get("random_starts", {})
    fell = "clip end" if f0.get("success_rate") == 1.0 else str(f0.get("fall_frame"))
    sha = (r.get("clip_sha256") or "-")[:8]
    return (
        f"| {scene} | {sha} | {fell} | {rs.get('success_rate', 0):.2g} "
        f"({round(rs.get('success_rate', 0) * rs.get('episodes', 0))}/{rs.get('episodes', 0)}) | "
        f"{rs.get('median_episode_length', float('nan')):.0f} | "
        f"{rs.get('episode_length', float('nan')):.1f} | {r['mpkpe_mm']:.0f} | "
        f"{r['tracking_reward']:.2f} |"
    )


HEADER = (
    "| scene | clip sha256 | frame 0: fell at frame | random starts: success | median steps "
    "| mean steps | MPKPE (mm) | tracking reward / step |\n|---|---|---|---|---|---|---|---|"
)


def main(argv=None) -> int:
    from meshmimic_envs.atomic import write_json_atomic

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--policy", required=True, help="run dir, bundle folder or 'replay'")
    p.add_argument("--scenes", default=",".join(SCENES), help="comma-separated scenes")
    p.add_argument("--random-starts", type=int, default=10, help="K random start frames")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument("--out", default=None, help="JSON file of the per-scene results")
    args = p.parse_args(argv)
    results = {}
    print(HEADER)
    for scene in [s.strip() for s in args.scenes.split(",") if s.strip()]:
        results[scene] = evaluate_on(args.policy, scene, args.random_starts, args.seed)
        print(row(scene, results[scene]), flush=True)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.out, {"policy": args.policy, "scenes": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
