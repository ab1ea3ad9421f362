"""The terrain of a monocular capture from the fitted primitives: ground prior and box completion
(:func:`complete_terrain`; the stage that fits and completes it: :mod:`.terrain_stage`).

:func:`meshmimic_envs.terrain.fit_terrain` sees one camera's partial, noisy view. Per-frame camera
jitter of a few tenths of a degree tilts each frame's cloud by centimetres at the range of the
floor, so the floor arrives as a band of several centimetres, which the fit may split into a ground
plane and thin "boxes" lying on it; a top seen at a grazing angle is sparse towards its far edge,
so a box comes out shallower than it is. The capture's world frame has its ground at ``z = 0``
(docs/capture.md), which fixes both:

1. **ground**: the ground plane is ``z = 0``; boxes whose top lies less than ``min_top`` above it
   are pieces of the floor and are dropped;
2. **extrusion**: every box stands on the ground (its bottom moved to ``z = 0``);
3. **duplicates**: two boxes whose footprints overlap by more than half of the smaller one's and
   whose tops differ by less than ``merge_dz`` are one box split into two layers by the noise; the
   taller is kept;
4. **extent**: each side of a box that faces away from the camera moves outwards to the
   ``extent_quantile`` quantile of its top points (within ``top_tol`` of its top height, normal
   within 30 deg of vertical, inside its footprint grown by ``search``) along that axis, when the
   fit's edge lies inside it, and then by the length that the pixel rows lost at its depth edge
   span on the top. The fit's half-density edge assumes a uniform point density over the top; a
   grazing view thins it towards the far edge, and at ten degrees one pixel row covers ten
   centimetres of the top, so the rows dropped with the depth edge (the far edge's flying pixels)
   cut the box short. Sides never move inwards; sides facing the camera keep the fit's (wall)
   edge;
5. **walls**: a fitted vertical plane is a box's face. Its upper edge (its points within
   ``wall_upper_band`` of its top) spans the box's top along it: a box with a side on that plane
   and its top at that height extends along the wall to the span's ends (a box cut in two where
   the person stood in front of it, or whose top was seen only in part), and a wall that no box
   explains (a top too high to be seen from the camera, or hidden) becomes a box behind it (away
   from the camera): up to a perpendicular wall of the same height that meets it, else to the
   support points at that height behind it, else ``wall_depth``, and never past a seen point
   below its top (a seen floor point behind the wall is free space). Its top is the wall's top
   edge (all but ``wall_top_outliers`` of its points below it) raised by the pixel row the
   depth-edge filter drops there, and never more than ``support_inside`` above the feet at rest
   on it. The longest walls are taken first;
6. **support**: the reconstructed person's feet at rest (``support`` points) above every solid by
   more than ``support_gap`` stand on a part of a top that was not seen: a box whose top is at
   their height and near them extends over them. They make no box of their own: a foot at rest
   in the air is more often one pressed against a wall, or a reconstruction error, than a top
   that neither the camera nor a wall showed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from meshmimic_envs.terrain import Box, Terrain


@dataclass(kw_only=True)
class SceneCfg:
    """Settings of :func:`complete_terrain`."""

    min_top: float = 0.08
    """Boxes whose top is lower than this above the ground are floor, m."""
    merge_dz: float = 0.12
    """Overlapping boxes whose tops differ by less than this are one box, m."""
    top_tol: float = 0.06
    """Points within this of a box's top height (and with a near-vertical normal) are its top, m."""
    search: float = 0.3
    """A box's top points are sought inside its footprint grown by this, m."""
    extent_quantile: float = 0.02
    """Quantile of the top points' coordinates that each side reaches (and the opposite one at
    ``1 - extent_quantile``)."""
    max_far_growth: float = 0.25
    """Most a far side moves for the pixel rows lost at its depth edge, m."""
    min_top_points: int = 30
    """Fewer top points than this leave a box's sides as fitted."""
    wall_tol: float = 0.05
    """Cloud points within this of a fitted wall's plane (normal within 30 deg of it) are the
    wall's points, m."""
    wall_box_tol: float = 0.12
    """A box side within this of a wall's plane (parallel within 10 deg) is that wall's solid, m."""
    wall_upper_band: float = 0.15
    """A wall's points within this below its top height are its upper edge (its span at the top),
    m."""
    wall_min_points: int = 60
    """Fewer points than this leave a wall out of the completion."""
    wall_min_span: float = 0.15
    """A wall whose upper edge is shorter than this is left out of the completion, m."""
    wall_top_outliers: float = 0.005
    """Share of a wall's points (at least 2) allowed above its top edge (stray pixels)."""
    wall_depth: float = 0.4
    """Depth behind a wall of a box made from that wall alone (no perpendicular wall, no support,
    no seen point behind it), m."""
    support_gap: float = 0.05
    """A support point (a foot at rest) farther than this above every solid and the ground is
    evidence of an unseen top, m."""
    support_min_frames: int = 6
    """Fewest support points at one height (within ``top_tol``) that make or extend a top."""
    support_reach: float = 0.3
    """Support points within this of each other across (and ``top_tol`` in height) are one
    foothold, m."""
    support_inside: float = 0.02
    """A box made from a wall whose top lies more than this above the median of the feet at rest
    on it comes down to that median (the feet bound an unseen top from above), m."""
    support_margin: float = 0.1
    """A top made or extended from support points reaches this beyond them (half a foot), m."""


