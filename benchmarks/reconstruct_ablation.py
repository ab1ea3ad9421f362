"""Ablation of the reconstruction on synthetic captures of climbing sequences.

Rows: raw input (depth-ratio scale, no optimisation), alignment only, full, full with each loss
removed, and alignment plus each loss alone.
Columns are means over the sequences of the metrics of :mod:`meshmimic_envs.reconstruct.metrics`.
Also writes
plots of the pelvis trajectory (truth, raw, alignment only, full) per sequence.

    OMP_NUM_THREADS=1 python benchmarks/reconstruct_ablation.py --sequences 0 1 2 --out
    /tmp/rec_ablation
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import time
from pathlib import Path

import numpy as np

from meshmimic_envs.capture.synthetic import CameraCfg, climb_capture
from meshmimic_envs.reconstruct import ReconstructCfg

rec = importlib.import_module("meshmimic_envs.reconstruct.reconstruct")

TERMS = ("align", "contact", "pen", "smooth", "foot")
VARIANTS = (
    ("raw", "align", "full")
    + tuple(f"-{t}" for t in TERMS)
    + tuple(f"+{t}" for t in TERMS if t != "align")
)
"""``-term``: full without that loss; ``+term``: alignment, then refinement with L_align and that
loss alone (its effect on the metric it targets, without smoothness doing the same work)."""
COLUMNS = (
    ("w_mpjpe_m", "W-MPJPE mm", 1e3),
    ("wa_mpjpe_m", "WA-MPJPE mm", 1e3),
    ("root_error_m", "root err mm", 1e3),
    ("scale_error", "|scale err| %", 1e2),
    ("scene_chamfer_m", "scene Chamfer cm", 1e2),
    ("penetration_mean_m", "pen mean mm", 1e3),
    ("penetration_frames_1cm", "pen >1cm %", 1e2),
    ("floating_m", "floating mm", 1e3),
    ("foot_skating_mps", "foot skate cm/s", 1e2),
)


def _cached_scene():
    """The scene depends only on the alignment result, which all full variants share: fit it
    once."""
    original = rec.build_scene
    cache = {}

    @functools.wraps(original)
    def build(points_w, normals_w, bounds, cfg, name, **kw):
        key = (points_w.shape, float(points_w.sum()), bounds.tobytes(), cfg.pen_sdf, cfg.tsdf_voxel)
        if key not in cache:
            cache[key] = original(points_w, normals_w, bounds, cfg, name, **kw)
        return cache[key]

    rec.build_scene = build


def run_variant(bundle, variant: str):
    cfg = ReconstructCfg()
    mode = variant if variant in ("raw", "align", "full") else "full"
    if variant.startswith("-"):
        cfg = cfg.without(variant[1:])
    elif variant.startswith("+"):
        cfg = cfg.without(*(t for t in TERMS if t not in ("align", variant[1:])))
    return rec.reconstruct(bundle, cfg, mode=mode)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--frames", default="400:1360", help="mocap frames A:B (120 Hz)")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--noise", default="medium")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument(
        "--plots",
        type=Path,
        default=None,
        help="folder of the trajectory plots (default: OUT/plots)",
    )
    ap.add_argument("--out", type=Path, default=Path("/tmp/reconstruct_ablation"))
    args = ap.parse_args()
    a, b = (int(x) for x in args.frames.split(":"))
    args.out.mkdir(parents=True, exist_ok=True)
    _cached_scene()
    rows: dict[str, list[dict]] = {v: [] for v in VARIANTS}
    speed = []
    for seq in args.sequences:
        t0 = time.perf_counter()
        bundle, motion, terrain, truth = climb_capture(
            seq,
            frames=(a, b),
            fps=args.fps,
            noise=args.noise,
            seed=seq,
            cam=CameraCfg(width=args.width, height=args.height),
        )
        from meshmimic_envs.capture import save_synthetic_truth

        folder = args.out / f"climb_{seq}"
        bundle.save(folder)
        save_synthetic_truth(folder, motion, terrain, truth)
        from meshmimic_envs.capture import CaptureBundle

        bundle = CaptureBundle.load(folder)
        print(
            f"climb/{seq}: {bundle.num_frames} frames synthesised in "
            f"{time.perf_counter() - t0:.1f} s, scale {truth['scale']:.3f} m/unit",
            flush=True,
        )
        trajectories = {"truth": motion.part("pelvis")}
        for v in VARIANTS:
            out, _, report = run_variant(bundle, v)
            m = dict(report["metrics"])
            m["scale_error"] = abs(m["scale_error"])
            rows[v].append(m)
            if v in ("raw", "align", "full"):
                trajectories[v] = out.part("pelvis")
            if v == "full":
                tm = report["timings"]
                speed.append((bundle.num_frames, tm["align_s"] + tm["refine_s"], tm["total_s"]))
            print(
                f"  {v:9s} W-MPJPE {1e3 * m['w_mpjpe_m']:6.1f} mm"
                f"  root {1e3 * m['root_error_m']:6.1f} mm"
                f"  scale err {1e2 * m['scale_error']:.2f} %",
                flush=True,
            )
        plots = args.plots or args.out / "plots"
        _plot(trajectories, motion.fps, plots / f"reconstruct_climb_{seq}.png", f"climb/{seq}")
    header = "| variant | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [header, "|" + "---|" * (len(COLUMNS) + 1)]
    for v in VARIANTS:
        vals = []
        for key, _, mult in COLUMNS:
            xs = [r[key] for r in rows[v] if r.get(key) is not None]
            vals.append(f"{mult * np.mean(xs):.1f}" if xs else "n/a")
        lines.append(f"| {v} | " + " | ".join(vals) + " |")
    frames = sum(s[0] for s in speed)
    opt_fps, total_fps = frames / sum(s[1] for s in speed), frames / sum(s[2] for s in speed)
    table = "\n".join(lines)
    print(
        f"\nSynthetic captures of climb/{args.sequences} (frames {args.frames} at "
        f"{args.fps:g} fps, {args.width}x{args.height}, noise {args.noise}); means over sequences."
    )
    print(table)
    print(
        f"\nfull pipeline: optimisation (alignment + refinement) {opt_fps:.1f} frames/s, "
        f"end to end (incl. back-projection and terrain fit) {total_fps:.1f} frames/s, one process"
    )
    (args.out / "ablation.json").write_text(
        json.dumps(
            {"rows": rows, "optimise_fps": opt_fps, "total_fps": total_fps}, indent=1, default=float
        )
    )
    (args.out / "ablation.md").write_text(table + "\n")


def _plot(traj: dict, fps: float, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    style = {
        "truth": ("k", 2.0),
        "raw": ("tab:red", 1.0),
        "align": ("tab:orange", 1.0),
        "full": ("tab:blue", 1.2),
    }
    for name, p in traj.items():
        c, lw = style[name]
        ax0.plot(p[:, 0], p[:, 1], color=c, lw=lw, label=name)
        ax1.plot(np.arange(len(p)) / fps, p[:, 2], color=c, lw=lw, label=name)
    ax0.set(xlabel="x (m)", ylabel="y (m)", title=f"{title}: pelvis, top view", aspect="equal")
    ax1.set(xlabel="t (s)", ylabel="pelvis z (m)", title="pelvis height")
    ax0.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
