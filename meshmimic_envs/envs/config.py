"""Configuration of the tracking env: the default term dicts (mjlab style) and the presets.

``tracking_cfg(scene="CB2", state_estimation=False)`` returns a fresh config; a variant changes one
entry by key (``cfg.rewards["action_rate_l2"].weight = -0.2``, ``del
cfg.observations["policy"]["base_lin_vel_b"]``). The types (:class:`TrackingCfg`, the term
configs) and their JSON form are in :mod:`meshmimic_envs.envs.config_types`, re-exported here.
The presets of ``gym.make`` / ``MeshMimicEnv`` (``play``, ``gentle``, ``action_offset``,
``state_estimation``) are functions of a config here (:func:`resolve_cfg`), not extra env ids."""

from __future__ import annotations

import dataclasses
import os
from typing import Literal

from meshmimic_envs.envs import contract
from meshmimic_envs.envs.config_types import (
    ACTION_OFFSETS,
    SCHEMA_VERSION,
    ObsTermCfg,
    RandomizationCfg,
    RewardTermCfg,
    SamplingCfg,
    TerminationTermCfg,
    TrackingCfg,
)
from meshmimic_envs.errors import InvalidConfig

__all__ = [
    "ACTION_OFFSETS",
    "GENTLE_FRICTION",
    "GENTLE_SCALE",
    "SCHEMA_VERSION",
    "ObsTermCfg",
    "RandomizationCfg",
    "RewardTermCfg",
    "SamplingCfg",
    "TerminationTermCfg",
    "TrackingCfg",
    "apply_gentle",
    "apply_play",
    "apply_state_estimation",
    "critic_terms",
    "policy_terms",
    "resolve_cfg",
    "reward_terms",
    "termination_terms",
    "tracking_cfg",
]

GENTLE_SCALE = 0.3
"""The gentle distribution's factor on the start-state noise half-widths and the torso CoM / joint
offsets (unitless)."""
GENTLE_FRICTION = (0.6, 1.2)
"""The gentle distribution's friction coefficient range (unitless)."""


def policy_terms(*, state_estimation: bool = True) -> dict[str, ObsTermCfg]:
    """The actor's terms in the contract's order (:mod:`~meshmimic_envs.envs.contract`), with
    BeyondMimic's noise levels (uniform half-widths)."""
    noise = {
        "ref_anchor_pos_b": 0.25,
        "ref_anchor_ori_b": 0.05,
        "base_lin_vel_b": 0.5,
        "base_ang_vel_b": 0.2,
        "joint_pos_rel": 0.01,
        "joint_vel": 0.5,
    }
    return {
        name: ObsTermCfg(term=name, noise=noise.get(name, 0.0))
        for name in contract.policy_term_names(state_estimation=state_estimation)
    }


def critic_terms() -> dict[str, ObsTermCfg]:
    """The critic's terms: the full policy terms without noise plus privileged state."""
    terms = {k: ObsTermCfg(term=v.term, params=dict(v.params)) for k, v in policy_terms().items()}
    terms.update({name: ObsTermCfg(term=name) for name in contract.CRITIC_PRIVILEGED_TERMS})
    return terms


def reward_terms() -> dict[str, RewardTermCfg]:
    """BeyondMimic's reward: weights and stds (m, rad, m/s, rad/s)."""
    tracking = {  # name: (weight, std)
        "anchor_pos_error_exp": (0.5, 0.3),
        "anchor_ori_error_exp": (0.5, 0.4),
        "body_pos_error_exp": (1.0, 0.3),
        "body_ori_error_exp": (1.0, 0.4),
        "body_lin_vel_error_exp": (1.0, 1.0),
        "body_ang_vel_error_exp": (1.0, 3.14),
    }
    terms = {
        name: RewardTermCfg(term=name, weight=w, params={"std": std})
        for name, (w, std) in tracking.items()
    }
    for name, w in (
        ("action_rate_l2", -0.1),
        ("joint_pos_limits", -10.0),
        ("undesired_contacts", -0.1),
    ):
        terms[name] = RewardTermCfg(term=name, weight=w)
    return terms


def termination_terms() -> dict[str, TerminationTermCfg]:
    """BeyondMimic's failure terms (thresholds in m; unitless for the gravity direction) and the
    time-out."""
    return {
        "bad_anchor_pos_z": TerminationTermCfg(term="bad_anchor_pos_z", params={"threshold": 0.25}),
        "bad_anchor_ori": TerminationTermCfg(term="bad_anchor_ori", params={"threshold": 0.8}),
        "bad_ee_pos_z": TerminationTermCfg(term="bad_ee_pos_z", params={"threshold": 0.25}),
        "time_out": TerminationTermCfg(term="time_out", time_out=True),
    }


def apply_play(cfg: TrackingCfg) -> TrackingCfg:
    """Evaluation mode, in place: no observation noise, no randomisation, start at frame 0 without
    noise (the MDP's terms unchanged). Returns ``cfg``."""
    cfg.play = True
    cfg.policy_noise = False
    cfg.randomization.enabled = False
    cfg.sampling.adaptive = False
    return cfg


