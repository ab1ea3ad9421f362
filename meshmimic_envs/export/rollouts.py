"""Policy rollouts of a Gymnasium env as LeRobot episodes: observations, PD-target actions, rewards,
done flags.

Works against the plain Gymnasium API of the MeshMimic envs: a Dict observation with ``policy`` and
``critic`` entries, a Box action, and ``env.unwrapped.default_joint_pos`` /
``env.unwrapped.action_scale`` (falling back to the G1 constants for a 29-dimensional action). Frame
``t`` holds the observation before step ``t``, the action taken, and what that step returned::

    observation.state       (P,)   the flattened ``policy`` observation
    observation.critic      (Q,)   the ``critic`` (privileged) observation, when the env has one
    observation.images.<c>  (H, W, 3) uint8 video (``render=True``, ``render_mode="rgb_array"``)
    action                  (A,)   PD targets, rad: ``default_joint_pos + action_scale * a``, with
                                   ``a`` the raw action clipped to the action space
    action.raw              (A,)   the policy output as given to ``env.step``
    next.reward             (1,)   reward of the step
    next.done               (1,)   bool, ``terminated or truncated``
    next.terminated         (1,)   bool, a failure term ended the episode
    next.truncated          (1,)   bool, time limit or clip end
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.export.lerobot_writer import DatasetCard, EpisodeData, Mode, export_lerobot
from meshmimic_envs.export.policies import (
    Policy,
    ScenePolicy,
    bundle_policy,
    load_policy,
    policies_root,
    scene_policy,
    zero_policy,
)
from meshmimic_envs.export.rollout_features import (
    control_fps,
    pd_target_map,
    rollout_features,
    term_element_names,
)

__all__ = [
    "Policy",
    "REFERENCE",
    "ScenePolicy",
    "bundle_policy",
    "control_fps",
    "export_rollouts",
    "load_policy",
    "make_env",
    "pd_target_map",
    "policies_root",
    "record_reference_replay",
    "record_rollouts",
    "replay_windows",
    "rollout_features",
    "scene_policy",
    "spread_start_frames",
    "term_element_names",
    "zero_policy",
]


def make_env(env_id: str, **kwargs) -> gym.Env:
    """``gymnasium.make(env_id)`` after ``import meshmimic_envs``; :class:`NameNotFound` lists the
    MeshMimic ids."""

    if env_id not in gym.registry:
        ids = sorted(k for k in gym.registry if k.startswith("MeshMimic"))
        raise NameNotFound(
            "environment",
            env_id,
            ids or ["(no MeshMimic env registered yet)"],
            "gymnasium.registry",
        )
    return gym.make(env_id, **kwargs)


REFERENCE = "reference"
"""``policy=REFERENCE``: the reference replay (:func:`record_reference_replay`)."""


def _tracking_env(env: gym.Env):
    """``env.unwrapped`` if it is a MeshMimic tracking env (a reference clip, start frames), else
    None."""
    base = env.unwrapped
    ok = all(hasattr(base, a) for a in ("ref", "set_reference_state", "observe", "frame"))
    return base if ok else None


def spread_start_frames(num_frames: int, episodes: int, min_steps: int) -> list[int]:
    """``episodes`` start frames spread evenly over a clip of ``num_frames`` frames, each with at
    least ``min_steps`` control steps after it (where the clip is long enough): the middles of
    ``episodes`` equal bins of ``[0, num_frames - 1 - min_steps]``."""
    span = max(0, num_frames - 1 - min_steps)
    return [min(int((i + 0.5) * span / episodes), num_frames - 2) for i in range(episodes)]


def replay_windows(
    num_frames: int, episodes: int, *, min_steps: int = 1, max_steps: int | None = None
) -> list[tuple[int, int]]:
    """``(start_frame, steps)`` of each reference-replay episode: ``episodes`` disjoint windows
    that cover the clip's ``num_frames - 1`` steps, each at least ``min_steps`` long (at most the
    clip) and at most ``max_steps``; windows that do not fit side by side are spread evenly over
    the clip and overlap.

    Raises:
        InvalidConfig: more episodes than distinct start frames for windows of that length.
    """
    steps = num_frames - 1
    length = min(steps, max(steps // episodes, min_steps))
    if max_steps:
        length = min(length, max_steps)
    if length * episodes <= steps:
        return [(i * length, length) for i in range(episodes)]
    span = steps - length
    if episodes > span + 1:
        raise InvalidConfig(
            f"{episodes} reference-replay episodes of {length} steps do not fit a clip of "
            f"{steps} steps (at most {span + 1} distinct windows); give fewer episodes or "
            "a smaller max_steps"
        )
    return [(round(i * span / (episodes - 1)), length) for i in range(episodes)]


def _pd_target(base, raw: np.ndarray, default: np.ndarray, scale: np.ndarray, low, high):
    """The PD target the env commanded for ``raw``: a MeshMimic env's own ``default_joint_pos +
    action_scale * action`` (after its residual offset and per-episode joint offsets), else
    ``default + scale * clip(raw)``."""
    action = getattr(base, "action", None)
    q0 = getattr(base, "default_joint_pos", None)
    if action is not None and q0 is not None and np.shape(action) == raw.shape:
        return np.asarray(q0) + np.asarray(base.action_scale) * np.asarray(action)
    return default + scale * np.clip(raw, low, high)


def _empty_rows() -> dict[str, list]:
    keys = (
        "observation.state",
        "observation.critic",
        "action",
        "action.raw",
        "next.reward",
        "next.terminated",
        "next.truncated",
        "image",
    )
    return {k: [] for k in keys}


def _add_obs(rows: dict[str, list], obs) -> None:
    if isinstance(obs, dict):
        rows["observation.state"].append(np.ravel(obs["policy"]))
        if "critic" in obs:
            rows["observation.critic"].append(np.ravel(obs["critic"]))
    else:
        rows["observation.state"].append(np.ravel(obs))


def _episode(rows: dict[str, list], task: str, camera: str, metadata: dict) -> EpisodeData:
    frames = {k: np.asarray(v) for k, v in rows.items() if v and k != "image"}
    frames["next.done"] = frames["next.terminated"] | frames["next.truncated"]
    if rows["image"]:
        frames[f"observation.images.{camera}"] = np.stack(rows["image"])
    return EpisodeData(
        task=task,
        frames=frames,
        metadata={**metadata, "terminated": bool(frames["next.terminated"][-1])},
    )


def record_rollouts(
    env: gym.Env,
    episodes: int,
    *,
    policy: Policy | None = None,
    seed: int = 0,
    max_steps: int | None = None,
    task: str = "",
    render: bool = False,
    camera: str = "render",
    start_frames: list[int] | None = None,
) -> Iterator[EpisodeData]:
    """Run ``policy`` for ``episodes`` episodes (reset with seeds ``seed, seed + 1, ...``) and
    yield each as it ends.

    Args:
        policy: ``obs -> action``; None is :func:`zero_policy` (give it explicitly: zero actions
            make a poor dataset).
        start_frames: reference frame of each episode's reset (``reset(options={"frame": f})``,
            MeshMimic envs); None: the env's own start-state distribution.

    An episode ends at ``terminated or truncated`` or after ``max_steps`` steps (default: the env's
    ``max_episode_steps``, else 10,000); the last frame of a cut episode has ``next.done`` False.
    """
    policy = policy or zero_policy(env)
    default, scale = pd_target_map(env)
    limit = max_steps or (
        env.spec.max_episode_steps if env.spec and env.spec.max_episode_steps else 10_000
    )
    env_name = env.spec.id if env.spec else type(env.unwrapped).__name__
    task = task or f"Track the reference motion of {env_name}"
    low, high = env.action_space.low, env.action_space.high
    if start_frames is not None and len(start_frames) != episodes:
        raise InvalidConfig(f"{len(start_frames)} start frames for {episodes} episodes")
    base = env.unwrapped
    for ep in range(episodes):
        options = {"frame": int(start_frames[ep])} if start_frames is not None else None
        obs, info = env.reset(seed=seed + ep, options=options)
        rows = _empty_rows()
        ret = 0.0
        for _ in range(limit):
            if render:
                rows["image"].append(np.asarray(env.render(), dtype=np.uint8))
            raw = np.asarray(policy(obs), dtype=np.float64).reshape(env.action_space.shape)
            _add_obs(rows, obs)
            obs, reward, terminated, truncated, _ = env.step(raw.astype(env.action_space.dtype))
            rows["action.raw"].append(raw.ravel())
            rows["action"].append(_pd_target(base, raw, default, scale, low, high).ravel())
            rows["next.reward"].append(float(reward))
            rows["next.terminated"].append(bool(terminated))
            rows["next.truncated"].append(bool(truncated))
            ret += float(reward)
            if terminated or truncated:
                break
        meta = {"kind": "rollout", "seed": seed + ep, "return": ret}
        if isinstance(info, dict) and "start_frame" in info:
            meta["start_frame"] = int(info["start_frame"])
        yield _episode(rows, task, camera, meta)


def record_reference_replay(
    env: gym.Env,
    episodes: int,
    *,
    seed: int = 0,
    max_steps: int | None = None,
    min_steps: int | None = None,
    task: str = "",
    render: bool = False,
    camera: str = "render",
) -> Iterator[EpisodeData]:
    """The reference replay of a MeshMimic env's clip as ``episodes`` episodes (disjoint windows,
    :func:`replay_windows`, at least ``min_steps`` long, default 2 s): what a perfect tracker
    observes and commands.

    Frame ``t`` (reference frame ``f``): the robot is put exactly in the reference state of ``f``
    (``set_reference_state``, no noise), the observation is read there, and the action is the PD
    target that reproduces the reference, ``q^ref[f + 1]`` (``action``; ``action.raw`` is
    ``(q^ref[f + 1] - q0) / action_scale``, clipped to the action space). ``next.reward`` and the
    flags are those of one env step with that action from the reference state (``next.truncated``
    at the clip's end).

    Raises:
        InvalidConfig: ``env`` is not a MeshMimic tracking env (no reference clip to replay).
    """
    base = _tracking_env(env)
    if base is None:
        raise InvalidConfig(
            f"env {env.spec.id if env.spec else env} has no reference clip to replay "
            "(needs a MeshMimic env); give a policy"
        )
    env_name = env.spec.id if env.spec else type(base).__name__
    task = task or f"Track the reference motion of {env_name}"
    low, high = env.action_space.low, env.action_space.high
    residual = getattr(base, "_action_offset", None)
    min_steps = 2 * control_fps(env) if min_steps is None else min_steps
    windows = replay_windows(
        base.ref.num_frames, episodes, min_steps=min_steps, max_steps=max_steps
    )
    for ep, (start, steps) in enumerate(windows):
        env.reset(seed=seed + ep, options={"frame": start, "noise": False})
        rows = _empty_rows()
        ret = 0.0
        for t in range(steps):
            frame = start + t
            base.set_reference_state(frame)
            if render:
                rows["image"].append(np.asarray(env.render(), dtype=np.uint8))
            _add_obs(rows, base.observe())
            target = base.ref.joint_pos[frame + 1]
            raw = np.clip((target - base.default_joint_pos) / base.action_scale, low, high)
            given = raw - residual[frame] if residual is not None else raw
            _, reward, terminated, truncated, _ = env.step(given.astype(env.action_space.dtype))
            rows["action.raw"].append(raw)
            rows["action"].append(base.default_joint_pos + base.action_scale * raw)
            rows["next.reward"].append(float(reward))
            rows["next.terminated"].append(bool(terminated))
            rows["next.truncated"].append(bool(truncated))
            ret += float(reward)
        yield _episode(
            rows,
            task,
            camera,
            {"kind": "reference_replay", "start_frame": start, "seed": seed + ep, "return": ret},
        )


# ---------------------------------------------------------------- the scenes' trained policies


def export_rollouts(
    env_or_id: gym.Env | str,
    episodes: int,
    root: str | os.PathLike,
    *,
    policy: Policy | str | os.PathLike | None = None,
    seed: int = 0,
    max_steps: int | None = None,
    card: DatasetCard | None = None,
    terrain_mesh: str | os.PathLike | None = None,
    mode: Mode = "create",
    render: bool = False,
    progress: bool = False,
    start_frames: list[int] | Literal["spread", "env"] = "spread",
    min_steps: int | None = None,
    play: bool = True,
) -> Path:
    """Roll ``policy`` out in the env for ``episodes`` episodes and write them as a LeRobot dataset
    at ``root``.

    Args:
        env_or_id: a Gymnasium env, or an id for :func:`make_env` (closed afterwards; a MeshMimic
            id is made with ``play=play``).
        policy: None or ``"reference"``: the reference replay (:func:`record_reference_replay`,
            MeshMimic envs only); a callable ``obs -> action``; a ``.onnx``/``.zip`` file
            (:func:`load_policy`) or a policy bundle folder; :func:`zero_policy` (``"zero"``) only
            when asked for.
        start_frames: for a policy on a MeshMimic env, the reference frame of each episode's
            reset: ``"spread"`` (:func:`spread_start_frames`, each episode runs to the clip's end
            or a failure), ``"env"`` (the env's own start distribution), or a list.
        min_steps: steps kept after the last ``"spread"`` start frame, and the shortest
            reference-replay window (default 2 s of control steps).
        render: also record ``env.render()`` frames (the env needs ``render_mode="rgb_array"``) as a
            video.

    Raises:
        InvalidConfig: unusable env or policy file. DatasetExists, InvalidDataset: see
            :func:`export_lerobot`.
    """
    if episodes < 1:
        raise InvalidConfig(f"episodes must be >= 1, got {episodes}")
    owned = isinstance(env_or_id, str)
    if owned:
        kwargs = {"render_mode": "rgb_array"} if render else {}
        if env_or_id.startswith("MeshMimic"):
            kwargs["play"] = play
        env = make_env(env_or_id, **kwargs)
    else:
        env = env_or_id
    try:
        replay = policy is None or (isinstance(policy, str) and policy == REFERENCE)
        if isinstance(policy, str) and policy == "zero":
            policy = zero_policy(env)
        elif not replay and isinstance(policy, (str, os.PathLike)):
            path = Path(policy)
            policy = bundle_policy(path) if path.is_dir() else load_policy(path)
        image_shape = None
        if render:
            env.reset(seed=seed)
            frame = env.render()
            if frame is None:
                raise InvalidConfig("render=True needs an env made with render_mode='rgb_array'")
            image_shape = tuple(np.asarray(frame).shape)
        features = rollout_features(env, image_shape=image_shape)
        env_name = env.spec.id if env.spec else type(env.unwrapped).__name__
        what = "reference replay" if replay else "policy rollouts"
        if card is None and mode != "append":
            card = DatasetCard(
                title=f"{env_name} {what}", description=f"{episodes} episodes of {env_name}."
            )
        if replay:
            stream = record_reference_replay(
                env, episodes, seed=seed, max_steps=max_steps, min_steps=min_steps, render=render
            )
        else:
            frames = None
            base = _tracking_env(env)
            if isinstance(start_frames, (list, tuple)):
                frames = [int(f) for f in start_frames]
            elif start_frames == "spread" and base is not None:
                fps = control_fps(env)
                frames = spread_start_frames(
                    base.ref.num_frames, episodes, 2 * fps if min_steps is None else min_steps
                )
            stream = record_rollouts(
                env,
                episodes,
                policy=policy,
                seed=seed,
                max_steps=max_steps,
                render=render,
                start_frames=frames,
            )
        return export_lerobot(
            root,
            stream,
            features=features,
            fps=control_fps(env),
            card=card,
            terrain_mesh=terrain_mesh,
            mode=mode,
            progress=progress,
        )
    finally:
        if owned:
            env.close()
