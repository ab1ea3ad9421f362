"""``ReconstructCfg``: weights and scales of the alignment and kinematic-consistency energies.

Every loss term is a mean of squared (Huber) residuals divided by a scale of its own unit (pixels,
metres, m/s^2), so the terms are dimensionless and the weights ``l_*`` compare them directly:

``L = l_a L_align + l_c L_contact + l_p L_pen + l_s L_smooth + l_f L_foot``
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from meshmimic_envs.errors import InvalidConfig


@dataclass(kw_only=True)
class ReconstructCfg:
    """Configuration of :func:`meshmimic_envs.reconstruct.reconstruct`."""

    l_a: float = 1.0
    """Weight of L_align (2D reprojection + symmetric Chamfer to the person's depth points),
    dimensionless."""
    l_c: float = 0.5
    """Weight of L_contact (body points pulled to the scene's contact pixels), dimensionless."""
    l_p: float = 3.0
    """Weight of L_pen (TSDF penetration beyond the slack, Huber), dimensionless (1 before issue
    20's fourth session: a foot 1 cm into a top cost a 25th of moving that one frame 1 cm
    against L_smooth, so the per-frame jitter left at high noise took contact frames in)."""
    l_s: float = 1.0
    """Weight of L_smooth (second differences of world joints times fps^2), dimensionless."""
    l_f: float = 0.5
    """Weight of L_foot (snapping of feet that are already near the surface), dimensionless."""

    reproj_sigma_px: float = 4.0
    """Scale of the 2D reprojection residual, pixels."""
    reproj_huber_px: float = 10.0
    """Huber threshold of the reprojection residual, pixels."""
    chamfer_weight: float = 1.0
    """Weight of the Chamfer part of L_align relative to the reprojection part, dimensionless."""
    chamfer_sigma: float = 0.02
    """Scale of the Chamfer residual, m."""
    chamfer_huber: float = 0.05
    """Huber threshold of the Chamfer residual, m."""
    chamfer_max_dist: float = 0.3
    """Correspondences farther than this are dropped (flying pixels, occluders), m."""
    facing_angle_deg: float = 50.0
    """A body point is camera-facing when its normal is within this angle of the direction to the
    camera, deg."""
    init_pose: str = "keypoints"
    """Initial scale and translations of the alignment: 'keypoints' (per-frame translation from
    the keypoints by Gauss-Newton PnP in the frames with 6 or more of them, the scale from the
    depth of the body points that land on person pixels, each frame moved along its ray onto its
    pixels' depth, the other frames interpolated in world: robust to occluders and to the error
    along the ray; docs/reconstruct.md) or 'depth_ratio' (median over frames of the median depth of
    all facing body points over the median person depth; tau 0: before issue 20)."""
    visibility: bool = True
    """Keep only the body points the camera sees (``align.visible_points``): a z-buffer of the
    body's own points drops those behind another limb, and at the initial pose those behind the
    scene or an occluder; the depth comparisons of the initial pose and the Chamfer terms then
    pair only points that have a pixel (False: every facing point, as before issue 20)."""
    align_outer_iters: int = 0
    """Alternations of Chamfer correspondence search and L-BFGS in the alignment stage (0: none,
    the refinement's L_align aligns with the world terms beside it; from the keypoint initial pose
    the separate stage made the worst cases worse: t10 W-MPJPE 25 -> 45 mm, the scale off by 2 %;
    4 before issue 20, from the depth-ratio pose)."""
    lbfgs_iters: int = 25
    """L-BFGS iterations per alternation."""
    refine_outer_iters: int = 2
    """Alternations in the kinematic-consistency stage (Chamfer correspondences and activations
    refreshed)."""
    contact_pass_iters: int = 25
    """L-BFGS iterations of the contact-consistent pass after the refinement (0: none; issue 20):
    the same energy, the scale held, L_pen and L_foot on the SDF of the whole output terrain
    (the solids the wall and support steps inferred included), so that the body does not pass
    through the terrain it is returned with."""
    contact_conflict: float | None = 0.03
    """In the contact-consistent pass, body points other than the feet that are deeper than this
    in the terrain when the pass starts stay out of L_pen: the pose is fixed, so such a point is a
    conflict between the pose and a guessed solid (the mocap's own thigh inside its box, t08)
    that moving the whole body does not resolve; the feet are always pushed onto the terrain they
    stand on. None: every point, m."""

    contact_band_px: int = 2
    """Half width of the morphological band around the person mask, pixels."""
    depth_edge_rel: float = 0.08
    """A depth edge: the 3x3 depth range exceeds this fraction of the depth (relative)."""
    edge_exclusion_px: int = 1
    """Dilation of the depth edges that are excluded from contact pixels, pixels."""
    contact_max_dist: float = 0.06
    """A contact pixel pairs with the nearest body point within this distance after alignment, m."""
    contact_gap_px: float = 1.0
    """Dead zone of the contact residual in pixel footprints at the pair's depth (a contact pixel
    lies about one footprint off the body even at the truth), pixels."""
    contact_plane: bool = True
    """L_contact measures the body point's height above the scene's tangent plane at the contact
    point (the fitted scene's normal there) instead of the distance to the point."""
    contact_sigma: float = 0.02
    """Scale of the contact residual, m."""
    contact_per_frame: int = 20
    """Most contact pairs kept per frame."""

    pen_slack: float = 0.0
    """Penetration allowed before L_pen acts, m (0.01 before issue 20: with the per-frame world
    error of 1-2 cm at medium and high noise, a centimetre allowed was a centimetre crossed)."""
    pen_sigma: float = 0.01
    """Scale of the penetration residual, m."""
    pen_huber: float = 0.05
    """Huber threshold of the penetration residual, m."""
    pen_saturation: float | None = None
    """Penetrations deeper than about this stop pushing (a redescending loss on top of the Huber:
    the body's pose is fixed, so a point this deep is a pose or scene error that moving the whole
    body cannot fix); None: Huber only (the default, which the canonical scene CB1 was built
    with; the sweep uses 0.05), m."""
    pen_points: int = 400
    """Body surface points per frame tested for penetration (subsampled evenly)."""
    pen_active: float = 0.08
    """Only points within this distance of the surface at the last refresh enter L_pen (kept below
    the TSDF truncation, where every farther point reads the same value), m."""
    pen_sdf: str = "tsdf"
    """SDF of L_pen and L_foot: 'tsdf' (TSDF grid of the fitted primitives and ground),
    'tsdf_points' (TSDF of the background cloud itself; slow) or 'terrain' (the fitted primitives'
    exact SDF)."""
    tsdf_voxel: float = 0.05
    """TSDF voxel size, m."""
    tsdf_truncation: float = 0.12
    """TSDF truncation distance, m."""

    smooth_sigma: float = 2.0
    """Scale of the world-joint acceleration residual, m/s^2."""

    foot_snap_dist: float = 0.04
    """A foot is snapped only where its lowest point is within this distance of the surface, m."""
    foot_sigma: float = 0.02
    """Scale of the foot snapping residual, m."""
    foot_stick_weight: float = 1.0
    """Weight of the holding part of L_foot (horizontal speed of a snapped foot point between
    consecutive snapped frames) relative to its snapping part, dimensionless."""
    foot_stick_sigma: float = 0.1
    """Scale of the held foot's horizontal speed, m/s."""

    chamfer_points: int | None = 300
    """Most person depth points and most camera-facing body points per frame in the Chamfer terms
    (an even subsample; None: all)."""
    cloud_stride: int = 2
    """Pixel stride of the background cloud, pixels."""
    cloud_frame_stride: int = 4
    """Every this many valid frames give background points (the scene is static), frames."""
    complete_scene: bool = True
    """Complete the fitted terrain with the capture's ground z = 0 (floor slabs dropped, boxes
    extruded to the ground, sides out to their top points; ``reconstruct.scene``)."""
    complete_walls: bool = True
    """Complete the terrain from its fitted walls too (``reconstruct.scene`` step 5): a box
    extends along its wall's upper edge, and a wall no box explains (a top too high to be seen)
    becomes a box behind it."""
    complete_support: bool = True
    """Complete the terrain from the aligned person's feet at rest (step 6): feet standing above
    every fitted solid extend a box at their height or make one."""
    support_speed: float = 0.3
    """A foot is at rest (a support point of step 6) where its lowest point moves slower than
    this between consecutive valid frames after the alignment, m/s."""
    fit_points: int | None = 20000
    """Most background points the terrain fit sees (an even random subsample; None: all)."""
    sdf_margin: float | None = 0.3
    """The penetration TSDF covers the body's surface points grown by this margin (None: the whole
    reconstructed scene), m."""
    cloud_voxel: float = 0.03
    """Voxel size of the background cloud's downsampling, m."""
    mask_dilation_px: int = 3
    """Dilation of the person mask before taking the background, pixels."""
    scene_margin: float = 1.5
    """The scene is reconstructed within the person's horizontal bounding box grown by this margin,
    m."""
    scene_top: float = 0.5
    """... and up to this height above the person's highest joint, m."""
    segment_frames: int = 100
    """Segment length of W-MPJPE / WA-MPJPE, frames."""

    def __post_init__(self) -> None:
        for name in ("l_a", "l_c", "l_p", "l_s", "l_f", "chamfer_weight"):
            if getattr(self, name) < 0:
                raise InvalidConfig(
                    f"ReconstructCfg.{name} must be >= 0, got {getattr(self, name)}"
                )
        for name in (
            "reproj_sigma_px",
            "chamfer_sigma",
            "contact_sigma",
            "pen_sigma",
            "smooth_sigma",
            "foot_sigma",
            "foot_stick_sigma",
            "tsdf_voxel",
            "tsdf_truncation",
            "cloud_voxel",
        ):
            if not getattr(self, name) > 0:
                raise InvalidConfig(f"ReconstructCfg.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.pen_slack < float("inf"):
            raise InvalidConfig(
                f"ReconstructCfg.pen_slack must be a finite depth >= 0 m, got {self.pen_slack}"
            )
        if self.contact_pass_iters < 0:
            raise InvalidConfig(
                "ReconstructCfg.contact_pass_iters must be >= 0 (0: no pass), got "
                f"{self.contact_pass_iters}"
            )
        if self.contact_conflict is not None and not self.contact_conflict > 0:
            raise InvalidConfig(
                f"ReconstructCfg.contact_conflict must be > 0 or None, got {self.contact_conflict}"
            )
        if self.init_pose not in ("depth_ratio", "keypoints"):
            raise InvalidConfig(
                f"ReconstructCfg.init_pose is {self.init_pose!r}; valid choices: depth_ratio, "
                "keypoints"
            )
        if self.pen_saturation is not None and not self.pen_saturation > 0:
            raise InvalidConfig(
                f"ReconstructCfg.pen_saturation must be > 0 or None, got {self.pen_saturation}"
            )
        if self.pen_sdf not in ("tsdf", "tsdf_points", "terrain"):
            raise InvalidConfig(
                f"ReconstructCfg.pen_sdf is {self.pen_sdf!r}; valid choices: tsdf, "
                "tsdf_points, terrain"
            )

    def to_dict(self) -> dict:
        return asdict(self)

    def without(self, *terms: str) -> ReconstructCfg:
        """A copy with the weights of ``terms`` ('align', 'contact', 'pen', 'smooth', 'foot') set to
        0."""
        keys = {"align": "l_a", "contact": "l_c", "pen": "l_p", "smooth": "l_s", "foot": "l_f"}
        for t in terms:
            if t not in keys:
                from meshmimic_envs.errors import NameNotFound

                raise NameNotFound("loss term", t, keys)
        return replace(self, **{keys[t]: 0.0 for t in terms})


LEGACY_SETTINGS = {
    "init_pose": "depth_ratio",
    "visibility": False,
    "align_outer_iters": 4,
    "complete_walls": False,
    "complete_support": False,
    "pen_slack": 0.01,
    "contact_pass_iters": 0,
    "l_p": 1.0,
}
"""The fields whose defaults issue 20 changed, at their values before it: the canonical scene CB1
is built with them (``scenes.sources``), so that its committed files rebuild exactly, until it is
rebuilt with the defaults (docs/reconstruct.md, "Robustness sweep")."""


def reconstruct_cfg(**overrides) -> ReconstructCfg:
    """A fresh default configuration with ``overrides``."""
    return ReconstructCfg(**overrides)
