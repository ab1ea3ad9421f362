"""What the viewer shows, as arrays: N robot trajectories on one MuJoCo world, their reference
ghosts, the clip's contact labels, the human motion and the reward terms, all at the clip's rate.

A :class:`Playback` holds no rendering code, so the browser view (:mod:`.app`) and the tests read
the same data. :func:`scene_playback` makes one from a scene (the clip posed kinematically);
:func:`meshmimic_envs.view.rollout.rollout_playback` from a policy run in the env.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.human.motion import BODY_PARTS
from meshmimic_envs.robots import g1
from meshmimic_envs.view.lite import lite_g1_spec

HUMAN_BONES: tuple[tuple[str, str], ...] = (
    ("pelvis", "spine"),
    ("spine", "head"),
    *(
        (f"{s}_{a}", f"{s}_{b}")
        for s in ("left", "right")
        for a, b in (
            ("shoulder", "elbow"),
            ("elbow", "hand"),
            ("hip", "knee"),
            ("knee", "ankle"),
            ("ankle", "toe"),
        )
    ),
    ("spine", "left_shoulder"),
    ("spine", "right_shoulder"),
    ("pelvis", "left_hip"),
    ("pelvis", "right_hip"),
)
"""The stick figure drawn for the human motion, over the common body parts
(:data:`meshmimic_envs.human.motion.BODY_PARTS`)."""

CONTACT_BODIES: dict[str, str] = dict(zip(g1.CONTACT_NAMES, g1.END_EFFECTORS, strict=True))
"""Clip contact column -> the G1 body its label is drawn at."""


@dataclass(kw_only=True, eq=False)
class Playback:
    """N robots on one world, ``T`` frames at ``fps``; frame ``i`` of robot ``k`` is its state
    ``i / fps`` seconds after its start."""

    model: mujoco.MjModel
    """The world: terrain geoms (fixed) and one G1 (``nq`` = 36)."""
    fps: float
    """Frames per second (the clip's, 50 Hz)."""
    qpos: np.ndarray  # (N, T, nq)
    """Each robot's state at each frame; a robot that stopped early holds its last state."""
    length: np.ndarray  # (N,) int
    """Frames each robot has (the rest repeat its last state)."""
    ref_frame: np.ndarray  # (N, T) int
    """The clip frame each robot follows at each frame."""
    ghost_qpos: np.ndarray | None = None  # (N, T, nq)
    """The reference state drawn as a see-through ghost (rollouts), or None (a clip alone)."""
    contacts: np.ndarray | None = None  # (T_clip, C) bool
    """The clip's contact labels, indexed by :attr:`ref_frame`."""
    contact_names: tuple[str, ...] = ()
    rewards: dict[str, np.ndarray] = field(default_factory=dict)  # term -> (N, T)
    """Per-step reward terms (``info["reward_<term>"]``) of a rollout; NaN past a robot's end."""
    terminated: list[str | None] = field(default_factory=list)
    """Per robot, the termination terms that ended its episode (None: it did not terminate)."""
    offsets: np.ndarray | None = None  # (N, 3) m
    """Where each robot (and its ghost) is drawn relative to its simulated position."""
    title: str = ""
    scene_folder: Path | None = None
    """The scene's folder (its ``terrain.obj`` is drawn again beside each shifted robot)."""
    human: HumanTrack | None = None
    """The human motion at the clip's frames (filled in the background, see :meth:`load_human`)."""

    def __post_init__(self) -> None:
        if self.qpos.ndim != 3 or self.qpos.shape[2] != self.model.nq:
            raise InvalidConfig(
                f"Playback.qpos has shape {self.qpos.shape}, expected (N, T, {self.model.nq})"
            )
        if self.offsets is None:
            self.offsets = np.zeros((self.num_robots, 3))
        if not self.terminated:
            self.terminated = [None] * self.num_robots
        self._bodies: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def num_robots(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[1])

    def terminal_frame(self, robot: int) -> int | None:
        """The last frame of ``robot`` when its episode terminated, else None."""
        return int(self.length[robot]) - 1 if self.terminated[robot] else None

    def body_poses(self, which: str = "robot") -> tuple[np.ndarray, np.ndarray]:
        """``(xpos (N, T, nbody, 3), xmat (N, T, nbody, 3, 3))`` of ``which`` ("robot" or
        "ghost") by forward kinematics, computed once (about 30 us a frame)."""
        if which not in self._bodies:
            q = self.qpos if which == "robot" else self.ghost_qpos
            if q is None:
                raise InvalidConfig("this playback has no ghost (a clip alone has no reference)")
            self._bodies[which] = forward_kinematics(self.model, q)
        return self._bodies[which]

    def contact_state(self, frame: int) -> np.ndarray:
        """``(N, C)`` bool: which clip contacts hold at ``frame`` for each robot's reference."""
        if self.contacts is None:
            return np.zeros((self.num_robots, 0), dtype=bool)
        return self.contacts[self.ref_frame[:, frame]]


@dataclass(kw_only=True, eq=False)
class HumanTrack:
    """The human motion resampled at the clip's frames."""

    positions: np.ndarray  # (T_clip, P, 3) m, body parts in ``parts`` order
    parts: tuple[str, ...]
    bones: np.ndarray  # (B, 2) int indices into ``parts``
    source: str = ""


def forward_kinematics(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body positions and rotation matrices of every state in ``qpos`` ``(..., nq)``."""
    flat = qpos.reshape(-1, model.nq)
    data = mujoco.MjData(model)
    xpos = np.empty((len(flat), model.nbody, 3))
    xmat = np.empty((len(flat), model.nbody, 9))
    for i, q in enumerate(flat):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        xpos[i], xmat[i] = data.xpos, data.xmat
    lead = qpos.shape[:-1]
    return xpos.reshape(*lead, model.nbody, 3), xmat.reshape(*lead, model.nbody, 3, 3)


def world_model(scene, *, lite: bool = True) -> mujoco.MjModel:
    """The scene's terrain with one G1, for drawing: no convex collision pieces (the viewer only
    poses the robot) and, with ``lite``, the decimated meshes of :func:`.lite.lite_g1_spec`."""
    from meshmimic_envs.terrain import compose_scene

    robot = lite_g1_spec() if lite else None
    return compose_scene(scene.terrain, robot_spec=robot).compile()


def lateral_axis(clip) -> int:
    """The world axis (0: x, 1: y) across the clip's motion: robots are drawn side by side along
    it, so that they do not walk into each other's copy of the terrain."""
    pelvis = clip.body_index("pelvis") if "pelvis" in clip.body_names else 0
    travel = np.abs(clip.body_pos_w[-1, pelvis, :2] - clip.body_pos_w[0, pelvis, :2])
    return 0 if travel[1] > travel[0] else 1


def terrain_width(model: mujoco.MjModel, axis: int = 1) -> float:
    """The terrain solids' extent along ``axis`` in metres (0 for a floor alone): the
    world-fixed geoms other than planes, from their bounding boxes."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    lo, hi = np.inf, -np.inf
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != 0 or model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        pts = data.geom_xpos[g] + (centre + corners * half) @ data.geom_xmat[g].reshape(3, 3).T
        lo, hi = min(lo, pts[:, axis].min()), max(hi, pts[:, axis].max())
    return float(hi - lo) if hi > lo else 0.0


MIN_SPACING = 1.2
"""Metres between robots drawn side by side, at least (a G1 is about 0.5 m wide)."""


def auto_spacing(model: mujoco.MjModel, axis: int = 1) -> float:
    """Metres between robots drawn side by side: the terrain's width plus 0.5 m, so that each
    robot's copy of the terrain stands clear of its neighbour's, and at least
    :data:`MIN_SPACING`."""
    return max(MIN_SPACING, round(terrain_width(model, axis) + 0.5, 2))


def side_by_side(n: int, spacing: float, axis: int = 1) -> np.ndarray:
    """``(n, 3)`` offsets: robot k shifted ``k * spacing`` metres along ``axis`` (+y by
    default), robot 0 where it is."""
    offsets = np.zeros((n, 3))
    offsets[:, axis] = spacing * np.arange(n)
    return offsets


def check_starts(starts: list[int], num_frames: int, where: str = "--start") -> list[int]:
    if not starts:
        raise InvalidConfig(f"{where}: give at least one start frame")
    bad = [s for s in starts if not 0 <= s < num_frames]
    if bad:
        raise InvalidConfig(
            f"{where}: start frame(s) {bad} outside the clip's frames 0..{num_frames - 1}"
        )
    return [int(s) for s in starts]


def scene_playback(
    scene,
    *,
    starts: list[int] = (0,),
    spacing: float | None = None,
    model: mujoco.MjModel | None = None,
) -> Playback:
    """The scene's reference clip, posed kinematically, once per start frame (robot k plays the
    clip from ``starts[k]`` and holds its last frame), drawn ``spacing`` m apart along y
    (default :func:`auto_spacing`)."""
    from meshmimic_envs.clips import qpos_from_clip

    clip = scene.clip
    starts = check_starts(list(starts), clip.num_frames)
    q = qpos_from_clip(clip)  # (T, 36)
    length = np.array([clip.num_frames - s for s in starts])
    steps = np.arange(int(length.max()))
    ref = np.minimum(np.array(starts)[:, None] + steps[None], clip.num_frames - 1)
    model = model if model is not None else world_model(scene)
    axis = lateral_axis(clip)
    if spacing is None:
        spacing = auto_spacing(model, axis)
    return Playback(
        model=model,
        fps=float(clip.fps),
        qpos=q[ref],
        length=length,
        ref_frame=ref,
        contacts=np.asarray(clip.contacts, dtype=bool),
        contact_names=tuple(clip.contact_names),
        offsets=side_by_side(len(starts), spacing if len(starts) > 1 else 0.0, axis),
        title=f"{scene.name}: reference clip",
        scene_folder=scene.folder,
    )


def human_track(scene, num_frames: int, fps: float) -> HumanTrack | None:
    """The scene's human motion (from its recipe: the capture or the authored motion, before
    retargeting's scaling) at the clip's ``num_frames`` frames, or None where the scene has none
    that is cheap to get (a user's scene without a recipe, or CB1, whose motion comes from a
    reconstruction)."""
    from meshmimic_envs.scenes.recipes import SCENES, scene_recipe
    from meshmimic_envs.scenes.sources import source_motion_and_terrain

    if scene.name not in SCENES:
        return None
    recipe = scene_recipe(scene.name)
    if recipe.motion.kind == "capture":
        return None
    motion, _, _ = source_motion_and_terrain(recipe)
    parts = tuple(p for p in _part_order() if p in motion.parts)
    cols = [motion.joint_names.index(motion.parts[p]) for p in parts]
    t = np.arange(num_frames) / fps
    rows = np.minimum(np.round(t * motion.fps).astype(int), motion.num_frames - 1)
    index = {p: i for i, p in enumerate(parts)}
    bones = np.array([(index[a], index[b]) for a, b in HUMAN_BONES if a in index and b in index])
    return HumanTrack(
        positions=motion.positions[rows][:, cols], parts=parts, bones=bones, source=motion.source
    )


def _part_order() -> tuple[str, ...]:

    return BODY_PARTS


def load_human_async(playback: Playback, scene, on_ready=None) -> threading.Thread:
    """Fill ``playback.human`` in a daemon thread (0.1-2.6 s: the viewer shows the robot first);
    ``on_ready()`` is called after."""

    def work() -> None:
        try:
            clip = scene.clip
            playback.human = human_track(scene, clip.num_frames, float(clip.fps))
        except Exception as exc:  # a missing capture file must not take the viewer down
            print(f"meshmimic view: no human motion for {scene.name}: {exc}", flush=True)
            return
        if on_ready is not None and playback.human is not None:
            on_ready()

    thread = threading.Thread(target=work, name="human-motion", daemon=True)
    thread.start()
    return thread
