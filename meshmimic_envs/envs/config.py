"""Configuration of the tracking env: term dicts (mjlab style) and dataclasses with units.

``tracking_cfg(scene="CB2", state_estimation=False)`` returns a fresh config; a variant changes one
entry by key (``cfg.rewards["action_rate_l2"].weight = -0.2``, ``del
cfg.observations["policy"]["base_lin_vel_b"]``)."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from meshmimic_envs.envs.terms import observations as obs
from meshmimic_envs.envs.terms import rewards as rew
from meshmimic_envs.envs.terms import terminations as term
from meshmimic_envs.robots import g1


@dataclass(kw_only=True)
class ObsTermCfg:
    """One observation term."""

    func: Callable[..., np.ndarray]
    """``(env, **params) -> (n,)`` array."""
    params: dict = field(default_factory=dict)
    """Keyword arguments of ``func``."""
    noise: float = 0.0
    """Half-width of the uniform noise added in training, in the term's units (0: none)."""


@dataclass(kw_only=True)
class RewardTermCfg:
    """One reward term; the env adds ``weight * func(env, **params)``."""

    func: Callable[..., float]
    """``(env, **params) -> float``."""
    weight: float
    """Multiplier (negative for penalties)."""
    params: dict = field(default_factory=dict)
    """Keyword arguments of ``func`` (for ``..._error_exp`` terms: ``std`` in the error's units)."""


@dataclass(kw_only=True)
class TerminationTermCfg:
    """One termination term."""

    func: Callable[..., bool]
    """``(env, **params) -> bool``."""
    params: dict = field(default_factory=dict)
    """Keyword arguments of ``func`` (thresholds in m or unitless)."""
    time_out: bool = False
    """True: the term truncates (the clip ended) instead of terminating (a failure)."""


@dataclass(kw_only=True)
class RandomizationCfg:
    """Domain randomisation (BeyondMimic's events), drawn at every reset except ``push``."""

    enabled: bool = True
    """False turns all of it off (``play=True``)."""
    friction_range: tuple[float, float] = (0.3, 1.6)
    """Sliding friction coefficient of the robot's collision geoms, uniform (unitless)."""
    torso_com_offset: tuple[float, float, float] = (0.025, 0.05, 0.05)
    """Half-widths of the uniform torso centre-of-mass offset, x y z in the torso frame, m."""
    joint_offset: float = 0.01
    """Half-width of the uniform per-joint offset of the default pose (encoder calibration error),
    rad."""
    push_interval_s: tuple[float, float] = (1.0, 3.0)
    """Time between pushes, uniform, s."""
    push_lin_vel: tuple[float, float, float] = (0.5, 0.5, 0.2)
    """Half-widths of the uniform pelvis velocity change of a push, x y z world, m/s."""
    push_ang_vel: tuple[float, float, float] = (0.52, 0.52, 0.78)
    """Half-widths of the uniform pelvis angular velocity change of a push, r p y, rad/s."""


@dataclass(kw_only=True)
class SamplingCfg:
    """Reference-state initialisation: adaptive start frames and start noise (BeyondMimic)."""

    adaptive: bool = True
    """Sample start frames by failure-weighted bins (else uniformly)."""
    bin_duration_s: float = 1.0
    """Length of one sampling bin, s."""
    uniform_ratio: float = 0.1
    """Probability mass spread uniformly over the bins (unitless)."""
    kernel_size: int = 1
    """Bins before a failing bin that share its weight (exponential kernel)."""
    kernel_decay: float = 0.8
    """Decay of the kernel per bin (unitless)."""
    failure_ema: float = 0.01
    """Weight of one episode's outcome in the exponential moving average of a bin's failure rate."""
    root_pos_noise: tuple[float, float, float] = (0.05, 0.05, 0.01)
    """Half-widths of the uniform start offset of the pelvis, x y z, m."""
    root_rot_noise: tuple[float, float, float] = (0.1, 0.1, 0.2)
    """Half-widths of the uniform start rotation of the pelvis, roll pitch yaw, rad."""
    root_lin_vel_noise: tuple[float, float, float] = (0.5, 0.5, 0.2)
    """Half-widths of the uniform start pelvis velocity offset, m/s."""
    root_ang_vel_noise: tuple[float, float, float] = (0.52, 0.52, 0.78)
    """Half-widths of the uniform start pelvis angular velocity offset, rad/s."""
    joint_pos_noise: float = 0.1
    """Half-width of the uniform start joint position offset (clipped to the limits), rad."""


