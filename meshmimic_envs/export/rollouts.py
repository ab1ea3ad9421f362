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

import json
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np

import meshmimic_envs
from meshmimic_envs.envs import contract
from meshmimic_envs.envs.registration import env_id
from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.export.features import Feature
from meshmimic_envs.export.lerobot_writer import DatasetCard, EpisodeData, Mode, export_lerobot
from meshmimic_envs.robots import g1

Policy = Callable[[dict | np.ndarray], np.ndarray]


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


def load_policy(path: str | os.PathLike) -> Policy:
    """A policy ``obs -> action`` from a file.

    ``.onnx``: an onnxruntime session fed the ``policy`` observation as float32 ``(1, P)`` (first
    input, first output). ``.zip``: a stable-baselines3 PPO model, ``predict(obs,
    deterministic=True)`` on the whole Dict observation if its space is a Dict, else on the
    ``policy`` entry.

    Raises:
        InvalidConfig: the file is missing or of another kind.
    """
    path = Path(path)
    if not path.is_file():
        raise InvalidConfig(f"policy file {path} does not exist")
    if path.suffix == ".onnx":
        import onnxruntime as ort

        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        input_name = session.get_inputs()[0].name

        def onnx_policy(obs):
            x = np.asarray(
                obs["policy"] if isinstance(obs, dict) else obs, dtype=np.float32
            ).reshape(1, -1)
            return np.asarray(session.run(None, {input_name: x})[0][0], dtype=np.float64)

        return onnx_policy
    if path.suffix == ".zip":
        from stable_baselines3 import PPO

        model = PPO.load(str(path), device="cpu")
        dict_obs = isinstance(model.observation_space, gym.spaces.Dict)

        def sb3_policy(obs):
            x = obs if dict_obs or not isinstance(obs, dict) else obs["policy"]
            return np.asarray(model.predict(x, deterministic=True)[0], dtype=np.float64)

        return sb3_policy
    raise InvalidConfig(
        f"policy file {path}: unknown kind {path.suffix!r}; valid choices: .onnx, .zip"
    )


def pd_target_map(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """``(default_joint_pos, action_scale)`` of ``env`` (its unwrapped attributes, else the G1
    constants).

    Raises:
        InvalidConfig: the env has neither and its action is not 29-dimensional.
    """
    dim = int(np.prod(env.action_space.shape))
    base = env.unwrapped
    default = getattr(base, "default_joint_pos", None)
    scale = getattr(base, "action_scale", None)
    if default is None or scale is None:
        if dim != len(g1.JOINT_NAMES):
            raise InvalidConfig(
                f"env {env.spec.id if env.spec else env}: no default_joint_pos/action_scale and a "
                f"{dim}-dimensional action, so PD targets cannot be formed"
            )
        default = g1.DEFAULT_JOINT_POS if default is None else default
        scale = g1.ACTION_SCALE if scale is None else scale
    default = np.broadcast_to(np.asarray(default, dtype=np.float64), (dim,)).copy()
    scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (dim,)).copy()
    return default, scale


def control_fps(env: gym.Env) -> int:
    """Control frequency: ``1 / env.unwrapped.dt``, else ``metadata["render_fps"]``; a whole number
    of Hz."""
    dt = getattr(env.unwrapped, "dt", None)
    fps = 1.0 / float(dt) if dt else env.metadata.get("render_fps")
    if not fps or abs(fps - round(fps)) > 1e-6:
        raise InvalidConfig(
            f"env control rate {fps} Hz is not a whole number; LeRobot needs integer fps"
        )
    return int(round(fps))


_XYZ = ("x", "y", "z")
_ROT6D = ("r00", "r01", "r10", "r11", "r20", "r21")  # mat[:, :2] row-major (frames.mat_to_6d)