def apply_gentle(cfg: TrackingCfg) -> TrackingCfg:
    """The gentle training distribution, in place (see :mod:`meshmimic_envs.train.gentle`): no
    pushes, start noise and calibration offsets times :data:`GENTLE_SCALE`, friction in
    :data:`GENTLE_FRICTION`; the MDP's terms unchanged. Returns ``cfg``."""
    r, s = cfg.randomization, cfg.sampling
    cfg.randomization = dataclasses.replace(
        r,
        friction_range=GENTLE_FRICTION,
        torso_com_offset=tuple(GENTLE_SCALE * x for x in r.torso_com_offset),
        joint_offset=GENTLE_SCALE * r.joint_offset,
        push_interval_s=(1e9, 1e9),  # never within an episode
    )
    cfg.sampling = dataclasses.replace(
        s,
        root_pos_noise=tuple(GENTLE_SCALE * x for x in s.root_pos_noise),
        root_rot_noise=tuple(GENTLE_SCALE * x for x in s.root_rot_noise),
        root_lin_vel_noise=tuple(GENTLE_SCALE * x for x in s.root_lin_vel_noise),
        root_ang_vel_noise=tuple(GENTLE_SCALE * x for x in s.root_ang_vel_noise),
        joint_pos_noise=GENTLE_SCALE * s.joint_pos_noise,
    )
    return cfg


def apply_state_estimation(cfg: TrackingCfg) -> TrackingCfg:
    """Make the policy group follow ``cfg.state_estimation``, in place: without state estimation
    the :data:`~meshmimic_envs.envs.contract.STATE_ESTIMATION_TERMS` are dropped. Returns
    ``cfg``."""
    if not cfg.state_estimation and "policy" in cfg.observations:
        policy = cfg.observations["policy"]
        for name in [k for k, t in policy.items() if t.term in contract.STATE_ESTIMATION_TERMS]:
            del policy[name]
    return cfg


def tracking_cfg(
    *,
    scene: str | None = None,
    scene_dir: str | os.PathLike | None = None,
    state_estimation: bool = True,
    play: bool = False,
    gentle: bool = False,
    action_offset: Literal["default", "reference"] = "default",
) -> TrackingCfg:
    """A fresh tracking config with the presets applied: ``play=True`` no noise, no
    randomisation, start at frame 0 (wins over ``gentle``); ``gentle=True`` the gentle training
    distribution; ``action_offset="reference"`` residual actions; ``state_estimation=False`` the
    ``-NoStateEst`` policy group."""
    cfg = TrackingCfg(
        scene=scene,
        scene_dir=scene_dir,
        state_estimation=state_estimation,
        action_offset=action_offset,
        observations={
            "policy": policy_terms(state_estimation=state_estimation),
            "critic": critic_terms(),
        },
        rewards=reward_terms(),
        terminations=termination_terms(),
    )
    if play:
        apply_play(cfg)
    elif gentle:
        apply_gentle(cfg)
    return cfg


def resolve_cfg(
    *,
    cfg: TrackingCfg | dict | None = None,
    scene: str | None = None,
    scene_dir: str | os.PathLike | None = None,
    state_estimation: bool = True,
    play: bool = False,
    gentle: bool | None = None,
    action_offset: str | None = None,
) -> TrackingCfg:
    """The config an env of these ``gym.make`` / ``MeshMimicEnv`` arguments runs (a new object).

    Without ``cfg``: :func:`tracking_cfg` of the other arguments. With ``cfg`` (a
    :class:`TrackingCfg` or its :meth:`~TrackingCfg.to_dict` form, e.g. a run's recorded config):
    a copy of it, which wins over ``scene``, ``scene_dir`` and ``state_estimation`` (the registered
    id's own arguments); ``play=True`` is applied on top (evaluation of a recorded config);
    ``gentle`` and ``action_offset`` must then be left out. Either way the policy group follows
    ``state_estimation`` (:func:`apply_state_estimation`).

    Raises:
        InvalidConfig: ``cfg`` together with ``gentle``/``action_offset``, or a bad value.
    """
    if cfg is None:
        out = tracking_cfg(
            scene=scene,
            scene_dir=scene_dir,
            state_estimation=state_estimation,
            play=play,
            gentle=bool(gentle),
            action_offset=action_offset or "default",
        )
    else:
        if gentle is not None or action_offset is not None:
            raise InvalidConfig(
                "give either cfg= or the presets gentle=/action_offset=, not both (a recorded "
                "config already holds its distribution and action offset)"
            )
        if isinstance(cfg, dict):
            out = TrackingCfg.from_dict(cfg)
        elif isinstance(cfg, TrackingCfg):
            out = cfg.copy()
        else:
            raise InvalidConfig(
                f"cfg must be a TrackingCfg or its to_dict() form, got {type(cfg).__name__}"
            )
        if play:
            apply_play(out)
    return apply_state_estimation(out)
