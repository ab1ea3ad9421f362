"""The eight MeshMimic scene recipes: where each scene's human motion and terrain come from.

A recipe is data: the motion source, the terrain source, an optional terrain augmentation (boxes
resized, the interaction mesh deformed with them) and retargeting overrides. Each kind of source is
its own frozen dataclass with typed fields:

- :class:`ClimbCapture` (real 53-joint climbing mocap, optionally edited) on :class:`ClimbBoxes`;
- :class:`CmuBvh` (a real CMU BVH clip) on :class:`GivenBoxes` or :class:`FlatGround`;
- :class:`SyntheticCapture` (a synthetic monocular capture, reconstructed) on
  :class:`ReconstructedTerrain`;
- :class:`AuthoredJump`, :class:`AuthoredVault` (authored from a contact plan) on
  :class:`PlanBoxes`;
- :class:`MotionFile` (a user's ``.bvh``/``.npy``/``.npz``) on :class:`MeshFile` or
  :class:`FlatGround`.

:mod:`meshmimic_envs.scenes.sources` builds each source (one function a class);
:func:`meshmimic_envs.scenes.build.build_scene` turns a recipe into ``datasets/<Scene>/``. A new
kind of source is a dataclass here and its build function there.

``card()`` writes a source in the layout the committed scene cards record (``scene.json``
``build.recipe``: a ``kind`` tag plus ``sequence``, ``file``, ``seconds``, ``authored``,
``params``, ``loop_seconds`` for a motion; ``kind``, ``sequence``, ``boxes``, ``file``, ``resize``
for a terrain), so a rebuild writes the same card.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import ClassVar, Literal

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.motions.arm import ArmEdit
from meshmimic_envs.motions.splice import PrependJump

Seconds = tuple[float, float]
"""A time window (start, stop) of a source motion, s."""


def _motion_card(kind: str, **given: object) -> dict:
    return {
        "kind": kind,
        "sequence": None,
        "file": None,
        "seconds": None,
        "authored": None,
        "params": {},
        "loop_seconds": None,
        **given,
    }


@dataclass(frozen=True, kw_only=True)
class CaptureEdits:
    """Edits of a captured window on its own (un-augmented) terrain, applied in this order
    (:func:`meshmimic_envs.motions.edit.edit_capture`); times on the capture's clock."""

    free_arm_edit: ArmEdit | None = None
    """One arm replaced by a donor frame's, carried with the torso."""
    prepend_jump: PrependJump | None = None
    """An authored jump onto a box spliced in front of the window."""

    def card(self) -> dict:
        return {f.name: asdict(v) for f in fields(self) if (v := getattr(self, f.name))}


@dataclass(frozen=True, kw_only=True)
class ClimbCapture:
    """A real climbing capture (holosoma-retargeting's 53-joint mocap, 120 Hz)."""

    kind: ClassVar[str] = "climb"
    sequence: int
    """Climbing sequence 0..4."""
    seconds: Seconds | None = None
    """Window of the capture, s (None: all of it)."""
    edits: CaptureEdits | None = None
    """Edits of the window (None: as captured)."""

    def card(self) -> dict:
        params = self.edits.card() if self.edits else {}
        return _motion_card(self.kind, sequence=self.sequence, seconds=self.seconds, params=params)


@dataclass(frozen=True, kw_only=True)
class CmuBvh:
    """A real CMU clip (cgspeed BVH) read from ``$MESHMIMIC_CMU_DIR``."""

    kind: ClassVar[str] = "bvh"
    file: str
    """BVH file name inside ``$MESHMIMIC_CMU_DIR``."""
    seconds: Seconds | None = None
    """Window of the clip, s (None: all of it)."""
    loop_seconds: float | None = None
    """Loop the clip's best gait cycle to this duration, s (None: no loop); see
    :func:`meshmimic_envs.motions.loop.loop_motion`."""

    def card(self) -> dict:
        return _motion_card(
            self.kind, file=self.file, seconds=self.seconds, loop_seconds=self.loop_seconds
        )


