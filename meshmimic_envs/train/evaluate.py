"""``evaluate(run_dir, episodes=K)``: tracking quality of a trained policy with randomisation off.

Each episode starts the env with ``play=True`` (no observation noise, no domain randomisation, start
at the clip's first frame) and runs the deterministic policy until a failure term fires or the clip
ends. Per control step ``t``, with ``p_b`` the robot's and ``p^ref_b`` the reference's world
positions of the tracked bodies (``env.body_pos_w``, ``env.ref_body_pos_w``, (B, 3) m):

- ``mpkpe_mm``: mean per-keypoint position error ``mean_t mean_b ||p^ref_b - p_b||`` (world frame,
  mm);
- ``torso_pos_error_mm``: the same for the anchor body (``env.anchor``) alone;
- ``ee_pos_error_mm``: the mean over the end effectors (``env.ee_index``: feet and hands);
- ``success_rate``: fraction of episodes that reach the clip's end (truncated, never terminated);
- ``episode_length`` (control steps) and ``return`` (undiscounted, unnormalised reward).

Start frames: by default every episode starts at frame 0 (the paper's setting: the whole clip);
``start_frames`` names others and ``random_starts=K`` adds K distinct frames drawn uniformly from
``[1, T - 2]`` with ``seed`` (the same K frames for every policy on a clip, so policies compare on
the same starts). Each episode's row has its ``start_frame`` and, when a failure term ended it, its
``fall_frame`` (the reference frame it fell at, ``start_frame + episode_length``); the summary
gives the means over all episodes, ``frame0`` (the episodes from frame 0) and ``random_starts``
(the others: success rate, mean and median episode length).

A policy bundle (``meshmimic export-policy``'s ONNX + metadata) is evaluated the same way
(:func:`evaluate_bundle`): its env is ``MeshMimicEnv(cfg=metadata.env_config, play=True)`` and
its observation normalisation is in the graph, so the figures of a run and of its export agree.
``eval.json`` records the clip file's sha256, so a figure names the clip version it used.

Writes ``eval.json`` (summary + per-episode rows) and ``eval.md`` (a markdown table), and with
``video`` the first episode as ``eval.mp4`` (``render_mode="rgb_array"``).

This module runs the episodes; the figures are ``train/eval_metrics.py``, the start frames
``train/eval_starts.py``, what is played (a run's model, a bundle, the zero action)
``train/eval_policies.py`` (all re-exported here).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from meshmimic_envs.atomic import atomic_path, write_json_atomic, write_text_atomic
from meshmimic_envs.envs.config import TrackingCfg
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.eval_metrics import (
    METRICS,
    TrackingErrorsWrapper,
    clip_sha256,
    markdown_table,
    summarize,
    tracking_errors_m,
    tracking_reward,
)
from meshmimic_envs.train.eval_policies import (
    BundleActor,
    ZeroActor,
    _base_env,
    _PlayEnvFactory,
    load_policy,
    run_play_env_cfgs,
)
from meshmimic_envs.train.eval_starts import (
    StartFramesWrapper,
    check_start_frames,
    random_start_frames,
)
from meshmimic_envs.train.make_env import algo_class, make_single_env

__all__ = [  # the names this module had before issue 22 split it (imported from here)
    "METRICS",
    "BundleActor",
    "StartFramesWrapper",
    "TrackingErrorsWrapper",
    "ZeroActor",
    "check_start_frames",
    "clip_sha256",
    "evaluate",
    "evaluate_actor",
    "evaluate_bundle",
    "load_policy",
    "markdown_table",
    "random_start_frames",
    "run_episodes",
    "run_play_env_cfgs",
    "summarize",
    "tracking_errors_m",
    "tracking_reward",
    "write_video",
    "zero_action_baseline",
    "algo_class",
    "_PlayEnvFactory",
    "_base_env",
]


def episode_row(
    success: bool, acc: dict[str, list[float]], length: int, ret: float, track: float
) -> dict[str, float]:
    """One episode's row of :func:`summarize`: success, the mean tracking errors (mm; ``acc``
    holds each step's ``eval_<k>_m`` in metres), its length (steps), return and tracking reward
    a step."""
    return {
        "success": float(success),
        "mpkpe_mm": 1e3 * float(np.mean(acc["mpkpe"])),
        "torso_pos_error_mm": 1e3 * float(np.mean(acc["torso_pos"])),
        "ee_pos_error_mm": 1e3 * float(np.mean(acc["ee_pos"])),
        "episode_length": length,
        "return": ret,
        "tracking_reward": track / length,
    }


def run_episodes(
    model,
    venv,
    episodes: int,
    *,
    deterministic: bool = True,
    video_path: Path | None = None,
    video_stride: int = 1,
    seed: int = 0,
    start_frames: list[int] | None = None,
    progress: bool = False,
) -> list[dict[str, float]]:
    """Per-episode metrics of ``episodes`` episodes of ``model`` on a one-env ``venv``; with
    ``video_path``, the first episode rendered every ``video_stride`` steps; with
    ``start_frames``, episode ``k`` starts at ``start_frames[k % len]`` (the env must be a
    :class:`StartFramesWrapper`)."""
    from tqdm import tqdm

    env = _base_env(venv)
    if start_frames is not None:
        if not isinstance(env, StartFramesWrapper):
            raise InvalidConfig(
                "start frames need a one-scene env (evaluate a generic run with scene=...)"
            )
        env.set_frames(start_frames)
    venv.seed(seed)
    obs = venv.reset()
    bar = tqdm(total=episodes, desc="eval episodes", unit="ep", disable=not progress)
    frames: list[np.ndarray] = []
    rows: list[dict[str, float]] = []
    state, start = None, np.ones(1, dtype=bool)
    acc = {"mpkpe": [], "torso_pos": [], "ee_pos": []}
    ret, track, length = 0.0, 0.0, 0
    while len(rows) < episodes:
        if video_path is not None and not rows and length % video_stride == 0:
            frames.append(venv.env_method("render")[0])
        action, state = model.predict(
            obs, state=state, episode_start=start, deterministic=deterministic
        )
        obs, reward, done, infos = venv.step(action)
        info = infos[0]
        ret += float(reward[0])
        track += tracking_reward(info)
        length += 1
        for k in acc:
            acc[k].append(info[f"eval_{k}_m"])
        start = done
        if done[0]:
            first = start_frames[len(rows) % len(start_frames)] if start_frames else 0
            success = bool(info.get("TimeLimit.truncated", False))
            rows.append(
                {
                    "start_frame": first,
                    "fall_frame": None if success else first + length,
                    **episode_row(success, acc, length, ret, track),
                }
            )
            acc = {k: [] for k in acc}
            ret, track, length = 0.0, 0.0, 0
            bar.update(1)
    bar.close()
    if video_path is not None and frames:
        fps = venv.get_attr("metadata")[0].get("render_fps", 50) / video_stride
        write_video(video_path, frames, fps=max(1, int(round(fps))))
    return rows


def write_video(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """An H.264 MP4 of RGB ``frames`` (written to a temp path first)."""
    import imageio.v2 as imageio

    with atomic_path(path) as tmp:
        imageio.mimsave(
            tmp, [np.asarray(f, dtype=np.uint8) for f in frames], fps=fps, macro_block_size=1
        )


def _episode_frames(
    venv, episodes: int, start_frames: list[int] | None, random_starts: int, seed: int
) -> tuple[list[int], int] | None:
    """The start frame of every episode, ``start_frames`` (default [0]) each ``episodes`` times
    then ``random_starts`` seeded random frames once each, and how many of them come first (the
    fixed ones); None for a multi-clip env."""
    env = _base_env(venv)
    ref = getattr(env.unwrapped, "ref", None)  # None: not a MeshMimic env (a custom test env)
    if not isinstance(env, StartFramesWrapper) or ref is None:
        if start_frames or random_starts:
            raise InvalidConfig(
                "start frames and random starts need one scene: evaluate a generic (multi-clip) "
                "run with scene=... (--scene)"
            )
        return None
    num_frames = env.unwrapped.ref.num_frames
    fixed = check_start_frames(start_frames if start_frames else [0], num_frames)
    frames = [f for f in fixed for _ in range(episodes)]
    return frames + random_start_frames(num_frames, random_starts, seed), len(frames)


def _play(
    model,
    venv,
    *,
    episodes: int,
    start_frames,
    random_starts: int,
    seed: int,
    deterministic: bool,
    video_path: Path | None,
    video_stride: int,
    progress: bool,
) -> tuple[list[dict], list[int] | None]:
    found = _episode_frames(venv, episodes, start_frames, random_starts, seed)
    frames, n_fixed = found if found is not None else (None, 0)
    rows = run_episodes(
        model,
        venv,
        len(frames) if frames is not None else episodes,
        deterministic=deterministic,
        seed=seed,
        video_path=video_path,
        video_stride=max(1, video_stride),
        start_frames=frames,
        progress=progress,
    )
    if frames is not None:
        for i, row in enumerate(rows):
            row["random_start"] = i >= n_fixed
    return rows, frames


def evaluate(
    run_dir: str | os.PathLike,
    *,
    episodes: int = 5,
    video: bool = False,
    deterministic: bool = True,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    scene: str | None = None,
    video_stride: int | None = None,
    start_frames: list[int] | None = None,
    random_starts: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate a ``meshmimic train`` run; writes ``eval.json`` and ``eval.md`` to ``out`` (default
    the run).

    ``scene``: evaluate on that scene instead of the run's own; ``video_stride``: render every this
    many steps (default the run's ``video_stride``); ``start_frames`` (default ``[0]``) are each
    played ``episodes`` times, then ``random_starts`` seeded random frames once each (module
    docstring). Raises :class:`InvalidConfig` for a folder that is not a finished run or a start
    frame outside the clip.
    """
    if episodes < 1:
        raise InvalidConfig(f"episodes must be >= 1, got {episodes}")
    run = Path(run_dir)
    out_dir = Path(out) if out is not None else run
    out_dir.mkdir(parents=True, exist_ok=True)
    model, venv, cfg = load_policy(run, video=video, scene=scene)
    stride = video_stride if video_stride is not None else cfg.video_stride
    env_cfgs = run_play_env_cfgs(run, scene)
    try:
        rows, frames = _play(
            model,
            venv,
            episodes=episodes,
            start_frames=start_frames,
            random_starts=random_starts,
            seed=seed,
            deterministic=deterministic,
            video_path=out_dir / "eval.mp4" if video else None,
            video_stride=stride,
            progress=progress,
        )
    finally:
        venv.close()
    summary = summarize(rows)
    result = {
        "run": str(run),
        "scenes": list(cfg.scenes) if scene is None else [scene],
        "env_id": cfg.env_id,
        "algo": cfg.algo,
        "deterministic": deterministic,
        "seed": seed,
        "clip_sha256": clip_sha256(env_cfgs[0]) if env_cfgs and len(env_cfgs) == 1 else None,
        **summary,
        "per_episode": rows,
    }
    write_json_atomic(out_dir / "eval.json", result)
    md = out_dir / "eval.md"
    write_text_atomic(md, markdown_table(summary, title=run.name))
    return result


