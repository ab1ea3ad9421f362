"""``RetargetCfg``: every setting of the interaction-mesh retargeter, with its unit."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

from meshmimic_envs.errors import InvalidConfig


@dataclass(kw_only=True)
class RetargetCfg:
    """Settings of :func:`meshmimic_envs.retarget.retarget` (all lengths in m, times in s, angles in
    rad)."""

    solve_fps: float = 30.0
    """Frame rate the per-frame SQP runs at (the human motion is resampled to it), Hz."""
    clip_fps: float = 50.0
    """Frame rate of the output clip (resampled from the solve), Hz."""
    robot_height: float = 1.32
    """Standing height of the G1 used for the height ratio, m."""
    human_scale: float | None = None
    """Scale applied to the human; None: ``robot_height / motion.height()`` (the height ratio)."""
    scale_about: Literal["feet", "origin"] = "feet"
    """Scaling centre: "feet" keeps the (soft-)lowest foot in place each frame, so contacts stay on
    the
    real terrain; "origin" scales the whole scene about the world origin (holosoma's convention,
    where the
    terrain must be scaled too)."""

    terrain_pool_points: int = 4000
    """Terrain surface samples the interaction mesh draws its terrain vertices from."""
    near_points_per_keypoint: int = 3
    """Nearest terrain samples added per human keypoint (dense near the body)."""
    near_radius: float = 0.6
    """Only terrain samples within this distance of a keypoint count as near, m."""
    far_points: int = 24
    """Terrain samples spread over the whole scene (the same each frame)."""

    first_frame_iters: int = 40
    """SQP iterations on the first frame (from the default pose)."""
    iters_per_frame: int = 3
    """SQP iterations on later frames (warm-started from the previous frame)."""
    step_tol: float = 1e-4
    """Stop iterating once ``max |dq|`` falls below this, rad or m."""
    trust_region: float = 0.12
    """Box trust region on each step, ``|dq_i| <= trust_region``, rad or m (per coordinate)."""
    first_trust_region: float = 0.3
    """Trust region on the first frame, rad or m."""

    w_laplacian: float = 1.0
    """Weight of the Laplacian-coordinate energy, 1/m^2."""
    w_smooth: float = 0.02
    """Weight of ``||q - q_prev||^2`` (temporal smoothness) per generalised coordinate."""
    w_posture: float = 2e-3
    """Weight pulling joints to the default stance (resolves joints the keypoints do not fix, e.g.
    wrists)."""
    w_damping: float = 1e-4
    """Levenberg damping ``||dq||^2``."""
    w_landing: float = 20.0
    """Weight pulling an end effector the human has in contact onto the surface (sdf -> 0),
    1/m^2."""
    w_flat_foot: float = 1.0
    """Weight aligning a landing foot's sole normal with the surface normal."""

    collision_margin: float = 0.0
    """Hard constraint ``sdf(p) - r >= margin`` for every robot collision point, m."""
    capsule_closest_points: bool = True
    """Besides the spheres along each capsule, constrain (and correct) each capsule's axis point
    nearest the terrain: between spheres a box edge entered a capsule by up to its radius (the
    hands by 5.8 mm, the shins by 3.9 mm in climbing sequence 1). False: spheres only (the scenes
    built before this setting)."""
    activation_distance: float = 0.08
    """Collision points farther than this from the terrain get no constraint row (they cannot reach
    it), m."""
    velocity_limit_scale: float = 1.0
    """Fraction of the G1 joint velocity limits enforced between consecutive frames."""
    base_accel_limit: float | None = 50.0
    """Bound on the root's (pelvis') acceleration between consecutive frames, m/s^2, per axis: its
    step may differ from the previous frame's by at most ``base_accel_limit dt^2`` (1 m/s of
    velocity change in a 50 Hz frame at 50), so releasing a stance hold cannot snap the pelvis
    (CB1's 16 cm in one frame, docs/retarget.md "One-frame jumps"). None: no bound (the scenes
    built before this setting)."""
    anchor_stance: bool = True
    """Hard-fix the pose of a foot the human keeps in contact (once the robot foot is on the
    surface)."""
    anchor_hands: bool = True
    """Hard-fix the position (not the orientation: the wrist may turn about the planted hand) of a
    supporting hand while the human hand is in contact, once the robot hand is on the surface."""
    anchor_touch_distance: float = 0.02
    """A robot foot or hand is on the surface when its lowest collision point was this close on
    the previous frame, m."""
    anchor_onto_surface: bool = True
    """A foot anchor is taken from the previous frame's foot pose moved along the terrain normal
    until its lowest collision point touches the surface (else the foot would stand up to
    ``anchor_touch_distance`` above it for the whole stance)."""
    anchor_first_frame: bool = True
    """A foot landing on the first frame (in stance, or pulled as standing) is held on the
    surface there too (the first frame solved again with its pose moved onto the surface as the
    anchor): the env starts from the first frame, and a foot the pull alone left 1-2 cm above
    the floor drops when an episode starts. False: the pull alone (the scenes built before)."""
    robot_stance: bool = True
    """Also hold a foot the human does not label, once the robot foot is on the surface while the
    human foot is near it, slower than ``stance_speed`` and near a plant point (``stance_*``):
    the stance of a run, which the human labels' 0.3 m/s test misses."""
    stance_touch_distance: float = 0.01
    """Robot-side stance: the robot foot's lowest collision point was this close to the terrain on
    the previous frame, m."""
    stance_speed: float = 1.0
    """Robot-side stance: the human foot (the slower of toe and ankle, 3-D speed) is slower than
    this, m/s."""
    stance_pull_speed: float = 0.15
    """Robot-side stance: a human foot inside the stance window that is this still (the slower
    of toe and ankle, 3-D speed), m/s, pulls a robot foot that has not touched yet onto the
    surface (``w_landing``), and holds it once within ``anchor_touch_distance``, as a labelled
    foot; 0: such a foot follows the mesh until it touches by itself (CB2's stood 7-9 cm above
    the floor for 1.4 s, its labels missed by the sole offset)."""
    swing_clearance: float = 0.008
    """A foot not in stance (a swing foot) keeps its collision spheres this far above the terrain,
    m (0: only non-penetration): a foot that skims the surface while it moves is a slipping
    contact in the physics."""
    stance_slide: float = 0.06
    """Robot-side stance: the human toe is within this (horizontally) of a plant point (a
    labelled frame, or the slowest frame of the run), m: a robot foot is held at most about this
    far from the human's."""
    stance_height: float = 0.10
    """Robot-side stance: the human toe stands less than this above the terrain (after the sole
    offset), m."""
    soften_on_infeasible: bool = True
    """If a QP is infeasible, retry it with foot and hand anchoring as a penalty, then also with
    penetrating spheres only kept from going deeper, before raising."""
    solver: str = "clarabel"
    """QP solver name for ``qpsolvers.solve_qp`` (clarabel, osqp, proxsuite, daqp, quadprog...)."""

    foot_contact_height: float = 0.05
    """Human foot contact: toe height above the terrain below this (after scaling), m."""
    sole_offset: float | None = None
    """Height of the human's foot joints above their soles beyond what the contact heights
    assume (marker-to-sole offset), subtracted from toe and ankle heights before the contact
    tests, m; None: estimated from the motion (:func:`contacts.estimate_sole_offset`)."""
    rest_toe_height: float = 0.03
    """Toe joint height above the ground of a standing foot that the contact heights assume
    (the estimate's reference: an estimated rest height above this is the sole offset), m."""
    ankle_contact_height: float = 0.10
    """Human foot contact: or ankle height above the terrain below this (after scaling), m."""
    hand_contact_height: float = 0.07
    """Human hand contact: wrist height above the terrain below this (after scaling), m."""
    contact_speed: float = 0.3
    """Contacts need the point's horizontal speed below this, m/s."""
    robot_foot_contact_height: float = 0.02
    """Robot foot contact label: lowest foot collision point this close to the terrain, m."""
    robot_hand_contact_height: float = 0.03
    """Robot hand contact label: hand collision surface this close to the terrain, m."""

    penetration_correction: bool = True
    """Run the TSDF-gradient penetration correction after the solve."""
    penetration_tolerance: float = 0.005
    """Correction target: minimum sdf over collision points >= -tolerance, m."""
    penetration_near: float = 0.01
    """Collision points with sdf below this join the mean-gradient direction, m."""
    penetration_smoothing: float = 2.0
    """Gaussian sigma of the temporal smoothing of correction offsets, frames (0: none)."""
    penetration_tsdf_voxel: float | None = None
    """Voxel size of a TSDF of the terrain for the correction, m (the paper's TSDF gradient);
    None: the terrain's exact SDF."""
    penetration_tsdf_truncation: float = 0.1
    """Truncation distance of that TSDF, m."""

    seed: int = 0
    """Seed of the terrain surface sampling."""
    progress: bool = False
    """Show a tqdm bar over frames."""

    def __post_init__(self) -> None:
        positive = (
            "solve_fps",
            "clip_fps",
            "robot_height",
            "trust_region",
            "first_trust_region",
            "velocity_limit_scale",
            "contact_speed",
            "near_radius",
            "stance_speed",
            "stance_slide",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise InvalidConfig(f"RetargetCfg.{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.stance_pull_speed < float("inf"):  # 0: off
            raise InvalidConfig(
                f"RetargetCfg.stance_pull_speed must be a finite speed >= 0 m/s (0: off), got "
                f"{self.stance_pull_speed}"
            )
        if self.base_accel_limit is not None and not 0 < self.base_accel_limit < float("inf"):
            raise InvalidConfig(
                "RetargetCfg.base_accel_limit must be a finite acceleration > 0 m/s^2 or None "
                f"(off), got {self.base_accel_limit}"
            )
        if self.human_scale is not None and not self.human_scale > 0:
            raise InvalidConfig(
                f"RetargetCfg.human_scale must be > 0 or None, got {self.human_scale}"
            )
        if self.sole_offset is not None and not 0.0 <= self.sole_offset <= 0.3:
            raise InvalidConfig(
                f"RetargetCfg.sole_offset must be in [0, 0.3] m or None, got {self.sole_offset}"
            )
        if self.scale_about not in ("feet", "origin"):
            raise InvalidConfig(
                f"RetargetCfg.scale_about must be 'feet' or 'origin', got {self.scale_about!r}"
            )
        for name in ("first_frame_iters", "iters_per_frame", "terrain_pool_points"):
            if getattr(self, name) < 1:
                raise InvalidConfig(f"RetargetCfg.{name} must be >= 1, got {getattr(self, name)}")

    def to_dict(self) -> dict:
        return asdict(self)
