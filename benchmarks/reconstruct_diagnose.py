"""Per-case diagnosis of the reconstruction sweep: what dominates the scene Chamfer and which frames
penetrate, and whether the motion or the terrain estimate is off (issue 20).

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/reconstruct_diagnose.py --out /tmp/rec_sweep \
        t05 t16 [--cfg '{"contact_pass_iters": 0}'] [--stages]

Per case (captures from ``OUT/captures``, rendered once like ``reconstruct_sweep.py``): the two
halves of the scene Chamfer (each sample's distance to the other surface) split by the true and the
fitted boxes and the ground; then, over the frames whose penetration of the true scene exceeds the
true motion's by more than 1 cm, the body parts and true solids involved, the depth, the same body
point's error against the truth (``dz``: too low when negative) and the depth in the
reconstruction's *own* output terrain (a body inside its own terrain: the optimisation let it;
outside its own but inside the truth: the terrain estimate is off). ``--stages`` logs instead,
per stage (initial pose, refinement, contact-consistent pass), the scale error, W-MPJPE and the
penetration shares (``stage_log``).
"""

from __future__ import annotations

import argparse
import json
import os
from collections import Counter
from pathlib import Path

import numpy as np


def _nearest_solid(terrain, points: np.ndarray) -> np.ndarray:
    """Index of the nearest box of ``terrain`` for each point, ``len(boxes)`` for the ground."""
    from meshmimic_envs.terrain import Terrain

    d = [Terrain(name="one", boxes=(b,), ground=False).sdf(points)[0] for b in terrain.boxes]
    return np.argmin(np.stack(d + [points[:, 2]]), axis=0)


def _box(b) -> str:
    c, h = np.asarray(b.center), np.asarray(b.half_extents)
    return (
        f"centre ({c[0]:.2f}, {c[1]:.2f}) size {2 * h[0]:.2f} x {2 * h[1]:.2f}"
        f" top {c[2] + h[2]:.2f} yaw {np.degrees(b.yaw):.0f}"
    )


def diagnose(case, out: Path, cfg: dict) -> None:
    from reconstruct_sweep import capture

    from meshmimic_envs.human.surface import SURFACE_BONES, body_surface_points
    from meshmimic_envs.reconstruct import ReconstructCfg, reconstruct
    from meshmimic_envs.reconstruct.metrics import person_region

    bundle = capture(case, out / "captures" / case.id)
    motion, terrain, rep = reconstruct(bundle, ReconstructCfg(**cfg))
    tt, tm = bundle.truth.terrain(), bundle.truth.motion()
    m = rep["metrics"]
    print(
        f"=== {case.id} climb/{case.sequence} {case.frames} x{case.person_scale} {case.noise}: "
        f"W-MPJPE {1e3 * m['w_mpjpe_m']:.0f} mm, scale error {1e2 * m['scale_error']:+.2f} %, "
        f"terrain {terrain.metadata.get('completed')}"
    )
    region = person_region(tm)

    def sample(ter):
        p = np.asarray(ter.surface_points(30000, rng=0, ground=True, margin=3.0))
        return p[np.all((p >= region[0]) & (p <= region[1]), axis=1)]

    for name, src, dst in (("truth -> fit", tt, terrain), ("fit -> truth", terrain, tt)):
        pts = sample(src)
        dist = np.abs(dst.sdf(pts)[0])
        owner = _nearest_solid(src, pts)
        print(f"  Chamfer half {name}: {1e2 * dist.mean():.2f} cm")
        for k in range(len(src.boxes) + 1):
            sel = owner == k
            label = _box(src.boxes[k]) if k < len(src.boxes) else "ground"
            if sel.any():
                print(
                    f"    {label}: mean {1e2 * dist[sel].mean():.1f} cm, share of the half "
                    f"{1e2 * dist[sel].sum() / len(pts):.2f} cm"
                )
    pp, _, part = body_surface_points(motion, points_per_bone=16)
    gp, _, _ = body_surface_points(tm, points_per_bone=16)
    n = min(len(pp), len(gp))
    pp, gp = pp[:n], gp[:n]

    def phi(ter, p):
        return ter.sdf(p.reshape(-1, 3))[0].reshape(p.shape[:2])

    phi_t, phi_g, phi_own = phi(tt, pp), phi(tt, gp), phi(terrain, pp)
    pen, truth_pen = np.maximum(0, -phi_t.min(1)), np.maximum(0, -phi_g.min(1))
    bad = np.flatnonzero(pen - truth_pen > 0.01)
    print(f"  frames > 1 cm deeper than the truth: {len(bad)} of {n}")
    if not len(bad):
        return
    k = phi_t[bad].argmin(1)
    solids = _nearest_solid(tt, pp[bad, k])
    err = pp[bad, k] - gp[bad, k]
    own = np.maximum(0, -phi_own[bad].min(1))
    print(
        "    parts",
        Counter(SURFACE_BONES[part[j]] for j in k).most_common(4),
        "solids",
        Counter("ground" if s == len(tt.boxes) else f"box {s}" for s in solids).most_common(),
    )
    print(
        f"    depth median {1e2 * np.median(pen[bad]):.1f} cm (the truth's "
        f"{1e2 * np.median(truth_pen[bad]):.1f}), that point's error "
        f"{1e2 * np.median(np.linalg.norm(err, axis=1)):.1f} cm "
        f"(dz {1e2 * np.median(err[:, 2]):+.1f}),"
        f" depth in its own terrain {1e2 * np.median(own):.1f} cm (> 1 cm in "
        f"{1e2 * np.mean(own > 0.01):.0f} % of them)"
    )


