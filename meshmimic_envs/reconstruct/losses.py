"""The energy terms of human-scene alignment and kinematic-consistency optimisation (torch,
float64).

Unknowns: a camera-frame translation ``tau_t`` (m) of the body in every valid frame and one scene
    scale ``s``
(metres per scene unit). The body's pose and shape are fixed: a camera-frame body point ``q`` of
frame ``t`` is the world point ``p = s c_t + R_t (q + tau_t)`` with ``cam_to_world_t = [R_t | c_t]``
in scene units. Scene points are ``s x`` for a scene point ``x`` in scene units.

Terms (each a mean of squared residuals over a scale, Huber ``rho_delta`` where stated; MeshMimic,
Sec. 3):

* ``L_align = mean_k c_k rho(|pi(K (J_k + tau)) - u_k| / sigma_px) + w_ch [Chamfer(body -> person) +
  Chamfer(person -> body)]``, the Chamfer parts ``mean rho(|q + tau - s x| / sigma_ch)`` over fixed
  nearest neighbour pairs between camera-facing body points and the person's depth points;
* ``L_contact = mean rho(max(0, n . (p - s x_contact) - g) / sigma_c)`` over contact pixel pairs
  (``n`` the scene's normal at the contact point; ``|p - s x_contact|`` where there is none), with a
  dead zone ``g`` of ``contact_gap_px`` pixel footprints (a contact pixel lies next to the body);
* ``L_pen = (1/V) sum_i rho(max(0, -(phi(p_i) + slack)) / sigma_p)`` with ``phi`` the scene's
  (T)SDF, over the body surface points within ``pen_active`` of the surface (the others have no
  gradient), per frame (``V`` frames);
* ``L_smooth = mean |a_t|^2 / sigma_a^2``, ``a_t`` the second divided difference of world joints
  (m/s^2, i.e. second differences times fps^2 at a constant rate; the true time steps across dropped
  frames);
* ``L_foot = mean rho(phi(p_foot) / sigma_f) + w_st mean rho(|v_xy| / sigma_v)`` over the lowest
  foot points of frames where that foot was within ``foot_snap_dist`` of the surface when the term
  was activated: snapped onto the surface, and (``v_xy`` the horizontal velocity of that same body
  point between two consecutive such frames, m/s) held in place while it stays there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

SdfFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def huber(x: torch.Tensor, delta: float) -> torch.Tensor:
    """``x^2`` below ``delta``, ``delta (2|x| - delta)`` above (so it equals the squared residual
    near 0)."""
    ax = x.abs()
    return torch.where(ax <= delta, x * x, delta * (2 * ax - delta))


def _robust_norm(v: torch.Tensor) -> torch.Tensor:
    return torch.sqrt((v * v).sum(-1) + 1e-12)


class _SdfQuery(torch.autograd.Function):
    """``phi(p)`` of a numpy SDF ``fn(points) -> (dist, grad)``, with its gradient in the backward
    pass."""

    @staticmethod
    def forward(ctx, points, fn):  # type: ignore[override]
        dist, grad = fn(points.detach().cpu().numpy().reshape(-1, 3))
        ctx.save_for_backward(
            torch.as_tensor(np.asarray(grad), dtype=points.dtype).reshape(points.shape)
        )
        return torch.as_tensor(np.asarray(dist), dtype=points.dtype).reshape(points.shape[:-1])

    @staticmethod
    def backward(ctx, g):  # type: ignore[override]
        (grad,) = ctx.saved_tensors
        return g[..., None] * grad, None


class GridSdf:
    """Trilinear lookup of a :class:`~meshmimic_envs.terrain.TSDF` in torch, differentiable in the
    points (``grid_sample``; the same interpolant as ``TSDF.query``, points outside the grid clamped
    onto it with zero gradient)."""

    def __init__(self, tsdf, dtype=torch.float64):
        self.values = torch.as_tensor(np.asarray(tsdf.values), dtype=dtype)[None, None]
        self.origin = torch.as_tensor(np.asarray(tsdf.origin), dtype=dtype)
        self.extent = torch.as_tensor(
            tsdf.voxel_size * (np.array(tsdf.shape) - 1.0), dtype=dtype
        ).clamp_min(1e-12)

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        """Signed distance ``(N,)`` at world points ``(N, 3)``, m."""
        # grid_sample's last coordinate indexes the first grid axis, so x, y, z go in reverse
        u = (2.0 * (points - self.origin) / self.extent - 1.0).flip(-1)
        out = torch.nn.functional.grid_sample(
            self.values.to(points.dtype),
            u.reshape(1, -1, 1, 1, 3),
            mode="bilinear",
            padding_mode="border",
            align_corners=True,
        )
        return out.reshape(points.shape[:-1])


def scaled_sdf(points: torch.Tensor, fn, s: torch.Tensor, s_ref: float) -> torch.Tensor:
    """Signed distance at world points (m) of a scene whose SDF was built at scale ``s_ref``.

    ``fn`` is a :class:`GridSdf` (torch) or a numpy ``fn(points) -> (dist, grad)``. Scaling the
    scene by ``s / s_ref`` about the origin scales distances alike:
    ``phi_s(p) = (s / s_ref) phi(p s_ref / s)``.
    """
    ratio = s / s_ref
    if isinstance(fn, GridSdf):
        return ratio * fn(points / ratio)
    return ratio * _SdfQuery.apply(points / ratio, fn)


@dataclass(eq=False)
class Problem:
    """The fixed data of the optimisation over the ``V`` valid frames (torch float64 tensors).

    Camera-frame body points are metres; scene points and camera positions are scene units.
    """

    intrinsics: torch.Tensor  # (3, 3)
    cam_rot: torch.Tensor  # (V, 3, 3)
    cam_pos: torch.Tensor  # (V, 3) units
    times: torch.Tensor  # (V,) s
    kp_cam: torch.Tensor  # (V, K, 3) m, body joints the keypoints detect
    kp_2d: torch.Tensor  # (V, K, 2) px
    kp_conf: torch.Tensor  # (V, K)
    smooth_cam: torch.Tensor  # (V, P, 3) m, joints whose world acceleration is penalised
    # Chamfer pairs, both directions: frame index, body point (m), person point (units), direction
    # 0/1
    ch_frame: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    ch_body: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64))
    ch_scene: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64))
    ch_dir: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    # contact pairs: frame index, body point (m, camera frame), scene point (units, world)
    ct_frame: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    ct_body: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64))
    ct_scene_w: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64))
    ct_gap: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.float64))
    ct_normal: torch.Tensor = field(  # scene's unit normal at the contact point, zero: none
        default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64)
    )
    # body points tested for penetration (those near the surface): frame index, body point (m,
    # camera frame)
    pen_frame: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    pen_body: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64))
    # active foot snapping points: frame index, body point (m, camera frame)
    ft_frame: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    ft_body: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64))
    # held feet: the same foot surface point in consecutive frames a and b (m, camera frames)
    fs_frame_a: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    fs_frame_b: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    fs_body_a: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64))
    fs_body_b: torch.Tensor = field(default_factory=lambda: torch.zeros(0, 3, dtype=torch.float64))
    sdf: SdfFn | None = None
    sdf_grid: GridSdf | None = None  # the same SDF in torch when it is a TSDF (faster)
    sdf_scale: float = 1.0


def to_world(
    q_cam: torch.Tensor,
    tau: torch.Tensor,
    s: torch.Tensor,
    cam_rot: torch.Tensor,
    cam_pos: torch.Tensor,
) -> torch.Tensor:
    """``s c + R (q + tau)``: world metres of camera-frame body points ``q_cam (V, N, 3)``."""
    return s * cam_pos[:, None] + torch.einsum("vij,vnj->vni", cam_rot, q_cam + tau[:, None])


def loss_align(tau: torch.Tensor, s: torch.Tensor, pb: Problem, cfg) -> torch.Tensor:
    """2D reprojection + symmetric Chamfer (see the module docstring)."""
    cam = pb.kp_cam + tau[:, None]
    uvw = cam @ pb.intrinsics.T
    uv = uvw[..., :2] / uvw[..., 2:3].clamp_min(1e-3)
    err = _robust_norm(uv - pb.kp_2d) / cfg.reproj_sigma_px
    reproj = (pb.kp_conf * huber(err, cfg.reproj_huber_px / cfg.reproj_sigma_px)).sum() / (
        pb.kp_conf.sum().clamp_min(1e-9)
    )
    total = reproj
    if len(pb.ch_frame) and cfg.chamfer_weight > 0:
        r = pb.ch_body + tau[pb.ch_frame] - s * pb.ch_scene
        e = huber(_robust_norm(r) / cfg.chamfer_sigma, cfg.chamfer_huber / cfg.chamfer_sigma)
        ch = 0.0
        for d in (0, 1):
            sel = pb.ch_dir == d
            if sel.any():
                ch = ch + e[sel].mean()
        total = total + cfg.chamfer_weight * ch
    return total


def loss_contact(tau: torch.Tensor, s: torch.Tensor, pb: Problem, cfg) -> torch.Tensor:
    """Contact pairs pulled together: ``mean rho(max(0, e - g) / sigma_c)`` with ``e = n . (p - s
    x)`` (the body point's height above the scene's tangent plane at the contact point, ``n`` the
    scene's normal there) where the pair has a normal, else ``e = |p - s x|``; ``p = s c + R (q +
    tau)``, ``g`` the pair's dead zone (``contact_gap_px`` pixel footprints at its depth).

    The contact pixel lies beside the body, on the surface behind or below it: pulling the body
    point onto it (point to point) drags the body into the scene, while the height above the
    tangent plane only removes floating.
    """
    if not len(pb.ct_frame):
        return tau.sum() * 0.0
    f = pb.ct_frame
    p = s * pb.cam_pos[f] + torch.einsum("nij,nj->ni", pb.cam_rot[f], pb.ct_body + tau[f])
    r = p - s * pb.ct_scene_w
    if len(pb.ct_normal) == len(f):
        has = (pb.ct_normal * pb.ct_normal).sum(-1) > 0.5
        e = torch.where(has, (r * pb.ct_normal).sum(-1), _robust_norm(r))
    else:
        e = _robust_norm(r)
    gap = torch.relu(e - pb.ct_gap)
    return huber(gap / cfg.contact_sigma, 3.0).mean()


def loss_pen(tau: torch.Tensor, s: torch.Tensor, pb: Problem, cfg) -> torch.Tensor:
    """TSDF penetration beyond the slack, Huber, summed over the points and averaged over the
    frames.

    Per frame rather than per point: only the few points that penetrate have a residual, and a
    mean over all the tested points (thousands near the surface) would dilute them to nothing.
    """
    if pb.sdf is None or not len(pb.pen_frame):
        return tau.sum() * 0.0
    f = pb.pen_frame
    p = s * pb.cam_pos[f] + torch.einsum("nij,nj->ni", pb.cam_rot[f], pb.pen_body + tau[f])
    phi = scaled_sdf(p, pb.sdf_grid or pb.sdf, s, pb.sdf_scale)
    depth = torch.relu(-(phi + cfg.pen_slack)) / cfg.pen_sigma
    rho = huber(depth, cfg.pen_huber / cfg.pen_sigma)
    if cfg.pen_saturation is not None:
        # redescending (Geman-McClure on the Huber value): a point deeper than pen_saturation
        # stops pushing. Only translations are unknown, so such a point is a pose or scene error
        # (the mocap's own foot 10 cm inside a box; a box completed too far) that moving the whole
        # body cannot fix: pushing it out moved the body 10 cm off the camera's evidence.
        c2 = (cfg.pen_saturation / cfg.pen_sigma) ** 2
        rho = rho * c2 / (c2 + rho)
    return rho.sum() / tau.shape[0]


def loss_smooth(tau: torch.Tensor, s: torch.Tensor, pb: Problem, cfg) -> torch.Tensor:
    """Mean squared world-joint acceleration (second divided differences, m/s^2) over sigma_a^2."""
    if tau.shape[0] < 3:
        return tau.sum() * 0.0
    p = to_world(pb.smooth_cam, tau, s, pb.cam_rot, pb.cam_pos)  # (V, P, 3)
    t = pb.times
    v = (p[1:] - p[:-1]) / (t[1:] - t[:-1])[:, None, None]
    a = 2 * (v[1:] - v[:-1]) / (t[2:] - t[:-2])[:, None, None]
    return ((a / cfg.smooth_sigma) ** 2).sum(-1).mean()


def loss_foot(tau: torch.Tensor, s: torch.Tensor, pb: Problem, cfg) -> torch.Tensor:
    """Active feet snapped onto the surface and held in place: ``mean rho(phi(p_foot) / sigma_f) +
    w_st mean rho(|v_xy| / sigma_v)`` (see the module docstring)."""
    total = tau.sum() * 0.0
    if pb.sdf is not None and len(pb.ft_frame):
        f = pb.ft_frame
        p = s * pb.cam_pos[f] + torch.einsum("nij,nj->ni", pb.cam_rot[f], pb.ft_body + tau[f])
        phi = scaled_sdf(p, pb.sdf_grid or pb.sdf, s, pb.sdf_scale)
        total = total + huber(phi / cfg.foot_sigma, 3.0).mean()
    if len(pb.fs_frame_a) and cfg.foot_stick_weight > 0:
        a, b = pb.fs_frame_a, pb.fs_frame_b
        pa = s * pb.cam_pos[a] + torch.einsum("nij,nj->ni", pb.cam_rot[a], pb.fs_body_a + tau[a])
        pb_ = s * pb.cam_pos[b] + torch.einsum("nij,nj->ni", pb.cam_rot[b], pb.fs_body_b + tau[b])
        speed = _robust_norm((pb_ - pa)[:, :2]) / (pb.times[b] - pb.times[a])
        total = total + cfg.foot_stick_weight * huber(speed / cfg.foot_stick_sigma, 3.0).mean()
    return total


LOSSES = {
    "align": loss_align,
    "contact": loss_contact,
    "pen": loss_pen,
    "smooth": loss_smooth,
    "foot": loss_foot,
}
"""Loss term name -> function ``(tau (V, 3), s (), problem, cfg) -> scalar``."""

WEIGHTS = {"align": "l_a", "contact": "l_c", "pen": "l_p", "smooth": "l_s", "foot": "l_f"}
"""Loss term name -> its weight's field in :class:`ReconstructCfg`."""


def total_loss(
    tau: torch.Tensor, s: torch.Tensor, pb: Problem, cfg, terms=None
) -> tuple[torch.Tensor, dict]:
    """``sum_k l_k L_k`` over ``terms`` (default: all with a positive weight) and the unweighted
    terms."""
    parts, total = {}, tau.sum() * 0.0
    for name, fn in LOSSES.items():
        w = getattr(cfg, WEIGHTS[name])
        if (terms is not None and name not in terms) or w <= 0:
            continue
        val = fn(tau, s, pb, cfg)
        parts[name] = val
        total = total + w * val
    return total, parts