def _footprint_overlap(a: Box, b: Box, samples: int = 24) -> float:
    """Fraction of ``a``'s footprint inside ``b``'s (on a ``samples x samples`` grid)."""
    g = (np.arange(samples) + 0.5) / samples * 2 - 1
    u, v = np.meshgrid(g * a.half_extents[0], g * a.half_extents[1])
    ca, sa = math.cos(a.yaw), math.sin(a.yaw)
    x = a.center[0] + ca * u - sa * v
    y = a.center[1] + sa * u + ca * v
    cb, sb = math.cos(b.yaw), math.sin(b.yaw)
    dx, dy = x - b.center[0], y - b.center[1]
    lu, lv = cb * dx + sb * dy, -sb * dx + cb * dy
    inside = (np.abs(lu) <= b.half_extents[0]) & (np.abs(lv) <= b.half_extents[1])
    return float(inside.mean())


def _top(box: Box) -> float:
    return float(box.center[2] + box.half_extents[2])


def _area(box: Box) -> float:
    return 4.0 * box.half_extents[0] * box.half_extents[1]


def _widened(
    box: Box,
    points: np.ndarray,
    normals: np.ndarray,
    cfg: SceneCfg,
    viewpoint: np.ndarray | None,
    pixel_angle: float,
    lost_px: float,
) -> Box:
    """``box`` with each side facing away from ``viewpoint`` (every side without one) moved out to
    the quantile of its top points (step 4)."""
    top = _top(box)
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    d = points[:, :2] - np.asarray(box.center[:2])
    local = np.c_[c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]]
    half = np.asarray(box.half_extents[:2], float)
    on_top = (
        (np.abs(points[:, 2] - top) < cfg.top_tol)
        & (np.abs(normals[:, 2]) > math.cos(math.radians(30.0)))
        & np.all(np.abs(local) <= half + cfg.search, axis=1)
    )
    if on_top.sum() < cfg.min_top_points:
        return box
    q = cfg.extent_quantile
    lo = np.minimum(-half, np.quantile(local[on_top], q, axis=0))
    hi = np.maximum(half, np.quantile(local[on_top], 1 - q, axis=0))
    if viewpoint is not None:  # a side facing the camera is seen (its wall fixed it): keep it
        dv = np.asarray(viewpoint[:2], float) - np.asarray(box.center[:2])
        toward = np.array([c * dv[0] + s * dv[1], -s * dv[0] + c * dv[1]])  # box frame
        lo = np.where(toward < -half, -half, lo)
        hi = np.where(toward > half, half, hi)
        if lost_px > 0 and viewpoint[2] > top:
            # the far edge's last pixel rows fall on the depth edge and are dropped; at a grazing
            # angle one row spans (distance / focal) / sin(elevation) of the top
            dist = math.hypot(float(np.linalg.norm(dv)), float(viewpoint[2] - top))
            row = lost_px * pixel_angle * dist * dist / float(viewpoint[2] - top)
            ray = -toward / max(float(np.linalg.norm(toward)), 1e-9)  # away from the camera
            grow = np.minimum(row * np.abs(ray), cfg.max_far_growth)
            lo = np.where(toward > half, lo - grow, lo)
            hi = np.where(toward < -half, hi + grow, hi)
    mid = (lo + hi) / 2
    centre = np.asarray(box.center[:2]) + np.array(
        [c * mid[0] - s * mid[1], s * mid[0] + c * mid[1]]
    )
    return replace(
        box,
        center=(float(centre[0]), float(centre[1]), box.center[2]),
        half_extents=(float((hi - lo)[0] / 2), float((hi - lo)[1] / 2), box.half_extents[2]),
    )


