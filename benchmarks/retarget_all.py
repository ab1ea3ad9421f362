"""Retarget the real climbing sequences onto their real terrains; metrics per sequence.

    python benchmarks/retarget_all.py [--frames A:B] [--seqs 0,1,2,3] [--out-dir DIR] [--augment]
                                      [--heldout]

Each sequence's 120 Hz mocap is solved at 30 Hz (clip at 50 Hz) on the boxes it was recorded with
(``assets.climb_box_files(i)``). ``--augment`` adds terrain augmentation rows: each sequence's box
whose top is nearest 47 cm raised to 60 cm. Besides the retarget metrics (at the solve rate), each
row gives the robot-side stance measure of the shipped 50 Hz clip replayed in its own env model
(``retarget.metrics.stance_metrics``: a foot is in stance when its collision geoms are within 5 mm
of the terrain; mean stance foot speed, share of stance steps faster than 5 cm/s, max penetration).

``--heldout`` runs only the inputs kept out of every tuning of issue 20 (the default sequences
exclude them): climbing sequence 4 on its boxes and the CMU clip 81_14 ("climb backwards off
ledge", BVH, from ``$MESHMIMIC_CMU_DIR``) on flat ground. Prints one row per run and writes the
figures as JSON (``--json``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

KEYS = (
    "frames",
    "seconds_per_frame",
    "penetration_max_m",
    "penetration_frames_over_1cm",
    "foot_sliding_fraction",
    "foot_sliding_mean_speed_mps",
    "contact_preservation",
    "contact_preservation_hands",
    "joint_limit_violation_frames",
    "velocity_limit_violation_frames",
    "stance_speed_mean_cm_s",
    "stance_fast_fraction",
    "stance_penetration_max_cm",
)
SHORT = (
    "frames",
    "s/frame",
    "pen max m",
    "pen>1cm",
    "slide frac",
    "slide m/s",
    "contact",
    "hands",
    "jlim",
    "vlim",
    "st cm/s",
    "st fast",
    "st pen cm",
)
HELDOUT_SEQS = (4,)
"""Climbing sequences never tuned on (issue 20); the default run leaves them out."""
HELDOUT_BVH = "cmu_81_14_climb_backwards_off_ledge_window_30fps.bvh"
"""A CMU clip never tuned on (issue 20), retargeted on flat ground."""


def _fmt(v) -> str:
    return f"{'-':>11s}" if v is None else f"{v:>11.4g}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--frames", default=None, help="frames A:B at 30 Hz for every sequence (default all)"
    )
    parser.add_argument("--seqs", default="0,1,2,3", help="climbing sequences (default 0-3)")
    parser.add_argument(
        "--heldout",
        action="store_true",
        help="run only the held-out inputs (sequence 4, CMU 81_14 on flat ground)",
    )
    parser.add_argument(
        "--out-dir", default=None, help="also save each clip (50 Hz) and its metrics here"
    )
    parser.add_argument(
        "--augment", action="store_true", help="add rows with a box raised from ~47 to 60 cm"
    )
    parser.add_argument(
        "--before",
        action="store_true",
        help="run with the settings before issue 20 (no sole offset, human-only stance, anchors "
        "where the foot touched, no swing clearance): the baseline of the stance columns",
    )
    parser.add_argument("--json", default=None, help="write all metrics as JSON here")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    import numpy as np

    from meshmimic_envs import assets
    from meshmimic_envs.human import load_climb
    from meshmimic_envs.retarget import RetargetCfg, retarget_detailed
    from meshmimic_envs.retarget.augment import retarget_augmented
    from meshmimic_envs.retarget.cli import parse_frames
    from meshmimic_envs.terrain import Terrain

    frames = parse_frames(args.frames)
    settings = {}
    if args.before:
        from meshmimic_envs.scenes.recipes import _BEFORE_ISSUE_20

        settings = dict(_BEFORE_ISSUE_20)
    results = {}
    print(f"{'run':28s}" + "".join(f"{s:>11s}" for s in SHORT), flush=True)
    inputs = []
    seqs = HELDOUT_SEQS if args.heldout else tuple(int(s) for s in args.seqs.split(","))
    for i in seqs:
        inputs.append(
            (
                f"seq {i}" + (" (held out)" if i in HELDOUT_SEQS else ""),
                lambda i=i: load_climb(i),
                lambda i=i: Terrain.from_mesh_files(assets.climb_box_files(i), name=f"climb{i}"),
            )
        )
    if args.heldout:
        from meshmimic_envs.human.bvh import load_bvh

        inputs.append(
            (
                "cmu 81_14 flat (held out)",
                lambda: load_bvh(assets.cmu_dir() / HELDOUT_BVH),
                lambda: Terrain.flat(name="flat"),
            )
        )
    for label, load_motion, load_terrain in inputs:
        motion, terrain = load_motion(), load_terrain()
        runs = [(label, None)]
        if args.augment:
            tops = np.array([b.top_height for b in terrain.boxes])
            k = int(np.argmin(np.abs(tops - 0.47)))
            runs.append((f"{label} box{k} {tops[k]:.2f}->0.60 m", k))
        for name, box in runs:
            start = time.perf_counter()
            if box is None:
                cfg = RetargetCfg(**settings)
                res, ter = retarget_detailed(motion, terrain, cfg, frames=frames), terrain
            else:
                res, ter = retarget_augmented(
                    motion,
                    terrain,
                    RetargetCfg(**settings),
                    box_index=box,
                    height=0.60,
                    frames=frames,
                )
            m = res.metrics(ter)
            m["wall_seconds"] = time.perf_counter() - start
            # the stance measure of what is shipped: the 50 Hz clip in its own env model
            st = res.clip_metrics(ter)["robot_stance"]
            m["clip_robot_stance"] = st
            m["stance_speed_mean_cm_s"] = st["stance_speed_mean_cm_s"]
            m["stance_fast_fraction"] = st["stance_fast_fraction"]
            m["stance_penetration_max_cm"] = st["penetration_max_cm"]
            results[name] = m
            print(f"{name:28s}" + "".join(_fmt(m[k]) for k in KEYS), flush=True)
            for line in m.get("warnings", []):
                print(f"  WARNING: {line}", flush=True)
            if args.out_dir:
                out = Path(args.out_dir)
                out.mkdir(parents=True, exist_ok=True)
                tag = name.replace(" ", "_").replace(">", "").replace("->", "_")
                res.clip.save(out / f"{tag}.npz")
                (out / f"{tag}.metrics.json").write_text(json.dumps(m, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
