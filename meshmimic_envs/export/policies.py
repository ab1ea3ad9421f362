"""Policies a rollout export runs: a policy file (ONNX or stable-baselines3 zip) as ``obs ->
action``, the zero policy, and the committed policy bundles of the scenes (``assets/policies``)."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import meshmimic_envs
from meshmimic_envs.envs import contract
from meshmimic_envs.envs.registration import env_id
from meshmimic_envs.errors import InvalidConfig

Policy = Callable[[dict | np.ndarray], np.ndarray]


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


def zero_policy(env: gym.Env) -> Policy:
    """Action 0 at every step: PD targets at the default pose (the G1 falls within about 1 s)."""
    shape = env.action_space.shape
    return lambda obs: np.zeros(shape)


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
