"""The eight MeshMimic scene recipes: where each scene's human motion and terrain come from.

A recipe is data: the motion source, the terrain source, an optional terrain augmentation (boxes
resized, the interaction mesh deformed with them) and retargeting overrides. Each kind of source is
its own frozen dataclass with typed fields, in :mod:`meshmimic_envs.scenes.source_types`
(re-exported here); :mod:`meshmimic_envs.scenes.sources` builds each one, and
:func:`meshmimic_envs.scenes.build.build_scene` turns a recipe into ``datasets/<Scene>/``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.motions.arm import ArmEdit
from meshmimic_envs.motions.splice import PrependJump
from meshmimic_envs.scenes.source_types import (
    AUTHORED_SOURCES,
    AuthoredJump,
    AuthoredVault,
    BoxSpec,
    CaptureEdits,
    ClimbBoxes,
    ClimbCapture,
    CmuBvh,
    FlatGround,
    GivenBoxes,
    MeshFile,
    MotionFile,
    MotionSource,
    PlanBoxes,
    ReconstructedTerrain,
    Resize,
    Seconds,
    SyntheticCapture,
    TerrainSource,
)

__all__ = [
    "AUTHORED_SOURCES",
    "AuthoredJump",
    "AuthoredVault",
    "BoxSpec",
    "CaptureEdits",
    "ClimbBoxes",
    "ClimbCapture",
    "CmuBvh",
    "FlatGround",
    "GivenBoxes",
    "MeshFile",
    "MotionFile",
    "MotionSource",
    "PlanBoxes",
    "ReconstructedTerrain",
    "Resize",
    "scene_recipe",
    "SceneRecipe",
    "SCENES",
    "Seconds",
    "SyntheticCapture",
    "TerrainSource",
]


@dataclass(frozen=True, kw_only=True)
class SceneRecipe:
    """Everything needed to rebuild one scene exactly."""

    name: str
    description: str
    motion: MotionSource
    terrain: TerrainSource
    captured: bool
    """True for real captured motion; False for authored ("authored, not captured")."""
    licence: str
    source: str
    """Provenance of the data, for the card."""
    retarget: dict = field(default_factory=dict)
    """Overrides of :class:`meshmimic_envs.retarget.RetargetCfg` fields."""
    notes: str = ""

    def __post_init__(self) -> None:
        # the terrains a motion brings must come with that motion
        brings = {PlanBoxes: AUTHORED_SOURCES, ReconstructedTerrain: (SyntheticCapture,)}
        needs = brings.get(type(self.terrain))
        if needs is not None and not isinstance(self.motion, needs):
            raise InvalidConfig(
                f"recipe {self.name}: terrain {type(self.terrain).__name__} comes with a "
                f"{' or '.join(t.__name__ for t in needs)} motion, not {type(self.motion).__name__}"
            )

    def card(self) -> dict:
        """The recipe as the scene card records it (``scene.json`` ``build.recipe``)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["retarget"] = card_retarget(out["retarget"])
        return {**out, "motion": self.motion.card(), "terrain": self.terrain.card()}


_CLIMB = "holosoma-retargeting==0.1.0 demo_data/climb/mocap_climb_seq_{i} (real optical mocap)"
_CMU = (
    "CMU Graphics Lab Motion Capture Database, clip {clip} (mocap.cs.cmu.edu, cgspeed BVH, "
    "30 fps). The data used in this project was obtained from mocap.cs.cmu.edu. The database was "
    "created with funding from NSF EIA-0196217."
)
_CMU_LICENCE = "CMU mocap terms: free for research and products; the data itself may not be resold"
_AUTHORED_LICENCE = "CC0-1.0 (authored by this project)"
_VAULT_SOURCE = (
    "authored, not captured: a contact plan (approach, hand support, flight over the box, "
    "landing) solved by inverse kinematics on a 1.7 m human skeleton"
)

