"""The eight scenes' clips, judged where the physics sees them: standing feet and stance.

    python benchmarks/retarget_scenes.py [--root DIR] [--scenes CB2,CB1] [--json FILE]

For each scene's clip (``datasets/<Scene>/clip.npz``, or under ``--root``, e.g. a second build
folder to compare with) replayed in its env model: where the recipe's human foot stands (toe still
and near the terrain it moved on, ``retarget.metrics.human_standing``), how high the robot foot's
collision geometry is above the terrain (median and 90th percentile sole height, share of those
foot-frames with the foot more than 2 cm up, the longest such run), the clip's first frame's sole
heights (the env's initial state), and the robot-side stance measure (mean stance foot speed,
share of stance steps faster than 5 cm/s, deepest penetration in the env model). Prints one row
per scene.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from meshmimic_envs.atomic import write_json_atomic
from meshmimic_envs.clips.kinematics import qpos_from_clip
from meshmimic_envs.retarget.metrics import robot_stance, scene_model, stance_metrics, standing_metrics
from meshmimic_envs.scenes.build import recipe_human_standing
from meshmimic_envs.scenes.recipes import SCENES
from meshmimic_envs.scenes.scene import load_scene


def score(folder, recipe) -> dict:
    scene = load_scene(folder)
    qpos = qpos_from_clip(scene.clip)
    model = scene_model(scene.terrain, collision_dir=scene.collision_dir)
    rep = robot_stance(qpos, scene.clip.fps, model)
    standing = recipe_human_standing(recipe)
    n = min(len(standing), len(qpos))
    out = standing_metrics(rep["clearance"][:n], standing[:n], scene.clip.fps)
    out.update(stance_metrics(qpos, scene.clip.fps, model, rep=rep))
    out["first_frame_sole_cm"] = np.round(rep["clearance"][0] * 100, 2).tolist()
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=None, help="folder holding <Scene>/ (default: datasets/)")
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    rows = {}
    print(
        "scene | standing foot-frames | hover > 2 cm | sole median / p90 (cm) | longest hover (s)"
        " | first frame L/R (cm) | stance mean (cm/s) | fast | pen. max (cm)"
    )
    for name in args.scenes.split(","):
        folder = name if args.root is None else f"{args.root}/{name}"
        r = rows[name] = score(folder, SCENES[name])
        fmt = lambda v, f="{:.2f}": "-" if v is None else f.format(v)  # noqa: E731
        print(
            f"{name} | {r['standing_foot_frames']} | {fmt(r['hover_fraction'], '{:.1%}')} | "
            f"{fmt(r['sole_height_median_cm'])} / {fmt(r['sole_height_p90_cm'])} | "
            f"{r['hover_longest_s']:.2f} | {r['first_frame_sole_cm'][0]:.1f} / "
            f"{r['first_frame_sole_cm'][1]:.1f} | {fmt(r['stance_speed_mean_cm_s'])} | "
            f"{fmt(r['stance_fast_fraction'], '{:.1%}')} | {r['penetration_max_cm']:.2f}",
            flush=True,
        )
    if args.json:
        write_json_atomic(args.json, rows, indent=1)


if __name__ == "__main__":
    sys.exit(main())