@dataclass(frozen=True, kw_only=True)
class SyntheticCapture:
    """A synthetic monocular capture of a climbing sequence (unknown depth scale, depth and
    keypoint noise), reconstructed into motion and terrain by :mod:`meshmimic_envs.reconstruct`."""

    kind: ClassVar[str] = "capture"
    sequence: int
    """Climbing sequence 0..4."""
    seconds: Seconds | None = None
    """Window of the sequence, s (None: all of it)."""
    noise: Literal["none", "low", "medium", "high"] = "medium"
    """Noise level of the synthetic capture."""
    seed: int = 0
    """Seed of the capture's noise."""
    fps: float = 30.0
    """Frame rate of the capture, Hz."""

    def card(self) -> dict:
        params = {"noise": self.noise, "seed": self.seed, "fps": self.fps}
        return _motion_card(self.kind, sequence=self.sequence, seconds=self.seconds, params=params)


def _given(source: object, required: tuple[str, ...]) -> dict:
    """The authoring arguments a recipe gives: the required ones and the optional ones not None."""
    return {
        f.name: getattr(source, f.name)
        for f in fields(source)
        if f.name in required or getattr(source, f.name) is not None
    }


@dataclass(frozen=True, kw_only=True)
class AuthoredJump:
    """A standing two-footed jump onto a box, authored from a contact plan
    (:func:`meshmimic_envs.motions.jump.author_jump_onto_box`); optional fields left None take the
    generator's defaults."""

    kind: ClassVar[str] = "authored"
    generator: ClassVar[str] = "author_jump_onto_box"
    box_height: float
    """m."""
    box_front_x: float | None = None
    """x of the box's front face, m."""
    box_depth: float | None = None
    """m."""
    box_width: float | None = None
    """m."""
    apex_above_landing: float | None = None
    """Pelvis apex above its landing height, m."""

    def arguments(self) -> dict:
        """The generator's keyword arguments."""
        return _given(self, ("box_height",))

    def card(self) -> dict:
        return _motion_card(self.kind, authored=self.generator, params=self.arguments())


@dataclass(frozen=True, kw_only=True)
class AuthoredVault:
    """A one-handed safety vault over a box, authored from a contact plan
    (:func:`meshmimic_envs.motions.vault.author_safety_vault`); optional fields left None take the
    generator's defaults."""

    kind: ClassVar[str] = "authored"
    generator: ClassVar[str] = "author_safety_vault"
    box_height: float
    """m."""
    hand: Literal["left", "right"]
    """The supporting hand."""
    approach_speed: float
    """Run-up speed, m/s."""
    box_depth: float | None = None
    """m."""
    box_width: float | None = None
    """m."""
    box_front_x: float | None = None
    """x of the box's front face, m."""
    pelvis_clearance: float | None = None
    """Pelvis height above the box top as it passes over, m."""

    def __post_init__(self) -> None:
        if self.hand not in ("left", "right"):
            raise NameNotFound("hand", self.hand, ("left", "right"), "AuthoredVault")

    def arguments(self) -> dict:
        """The generator's keyword arguments."""
        return _given(self, ("box_height", "hand", "approach_speed"))

    def card(self) -> dict:
        return _motion_card(self.kind, authored=self.generator, params=self.arguments())


@dataclass(frozen=True, kw_only=True)
class MotionFile:
    """A user's motion file (``.bvh``, 53-joint ``.npy`` or ``HumanMotion`` ``.npz``)."""

    kind: ClassVar[str] = "file"
    file: str
    """Path of the file."""
    seconds: Seconds | None = None
    """Window of the motion, s (None: all of it)."""

    def card(self) -> dict:
        return _motion_card(self.kind, file=self.file, seconds=self.seconds)


MotionSource = ClimbCapture | CmuBvh | SyntheticCapture | AuthoredJump | AuthoredVault | MotionFile
"""Where a scene's human motion comes from."""
AUTHORED_SOURCES = (AuthoredJump, AuthoredVault)
"""The motion sources authored from a contact plan (the plan brings the terrain's boxes)."""