def term_element_names(env: gym.Env, term: str, size: int) -> tuple[str, ...]:
    """Names of the ``size`` values of observation term ``term`` of ``env``, from joint and body
    names; ``<term>.<i>`` for a term this function does not know.

    ``ref_joint_pos``/``ref_joint_vel``: ``<term>.t-5.<joint>`` .. ``<term>.t+5.<joint>`` (history,
    current, future frames); per-joint terms: ``<term>.<joint>``; 3-vectors: ``<term>.x|y|z``;
    6D rotations (first two columns of the matrix, row-major): ``<term>.r00`` .. ``<term>.r21``,
    per body for ``body_ori_b`` (``body_ori_b.<body>.r00``); ``body_pos_b.<body>.x``;
    ``height_scan.x+0.50.y-0.50`` (grid point offsets in the torso's yaw frame, m).
    """
    base = env.unwrapped
    cfg = getattr(base, "cfg", None)
    joints = tuple(getattr(base, "joint_names", None) or g1.JOINT_NAMES)
    bodies = tuple(getattr(cfg, "tracked_bodies", None) or g1.TRACKED_BODIES)
    names: list[str] | None = None
    if term in ("ref_joint_pos", "ref_joint_vel") and size % len(joints) == 0:
        frames = size // len(joints)
        past = int(getattr(cfg, "history_steps", (frames - 1) // 2))
        names = [
            f"{term}.t{k - past:+d}.{j}" if k != past else f"{term}.t.{j}"
            for k in range(frames)
            for j in joints
        ]
    elif size == len(joints) and term in ("joint_pos_rel", "joint_vel", "last_action"):
        names = [f"{term}.{j}" for j in joints]
    elif size == 3:
        names = [f"{term}.{a}" for a in _XYZ]
    elif size == 6 and term.endswith("_ori_b"):
        names = [f"{term}.{a}" for a in _ROT6D]
    elif term == "body_pos_b" and size == 3 * len(bodies):
        names = [f"{term}.{b}.{a}" for b in bodies for a in _XYZ]
    elif term == "body_ori_b" and size == 6 * len(bodies):
        names = [f"{term}.{b}.{a}" for b in bodies for a in _ROT6D]
    elif term == "height_scan":
        n = int(getattr(cfg, "height_scan_size", round(size**0.5)))
        spacing = float(getattr(cfg, "height_scan_spacing", 0.1))
        if n * n == size:
            g = (np.arange(n) - (n - 1) / 2) * spacing  # meshgrid "xy": x varies fastest
            names = [f"{term}.x{g[ix]:+.2f}.y{g[iy]:+.2f}" for iy in range(n) for ix in range(n)]
    if names is None:
        names = [f"{term}.{i}" for i in range(size)]
    return tuple(names)


def _names(env: gym.Env, group: str, dim: int) -> tuple[str, ...]:
    """Element names of observation group ``group`` from ``env.unwrapped.observation_structure``
    (``{group: {term: slice}}`` or ``{term: slice}``) and :func:`term_element_names`, else
    ``<group>.<i>``."""
    structure = getattr(env.unwrapped, "observation_structure", None)
    if isinstance(structure, dict) and isinstance(structure.get(group), dict):
        structure = structure[group]
    names = [f"{group}.{i}" for i in range(dim)]
    if isinstance(structure, dict):
        for term, sl in structure.items():
            if isinstance(sl, (tuple, list)) and len(sl) == 2:
                sl = slice(*sl)
            if isinstance(sl, slice):
                idx = range(dim)[sl]
                if len(idx) and idx[-1] < dim:
                    for i, name in zip(idx, term_element_names(env, term, len(idx)), strict=True):
                        names[i] = name
    return tuple(names)


def _action_names(env: gym.Env, dim: int) -> tuple[str, ...]:
    names = getattr(env.unwrapped, "joint_names", None)
    if names is None and dim == len(g1.JOINT_NAMES):
        names = g1.JOINT_NAMES
    return (
        tuple(names)
        if names is not None and len(names) == dim
        else tuple(f"action.{i}" for i in range(dim))
    )


def _obs_dims(env: gym.Env) -> tuple[int, int | None]:
    space = env.observation_space
    if isinstance(space, gym.spaces.Dict):
        if "policy" not in space.spaces:
            raise InvalidConfig(
                f"observation space has keys {list(space.spaces)}; expected 'policy' (and 'critic')"
            )
        critic = space.spaces.get("critic")
        return (
            int(np.prod(space["policy"].shape)),
            int(np.prod(critic.shape)) if critic is not None else None,
        )
    return int(np.prod(space.shape)), None


def rollout_features(
    env: gym.Env, *, image_shape: tuple[int, int, int] | None = None, camera: str = "render"
) -> dict[str, Feature]:
    """The features :func:`record_rollouts` writes for ``env``."""
    p_dim, c_dim = _obs_dims(env)
    a_dim = int(np.prod(env.action_space.shape))
    names = _action_names(env, a_dim)
    features = {
        "observation.state": Feature(
            dtype="float32", shape=(p_dim,), names=_names(env, "policy", p_dim)
        )
    }
    if c_dim is not None:
        features["observation.critic"] = Feature(
            dtype="float32", shape=(c_dim,), names=_names(env, "critic", c_dim)
        )
    if image_shape is not None:
        features[f"observation.images.{camera}"] = Feature(
            dtype="video", shape=image_shape, names=("height", "width", "channels")
        )
    features.update(
        {
            "action": Feature(dtype="float32", shape=(a_dim,), names=names),
            "action.raw": Feature(dtype="float32", shape=(a_dim,), names=names),
            "next.reward": Feature(dtype="float32", shape=(1,)),
            "next.done": Feature(dtype="bool", shape=(1,)),
            "next.terminated": Feature(dtype="bool", shape=(1,)),
            "next.truncated": Feature(dtype="bool", shape=(1,)),
        }
    )
    return features


def zero_policy(env: gym.Env) -> Policy:
    """Action 0 at every step: PD targets at the default pose (the G1 falls within about 1 s)."""
    shape = env.action_space.shape
    return lambda obs: np.zeros(shape)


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


def policies_root() -> Path:
    """Folder of the committed policy bundles: ``$MESHMIMIC_POLICIES``, else the repository's
    ``assets/policies`` (an editable install), else the installed copy ``meshmimic_envs/_policies``.
    """
    if os.environ.get("MESHMIMIC_POLICIES"):
        return Path(os.environ["MESHMIMIC_POLICIES"]).expanduser()

    package = Path(meshmimic_envs.__file__).resolve().parent
    repo, installed = package.parent / "assets" / "policies", package / "_policies"
    checkout = (package.parent / "pyproject.toml").is_file()  # not site-packages/assets
    return installed if (not checkout or not repo.is_dir()) and installed.is_dir() else repo


@dataclass(frozen=True)
class ScenePolicy:
    """A committed policy bundle that tracks a scene's clip."""

    bundle: Path
    """The bundle folder (``policy.onnx`` + ``metadata.json``)."""
    env_id: str
    """The env whose ``policy`` observation the bundle reads (``-NoStateEst`` or not)."""


def scene_policy(scene: str) -> ScenePolicy | None:
    """The committed policy bundle whose ``clip_id`` is ``scene`` (the first by folder name), and
    the env id it runs in; None if the scene has none."""
    root = policies_root()
    if not root.is_dir():
        return None
    for meta_file in sorted(root.glob("*/metadata.json")):
        try:
            meta = json.loads(meta_file.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if not isinstance(meta, dict) or meta.get("clip_id") != scene:
            continue

        terms = meta.get("observation_terms") or {}
        state_est = any(t in terms for t in contract.STATE_ESTIMATION_TERMS)
        return ScenePolicy(
            bundle=meta_file.parent, env_id=env_id(scene, state_estimation=state_est)
        )
    return None


def bundle_policy(folder: str | os.PathLike) -> Policy:
    """The ONNX actor of a policy bundle as ``obs -> action`` (``policy.onnx`` of the folder)."""
    return load_policy(Path(folder) / "policy.onnx")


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