@dataclass(kw_only=True)
class TrackingCfg:
    """The tracking MDP of a ``MeshMimic-<Scene>-v0`` env."""

    scene: str | None = None
    """Scene name under ``datasets_root()`` (``"CB2"``); or give ``scene_dir``."""
    scene_dir: str | os.PathLike | None = None
    """Path of a scene folder; wins over ``scene``."""
    state_estimation: bool = True
    """False drops the torso position and base linear velocity from the policy (``-NoStateEst``)."""
    play: bool = False
    """Evaluation: no observation noise, no randomisation, start at frame 0 without noise."""
    decimation: int = 4
    """Physics steps per control step (5 ms each: 200 Hz physics, 50 Hz control)."""
    history_steps: int = 5
    """Past reference frames in the policy's reference joint terms."""
    future_steps: int = 5
    """Future reference frames in the policy's reference joint terms."""
    anchor_body: str = g1.ANCHOR_BODY
    """The body the MDP is anchored to."""
    tracked_bodies: tuple[str, ...] = g1.TRACKED_BODIES
    """Bodies compared by the tracking rewards and given to the critic."""
    end_effectors: tuple[str, ...] = g1.END_EFFECTORS
    """Bodies whose height error terminates an episode."""
    allowed_contact_bodies: tuple[str, ...] = g1.FEET + g1.HANDS
    """Bodies whose contacts are not penalised."""
    action_limit: float = 5.0
    """Bound of the action space, in units of the action scale."""
    action_offset: Literal["default", "reference"] = "default"
    """What an action is relative to. ``"default"``: PD target ``q0 + scale * a`` (BeyondMimic).
    ``"reference"`` (residual): PD target ``q^ref_t + (q0 - q0_nominal) + scale * a``, so the zero
    action replays the clip; the env then records and observes the equivalent ``"default"`` action
    ``a + (q^ref_t - q0_nominal) / scale``, and the rewards, terminations and observations are the
    ``"default"`` MDP's."""
    soft_joint_limit_factor: float = 0.9
    """Fraction of each joint's range (about its middle) inside which no limit penalty applies."""
    height_scan_size: int = 11
    """Points per side of the critic's square height grid."""
    height_scan_spacing: float = 0.1
    """Spacing of the height grid, m."""
    height_raster_resolution: float = 0.02
    """Cell size of the height raster sampled once from the terrain, m."""
    height_raster_margin: float = 2.0
    """Raster margin around the terrain and the clip's footprint, m."""
    observations: dict[str, dict[str, ObsTermCfg]]
    """Groups ``policy`` and ``critic`` of observation terms, in order."""
    rewards: dict[str, RewardTermCfg]
    """Reward terms by name (``reward = sum weight * term``, not scaled by dt)."""
    terminations: dict[str, TerminationTermCfg]
    """Termination and truncation terms by name."""
    randomization: RandomizationCfg = field(default_factory=RandomizationCfg)
    """Domain randomisation."""
    sampling: SamplingCfg = field(default_factory=SamplingCfg)
    """Start-state sampling."""
    policy_noise: bool = True
    """Add each policy term's noise (off when ``play``)."""