def evaluate_actor(
    actor,
    env_cfg,
    *,
    episodes: int = 1,
    seed: int = 0,
    start_frames: list[int] | None = None,
    random_starts: int = 0,
    video_path: Path | None = None,
    video_stride: int = 2,
    progress: bool = False,
) -> dict[str, Any]:
    """The evaluation summary (with ``per_episode``) of ``actor`` (anything with SB3's
    ``predict`` on raw observations) in ``MeshMimicEnv(cfg=env_cfg, play=True)``."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    if episodes < 1:
        raise InvalidConfig(f"episodes must be >= 1, got {episodes}")
    cfg = env_cfg if isinstance(env_cfg, TrackingCfg) else TrackingCfg.from_dict(env_cfg)
    venv = DummyVecEnv([_PlayEnvFactory(None, video_path is not None, (320, 240), [cfg])])
    try:
        rows, _ = _play(
            actor,
            venv,
            episodes=episodes,
            start_frames=start_frames,
            random_starts=random_starts,
            seed=seed,
            deterministic=True,
            video_path=video_path,
            video_stride=video_stride,
            progress=progress,
        )
    finally:
        venv.close()
    return {
        "scenes": [cfg.scene],
        "deterministic": True,
        "seed": seed,
        "clip_sha256": clip_sha256(cfg),
        **summarize(rows),
        "per_episode": rows,
    }


def evaluate_bundle(
    bundle_dir: str | os.PathLike,
    *,
    episodes: int = 1,
    seed: int = 0,
    out: str | os.PathLike | None = None,
    start_frames: list[int] | None = None,
    random_starts: int = 0,
    video: bool = False,
    video_stride: int = 2,
    progress: bool = False,
) -> dict[str, Any]:
    """Evaluate a policy bundle (``policy.onnx`` + ``metadata.json``) as :func:`evaluate`
    evaluates a run, in the bundle's own env (``MeshMimicEnv(cfg=metadata.env_config,
    play=True)``); writes ``eval.json`` and ``eval.md`` to ``out`` when given (a committed
    bundle's folder stays as it is).

    Raises:
        InvalidBundle: not a bundle (:func:`~meshmimic_envs.deploy.bundle.load_bundle`).
        InvalidConfig: a schema-1 bundle without ``env_config``, or a bad start frame.
    """
    from meshmimic_envs.deploy.bundle import load_bundle

    bundle = load_bundle(bundle_dir)
    if not bundle.metadata.env_config:
        raise InvalidConfig(f"{bundle_dir}: the bundle records no env_config (schema 1)")
    result = {
        "bundle": str(bundle_dir),
        **evaluate_actor(
            BundleActor(bundle),
            bundle.metadata.env_config,
            episodes=episodes,
            seed=seed,
            start_frames=start_frames,
            random_starts=random_starts,
            video_path=Path(out) / "eval.mp4" if video and out is not None else None,
            video_stride=video_stride,
            progress=progress,
        ),
    }
    if out is not None:
        out_dir = Path(out)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out_dir / "eval.json", result)
        write_text_atomic(out_dir / "eval.md", markdown_table(result, title=Path(bundle_dir).name))
    return result


def zero_action_baseline(cfg, *, episodes: int, play: bool, seed: int = 0) -> dict[str, Any]:
    """The evaluation metrics with ``a = 0`` (the servos hold the default stance) on ``cfg``'s env.

    ``play=False`` keeps the training distribution (random start frames, start noise, domain
    randomisation): the baseline of the training curves. ``play=True`` is the baseline of
    :func:`evaluate`.
    """
    env = TrackingErrorsWrapper(make_single_env(cfg, extra_kwargs={"play": True} if play else None))
    rows = []
    env.reset(seed=seed)
    zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    for _ in range(episodes):
        env.reset()
        acc: dict[str, list[float]] = {"mpkpe": [], "torso_pos": [], "ee_pos": []}
        ret = track = 0.0
        length, done, truncated = 0, False, False
        while not done:
            _, reward, terminated, truncated, info = env.step(zero)
            ret, track, length = ret + float(reward), track + tracking_reward(info), length + 1
            for k in acc:
                acc[k].append(info[f"eval_{k}_m"])
            done = terminated or truncated
        rows.append(episode_row(truncated, acc, length, ret, track))
    env.close()
    return {"play": play, **summarize(rows)}