_BEFORE_STANDING = {"stance_pull_speed": 0.0, "anchor_first_frame": False}
"""The standing-foot pull and the first frame's foot anchors off: the scenes whose clips did not
float where the human stands keep their clips (and the policies trained on them) as built
(docs/scenes.md "Standing feet"); CB2 and CB1 are rebuilt with them."""

_BEFORE_ISSUE_20 = {
    "sole_offset": 0.0,
    "robot_stance": False,
    "anchor_onto_surface": False,
    "swing_clearance": 0.0,
    **_BEFORE_STANDING,
}
"""Retarget settings that reproduce the clips built before issue 20 (no sole offset, human-only
stance labels, foot anchors where the foot touched, no swing clearance)."""

_BEFORE_JUMPS = {"base_accel_limit": None}
"""No bound on the pelvis' acceleration between frames: the committed clips keep their one-frame
jumps where stance holds end (docs/retarget.md "One-frame jumps") until they are rebuilt, so they
and the policies trained on them stay as built."""

CARD_SINCE = dict(_BEFORE_JUMPS)
"""RetargetCfg settings newer than the committed scene cards, with the value every committed
recipe pins: a card leaves such a setting out while it has that value (``build.recipe.retarget``
and ``build.retarget_cfg``), so the committed cards rebuild byte-identical; a scene built with
the setting on lists it."""


def card_retarget(settings: dict) -> dict:
    """``settings`` (RetargetCfg fields) without those at their :data:`CARD_SINCE` value."""
    return {k: v for k, v in settings.items() if not (k in CARD_SINCE and v == CARD_SINCE[k])}


_SPHERES_ONLY = {"capsule_closest_points": False}
"""The scenes were solved with spheres along each capsule only; kept so their clips (and the
policies trained on them) stay as built (issue 20's capsule rows: docs/retarget.md)."""