def _deduplicated(boxes: list[Box], cfg: SceneCfg, *, larger: bool = False) -> list[Box]:
    """Step 3: of two boxes whose footprints overlap by more than half of the smaller one's and
    whose tops differ by less than ``merge_dz``, the taller (tallest first; ``larger``: the one
    with the larger footprint, after steps 5-6, where a sliver made from a stray wall must not
    replace the box its wall belongs to)."""
    kept: list[Box] = []
    for b in sorted(boxes, key=lambda b: -_area(b) if larger else -_top(b)):
        duplicate = any(
            _top(k) - _top(b) < cfg.merge_dz
            and _footprint_overlap(*sorted((b, k), key=_area)) > 0.5
            for k in kept
        )
        if not duplicate:
            kept.append(b)
    return kept


def _side_frame(box: Box) -> tuple[np.ndarray, np.ndarray]:
    """The box's local x and y axes in the world xy plane (rows)."""
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    return np.array([c, s]), np.array([-s, c])


def _box_from_bounds(
    axis: np.ndarray, lo: np.ndarray, hi: np.ndarray, origin: np.ndarray, top: float
) -> Box:
    """A box standing on the ground with local x along ``axis`` (2,), spanning ``lo..hi`` (2,) in
    the local coordinates about ``origin`` (2,), up to ``top``."""
    ax = axis / np.linalg.norm(axis)
    ay = np.array([-ax[1], ax[0]])
    mid = origin + ax * (lo[0] + hi[0]) / 2 + ay * (lo[1] + hi[1]) / 2
    return Box(
        center=(float(mid[0]), float(mid[1]), top / 2),
        half_extents=(float(hi[0] - lo[0]) / 2, float(hi[1] - lo[1]) / 2, top / 2),
        yaw=math.atan2(ax[1], ax[0]),
    )


def _box_local(box: Box) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(axes (2, 2), origin (2,), lo (2,), hi (2,))`` of a box's footprint."""
    ax, ay = _side_frame(box)
    half = np.asarray(box.half_extents[:2], float)
    return np.stack([ax, ay]), np.asarray(box.center[:2], float), -half, half


def _from_local(axes: np.ndarray, origin: np.ndarray, lo, hi, top: float) -> Box:
    return _box_from_bounds(axes[0], np.asarray(lo), np.asarray(hi), origin, top)


@dataclass
class _Wall:
    normal: np.ndarray  # (2,) horizontal unit normal, towards the camera
    offset: float  # normal . xy on the plane, m
    along: np.ndarray  # (2,) unit axis along the wall
    lo: float  # span of the upper edge along ``along``, m
    hi: float
    top: float  # top height, m