def policy_terms(*, state_estimation: bool = True) -> dict[str, ObsTermCfg]:
    """The actor's terms, with BeyondMimic's noise levels (uniform half-widths)."""
    terms = {
        "ref_joint_pos": ObsTermCfg(func=obs.ref_joint_pos),
        "ref_joint_vel": ObsTermCfg(func=obs.ref_joint_vel),
        "ref_anchor_pos_b": ObsTermCfg(func=obs.ref_anchor_pos_b, noise=0.25),
        "ref_anchor_ori_b": ObsTermCfg(func=obs.ref_anchor_ori_b, noise=0.05),
        "base_lin_vel_b": ObsTermCfg(func=obs.base_lin_vel_b, noise=0.5),
        "base_ang_vel_b": ObsTermCfg(func=obs.base_ang_vel_b, noise=0.2),
        "joint_pos_rel": ObsTermCfg(func=obs.joint_pos_rel, noise=0.01),
        "joint_vel": ObsTermCfg(func=obs.joint_vel, noise=0.5),
        "last_action": ObsTermCfg(func=obs.last_action),
    }
    if not state_estimation:
        del terms["ref_anchor_pos_b"], terms["base_lin_vel_b"]
    return terms


def critic_terms() -> dict[str, ObsTermCfg]:
    """The critic's terms: the full policy terms without noise plus privileged state."""
    terms = {k: ObsTermCfg(func=v.func, params=dict(v.params)) for k, v in policy_terms().items()}
    terms.update(
        body_pos_b=ObsTermCfg(func=obs.body_pos_b),
        body_ori_b=ObsTermCfg(func=obs.body_ori_b),
        height_scan=ObsTermCfg(func=obs.height_scan),
        anchor_pos_w=ObsTermCfg(func=obs.anchor_pos_w),
    )
    return terms


def reward_terms() -> dict[str, RewardTermCfg]:
    """BeyondMimic's reward: weights and stds (m, rad, m/s, rad/s)."""
    return {
        "anchor_pos_error_exp": RewardTermCfg(
            func=rew.anchor_pos_error_exp, weight=0.5, params={"std": 0.3}
        ),
        "anchor_ori_error_exp": RewardTermCfg(
            func=rew.anchor_ori_error_exp, weight=0.5, params={"std": 0.4}
        ),
        "body_pos_error_exp": RewardTermCfg(
            func=rew.body_pos_error_exp, weight=1.0, params={"std": 0.3}
        ),
        "body_ori_error_exp": RewardTermCfg(
            func=rew.body_ori_error_exp, weight=1.0, params={"std": 0.4}
        ),
        "body_lin_vel_error_exp": RewardTermCfg(
            func=rew.body_lin_vel_error_exp, weight=1.0, params={"std": 1.0}
        ),
        "body_ang_vel_error_exp": RewardTermCfg(
            func=rew.body_ang_vel_error_exp, weight=1.0, params={"std": 3.14}
        ),
        "action_rate_l2": RewardTermCfg(func=rew.action_rate_l2, weight=-0.1),
        "joint_pos_limits": RewardTermCfg(func=rew.joint_pos_limits, weight=-10.0),
        "undesired_contacts": RewardTermCfg(func=rew.undesired_contacts, weight=-0.1),
    }


def termination_terms() -> dict[str, TerminationTermCfg]:
    """BeyondMimic's failure terms (thresholds in m; unitless for the gravity direction) and the
    time-out."""
    return {
        "bad_anchor_pos_z": TerminationTermCfg(
            func=term.bad_anchor_pos_z, params={"threshold": 0.25}
        ),
        "bad_anchor_ori": TerminationTermCfg(func=term.bad_anchor_ori, params={"threshold": 0.8}),
        "bad_ee_pos_z": TerminationTermCfg(func=term.bad_ee_pos_z, params={"threshold": 0.25}),
        "time_out": TerminationTermCfg(func=term.time_out, time_out=True),
    }


def tracking_cfg(
    *,
    scene: str | None = None,
    scene_dir: str | os.PathLike | None = None,
    state_estimation: bool = True,
    play: bool = False,
) -> TrackingCfg:
    """A fresh tracking config (``play=True``: no noise, no randomisation, start at frame 0)."""
    cfg = TrackingCfg(
        scene=scene,
        scene_dir=Path(scene_dir) if scene_dir is not None else None,
        state_estimation=state_estimation,
        play=play,
        observations={
            "policy": policy_terms(state_estimation=state_estimation),
            "critic": critic_terms(),
        },
        rewards=reward_terms(),
        terminations=termination_terms(),
    )
    if play:
        cfg.policy_noise = False
        cfg.randomization.enabled = False
        cfg.sampling.adaptive = False
    return cfg
