"""End-to-end speed of ``reconstruct()`` on one core: wall and CPU time per frame, the defaults,
those before the contact-consistent pass and the settings before issue 20, alternated on the same
captures.

    OMP_NUM_THREADS=1 nice -n 10 taskset -c 1 python benchmarks/reconstruct_speed.py DIR [DIR ...] \
        --repeats 3 [--settings default before legacy]

Each ``DIR`` is a capture bundle (``meshmimic capture synth ... --out DIR``, or a sweep case's
``OUT/captures/tNN``). ``time.process_time`` (this process's CPU time) is less affected by other
jobs on a loaded machine than the wall clock; both are reported, medians over the repeats.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bundles", nargs="+", type=Path)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="JSON of the timings")
    ap.add_argument(
        "--settings", nargs="*", default=None, help="default, before, legacy (default: all)"
    )
    args = ap.parse_args()
    import torch

    from meshmimic_envs.capture import CaptureBundle
    from meshmimic_envs.reconstruct import LEGACY_SETTINGS, ReconstructCfg, reconstruct

    torch.set_num_threads(1)
    settings = {
        "default": {},
        # the defaults of issue 20's second session (before the contact-consistent pass)
        "before": {"pen_slack": 0.01, "contact_pass_iters": 0},
        "legacy": LEGACY_SETTINGS,
    }
    if args.settings:
        settings = {k: settings[k] for k in args.settings}
    rows = []
    for folder in args.bundles:
        bundle = CaptureBundle.load(folder)
        bundle = replace(bundle, truth=None)  # time the stage, not the metrics
        times: dict[str, list] = {k: [] for k in settings}
        for _ in range(args.repeats):
            for name, cfg in settings.items():  # alternated: the load drifts between runs
                w0, c0 = time.perf_counter(), time.process_time()
                _, _, report = reconstruct(bundle, ReconstructCfg(**cfg))
                times[name].append(
                    (time.perf_counter() - w0, time.process_time() - c0, report["timings"])
                )
        n = bundle.num_frames
        for name, ts in times.items():
            wall = float(np.median([t[0] for t in ts]))
            cpu = float(np.median([t[1] for t in ts]))
            stages = {
                k: float(np.median([t[2][k] for t in ts]))
                for k in (
                    "backproject_s",
                    "align_s",
                    "background_s",
                    "terrain_s",
                    "refine_s",
                    "contact_s",
                )
                if all(k in t[2] for t in ts)
            }
            row = {
                "bundle": str(folder),
                "settings": name,
                "frames": n,
                "wall_s": wall,
                "cpu_s": cpu,
                "frames_per_s": n / wall,
                "cpu_frames_per_s": n / cpu,
                "stages_s": stages,
            }
            rows.append(row)
            print(
                f"{folder.name} {name}: {n} frames, wall {wall:.2f} s ({n / wall:.1f} frames/s), "
                f"CPU {cpu:.2f} s ({n / cpu:.1f} frames/s); "
                + ", ".join(f"{k[:-2]} {v:.2f}" for k, v in stages.items())
            )
    result = {"rows": rows, "load": os.getloadavg(), "repeats": args.repeats}
    if args.out:
        from meshmimic_envs.atomic import write_text_atomic

        write_text_atomic(args.out, json.dumps(result, indent=1))
    print("load average", os.getloadavg())


if __name__ == "__main__":
    main()