def _walls(
    terrain: Terrain,
    points: np.ndarray,
    normals: np.ndarray,
    cfg: SceneCfg,
    viewpoint: np.ndarray | None,
) -> list[_Wall]:
    """The fitted vertical planes, each with its top height and the span of its upper edge."""
    out = []
    for poly in terrain.planes:
        n = np.asarray(poly.normal, float)
        if abs(n[2]) > math.sin(math.radians(12.0)):
            continue
        nh = n[:2] / np.linalg.norm(n[:2])
        along = np.array([-nh[1], nh[0]])
        v = np.asarray(poly.vertices, float)
        d = float(np.median(v[:, :2] @ nh))
        a_v = v[:, :2] @ along
        on = (
            (np.abs(points[:, :2] @ nh - d) < cfg.wall_tol)
            & (np.abs(normals[:, :2] @ nh) > math.cos(math.radians(30.0)))
            & (points[:, :2] @ along > a_v.min() - cfg.wall_tol)
            & (points[:, :2] @ along < a_v.max() + cfg.wall_tol)
            & (points[:, 2] > v[:, 2].min() - cfg.wall_tol)
        )
        if on.sum() < cfg.wall_min_points:
            continue
        wp = points[on]
        # its top edge: the height that all but a few of its points (stray pixels) stay below. (The
        # 98 % quantile, before: a wall's points spread over its whole height, so that quantile
        # lies 2 % of the height below its top, 2.3 cm for a 1.14 m box; issue 20, t23.)
        zs = np.sort(wp[:, 2])
        top = float(zs[-1 - min(len(zs) - 1, max(2, int(cfg.wall_top_outliers * len(zs))))])
        if top < cfg.min_top:
            continue
        upper = wp[wp[:, 2] > top - cfg.wall_upper_band]
        if len(upper) < 5:
            continue
        lo, hi = np.quantile(upper[:, :2] @ along, [0.01, 0.99])
        if hi - lo < cfg.wall_min_span:
            continue
        if viewpoint is not None and np.asarray(viewpoint[:2]) @ nh < d:
            nh, d, along, lo, hi = -nh, -d, -along, -hi, -lo  # the normal faces the camera
        out.append(_Wall(nh, d, along, float(lo), float(hi), top))
    return out


def _wall_side(box: Box, wall: _Wall, cfg: SceneCfg) -> int | None:
    """The index (0: local x, 1: local y) of the box axis whose side lies on ``wall``, or None."""
    axes, origin, lo, hi = _box_local(box)
    for k in range(2):
        cos = float(axes[k] @ wall.normal)
        if abs(cos) < math.cos(math.radians(10.0)):
            continue
        # the box's side facing the wall's normal direction
        side = origin @ wall.normal + (hi[k] if cos > 0 else -lo[k]) * abs(cos)
        if abs(side - wall.offset) < cfg.wall_box_tol:
            return k
    return None


def _wall_box(
    wall: _Wall,
    walls: list[_Wall],
    points: np.ndarray,
    normals: np.ndarray,
    support: np.ndarray,
    cfg: SceneCfg,
    lost_row: float = 0.0,
) -> Box:
    """A box behind a wall that no box explains (step 5); its top is the wall's top edge raised
    by ``lost_row`` (m: the pixel row at the edge, which the depth-edge filter drops where the top
    behind the edge is not seen)."""
    lo, hi = wall.lo, wall.hi
    inward = -wall.normal  # away from the camera
    depth = None
    for other in walls:  # a perpendicular wall of the same height at one end
        if other is wall or abs(other.top - wall.top) > cfg.merge_dz:
            continue
        if abs(other.normal @ wall.along) < math.cos(math.radians(10.0)):
            continue
        pos = other.offset / float(other.normal @ wall.along)  # its plane along ``along``
        if min(abs(pos - lo), abs(pos - hi)) > cfg.wall_box_tol:
            continue
        # its span, measured from the wall's plane into the solid
        sign = float(np.sign(other.along @ inward))
        ends = sign * np.array([other.lo, other.hi]) + wall.offset
        reach = float(ends.max())
        if reach > cfg.wall_box_tol:
            depth = max(depth or 0.0, reach)
            if abs(pos - lo) < abs(pos - hi):
                lo = pos
            else:
                hi = pos
    rel = points[:, :2] @ inward + wall.offset  # distance behind the wall's plane
    at = points[:, :2] @ wall.along
    if depth is None and len(support):
        s_rel = support[:, :2] @ inward + wall.offset
        s_at = support[:, :2] @ wall.along
        near = (
            (np.abs(support[:, 2] - wall.top) < cfg.top_tol)
            & (s_rel > 0)
            & (s_rel < 1.5)
            & (s_at > lo - cfg.search)
            & (s_at < hi + cfg.search)
        )
        if near.sum() >= cfg.support_min_frames:
            depth = float(s_rel[near].max()) + cfg.support_margin
    depth = cfg.wall_depth if depth is None else depth
    # a seen floor point behind the wall is free space: the box ends before it (floor points
    # only: flying pixels around the person standing in front of or on the box have random
    # normals and lie anywhere)
    floor = (np.abs(points[:, 2]) < cfg.top_tol) & (normals[:, 2] > math.cos(math.radians(30.0)))
    seen = (rel > cfg.wall_box_tol) & (at > lo) & (at < hi) & floor
    if seen.sum() >= 3:
        depth = max(cfg.wall_box_tol, min(depth, float(np.sort(rel[seen])[2])))
    top = wall.top + lost_row
    if len(support):
        # feet at rest on the box bound its unseen top from above: a wall's edge read too high
        # (stray pixels above it at high noise, t16: 5 cm) would hold them inside the solid
        s_rel = support[:, :2] @ inward + wall.offset
        s_at = support[:, :2] @ wall.along
        on = (
            (s_rel > 0)
            & (s_rel < depth)
            & (s_at > lo)
            & (s_at < hi)
            & (np.abs(support[:, 2] - top) < cfg.merge_dz)
        )
        if on.sum() >= cfg.support_min_frames:
            rest = float(np.median(support[on, 2]))
            if rest < top - cfg.support_inside:
                top = rest
    return _box_from_bounds(
        wall.along, np.array([lo, 0.0]), np.array([hi, depth]), wall.normal * wall.offset, top
    )


