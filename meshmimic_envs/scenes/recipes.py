"""The eight MeshMimic scene recipes: where each scene's human motion and terrain come from.

A recipe is data: the motion source (a real climbing capture, a real CMU capture, a synthetic
monocular capture that goes through reconstruction, or a motion authored from a contact plan), the
frame range, the terrain (the capture's own boxes, boxes given by dimensions, or the reconstructed
terrain), an optional terrain augmentation (a box resized, the interaction mesh deformed with it)
and retargeting overrides.
:func:`meshmimic_envs.scenes.build.build_scene` turns a recipe into ``datasets/<Scene>/``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from meshmimic_envs.errors import NameNotFound

MotionKind = Literal["climb", "bvh", "capture", "authored", "file"]


@dataclass(frozen=True, kw_only=True)
class MotionSource:
    """Where a scene's human motion comes from."""

    kind: MotionKind
    """climb: real 53-joint mocap (holosoma); bvh: a real CMU clip; capture: a synthetic monocular
    capture of a climbing sequence, reconstructed; authored: a contact-plan motion; file: a user's
    .npy/.bvh/.npz."""
    sequence: int | None = None
    """Climbing sequence 0..4 (climb, capture)."""
    file: str | None = None
    """BVH file name inside ``$MESHMIMIC_CMU_DIR`` (bvh) or a path (file)."""
    seconds: tuple[float, float] | None = None
    """Time window of the source motion, s (None: all of it)."""
    authored: str | None = None
    """Name of the authoring function in :mod:`meshmimic_envs.human.authored` (authored)."""
    params: dict = field(default_factory=dict)
    """Keyword arguments of the authoring function or the synthetic capture."""
    loop_seconds: float | None = None
    """Loop the motion's best gait cycle to this duration, s (None: no loop); see
    :func:`meshmimic_envs.human.loop.loop_motion`."""


@dataclass(frozen=True, kw_only=True)
class BoxSpec:
    """A box given by dimensions: centre of its footprint, size, height and yaw (metres,
    radians)."""

    center_xy: tuple[float, float]
    size_xy: tuple[float, float]
    height: float
    yaw: float = 0.0


@dataclass(frozen=True, kw_only=True)
class TerrainSource:
    """Where a scene's terrain comes from."""

    kind: Literal["climb", "boxes", "flat", "authored", "reconstructed", "file"]
    """climb: the boxes of climbing sequence ``sequence``; boxes: ``boxes``; flat: ground only;
    authored: the box of the authored motion's contact plan; reconstructed: from the capture; file:
    a mesh file."""
    sequence: int | None = None
    boxes: tuple[BoxSpec, ...] = ()
    file: str | None = None
    resize: tuple[tuple[int, float], ...] = ()
    """Terrain augmentation: (box index, new height in m) pairs applied to the source terrain."""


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

SCENES: dict[str, SceneRecipe] = {
    "Walk1": SceneRecipe(
        name="Walk1",
        description="Flat walking: a straight level walk at about 1.35 m/s for 12 s (the real "
        "capture's gait cycle, looped).",
        motion=MotionSource(kind="bvh", file="cmu_07_01_walk_30fps.bvh", loop_seconds=12.0),
        terrain=TerrainSource(kind="flat"),
        captured=True,
        licence=_CMU_LICENCE,
        source=_CMU.format(clip="07_01 walk"),
        notes="The capture holds 1.5 s (a little more than one gait cycle). Its best-matching "
        "1.08 s cycle is repeated to 12 s at 120 Hz, each repetition shifted by the cycle's "
        "displacement and the 3 cm seam mismatch spread over the cycle "
        "(meshmimic_envs.human.loop).",
    ),
    "JB1": SceneRecipe(
        name="JB1",
        description="Jump onto a 40 cm box: a two-footed standing jump from the ground onto the "
        "box top.",
        motion=MotionSource(
            kind="authored", authored="author_jump_onto_box", params={"box_height": 0.40}
        ),
        terrain=TerrainSource(kind="authored"),
        captured=False,
        licence=_AUTHORED_LICENCE,
        source="authored, not captured: a contact plan (takeoff, ballistic flight to the apex the "
        "box height needs, landing) solved by inverse kinematics on a 1.7 m human skeleton",
    ),
    "JB2": SceneRecipe(
        name="JB2",
        description="Running single-leg jump onto a box: running at about 3 m/s, the left foot "
        "steps up onto a 0.3 m platform, runs along it and steps down.",
        motion=MotionSource(kind="bvh", file="cmu_127_34_run_over_step_onto_obstacle_30fps.bvh"),
        terrain=TerrainSource(
            kind="boxes", boxes=(BoxSpec(center_xy=(0.28, -0.05), size_xy=(2.1, 1.0), height=0.30),)
        ),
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
        motion=MotionSource(
            kind="capture",
            sequence=3,
            seconds=(0.5, 8.0),
            params={"noise": "medium", "seed": 0, "fps": 30.0},
        ),
        terrain=TerrainSource(kind="reconstructed", sequence=3),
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
        motion=MotionSource(kind="climb", sequence=2, seconds=(1.0, 5.5)),
        terrain=TerrainSource(kind="climb", sequence=2, resize=((1, 0.60),)),
        captured=True,
        licence="Apache-2.0",
        source=_CLIMB.format(i=2) + ", box 2 resized 0.47 -> 0.60 m",
    ),
    "SV1": SceneRecipe(
        name="SV1",
        description="Safety vault over a box: run up, the left hand on the box top, the legs swing "
        "over the side and land beyond it.",
        motion=MotionSource(
            kind="authored",
            authored="author_safety_vault",
            params={"box_height": 0.55, "hand": "left", "approach_speed": 2.5},
        ),
        terrain=TerrainSource(kind="authored"),
        captured=False,
        licence=_AUTHORED_LICENCE,
        source=_VAULT_SOURCE,
    ),
    "SV2": SceneRecipe(
        name="SV2",
        description="Safety vault over a higher, shallower box, mirrored: the right hand supports, "
        "faster approach.",
        motion=MotionSource(
            kind="authored",
            authored="author_safety_vault",
            params={"box_height": 0.60, "hand": "right", "approach_speed": 2.8, "box_depth": 0.3},
        ),
        terrain=TerrainSource(kind="authored"),
        captured=False,
        licence=_AUTHORED_LICENCE,
        source=_VAULT_SOURCE,
    ),
    "JCD1": SceneRecipe(
        name="JCD1",
        description="From a 18 cm box, climb onto a 60 cm box and climb down again with hand "
        "support on its top (real capture on a 95 cm box, augmented to 60 cm).",
        motion=MotionSource(kind="climb", sequence=1, seconds=(2.5, 16.5)),
        terrain=TerrainSource(kind="climb", sequence=1, resize=((0, 0.60),)),
        captured=True,
        licence="Apache-2.0",
        source=_CLIMB.format(i=1) + ", box 1 resized 0.95 -> 0.60 m",
        notes="The capture starts standing on the low (18 cm) box: the paper's jump onto a 20 cm "
        "box is not in it, and the descent uses both hands where the paper's uses one.",
    ),
}
"""Scene name -> recipe."""


def scene_recipe(name: str) -> SceneRecipe:
    """The recipe of scene ``name`` (one of :data:`SCENES`)."""
    if name not in SCENES:
        raise NameNotFound("scene", name, SCENES)
    return SCENES[name]
