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
from collections.abc import Callable, Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.export.features import Feature
from meshmimic_envs.export.lerobot_writer import DatasetCard, EpisodeData, Mode, export_lerobot
from meshmimic_envs.robots import g1

Policy = Callable[[dict | np.ndarray], np.ndarray]


def make_env(env_id: str, **kwargs) -> gym.Env:
    """``gymnasium.make(env_id)`` after ``import meshmimic_envs``; :class:`NameNotFound` lists the
    MeshMimic ids."""
    import meshmimic_envs  # noqa: F401  (registers the MeshMimic envs)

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


def _names(env: gym.Env, group: str, dim: int) -> tuple[str, ...]:
    """Element names from ``env.unwrapped.observation_structure`` (``{group: {term: slice}}`` or
    ``{term: slice}``), else ``<group>.<i>``."""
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
                    for k, i in enumerate(idx):
                        names[i] = f"{term}.{k}"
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
    """Action 0 at every step: PD targets at the default pose."""
    shape = env.action_space.shape
    return lambda obs: np.zeros(shape)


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
) -> Iterator[EpisodeData]:
    """Run ``episodes`` episodes (reset with seeds ``seed, seed + 1, ...``) and yield each as it
    ends.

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
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        rows: dict[str, list] = {
            k: []
            for k in (
                "observation.state",
                "observation.critic",
                "action",
                "action.raw",
                "next.reward",
                "next.terminated",
                "next.truncated",
                "image",
            )
        }
        ret = 0.0
        for _ in range(limit):
            if render:
                rows["image"].append(np.asarray(env.render(), dtype=np.uint8))
            raw = np.asarray(policy(obs), dtype=np.float64).reshape(env.action_space.shape)
            applied = np.clip(raw, low, high)  # the env clips too; record what it acts on
            if isinstance(obs, dict):
                rows["observation.state"].append(np.ravel(obs["policy"]))
                if "critic" in obs:
                    rows["observation.critic"].append(np.ravel(obs["critic"]))
            else:
                rows["observation.state"].append(np.ravel(obs))
            obs, reward, terminated, truncated, _ = env.step(raw.astype(env.action_space.dtype))
            rows["action.raw"].append(raw.ravel())
            rows["action"].append(default + scale * applied.ravel())
            rows["next.reward"].append(float(reward))
            rows["next.terminated"].append(bool(terminated))
            rows["next.truncated"].append(bool(truncated))
            ret += float(reward)
            if terminated or truncated:
                break
        frames = {k: np.asarray(v) for k, v in rows.items() if v and k != "image"}
        frames["next.done"] = frames["next.terminated"] | frames["next.truncated"]
        if render:
            frames[f"observation.images.{camera}"] = np.stack(rows["image"])
        yield EpisodeData(
            task=task,
            frames=frames,
            metadata={
                "kind": "rollout",
                "seed": seed + ep,
                "return": ret,
                "terminated": bool(frames["next.terminated"][-1]),
            },
        )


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
) -> Path:
    """Roll ``policy`` out in the env for ``episodes`` episodes and write them as a LeRobot dataset
    at ``root``.

    Args:
        env_or_id: a Gymnasium env, or an id for :func:`make_env` (closed afterwards).
        policy: None (zero action: hold the default pose), a callable ``obs -> action``, or a
            ``.onnx``/``.zip`` file (:func:`load_policy`).
        render: also record ``env.render()`` frames (the env needs ``render_mode="rgb_array"``) as a
            video.

    Raises:
        InvalidConfig: unusable env or policy file. DatasetExists, InvalidDataset: see
            :func:`export_lerobot`.
    """
    if episodes < 1:
        raise InvalidConfig(f"episodes must be >= 1, got {episodes}")
    owned = isinstance(env_or_id, str)
    env = (
        make_env(env_or_id, **({"render_mode": "rgb_array"} if render else {}))
        if owned
        else env_or_id
    )
    try:
        if isinstance(policy, (str, os.PathLike)):
            policy = load_policy(policy)
        image_shape = None
        if render:
            env.reset(seed=seed)
            frame = env.render()
            if frame is None:
                raise InvalidConfig("render=True needs an env made with render_mode='rgb_array'")
            image_shape = tuple(np.asarray(frame).shape)
        features = rollout_features(env, image_shape=image_shape)
        env_name = env.spec.id if env.spec else type(env.unwrapped).__name__
        if card is None and mode != "append":
            card = DatasetCard(
                title=f"{env_name} policy rollouts",
                description=f"{episodes} episodes of {env_name}.",
            )
        stream = record_rollouts(
            env, episodes, policy=policy, seed=seed, max_steps=max_steps, render=render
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