def _complete_walls(
    boxes: list[Box],
    walls: list[_Wall],
    points: np.ndarray,
    normals: np.ndarray,
    support: np.ndarray,
    cfg: SceneCfg,
    viewpoint: np.ndarray | None = None,
    row_px: float = 0.0,
) -> tuple[list[Box], int, int]:
    """Step 5: boxes extended along their walls, and boxes made from unexplained walls (their top
    raised by ``row_px`` pixel angles at the wall's distance from ``viewpoint``: the lost row)."""
    extended = made = 0
    # the longest upper edges first (the best seen faces): ordered by height, a short stray plane
    # a centimetre taller than the true face made its box first and explained the face (t09)
    for wall in sorted(walls, key=lambda w: -(w.hi - w.lo)):
        explained = False
        for i, box in enumerate(boxes):
            k = _wall_side(box, wall, cfg)
            if k is None or _top(box) < wall.top - cfg.merge_dz:
                continue
            explained = True
            if abs(_top(box) - wall.top) > cfg.merge_dz:
                continue  # a taller box whose wall's upper part was not seen: keep it
            axes, origin, lo, hi = _box_local(box)
            j = 1 - k  # the box axis along the wall
            sign = float(np.sign(axes[j] @ wall.along))
            a_lo, a_hi = sorted(sign * np.array([wall.lo, wall.hi]) - float(origin @ axes[j]))
            new_lo, new_hi = lo.copy(), hi.copy()
            new_lo[j], new_hi[j] = min(lo[j], a_lo), max(hi[j], a_hi)
            if new_lo[j] < lo[j] - 1e-6 or new_hi[j] > hi[j] + 1e-6:
                boxes[i] = _from_local(axes, origin, new_lo, new_hi, _top(box))
                extended += 1
        if not explained:
            row = 0.0
            if viewpoint is not None and row_px > 0:
                dist = math.hypot(
                    float(np.asarray(viewpoint[:2]) @ wall.normal - wall.offset),
                    float(viewpoint[2] - wall.top),
                )
                row = row_px * dist
            boxes.append(_wall_box(wall, walls, points, normals, support, cfg, row))
            made += 1
    return boxes, extended, made


