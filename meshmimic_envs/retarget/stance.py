"""Where a foot is held: the robot-side stance window (a running stance the human labels miss)
and a stance foot's anchor pose, moved onto the surface."""

from __future__ import annotations

import numpy as np

from meshmimic_envs.retarget.config import RetargetCfg
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import FOOT_PARTS, KEYPOINT_PARTS


def foot_anchor(kin: G1Kinematics, q: np.ndarray, e: int, terrain, cfg: RetargetCfg):
    """Foot ``e``'s pose at ``q``; with ``cfg.anchor_onto_surface`` moved along the terrain normal
    at its lowest collision point until that point touches the surface."""
    kin.set(q)
    pos, rot = kin.body_pose(kin.foot_bodies[e])
    if cfg.anchor_onto_surface:
        idx = kin.foot_points[e]
        dist, grad = terrain.sdf(kin.collision_points()[idx])
        clear = np.asarray(dist) - kin.point_radius[idx]
        low = int(np.argmin(clear))
        if clear[low] > 0.0:
            pos = pos - clear[low] * np.asarray(grad)[low]
    return pos, rot


def still_feet(keypoints: np.ndarray, fps: float) -> np.ndarray:
    """``(T, 2)`` speed of each human foot, m/s: the slower of its toe's and ankle's 3-D speeds
    (central differences; 0 for a single frame)."""
    if len(keypoints) < 2:
        return np.zeros((len(keypoints), 2))
    out = []
    for ankle, toe in FOOT_PARTS:
        pa = keypoints[:, KEYPOINT_PARTS.index(ankle)]
        pt = keypoints[:, KEYPOINT_PARTS.index(toe)]
        out.append(
            np.minimum(
                np.linalg.norm(np.gradient(pt, 1.0 / fps, axis=0), axis=1),
                np.linalg.norm(np.gradient(pa, 1.0 / fps, axis=0), axis=1),
            )
        )
    return np.stack(out, axis=1)


def robot_stance_window(
    keypoints: np.ndarray,
    fps: float,
    terrain,
    cfg: RetargetCfg,
    sole_offset: np.ndarray,
    human_contacts: np.ndarray,
) -> np.ndarray:
    """``(T, 2)`` bool: frames where the human foot permits a robot-side stance (see
    :func:`solve_trajectory`).

    A human foot is *planted-ish* while its toe stands less than ``cfg.stance_height`` above the
    terrain (after ``sole_offset``) and the slower of its toe and ankle (3-D speed) is below
    ``cfg.stance_speed``. A run of such frames without a human label is in the window where the
    toe is within ``cfg.stance_slide`` (horizontally) of its place at the run's slowest frame (a
    running stance: the foot lands at speed and the human labels, slower than ``contact_speed``,
    catch little or nothing of it: CMU 127_34's left foot on the platform, 2 frames, removed as a
    blip). A run with labels adds only the lead-in to its first label, within ``stance_slide`` of
    that label's toe (a touchdown at speed). Nothing is added after a label (the foot is lifting
    off) or between two labels (the foot is stepping: holding it would leave it behind).
    """
    num = len(keypoints)
    out = np.zeros((num, 2), dtype=bool)
    if num < 2:
        return out
    hc = np.asarray(human_contacts, dtype=bool)[:, :2]
    for e, (ankle, toe) in enumerate(FOOT_PARTS):
        pa = keypoints[:, KEYPOINT_PARTS.index(ankle)]
        pt = keypoints[:, KEYPOINT_PARTS.index(toe)]
        speed = np.minimum(
            np.linalg.norm(np.gradient(pt, 1.0 / fps, axis=0), axis=1),
            np.linalg.norm(np.gradient(pa, 1.0 / fps, axis=0), axis=1),
        )
        height = np.asarray(terrain.sdf(pt)[0]) - sole_offset[:, e]
        ok = (height < cfg.stance_height) & (speed < cfg.stance_speed)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):  # runs [a, b)
            labelled = np.flatnonzero(hc[a:b, e]) + a
            if len(labelled):  # the lead-in to the run's first label only
                plant, a, b = labelled[0], a, labelled[0]
            else:
                plant = a + int(np.argmin(speed[a:b]))
            d = np.linalg.norm(pt[a:b, :2] - pt[plant, :2], axis=-1)
            out[a:b, e] = d < cfg.stance_slide
        if cfg.stance_pull_speed > 0:
            # a standing foot, labelled or not, before or after a label (the labels' fixed toe
            # height misses a capture whose standing toe varies by centimetres: CB1's left foot
            # stood alone 6.6-8 cm up, 1 mm over the label's test): from a frame where it is
            # still, for as long as it stays planted-ish within stance_slide of that frame's toe
            still = ok & (speed < cfg.stance_pull_speed)
            t = 0
            while t < num:
                if not still[t]:
                    t += 1
                    continue
                s = t
                while t < num and ok[t] and np.linalg.norm(pt[t, :2] - pt[s, :2]) < cfg.stance_slide:
                    out[t, e] = True
                    t += 1
    return out