@dataclass(frozen=True, kw_only=True)
class BoxSpec:
    """A box given by dimensions: centre of its footprint, size, height and yaw (metres,
    radians)."""

    center_xy: tuple[float, float]
    size_xy: tuple[float, float]
    height: float
    yaw: float = 0.0


Resize = tuple[tuple[int, float], ...]
"""Terrain augmentation: (box index, new height in m) pairs applied to the source terrain."""


def _terrain_card(kind: str, **given: object) -> dict:
    return {"kind": kind, "sequence": None, "boxes": [], "file": None, "resize": [], **given}


@dataclass(frozen=True, kw_only=True)
class ClimbBoxes:
    """The boxes of a climbing sequence (holosoma's meshes)."""

    kind: ClassVar[str] = "climb"
    sequence: int
    """Climbing sequence 0..4."""
    resize: Resize = ()
    """Terrain augmentation of the robot's terrain (the human's keeps the captured boxes)."""

    def card(self) -> dict:
        return _terrain_card(self.kind, sequence=self.sequence, resize=self.resize)


@dataclass(frozen=True, kw_only=True)
class GivenBoxes:
    """Boxes given by dimensions on flat ground."""

    kind: ClassVar[str] = "boxes"
    boxes: tuple[BoxSpec, ...]
    resize: Resize = ()

    def card(self) -> dict:
        boxes = [asdict(b) for b in self.boxes]
        return _terrain_card(self.kind, boxes=boxes, resize=self.resize)


@dataclass(frozen=True, kw_only=True)
class FlatGround:
    """The ground plane alone."""

    kind: ClassVar[str] = "flat"
    resize: ClassVar[Resize] = ()

    def card(self) -> dict:
        return _terrain_card(self.kind)


@dataclass(frozen=True, kw_only=True)
class PlanBoxes:
    """The boxes of the authored motion's contact plan."""

    kind: ClassVar[str] = "authored"
    resize: Resize = ()

    def card(self) -> dict:
        return _terrain_card(self.kind, resize=self.resize)


@dataclass(frozen=True, kw_only=True)
class ReconstructedTerrain:
    """The terrain reconstructed from a :class:`SyntheticCapture` of climbing sequence
    ``sequence``."""

    kind: ClassVar[str] = "reconstructed"
    sequence: int
    resize: Resize = ()

    def card(self) -> dict:
        return _terrain_card(self.kind, sequence=self.sequence, resize=self.resize)


@dataclass(frozen=True, kw_only=True)
class MeshFile:
    """A user's terrain mesh file."""

    kind: ClassVar[str] = "file"
    file: str
    resize: Resize = ()

    def card(self) -> dict:
        return _terrain_card(self.kind, file=self.file, resize=self.resize)


TerrainSource = ClimbBoxes | GivenBoxes | FlatGround | PlanBoxes | ReconstructedTerrain | MeshFile
"""Where a scene's terrain comes from."""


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

_BEFORE_ISSUE_20 = {
    "sole_offset": 0.0,
    "robot_stance": False,
    "anchor_onto_surface": False,
    "swing_clearance": 0.0,
}
"""Retarget settings that reproduce the clips built before issue 20 (no sole offset, human-only
stance labels, foot anchors where the foot touched, no swing clearance)."""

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
        retarget={"scale_about": "origin", **_BEFORE_ISSUE_20, **_SPHERES_ONLY},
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
        retarget=dict(_SPHERES_ONLY),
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
        retarget=dict(_SPHERES_ONLY),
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
        retarget=dict(_SPHERES_ONLY),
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
        # built before issue 20 but for its anchors: held where the foot touched, the left foot
        # stood 18.7 mm above the box top in stance; on the surface the clip moves by <= 1.9 cm
        retarget={**_BEFORE_ISSUE_20, "anchor_onto_surface": True, **_SPHERES_ONLY},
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
        retarget=dict(_SPHERES_ONLY),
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
        retarget=dict(_SPHERES_ONLY),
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
        retarget={"foot_contact_height": 0.055, **_SPHERES_ONLY},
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
