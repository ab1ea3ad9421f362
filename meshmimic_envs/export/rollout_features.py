"""The LeRobot features of a rollout: the PD-target map and control rate of an env, and a name for
every element of its observation terms and action (see :mod:`meshmimic_envs.export.rollouts`)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.export.features import Feature
from meshmimic_envs.robots import g1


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
