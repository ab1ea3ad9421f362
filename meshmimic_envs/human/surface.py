"""A body surface proxy: one capsule per bone between body parts, with radii of an adult (SMPL
stand-in).

The SMPL family of body models cannot be downloaded here, so contact and penetration reasoning
uses capsules
placed on the :data:`~meshmimic_envs.human.motion.BODY_PARTS` of any :class:`HumanMotion`. A
capsule is the
set of points within ``radius`` of the segment ``a b``; its signed distance is

    d(x) = || x - (a + clip(((x - a) . (b - a)) / |b - a|^2, 0, 1) (b - a)) || - radius.

Derived points: ``neck`` = mid-shoulders; the head is a sphere of radius 0.11 m centred 0.10 m
beyond the head
joint along neck -> head; the hand a sphere of 0.04 m at the hand (wrist) joint; the foot a
capsule of
0.03 m from a heel point 0.036 m below the ankle along knee -> ankle to the toe joint (so a foot
of a 1.7 m
person standing flat, ankle 0.066 m and toe joint 0.03 m above the floor, touches z = 0). Radii
are round
figures for an adult of about 1.7 m (thigh 0.075, shank 0.05, upper arm 0.05, forearm 0.04, trunk
0.12 m),
not a fitted body shape: use the proxy for contact and penetration checks at the centimetre level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human.motion import BODY_PARTS, HumanMotion

HEAD_CENTRE_OFFSET = 0.10
"""Head sphere centre beyond the head joint along neck -> head, m."""
HEEL_OFFSET = 0.036
"""Heel point below the ankle along knee -> ankle, m."""


@dataclass(frozen=True)
class BoneCapsule:
    """A capsule between two body points (body parts, or ``neck``/``head_centre``/``*_heel``),
    radius in m."""

    name: str
    start: str
    end: str
    radius: float  # m


BODY_CAPSULES: tuple[BoneCapsule, ...] = (
    BoneCapsule("pelvis", "left_hip", "right_hip", 0.10),
    BoneCapsule("abdomen", "pelvis", "spine", 0.12),
    BoneCapsule("chest", "spine", "neck", 0.12),
    BoneCapsule("shoulders", "left_shoulder", "right_shoulder", 0.06),
    BoneCapsule("neck", "neck", "head", 0.05),
    BoneCapsule("head", "head_centre", "head_centre", 0.11),
    *(
        BoneCapsule(f"{s}_{name}", f"{s}_{a}", f"{s}_{b}", r)
        for s in ("left", "right")
        for name, a, b, r in (
            ("upper_arm", "shoulder", "elbow", 0.05),
            ("forearm", "elbow", "hand", 0.04),
            ("hand", "hand", "hand", 0.04),
            ("thigh", "hip", "knee", 0.075),
            ("shank", "knee", "ankle", 0.05),
            ("foot", "heel", "toe", 0.03),
        )
    ),
)
"""The proxy's capsules, in the order of ``part_ids``."""

SURFACE_BONES: tuple[str, ...] = tuple(c.name for c in BODY_CAPSULES)
"""Capsule names; ``part_ids`` returned by :func:`body_surface_points` index this tuple."""


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _body_points(motion: HumanMotion) -> dict[str, np.ndarray]:
    """Body parts and derived points used by the capsules, each ``(T, 3)``."""
    pts = {p: motion.part(p) for p in BODY_PARTS}  # NameNotFound names a missing part
    pts["neck"] = 0.5 * (pts["left_shoulder"] + pts["right_shoulder"])
    pts["head_centre"] = pts["head"] + HEAD_CENTRE_OFFSET * _unit(pts["head"] - pts["neck"])
    for s in ("left", "right"):
        shin = _unit(pts[f"{s}_ankle"] - pts[f"{s}_knee"])
        pts[f"{s}_heel"] = pts[f"{s}_ankle"] + HEEL_OFFSET * shin
    return pts


@dataclass(frozen=True)
class Capsules:
    """The body proxy of a motion: capsule ``b`` at frame ``t`` spans ``start[t, b]`` - ``end[t,
    b]``."""

    names: tuple[str, ...]
    start: np.ndarray  # (T, B, 3) m, world
    end: np.ndarray  # (T, B, 3) m, world
    radius: np.ndarray  # (B,) m

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """``(T, N)`` signed distance of ``points`` ((N, 3) or (T, N, 3), m) to the body: < 0
        inside."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim == 2:
            pts = np.broadcast_to(pts, (self.start.shape[0],) + pts.shape)
        a, b = self.start[:, None], self.end[:, None]  # (T, 1, B, 3)
        ab = b - a
        ap = pts[:, :, None] - a  # (T, N, B, 3)
        denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-12)
        s = np.clip(np.sum(ap * ab, axis=-1) / denom, 0.0, 1.0)
        dist = np.linalg.norm(ap - s[..., None] * ab, axis=-1) - self.radius
        return dist.min(axis=-1)

    def lowest_z(self) -> np.ndarray:
        """``(T, B)`` lowest height of each capsule's surface, m."""
        return np.minimum(self.start[..., 2], self.end[..., 2]) - self.radius


def capsules(motion: HumanMotion, *, radius_scale: float = 1.0) -> Capsules:
    """The capsule proxy (:data:`BODY_CAPSULES`) of ``motion``, radii times ``radius_scale``.

    Raises:
        NameNotFound: the motion lacks a body part the proxy needs (all of BODY_PARTS are used).
        InvalidConfig: ``radius_scale`` is not > 0.
    """
    if not radius_scale > 0:
        raise InvalidConfig(f"radius_scale must be > 0, got {radius_scale}")
    pts = _body_points(motion)
    start = np.stack([pts[c.start] for c in BODY_CAPSULES], axis=1)
    end = np.stack([pts[c.end] for c in BODY_CAPSULES], axis=1)
    radius = radius_scale * np.array([c.radius for c in BODY_CAPSULES])
    return Capsules(SURFACE_BONES, start, end, radius)


