"""Reconstruction metrics: world-frame joint errors, scene Chamfer and physical plausibility.

* **W-MPJPE** (GLAMR/SLAHMR/WHAM convention): split into segments of ``segment`` frames; rigidly
  align each predicted segment to the truth with the rotation and translation (Kabsch) that best
  fits its first two frames; mean joint error over the segment. **WA-MPJPE**: the same, aligned over
  the whole segment. Both are rigid (no scale), so a wrong metric scale shows. Metres.
* **scene Chamfer**: symmetric mean distance between the predicted and the true exposed surfaces
  (solids and ground) within 1 m of the person's horizontal bounds: points sampled on each surface,
  their distance to the *other surface* (``|phi|``, the other terrain's exact SDF), metres. The
  earlier estimator (``scene_chamfer_points_m``, kept beside it) took the distance to the nearest
  of the other's 30,000 *sampled points*: two independent samplings of one and the same surface at
  that density are 2.2-2.4 cm apart on average (the mean nearest-neighbour spacing), so it read
  2.3 cm for a perfect scene and its figures were mostly that floor (issue 20).
* **penetration**: per frame, the deepest body proxy point inside the true scene (``max(0, -min
  phi)``); mean over frames, max, and fraction of frames deeper than 1 cm. With the truth: the
  same fraction for the true motion (the mocap enters the boxes in some windows) and the fraction
  of frames whose penetration exceeds the true motion's by more than 1 cm (``excess``).
* **floating**: over frames where the true body touches the true scene (lowest proxy point within 2
  cm), the mean of ``max(0, min phi - 2 cm)`` of the prediction, metres.
* **foot skating**: mean horizontal speed of the foot joints (ankles, toes) over frames where that
  foot's lowest proxy point is within 3 cm of the true surface, m/s.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from meshmimic_envs.human.surface import SURFACE_BONES, body_surface_points
from meshmimic_envs.terrain import chamfer_distance


def kabsch(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``R`` (3, 3) and translation ``t`` minimising ``sum |R src + t - dst|^2`` (N, 3)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((src - mu_s).T @ (dst - mu_d))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, mu_d - rot @ mu_s


def _segments(n: int, segment: int) -> list[slice]:
    starts = range(0, n, segment)
    out = [slice(a, min(a + segment, n)) for a in starts]
    return [sl for sl in out if sl.stop - sl.start >= 2]


def w_mpjpe(
    pred: np.ndarray, truth: np.ndarray, segment: int = 100, *, whole: bool = False
) -> float:
    """Mean over segments of the MPJPE after rigid alignment on the first two frames (``whole``:
    all), m."""
    errs = []
    for sl in _segments(len(pred), segment):
        p, g = pred[sl], truth[sl]
        fit = slice(None) if whole else slice(0, 2)
        rot, t = kabsch(p[fit].reshape(-1, 3), g[fit].reshape(-1, 3))
        errs.append(np.linalg.norm(p @ rot.T + t - g, axis=-1).mean())
    return float(np.mean(errs))


def _phi(terrain, pts: np.ndarray) -> np.ndarray:
    return terrain.sdf(pts.reshape(-1, 3))[0].reshape(pts.shape[:-1])


def plausibility(motion, terrain, truth_motion=None) -> dict:
    """Penetration, floating and foot skating of ``motion`` against ``terrain`` (see the module
    docstring)."""
    pts, _, part = body_surface_points(motion, points_per_bone=16)
    phi = _phi(terrain, pts)  # (T, N)
    low = phi.min(axis=1)
    pen = np.maximum(0.0, -low)
    out = {
        "penetration_mean_m": float(pen.mean()),
        "penetration_max_m": float(pen.max()),
        "penetration_frames_1cm": float((pen > 0.01).mean()),
    }
    if truth_motion is not None:
        tp, _, _ = body_surface_points(truth_motion, points_per_bone=16)
        touching = _phi(terrain, tp).min(axis=1) < 0.02
        out["floating_m"] = (
            float(np.maximum(0.0, low[touching] - 0.02).mean()) if touching.any() else 0.0
        )
    speeds = []
    for side in ("left", "right"):
        foot = part == SURFACE_BONES.index(f"{side}_foot")
        near = phi[:, foot].min(axis=1) < 0.03
        joints = [motion.part(p) for p in (f"{side}_ankle", f"{side}_toe") if p in motion.parts]
        if not joints or motion.num_frames < 2:
            continue
        vel = np.stack(
            [np.linalg.norm(np.diff(j[:, :2], axis=0), axis=1) * motion.fps for j in joints]
        ).mean(0)
        both = near[1:] & near[:-1]
        if both.any():
            speeds.append(vel[both])
    out["foot_skating_mps"] = float(np.concatenate(speeds).mean()) if speeds else 0.0
    return out


def penetration_excess(motion, terrain, truth_motion) -> dict:
    """The true motion's own share of frames deeper than 1 cm in ``terrain``, the share of
    frames where ``motion`` goes more than 1 cm deeper than the truth does (``excess``), and,
    over the frames where the truth is at most 1 cm deep, the share where ``motion`` is deeper
    than 1 cm (``clear``; NaN when the truth is deeper than 1 cm in every frame).

    The climbing mocap itself enters its boxes in some windows (up to 11 cm in climb/1, mocap
    frames 1600:1960; h02 of the sweep 77 % of its frames): what the reconstruction adds to that
    is its own penetration. ``excess`` counts it in every frame, also where the mocap's own body
    is inside (there the reconstruction's terrain term pushes towards a surface the truth is
    already through); ``clear`` is the literal goal (frames deeper than 1 cm) on the frames where
    a faithful reconstruction can meet it."""
    n = min(motion.num_frames, truth_motion.num_frames)

    def depth(m):
        pts, _, _ = body_surface_points(m, points_per_bone=16)
        return np.maximum(0.0, -_phi(terrain, pts[:n]).min(axis=1))

    pen, truth_pen = depth(motion), depth(truth_motion)
    clear = truth_pen <= 0.01
    return {
        "truth_penetration_frames_1cm": float((truth_pen > 0.01).mean()),
        "penetration_excess_frames_1cm": float((pen - truth_pen > 0.01).mean()),
        "penetration_clear_frames_1cm": float((pen[clear] > 0.01).mean())
        if clear.any()
        else float("nan"),
    }


def scene_chamfer(
    pred_terrain,
    truth_terrain,
    region: np.ndarray | None = None,
    n: int = 30000,
    seed: int = 0,
    *,
    to: Literal["surface", "points"] = "surface",
) -> float:
    """Symmetric Chamfer between the exposed surfaces (solids and ground) of two terrains, m.

    Both are sampled with ``Terrain.surface_points`` (``n`` points, the ground over a 3 m margin
    around the solids) and cropped to ``region`` ``(2, 3)`` (where the person moves), so that the
    compared ground areas agree and a fitted ground slab counts as ground. ``to="surface"``: each
    sample's distance to the other terrain's surface, ``|phi_other(p)|`` (exact SDF; the limit of
    the point estimator as ``n`` grows); ``"points"``: to the nearest of the other's samples
    (:func:`meshmimic_envs.terrain.chamfer_distance`; biased upwards by the samples' spacing,
    about 2.3 cm at 30,000 points over these scenes, see the module docstring).
    """

    def sample(ter):
        pts = np.asarray(ter.surface_points(n, rng=seed, ground=True, margin=3.0))
        if region is not None:
            pts = pts[np.all((pts >= region[0]) & (pts <= region[1]), axis=1)]
        return pts

    a, b = sample(pred_terrain), sample(truth_terrain)
    if to == "points":
        return float(chamfer_distance(a, b))
    if not len(a) or not len(b):
        raise ValueError("scene_chamfer: no surface sample inside the region")
    return 0.5 * float(
        np.abs(truth_terrain.sdf(a)[0]).mean() + np.abs(pred_terrain.sdf(b)[0]).mean()
    )


def person_region(motion, margin: float = 1.0) -> np.ndarray:
    """``(2, 3)``: the motion's joint bounds grown by ``margin`` m horizontally, m."""
    pts = motion.positions.reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    lo[:2] -= margin
    hi[:2] += margin
    lo[2], hi[2] = -0.5, hi[2] + 0.3
    return np.stack([lo, hi])


def reconstruction_metrics(
    motion, terrain, truth_motion, truth_terrain, *, segment: int = 100
) -> dict:
    """All metrics of a reconstruction against the truth; joint errors in metres."""
    n = min(motion.num_frames, truth_motion.num_frames)
    pred, gt = motion.positions[:n], truth_motion.positions[:n]
    out = {
        "w_mpjpe_m": w_mpjpe(pred, gt, segment),
        "wa_mpjpe_m": w_mpjpe(pred, gt, segment, whole=True),
        "root_error_m": float(
            np.linalg.norm(
                motion.part("pelvis")[:n] - truth_motion.part("pelvis")[:n], axis=1
            ).mean()
        )
        if "pelvis" in motion.parts
        else None,
    }
    try:
        region = person_region(truth_motion)
        out["scene_chamfer_m"] = scene_chamfer(terrain, truth_terrain, region)
        out["scene_chamfer_points_m"] = scene_chamfer(terrain, truth_terrain, region, to="points")
    except Exception as exc:  # a degenerate fitted scene must not hide the motion metrics
        out["scene_chamfer_m"] = out["scene_chamfer_points_m"] = None
        out["scene_chamfer_error"] = str(exc)
    out.update(plausibility(motion, truth_terrain, truth_motion))
    return out
