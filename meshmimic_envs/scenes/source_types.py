"""The kinds of source a scene recipe names, one frozen dataclass each with typed fields:

- :class:`ClimbCapture` (real 53-joint climbing mocap, optionally edited) on :class:`ClimbBoxes`;
- :class:`CmuBvh` (a real CMU BVH clip) on :class:`GivenBoxes` or :class:`FlatGround`;
- :class:`SyntheticCapture` (a synthetic monocular capture, reconstructed) on
  :class:`ReconstructedTerrain`;
- :class:`AuthoredJump`, :class:`AuthoredVault` (authored from a contact plan) on
  :class:`PlanBoxes`;
- :class:`MotionFile` (a user's ``.bvh``/``.npy``/``.npz``) on :class:`MeshFile` or
  :class:`FlatGround`.

:mod:`meshmimic_envs.scenes.sources` builds each source (one function a class); a new kind of source
is a dataclass here and its build function there.

``card()`` writes a source in the layout the committed scene cards record (``scene.json``
``build.recipe``: a ``kind`` tag plus ``sequence``, ``file``, ``seconds``, ``authored``,
``params``, ``loop_seconds`` for a motion; ``kind``, ``sequence``, ``boxes``, ``file``, ``resize``
for a terrain), so a rebuild writes the same card.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import ClassVar, Literal

from meshmimic_envs.errors import NameNotFound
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