def _complete_support(
    boxes: list[Box], support: np.ndarray, cfg: SceneCfg
) -> tuple[list[Box], int]:
    """Step 6: support points above every solid by more than ``support_gap`` extend a box whose
    top is at their height near them."""
    extended = 0
    if len(support) < cfg.support_min_frames:
        return boxes, extended
    ter = Terrain(name="partial", boxes=tuple(boxes), ground=True)
    phi = ter.sdf(support)[0]
    free = support[(phi > cfg.support_gap) & (support[:, 2] >= cfg.min_top)]
    while len(free) >= cfg.support_min_frames:
        # the densest foothold: points within top_tol in height and support_reach across
        close = (np.abs(free[:, 2][:, None] - free[:, 2][None]) < cfg.top_tol) & (
            np.linalg.norm(free[:, None, :2] - free[None, :, :2], axis=-1) < cfg.support_reach
        )
        counts = close.sum(1)
        k = int(np.argmax(counts))
        if counts[k] < cfg.support_min_frames:
            break
        group = close[k]
        pts = free[group]
        free = free[~group]
        top = float(np.median(pts[:, 2]))
        best = None
        for i, box in enumerate(boxes):
            axes, origin, lo, hi = _box_local(box)
            loc = (pts[:, :2] - origin) @ axes.T
            out = np.maximum(0, np.maximum(lo - loc, loc - hi)).max()
            if abs(_top(box) - top) < cfg.merge_dz and out < cfg.search:
                best = i
                break
        if best is not None:
            axes, origin, lo, hi = _box_local(boxes[best])
            loc = (pts[:, :2] - origin) @ axes.T
            new_lo = np.minimum(lo, loc.min(0) - cfg.support_margin)
            new_hi = np.maximum(hi, loc.max(0) + cfg.support_margin)
            boxes[best] = _from_local(axes, origin, new_lo, new_hi, _top(boxes[best]))
            extended += 1
    return boxes, extended


def complete_terrain(
    terrain: Terrain,
    points: np.ndarray,
    normals: np.ndarray,
    cfg: SceneCfg | None = None,
    *,
    viewpoint: np.ndarray | None = None,
    pixel_angle: float = 0.0,
    lost_px: float = 0.0,
    support: np.ndarray | None = None,
    walls: bool = False,
) -> Terrain:
    """The fitted ``terrain`` with the ground at ``z = 0`` and its boxes completed (see the module
    docstring); ``points (N, 3)`` and ``normals (N, 3)`` are the cloud it was fitted to, m.

    With ``viewpoint`` (3,) (the mean camera position, m) only the sides that the camera sees from
    behind move (a side the camera faces was seen with its wall); without it, every side may.
    ``pixel_angle`` (rad, 1 / focal length in pixels) and ``lost_px`` (pixel rows the cloud lost
    at a depth edge) move each far side out by the length those rows span on the top. ``walls``
    turns on step 5 (the fitted vertical planes in ``terrain.planes``); ``support`` (M, 3), the
    reconstructed person's feet at rest (m), turns on step 6."""
    cfg = cfg or SceneCfg()
    kept = _deduplicated([b for b in terrain.boxes if _top(b) >= cfg.min_top], cfg)
    out = []
    for b in kept:
        b = _widened(b, points, normals, cfg, viewpoint, pixel_angle, lost_px)
        top = _top(b)
        out.append(
            replace(
                b,
                center=(b.center[0], b.center[1], top / 2),
                half_extents=(b.half_extents[0], b.half_extents[1], top / 2),
            )
        )
    meshes = tuple(
        m for m in terrain.meshes if float(np.asarray(m.vertices)[:, 2].max()) >= cfg.min_top
    )
    completed = {
        "boxes_fitted": len(terrain.boxes),
        "boxes_kept": len(out),
        "meshes_dropped": len(terrain.meshes) - len(meshes),
    }
    support = np.zeros((0, 3)) if support is None else np.asarray(support, float).reshape(-1, 3)
    if walls:
        found = _walls(terrain, points, normals, cfg, viewpoint)
        out, n_ext, n_made = _complete_walls(
            out, found, points, normals, support, cfg, viewpoint, lost_px * pixel_angle
        )
        completed.update(walls=len(found), wall_extended=n_ext, wall_boxes=n_made)
    if len(support):
        out, n_ext = _complete_support(out, support, cfg)
        completed.update(support_points=len(support), support_extended=n_ext)
    if walls or len(support):
        out = _deduplicated(out, cfg, larger=True)
    return replace(
        terrain,
        boxes=tuple(out),
        ground=True,
        meshes=meshes,
        metadata={**terrain.metadata, "completed": completed},
    )