def stage_log(case, out: Path, cfg: dict) -> None:
    """Per stage (``init``: the keypoint pose, ``refine``: after the refinement, ``full``: after
    the contact-consistent pass): the scale error, W-MPJPE, the shares of frames deeper than 1 cm
    than the truth (``excess``), deeper than 1 cm where the truth is clear, deeper than 1 cm in
    the reconstruction's *own* terrain, the pelvis height error, and the body parts of the excess
    frames."""
    from reconstruct_sweep import capture

    from meshmimic_envs.human.motion import HumanMotion
    from meshmimic_envs.human.surface import SURFACE_BONES, body_surface_points
    from meshmimic_envs.reconstruct import ReconstructCfg, reconstruct
    from meshmimic_envs.reconstruct.metrics import w_mpjpe
    from meshmimic_envs.reconstruct.reconstruct import _fill_dropped, world_of

    bundle = capture(case, out / "captures" / case.id)
    trace: dict = {}
    _, terrain, _ = reconstruct(bundle, ReconstructCfg(**cfg), trace=trace)
    tm, tt = bundle.truth.motion(), bundle.truth.terrain()

    def depth(motion, ter):
        pts, _, part = body_surface_points(motion, points_per_bone=16)
        phi = ter.sdf(pts.reshape(-1, 3))[0].reshape(pts.shape[:2])
        return np.maximum(0.0, -phi.min(axis=1)), part[phi.argmin(axis=1)]

    truth_pen, _ = depth(tm, tt)
    clear = truth_pen <= 0.01
    print(
        f"=== {case.id} climb/{case.sequence} {case.frames} x{case.person_scale} {case.noise}: "
        f"the truth deeper than 1 cm in {1e2 * np.mean(~clear):.0f} % of its frames; terrain "
        f"{len(terrain.boxes)} boxes {terrain.metadata.get('completed')}"
    )
    vi = trace["valid_idx"]
    for stage in ("init", "refine", "full"):
        if stage not in trace:
            continue
        tau, s = trace[stage]
        joints = world_of(bundle.joints_cam[vi], tau, s, bundle.cam_to_world[vi])
        joints = _fill_dropped(joints, vi, bundle.num_frames)
        motion = HumanMotion(bundle.joint_names, joints, bundle.fps, dict(bundle.parts))
        pen, part = depth(motion, tt)
        own, _ = depth(motion, terrain)
        excess = pen - truth_pen > 0.01
        dz = (motion.part("pelvis") - tm.part("pelvis"))[:, 2]
        parts = Counter(SURFACE_BONES[k] for k in part[excess]).most_common(3)
        print(
            f"  {stage:6s} scale error {1e2 * (s / bundle.truth.scale - 1):+.2f} %, W-MPJPE "
            f"{1e3 * w_mpjpe(joints, tm.positions):.0f} mm; excess {1e2 * excess.mean():.0f} %, "
            f"where the truth is clear {1e2 * np.mean(pen[clear] > 0.01) if clear.any() else 0:.0f}"
            f" %, in its own terrain {1e2 * np.mean(own > 0.01):.0f} %; pelvis dz "
            f"{1e2 * dz.mean():+.1f} +- {1e2 * dz.std():.1f} cm; excess parts {parts}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="+", help="case ids of reconstruct_sweep.py (t00..t29)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/reconstruct_sweep"))
    ap.add_argument("--cfg", default="{}", help="a JSON dict of ReconstructCfg fields")
    ap.add_argument(
        "--stages", action="store_true", help="per-stage penetration and errors (stage_log)"
    )
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from reconstruct_sweep import cases

    known = {c.id: c for c in cases()}
    for cid in args.cases:
        (stage_log if args.stages else diagnose)(known[cid], args.out, json.loads(args.cfg))


if __name__ == "__main__":
    main()