def _pattern(length: float, radius: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points spread by area over a capsule along local +z: (segment fraction (n,), local
    dirs (n, 3)).

    A meridian runs from the start pole over the start cap (arc pi r / 2), the cylinder (length L)
    and the end
    cap; the area density along it is the circle radius there, so stratified samples of its
    inverse CDF, at
    golden-angle longitudes, spread the points evenly.
    """
    s_grid = np.linspace(0.0, np.pi * radius + length, 2001)
    cap = 0.5 * np.pi * radius
    ring = np.where(
        s_grid < cap,
        radius * np.sin(s_grid / max(radius, 1e-12)),
        np.where(
            s_grid > cap + length,
            radius * np.sin((np.pi * radius + length - s_grid) / max(radius, 1e-12)),
            radius,
        ),
    )
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (ring[1:] + ring[:-1]) * np.diff(s_grid))])
    s = np.interp((np.arange(n) + 0.5) / n * cdf[-1], cdf, s_grid)
    theta = np.arange(n) * np.pi * (3.0 - np.sqrt(5.0))
    frac = np.clip((s - cap) / max(length, 1e-12), 0.0, 1.0) if length > 0 else np.zeros(n)
    phi = np.where(
        s < cap, s / radius, np.where(s > cap + length, (s - length) / radius, 0.5 * np.pi)
    )
    dirs = np.stack(
        [np.sin(phi) * np.cos(theta), np.sin(phi) * np.sin(theta), -np.cos(phi)], axis=1
    )
    return frac, dirs


def _frames_along(axis: np.ndarray) -> np.ndarray:
    """``(T, 3, 3)`` rotations taking local +z to ``axis`` (T, 3), twisting minimally from the
    mean axis."""
    mean = axis.mean(axis=0)
    ref = mean / np.linalg.norm(mean) if np.linalg.norm(mean) > 1e-6 else axis[0]
    helper = np.array([1.0, 0.0, 0.0]) if abs(ref[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = _unit(np.cross(helper, ref))
    r0 = np.stack([e1, np.cross(ref, e1), ref], axis=1)  # columns: local x, y, z
    c = axis @ ref  # (T,)
    w = np.cross(ref, axis)
    wx = np.zeros((len(axis), 3, 3))
    wx[:, 0, 1], wx[:, 0, 2], wx[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    wx = wx - np.transpose(wx, (0, 2, 1))
    rot = np.eye(3) + wx + (wx @ wx) / np.maximum(1.0 + c, 1e-9)[:, None, None]
    flip = c < -1.0 + 1e-6  # opposite to the reference: half turn about local x
    if np.any(flip):
        rot[flip] = 2.0 * np.outer(e1, e1) - np.eye(3)
    return rot @ r0


def body_surface_points(
    motion: HumanMotion,
    frame: int | None = None,
    points_per_bone: int = 32,
    *,
    radius_scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points on the capsule proxy's surface with outward unit normals.

    Args:
        motion: a motion with every body part mapped.
        frame: one frame index, or ``None`` for all frames.
        points_per_bone: points on each capsule (spread by area, the same pattern every frame).
        radius_scale: factor on the capsule radii.

    Returns:
        ``points`` ``(T, N, 3)`` m world (``(N, 3)`` for one frame), ``normals`` the same shape,
        ``part_ids`` ``(N,)`` indices into :data:`SURFACE_BONES`, with ``N = points_per_bone * 24``.
        Points of one capsule may lie inside a neighbouring capsule where bones meet.
    """
    if points_per_bone < 1:
        raise InvalidConfig(f"points_per_bone must be >= 1, got {points_per_bone}")
    caps = capsules(motion, radius_scale=radius_scale)
    start, end = caps.start, caps.end
    if frame is not None:
        start, end = start[[frame]], end[[frame]]
    t = start.shape[0]
    points, normals, ids = [], [], []
    for b, radius in enumerate(caps.radius):
        seg = end[:, b] - start[:, b]  # (T, 3)
        length = np.linalg.norm(seg, axis=1)
        frac, dirs = _pattern(float(length.mean()), float(radius), points_per_bone)
        if length.max() < 1e-9:
            rot = np.broadcast_to(np.eye(3), (t, 3, 3))
        else:
            rot = _frames_along(_unit(np.where(length[:, None] > 1e-9, seg, seg.mean(0))))
        n_w = np.einsum("tab,nb->tna", rot, dirs)
        p_w = start[:, b, None] + frac[None, :, None] * seg[:, None] + radius * n_w
        points.append(p_w)
        normals.append(n_w)
        ids.append(np.full(points_per_bone, b))
    pts, nrm = np.concatenate(points, axis=1), np.concatenate(normals, axis=1)
    if frame is not None:
        pts, nrm = pts[0], nrm[0]
    return pts, nrm, np.concatenate(ids)


def standing_height(motion: HumanMotion) -> float:
    """Stature estimate, m: 95th percentile over frames of head-sphere top minus the lowest proxy
    point."""
    caps = capsules(motion)
    head = SURFACE_BONES.index("head")
    top = caps.end[:, head, 2] + caps.radius[head]
    return float(np.percentile(top - caps.lowest_z().min(axis=1), 95))
