"""``RetargetResult``: what a retargeting run produced, and its metrics on the solved frames or the
shipped clip."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.clips.kinematics import qpos_from_clip
from meshmimic_envs.retarget.jumps import clip_jumps, jump_warnings
from meshmimic_envs.retarget.metrics import (
    contact_warnings,
    retarget_metrics,
    robot_stance,
    scene_model,
    stance_metrics,
    standing_metrics,
)


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """Everything a retargeting run produced (the clip and what the metrics need)."""

    clip: Clip
    """The G1 clip at ``cfg.clip_fps``."""
    qpos: np.ndarray  # (T, 36) at fps
    fps: float
    """Frame rate of ``qpos`` (the solve rate), Hz."""
    human_keypoints: np.ndarray  # (T, K, 3) scaled human, m
    human_contacts: np.ndarray  # (T, 4) bool
    robot_contacts: np.ndarray  # (T, 4) bool
    root_offsets: np.ndarray  # (T, 3) penetration correction, m
    scale: float
    seconds_per_frame: float
    """Solve time (meshes, SQP, penetration correction) per solved frame, s."""
    stance: np.ndarray | None = None  # (T, 2) bool
    """Feet the solve held as stance (human labels or robot-side stance), at ``fps``."""
    sole_offset: np.ndarray | None = None  # (T, 2) m
    """Marker-to-sole offset used for the feet's contact labels (:func:`estimate_sole_offset`)."""
    report: dict | None = None
    """What the run estimated (sole offsets per surface) and its warnings."""
    human_standing: np.ndarray | None = None  # (T, 2) bool
    """Where the human foot stands on the terrain it moved on (:func:`metrics.human_standing`)."""

    def metrics(self, terrain, *, model=None) -> dict:
        """:func:`metrics.retarget_metrics` of this run on ``terrain``, at the solve rate, with the
        robot-side stance measure (:func:`metrics.stance_metrics`) in ``model`` (default: the env
        model of ``terrain``) and the run's warnings (:func:`metrics.contact_warnings`)."""
        out = retarget_metrics(
            self.qpos,
            self.fps,
            terrain,
            self.human_contacts,
            seconds_per_frame=self.seconds_per_frame,
        )
        return self._with_stance(out, self.qpos, self.fps, terrain, model)

    def _with_stance(self, out: dict, qpos, fps, terrain, model, nearest=None) -> dict:
        model = model if model is not None else scene_model(terrain)
        rep = robot_stance(qpos, fps, model)
        stance = stance_metrics(qpos, fps, model, rep=rep)
        out["not_measured"].update(stance.pop("not_measured"))
        out["robot_stance"] = stance
        if self.human_standing is not None:
            standing = self.human_standing if nearest is None else self.human_standing[nearest]
            out["standing"] = standing_metrics(rep["clearance"], standing, fps)
        out["sole_offset"] = (self.report or {}).get("sole_offset")
        out["warnings"] = contact_warnings(self.human_keypoints, self.fps, self.human_contacts, out)
        # one-frame jumps of the shipped clip (retarget.jumps), kept apart from ``warnings`` so
        # that the committed scene cards stay as built (scenes.build leaves both out of the card)
        jumps = clip_jumps(self.clip.body_pos_w, self.clip.body_names, self.clip.fps)
        out["clip_jumps"] = jumps
        out["jump_warnings"] = jump_warnings(jumps)
        return out

    def clip_metrics(self, terrain, *, model=None) -> dict:
        """The same metrics on the shipped clip (``cfg.clip_fps``), human contacts taken from the
        nearest solved frame: what a scene card reports."""
        nearest = np.clip(
            np.round(np.arange(self.clip.num_frames) * self.fps / self.clip.fps),
            0,
            len(self.qpos) - 1,
        ).astype(int)
        qpos = qpos_from_clip(self.clip)
        out = retarget_metrics(
            qpos,
            self.clip.fps,
            terrain,
            self.human_contacts[nearest],
            seconds_per_frame=self.seconds_per_frame,
        )
        return self._with_stance(out, qpos, self.clip.fps, terrain, model, nearest)