SCENES: dict[str, SceneRecipe] = {
    "Walk1": SceneRecipe(
        name="Walk1",
        description="Flat walking: a straight level walk at about 1.25 m/s for 12 s (the real "
        "capture's gait cycle, looped).",
        motion=CmuBvh(file="cmu_07_01_walk_30fps.bvh", loop_seconds=12.0),
        terrain=FlatGround(),
        # Built before issue 20's stance changes and kept: its clip meets the robot-side stance
        # goals as it is (docs/scenes.md) and the trained Walk1 policy and the env regression
        # record follow it.
        retarget={"scale_about": "origin", **_BEFORE_ISSUE_20, **_SPHERES_ONLY, **_BEFORE_JUMPS},
        captured=True,
        licence=_CMU_LICENCE,
        source=_CMU.format(clip="07_01 walk"),
        notes="The capture holds 1.5 s (a little more than one gait cycle). Its best-matching "
        "1.08 s cycle is repeated to 12 s at 120 Hz, each repetition shifted by the cycle's "
        "displacement and the 3 cm seam mismatch spread over the cycle "
        "(meshmimic_envs.human.loop). On flat ground the whole walk is scaled to the robot "
        "(about the origin), so the G1 walks at about 1.25 m/s with the human's gait "
        "proportions; scaling about the stance foot kept the human's 1.36 m/s and turned the "
        "shorter legs' walk into one with flight phases.",
    ),
    "JB1": SceneRecipe(
        name="JB1",
        description="Jump onto a 40 cm box: a two-footed standing jump from the ground onto the "
        "box top.",
        motion=AuthoredJump(box_height=0.40),
        terrain=PlanBoxes(),
        retarget={**_SPHERES_ONLY, **_BEFORE_STANDING, **_BEFORE_JUMPS},
        captured=False,
        licence=_AUTHORED_LICENCE,
        source="authored, not captured: a contact plan (takeoff, ballistic flight to the apex the "
        "box height needs, landing) solved by inverse kinematics on a 1.7 m human skeleton",
    ),
    "JB2": SceneRecipe(
        name="JB2",
        description="Running single-leg jump onto a box: running at about 3 m/s, the left foot "
        "steps up onto a 0.3 m platform, runs along it and steps down.",
        motion=CmuBvh(file="cmu_127_34_run_over_step_onto_obstacle_30fps.bvh"),
        terrain=GivenBoxes(
            boxes=(BoxSpec(center_xy=(0.28, -0.05), size_xy=(2.1, 1.0), height=0.30),)
        ),
        retarget={**_SPHERES_ONLY, **_BEFORE_STANDING, **_BEFORE_JUMPS},
        captured=True,
        licence=_CMU_LICENCE,
        source=_CMU.format(clip="127_34 run over (step onto obstacle)"),
        notes="The platform is placed from the capture's elevated foot contacts (toe joints at "
        "0.30-0.38 m between x = -0.6 and 1.2 m); CMU gives no scene geometry.",
    ),
    "CB1": SceneRecipe(
        name="CB1",
        description="Climbing boxes, from video: walk up to a 47 cm box and step onto it, then "
        "climb onto the 95 cm box; the motion and the boxes are reconstructed from a synthetic "
        "monocular capture.",
        motion=SyntheticCapture(sequence=3, seconds=(0.5, 8.0), noise="medium", seed=0, fps=30.0),
        terrain=ReconstructedTerrain(sequence=3),
        # the retargeter's defaults: the reconstructed feet rest 4-8 cm above the ground, which the
        # labels' fixed height misses; without the standing pull the clip's feet stood 6-12 cm up
        # (docs/scenes.md "Standing feet")
        retarget={**_BEFORE_JUMPS},
        captured=True,
        licence="Apache-2.0 (holosoma-retargeting demo data); capture synthesised by this project",
        source=_CLIMB.format(i=3)
        + ", rendered as a synthetic monocular capture (unknown depth scale, depth and "
        "keypoint noise) and reconstructed by meshmimic_envs.reconstruct",
    ),
    "CB2": SceneRecipe(
        name="CB2",
        description="Side climb onto a 60 cm box: the real capture climbs a 47 cm box; terrain "
        "augmentation raises it to 60 cm and the interaction mesh carries the motion with it.",
        motion=ClimbCapture(sequence=2, seconds=(1.0, 5.5)),
        terrain=ClimbBoxes(sequence=2, resize=((1, 0.60),)),
        # the retargeter's defaults: with the settings of before issue 20 (no sole offset, human
        # labels only) the feet stood 7-21 cm above the floor for the first 1.4 s, unlabelled
        # (docs/scenes.md "Standing feet")
        retarget={**_BEFORE_JUMPS},
        captured=True,
        licence="Apache-2.0",
        source=_CLIMB.format(i=2) + ", box 2 resized 0.47 -> 0.60 m",
    ),
    "SV1": SceneRecipe(
        name="SV1",
        description="Safety vault over a box: run up, the left hand on the box top, the legs swing "
        "over the side and land beyond it.",
        motion=AuthoredVault(box_height=0.55, hand="left", approach_speed=2.5),
        terrain=PlanBoxes(),
        retarget={**_SPHERES_ONLY, **_BEFORE_STANDING, **_BEFORE_JUMPS},
        captured=False,
        licence=_AUTHORED_LICENCE,
        source=_VAULT_SOURCE,
    ),
    "SV2": SceneRecipe(
        name="SV2",
        description="Safety vault over a higher, shallower box, mirrored: the right hand supports, "
        "faster approach.",
        motion=AuthoredVault(box_height=0.60, hand="right", approach_speed=2.8, box_depth=0.3),
        terrain=PlanBoxes(),
        retarget={**_SPHERES_ONLY, **_BEFORE_STANDING, **_BEFORE_JUMPS},
        captured=False,
        licence=_AUTHORED_LICENCE,
        source=_VAULT_SOURCE,
    ),
    "JCD1": SceneRecipe(
        name="JCD1",
        description="Jump onto a 20 cm box, climb onto a 60 cm box, climb down with one hand on "
        "its top: an authored two-footed jump onto the capture's low box, then the real climb "
        "(boxes augmented from 18 to 20 cm and from 95 to 60 cm), the descent edited to "
        "single-hand support.",
        motion=ClimbCapture(
            sequence=1,
            seconds=(2.0, 16.5),
            edits=CaptureEdits(
                # The capture's descent uses both hands (so do those of sequences 0 and 3; in
                # sequence 2 the hands are lifted while stepping down onto its 47 cm box, which
                # this terrain lacks): the right arm is replaced by the relaxed right arm of
                # t = 7.8 s (standing on the high box), carried with the torso. splice.best_donor
                # ranks t = 2.1 s higher (18 cm from the boxes against 12.8 cm), but that arm is
                # reaching out for the box.
                free_arm_edit=ArmEdit(side="right", start=10.8, end=16.1, fade=0.4, donor=7.8),
                prepend_jump=PrependJump(
                    box_index=1,
                    blend=0.5,
                    takeoff_gap=0.35,
                    apex_above_landing=0.12,
                    landing_reach=0.2,
                    landing_lean=0.4,
                ),
            ),
        ),
        terrain=ClimbBoxes(sequence=1, resize=((0, 0.60), (1, 0.20))),
        captured=True,
        # Standing on the high box (capture 8-10.6 s) this subject's right toe joint is 4.8-4.9 cm
        # above its top (scaled): at the default 5 cm its contact label flickers and the robot
        # foot, released for two frames, hovers 3 cm up for 2 s.
        retarget={
            "foot_contact_height": 0.055,
            **_SPHERES_ONLY,
            **_BEFORE_STANDING,
            **_BEFORE_JUMPS,
        },
        licence="Apache-2.0 (the climbing capture, holosoma-retargeting demo data); the "
        "authored jump CC0-1.0 (authored by this project)",
        source="authored, not captured: the jump (a contact plan solved by inverse kinematics "
        "on the captured subject's segment lengths, meshmimic_envs.human.authored); then "
        + _CLIMB.format(i=1)
        + " 2.0-16.5 s, its right arm edited 10.8-16.1 s; boxes resized 0.18 -> 0.20 m and "
        "0.95 -> 0.60 m",
        notes="Parts (clip clock in scene.json motion_parts): (1) authored, not captured: a "
        "standing two-footed jump from the ground onto the capture's low box (takeoff 0.35 m "
        "before its edge, landing where the capture's feet stand at 2.0 s), on the capture "
        "subject's own segment lengths, placed by a yaw and a translation so that its final "
        "pose is the capture's pose at 2.0 s, cross-faded into the capture over 0.5 s "
        "(length-keeping joint cross-fade; the feet stay put). (2) captured: holosoma climbing "
        "sequence 1 from 2.0 s: hands onto the high box, climb onto it, stand, sit on its edge "
        "and slide down to the floor. (3) edited: from 10.8 to 16.1 s of the capture the right "
        "elbow and wrist are replaced by those of the capture's frame at 7.8 s (arm hanging "
        "relaxed while standing on the high box) in the torso frame, carried rigidly with the "
        "torso (shoulder as captured), faded in and out over 0.4 s; the capture's right hand "
        "rested on the box top from about 11.8 to 15.6 s, so the descent is supported by the "
        "left hand alone. The human motion is the 17 common body parts (finger joints dropped). "
        "The robot's boxes are 0.20 and 0.60 m; the human's stay the captured 0.18 and 0.95 m "
        "(terrain augmentation).",
    ),
}
"""Scene name -> recipe."""


def scene_recipe(name: str) -> SceneRecipe:
    """The recipe of scene ``name`` (one of :data:`SCENES`)."""
    if name not in SCENES:
        raise NameNotFound("scene", name, SCENES)
    return SCENES[name]
