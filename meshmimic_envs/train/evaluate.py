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

Writes ``eval.json`` (summary + per-episode rows) and ``eval.md`` (a markdown table), and with
``video`` the first episode as ``eval.mp4`` (``render_mode="rgb_array"``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from meshmimic_envs.atomic import atomic_path, write_json_atomic, write_text_atomic
from meshmimic_envs.errors import InvalidConfig, MeshMimicError
from meshmimic_envs.train.make_env import algo_class, make_single_env

METRICS = (
    "success_rate",
    "mpkpe_mm",
    "torso_pos_error_mm",
    "ee_pos_error_mm",
    "episode_length",
    "return",
)


def tracking_reward(info: dict) -> float:
    """The sum of the weighted ``*_error_exp`` tracking terms of a step's ``info`` (0 if none)."""
    return float(
        sum(v for k, v in info.items() if k.startswith("reward_") and k.endswith("_error_exp"))
    )


def tracking_errors_m(env: gym.Env) -> dict[str, float]:
    """World-frame position errors of the step (m): mean over bodies, anchor, end effectors."""
    u = env.unwrapped
    try:
        body, ref = np.asarray(u.body_pos_w), np.asarray(u.ref_body_pos_w)  # (B, 3) m
        anchor, ee = u.anchor, np.asarray(u.ee_index)
    except AttributeError as exc:
        raise MeshMimicError(
            f"{type(u).__name__} lacks the tracked-body arrays the evaluation reads "
            f"(body_pos_w, ref_body_pos_w, anchor, ee_index): {exc}"
        ) from exc
    d = np.linalg.norm(ref - body, axis=-1)  # (B,)
    return {"mpkpe": float(d.mean()), "torso_pos": float(d[anchor]), "ee_pos": float(d[ee].mean())}


class TrackingErrorsWrapper(gym.Wrapper):
    """Adds ``info["eval_<error>_m"]`` after each step, before a VecEnv resets the env."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info.update({f"eval_{k}_m": v for k, v in tracking_errors_m(self.env).items()})
        return obs, reward, terminated, truncated, info


class _PlayEnvFactory:
    """The play env of a run: ``MeshMimicEnv(cfg=<recorded env config>, play=True)`` for each of
    ``env_cfgs`` (a ``MultiClipEnv`` over several), with no registry lookup; ``make_single_env``
    of the train config for a run on another env (``env_cfgs`` None)."""

    def __init__(self, cfg, render: bool, size: tuple[int, int] | None = None, env_cfgs=None):
        self.cfg, self.render, self.size, self.env_cfgs = cfg, render, size, env_cfgs

    def __call__(self) -> gym.Env:
        extra: dict[str, Any] = {"play": True}
        if self.render:
            extra["render_mode"] = "rgb_array"
            if self.size is not None:
                extra["width"], extra["height"] = self.size
        if self.env_cfgs is None:
            return TrackingErrorsWrapper(make_single_env(self.cfg, extra_kwargs=extra))
        from meshmimic_envs.envs.tracking import MeshMimicEnv

        envs = [MeshMimicEnv(cfg=c, **extra) for c in self.env_cfgs]
        if len(envs) == 1:
            return TrackingErrorsWrapper(envs[0])
        from meshmimic_envs.train.multiclip import MultiClipEnv

        return TrackingErrorsWrapper(MultiClipEnv(envs, names=[c.scene for c in self.env_cfgs]))


def run_play_env_cfgs(run_dir: str | os.PathLike, scene: str | None = None):
    """The env configs :func:`evaluate` plays a run on: the run's recorded ``env`` (or an old run's,
    migrated: :func:`~meshmimic_envs.train.config.run_env_cfgs`); with ``scene``, the first of them
    on that scene. None for a run on a non-MeshMimic env."""
    import json

    from meshmimic_envs.train.config import run_env_cfgs

    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise InvalidConfig(f"{path}: no config.json (is {run_dir} a `meshmimic train` run dir?)")
    cfgs = run_env_cfgs(json.loads(path.read_text()), where=str(path))
    if cfgs is None or scene is None:
        return cfgs
    first = cfgs[0].copy()
    first.scene, first.scene_dir = scene, None
    return [first]


def load_policy(
    run_dir: str | os.PathLike,
    *,
    video: bool = False,
    scene: str | None = None,
    video_size: tuple[int, int] | None = None,
):
    """``(model, venv, cfg)``: a run's model and a one-env play VecEnv with its frozen obs
    statistics.

    ``scene`` evaluates on that scene instead of the run's own (a generic tracker on one of its
    clips).
    """
    import dataclasses

    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from meshmimic_envs.train.config import load_train_cfg

    run = Path(run_dir)
    cfg = load_train_cfg(run)
    if scene is not None:
        cfg = dataclasses.replace(cfg, scenes=(scene,), env_id=None)
    if not (run / "model.zip").is_file():
        raise InvalidConfig(f"{run}: no model.zip (has the training finished?)")
    env_cfgs = run_play_env_cfgs(run, scene)
    venv = DummyVecEnv([_PlayEnvFactory(cfg, video, video_size or cfg.video_size, env_cfgs)])
    if (run / "vecnormalize.pkl").is_file():
        venv = VecNormalize.load(str(run / "vecnormalize.pkl"), venv)
        venv.training, venv.norm_reward = False, False
    model = algo_class(cfg.algo).load(str(run / "model.zip"), device="cpu")
    return model, venv, cfg


def run_episodes(
    model,
    venv,
    episodes: int,
    *,
    deterministic: bool = True,
    video_path: Path | None = None,
    video_stride: int = 1,
    seed: int = 0,
) -> list[dict[str, float]]:
    """Per-episode metrics of ``episodes`` episodes of ``model`` on a one-env ``venv``; with
    ``video_path``, the first episode rendered every ``video_stride`` steps."""
    venv.seed(seed)
    obs = venv.reset()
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
            rows.append(
                {
                    "success": float(bool(info.get("TimeLimit.truncated", False))),
                    "mpkpe_mm": 1e3 * float(np.mean(acc["mpkpe"])),
                    "torso_pos_error_mm": 1e3 * float(np.mean(acc["torso_pos"])),
                    "ee_pos_error_mm": 1e3 * float(np.mean(acc["ee_pos"])),
                    "episode_length": length,
                    "return": ret,
                    "tracking_reward": track / length,
                }
            )
            acc = {k: [] for k in acc}
            ret, track, length = 0.0, 0.0, 0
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


def summarize(rows: list[dict[str, float]]) -> dict[str, float]:
    """Means over episodes (``success_rate`` from the per-episode ``success``)."""
    out = {"episodes": len(rows), "success_rate": float(np.mean([r["success"] for r in rows]))}
    for k in (*METRICS[1:], "tracking_reward"):
        out[k] = float(np.mean([r[k] for r in rows]))
    out["episode_tracking_reward"] = float(
        np.mean([r["tracking_reward"] * r["episode_length"] for r in rows])
    )
    return out


def markdown_table(summary: dict[str, float], title: str = "") -> str:
    """A one-row markdown table of the summary metrics."""
    head = "| " + " | ".join(("run",) + METRICS) + " |"
    sep = "|" + "---|" * (len(METRICS) + 1)
    row = "| " + " | ".join([title] + [f"{summary[k]:.3g}" for k in METRICS]) + " |"
    return "\n".join([head, sep, row]) + "\n"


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
) -> dict[str, Any]:
    """Evaluate a ``meshmimic train`` run; writes ``eval.json`` and ``eval.md`` to ``out`` (default
    the run).

    ``scene``: evaluate on that scene instead of the run's own; ``video_stride``: render every this
    many steps (default the run's ``video_stride``). Raises :class:`InvalidConfig` for a
    folder that is not a finished run.
    """
    if episodes < 1:
        raise InvalidConfig(f"episodes must be >= 1, got {episodes}")
    run = Path(run_dir)
    out_dir = Path(out) if out is not None else run
    out_dir.mkdir(parents=True, exist_ok=True)
    model, venv, cfg = load_policy(run, video=video, scene=scene)
    stride = video_stride if video_stride is not None else cfg.video_stride
    try:
        rows = run_episodes(
            model,
            venv,
            episodes,
            deterministic=deterministic,
            seed=seed,
            video_path=out_dir / "eval.mp4" if video else None,
            video_stride=max(1, stride),
        )
    finally:
        venv.close()
    summary = summarize(rows)
    result = {
        "run": str(run),
        "scenes": list(cfg.scenes),
        "env_id": cfg.env_id,
        "algo": cfg.algo,
        "deterministic": deterministic,
        **summary,
        "per_episode": rows,
    }
    write_json_atomic(out_dir / "eval.json", result)
    md = out_dir / "eval.md"
    write_text_atomic(md, markdown_table(summary, title=run.name))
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
        rows.append(
            {
                "success": float(truncated),
                "mpkpe_mm": 1e3 * float(np.mean(acc["mpkpe"])),
                "torso_pos_error_mm": 1e3 * float(np.mean(acc["torso_pos"])),
                "ee_pos_error_mm": 1e3 * float(np.mean(acc["ee_pos"])),
                "episode_length": length,
                "return": ret,
                "tracking_reward": track / length,
            }
        )
    env.close()
    return {"play": play, **summarize(rows)}
