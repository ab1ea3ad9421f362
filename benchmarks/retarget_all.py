"""Retarget all five real climbing sequences onto their real terrains; metrics per sequence.

    python benchmarks/retarget_all.py [--frames A:B] [--out-dir DIR] [--augment]

Each sequence's 120 Hz mocap is solved at 30 Hz (clip at 50 Hz) on the boxes it was recorded with
(``assets.climb_box_files(i)``). ``--augment`` adds terrain augmentation rows: each sequence's box
whose top is nearest 47 cm raised to 60 cm. Prints one row per run and writes the figures as JSON
(``--json``).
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
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--frames", default=None, help="frames A:B at 30 Hz for every sequence (default all)"
    )
    parser.add_argument("--seqs", default="0,1,2,3,4")
    parser.add_argument(
        "--out-dir", default=None, help="also save each clip (50 Hz) and its metrics here"
    )
    parser.add_argument(
        "--augment", action="store_true", help="add rows with a box raised from ~47 to 60 cm"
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
    results = {}
    print(f"{'run':28s}" + "".join(f"{s:>11s}" for s in SHORT), flush=True)
    for i in (int(s) for s in args.seqs.split(",")):
        motion = load_climb(i)
        terrain = Terrain.from_mesh_files(assets.climb_box_files(i), name=f"climb{i}")
        runs = [(f"seq {i}", None)]
        if args.augment:
            tops = np.array([b.top_height for b in terrain.boxes])
            k = int(np.argmin(np.abs(tops - 0.47)))
            runs.append((f"seq {i} box{k} {tops[k]:.2f}->0.60 m", k))
        for name, box in runs:
            start = time.perf_counter()
            if box is None:
                res, ter = retarget_detailed(motion, terrain, RetargetCfg(), frames=frames), terrain
            else:
                res, ter = retarget_augmented(
                    motion, terrain, RetargetCfg(), box_index=box, height=0.60, frames=frames
                )
            m = res.metrics(ter)
            m["wall_seconds"] = time.perf_counter() - start
            results[name] = m
            print(f"{name:28s}" + "".join(f"{m[k]:>11.4g}" for k in KEYS), flush=True)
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
