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


class StartFramesWrapper(gym.Wrapper):
    """Starts episode ``k`` at reference frame ``frames[k % len(frames)]``
    (``reset(options={"frame": f})``); :meth:`set_frames` replaces the list and starts over."""

    def __init__(self, env: gym.Env, frames: list[int] | None = None):
        super().__init__(env)
        self.frames, self.index = (list(frames) if frames else None), 0

    def set_frames(self, frames: list[int]) -> None:
        self.frames, self.index = [int(f) for f in frames], 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if not self.frames:  # no start frames set: the env's own start (play mode: frame 0)
            return self.env.reset(seed=seed, options=options)
        frame = self.frames[self.index % len(self.frames)]
        self.index += 1
        return self.env.reset(seed=seed, options={**(options or {}), "frame": frame})


def random_start_frames(num_frames: int, k: int, seed: int = 0) -> list[int]:
    """``k`` distinct start frames drawn uniformly from ``[1, num_frames - 2]`` (every frame a
    reset accepts but 0), sorted; all of them when the clip has fewer."""
    if k < 0:
        raise InvalidConfig(f"random_starts must be >= 0, got {k}")
    pool = np.arange(1, max(num_frames - 1, 1))
    if k == 0 or pool.size == 0:
        return []
    rng = np.random.default_rng(seed)
    return sorted(int(f) for f in rng.choice(pool, size=min(k, pool.size), replace=False))


def check_start_frames(frames, num_frames: int) -> list[int]:
    """``frames`` as ints inside ``[0, num_frames - 2]`` (what ``reset`` accepts), or
    :class:`InvalidConfig` naming the first bad one."""
    out = []
    for f in frames:
        if isinstance(f, bool) or int(f) != f or not 0 <= int(f) <= num_frames - 2:
            raise InvalidConfig(
                f"start frame {f!r} is outside [0, {num_frames - 2}] (the clip has {num_frames} "
                "frames; the last one cannot start an episode)"
            )
        out.append(int(f))
    return out


def _base_env(venv) -> gym.Env:
    """The single env inside a one-env DummyVecEnv (under a VecNormalize)."""
    while not hasattr(venv, "envs"):
        venv = venv.venv
    return venv.envs[0]


class BundleActor:
    """A policy bundle's ONNX actor with the ``predict`` of an SB3 model (raw observations: the
    normalisation is in the graph)."""

    def __init__(self, bundle):
        self.bundle = bundle

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        x = np.asarray(obs["policy"], dtype=np.float32).reshape(1, -1)
        meta = self.bundle.metadata
        (out,) = self.bundle.session.run([meta.onnx_output], {meta.onnx_input: x})
        return np.asarray(out, dtype=np.float32), None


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
            return StartFramesWrapper(
                TrackingErrorsWrapper(make_single_env(self.cfg, extra_kwargs=extra))
            )
        from meshmimic_envs.envs.tracking import MeshMimicEnv

        envs = [MeshMimicEnv(cfg=c, **extra) for c in self.env_cfgs]
        if len(envs) == 1:
            return StartFramesWrapper(TrackingErrorsWrapper(envs[0]))
        from meshmimic_envs.train.multiclip import MultiClipEnv

        # several clips: an episode's clip is drawn at reset, so start frames stay at 0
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
                    "success": float(success),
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


def summarize(rows: list[dict[str, float]]) -> dict[str, Any]:
    """Means over episodes (``success_rate`` from the per-episode ``success``); with start frames
    recorded, ``frame0`` (the episodes from frame 0: success, length, the frame it fell at) and
    ``random_starts`` (the others: success rate, mean and median length) as well."""
    out: dict[str, Any] = {
        "episodes": len(rows),
        "success_rate": float(np.mean([r["success"] for r in rows])),
    }
    for k in (*METRICS[1:], "tracking_reward"):
        out[k] = float(np.mean([r[k] for r in rows]))
    out["episode_tracking_reward"] = float(
        np.mean([r["tracking_reward"] * r["episode_length"] for r in rows])
    )
    if rows and "start_frame" in rows[0]:
        zero = [r for r in rows if r["start_frame"] == 0 and not r.get("random_start")]
        others = [r for r in rows if r.get("random_start")]
        if zero:
            falls = [r["fall_frame"] for r in zero if r["fall_frame"] is not None]
            out["frame0"] = {
                "episodes": len(zero),
                "success_rate": float(np.mean([r["success"] for r in zero])),
                "episode_length": float(np.mean([r["episode_length"] for r in zero])),
                "fall_frame": int(np.median(falls)) if falls else None,
                "mpkpe_mm": float(np.mean([r["mpkpe_mm"] for r in zero])),
            }
        if others:
            lengths = [r["episode_length"] for r in others]
            out["random_starts"] = {
                "episodes": len(others),
                "start_frames": sorted({r["start_frame"] for r in others}),
                "success_rate": float(np.mean([r["success"] for r in others])),
                "episode_length": float(np.mean(lengths)),
                "median_episode_length": float(np.median(lengths)),
                "mpkpe_mm": float(np.mean([r["mpkpe_mm"] for r in others])),
            }
    return out


def markdown_table(summary: dict[str, Any], title: str = "") -> str:
    """A one-row markdown table of the summary metrics (with the frame-0 and random-start columns
    when the summary has them)."""
    cols = [k for k in METRICS]
    cells = [f"{summary[k]:.3g}" for k in METRICS]
    f0, rs = summary.get("frame0"), summary.get("random_starts")
    if f0:
        cols += ["frame 0: success", "frame 0: fell at"]
        cells += [
            f"{f0['success_rate']:.3g}",
            "-" if f0["fall_frame"] is None else str(f0["fall_frame"]),
        ]
    if rs:
        cols += [f"{rs['episodes']} random starts: success", "median length"]
        cells += [f"{rs['success_rate']:.3g}", f"{rs['median_episode_length']:.3g}"]
    head = "| " + " | ".join(["run", *cols]) + " |"
    sep = "|" + "---|" * (len(cols) + 1)
    row = "| " + " | ".join([title, *cells]) + " |"
    return "\n".join([head, sep, row]) + "\n"


def clip_sha256(scene_cfg) -> str | None:
    """sha256 of the ``clip.npz`` an env config reads (``scene_dir`` or ``datasets/<scene>``);
    None when it cannot be found (a synthetic test scene)."""
    import hashlib

    try:
        if getattr(scene_cfg, "scene_dir", None):
            folder = Path(scene_cfg.scene_dir)
        else:
            from meshmimic_envs.scenes.scene import scene_folder

            folder = Path(scene_folder(scene_cfg.scene))
        return hashlib.sha256((folder / "clip.npz").read_bytes()).hexdigest()
    except (MeshMimicError, OSError, TypeError, AttributeError):
        return None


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


class ZeroActor:
    """``a = 0`` with the ``predict`` of an SB3 model: in a residual env
    (``action_offset="reference"``) the open-loop replay of the reference, in the default env the
    servos holding the default pose."""

    def __init__(self, num_joints: int = 29):
        self.num_joints = num_joints

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros((1, self.num_joints), dtype=np.float32), None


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

    from meshmimic_envs.envs.config import TrackingCfg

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
