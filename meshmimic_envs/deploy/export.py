"""Exporting a policy bundle: an actor (torch module or SB3 checkpoint) with its normaliser baked
into ONNX.

The exported graph computes ``actor(clip((obs - mean) / sqrt(var + eps), -c, c))`` (SB3
``VecNormalize``'s formula, ``eps = 1e-8``), so the robot feeds raw observations. The export is
checked: onnxruntime and torch agree to ``1e-5`` on random observations, or
:class:`~meshmimic_envs.errors.InvalidBundle` is raised.
"""

from __future__ import annotations

import io
import json
import os
import pickle
from pathlib import Path

import numpy as np
import torch
from torch import nn

from meshmimic_envs.deploy.bundle import (
    BundleMetadata,
    check_metadata,
    g1_metadata,
    onnx_session,
    write_bundle,
)
from meshmimic_envs.errors import InvalidBundle
from meshmimic_envs.train.config import run_env_cfgs

ONNX_OPSET = 17
EXPORT_TOLERANCE = 1e-5
"""Largest allowed |onnxruntime - torch| on the export check."""


class NormalizedActor(nn.Module):
    """``actor(clip((obs - mean) / sqrt(var + eps), -clip, clip))``, or ``actor(obs)``."""

    def __init__(
        self,
        actor: nn.Module,
        mean: np.ndarray | None = None,
        var: np.ndarray | None = None,
        clip: float | None = None,
        epsilon: float = 1e-8,
    ):
        super().__init__()
        self.actor = actor
        self.normalize = mean is not None
        if self.normalize:
            self.register_buffer("mean", torch.as_tensor(np.asarray(mean), dtype=torch.float32))
            std = np.sqrt(np.asarray(var, dtype=np.float64) + epsilon)
            self.register_buffer("inv_std", torch.as_tensor(1.0 / std, dtype=torch.float32))
        self.clip = None if clip is None else float(clip)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self.normalize:
            obs = (obs - self.mean) * self.inv_std
            if self.clip is not None:
                obs = torch.clamp(obs, -self.clip, self.clip)
        return self.actor(obs)


class ReferenceReplayActor(nn.Module):
    """The reference-replay policy: ``a = (q^ref_t - q0) / action_scale``, so the PD target is the
    clip's pose.

    ``q^ref_t`` is the current frame (index ``history_steps``) of the ``ref_joint_pos`` term of the
    observation.
    """

    def __init__(self, metadata: BundleMetadata):
        super().__init__()
        start, _ = metadata.observation_terms["ref_joint_pos"]
        self.start = start + metadata.history_steps * len(metadata.joint_names)
        self.register_buffer(
            "default", torch.as_tensor(metadata.default_joint_pos, dtype=torch.float32)
        )
        self.register_buffer(
            "inv_scale", torch.as_tensor(1.0 / metadata.array("action_scale"), dtype=torch.float32)
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        q_ref = obs[..., self.start : self.start + self.default.shape[0]]
        return (q_ref - self.default) * self.inv_scale


class ResidualActor(nn.Module):
    """A residual actor made default-relative: ``a = actor(obs) + (q^ref_t - q0) / scale``.

    For policies trained with ``TrackingCfg.action_offset = "reference"`` (PD target ``q^ref_t +
    scale * a``, :mod:`meshmimic_envs.train.residual`): the offset is read from the observation as
    :class:`ReferenceReplayActor` does, so the bundle keeps the usual ``q0 + scale * a`` contract.
    """

    def __init__(self, actor: nn.Module, metadata: BundleMetadata):
        super().__init__()
        self.actor = actor
        self.offset = ReferenceReplayActor(metadata)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(obs) + self.offset(obs)


def run_env_cfg(config: dict):
    """The env config a run's policy was trained on (a
    :class:`~meshmimic_envs.envs.config.TrackingCfg`), from its ``config.json`` record (its
    ``env``; an older run's ``train`` section, legacy ids migrated); None for a run on a
    non-MeshMimic env. ``config`` is the whole record or its ``train`` section. No registry
    lookup when the record has ``env``.

    Raises:
        InvalidBundle: a multi-clip run (a bundle tracks one clip).
    """

    cfgs = run_env_cfgs(config)
    if cfgs is None:
        return None
    if len(cfgs) != 1:
        raise InvalidBundle(
            f"run config: {len(cfgs)} env configs (a multi-clip run); a bundle tracks one clip, "
            "export a per-scene fine-tune"
        )
    return cfgs[0]


def run_action_offset(config: dict) -> str:
    """``"default"`` or ``"reference"``: how the actions of a run are meant (its recorded env
    config's ``action_offset``; ``"default"`` for a non-MeshMimic env)."""
    cfg = run_env_cfg(config)
    return "default" if cfg is None else cfg.action_offset


def run_state_estimation(config: dict) -> bool:
    """Whether a run's policy reads the state-estimation terms: its env config's
    ``state_estimation``, else the train section's."""
    cfg = run_env_cfg(config)
    if cfg is not None:
        return cfg.state_estimation
    return bool(config.get("train", config).get("state_estimation", True))


class Sb3Actor(nn.Module):
    """The deterministic action of an SB3 ``ActorCriticPolicy``:
    ``action_net(mlp_extractor.forward_actor(f))``.

    ``f`` is the actor's features of the observation; a Dict observation space gets the vector as
    its ``"policy"`` entry (the env's actor group).
    """

    def __init__(self, policy, obs_key: str | None = None):
        super().__init__()
        self.policy = policy
        self.obs_key = obs_key

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        policy = self.policy
        if hasattr(
            policy, "actor_forward"
        ):  # a custom asymmetric policy may expose its actor directly
            return policy.actor_forward(obs)
        x = {self.obs_key: obs} if self.obs_key else obs
        extractor = getattr(policy, "pi_features_extractor", None) or policy.features_extractor
        features = extractor(x)
        latent = policy.mlp_extractor.forward_actor(features)
        return policy.action_net(latent)


def _find_checkpoint(path: Path) -> tuple[Path, Path | None]:
    """``(model.zip, vecnormalize.pkl or None)`` from a run folder or a zip path."""
    if path.is_dir():
        zips = (
            [path / "model.zip"] if (path / "model.zip").is_file() else sorted(path.glob("*.zip"))
        )
        if not zips:
            raise InvalidBundle(f"{path}: no SB3 checkpoint (model.zip) in this folder")
        model_zip = zips[0]
    elif path.is_file():
        model_zip = path
    else:
        raise InvalidBundle(f"{path}: no such checkpoint (give a run folder or its model.zip)")
    norm = [
        p
        for p in (model_zip.parent / "vecnormalize.pkl", model_zip.with_suffix(".pkl"))
        if p.is_file()
    ]
    return model_zip, (norm[0] if norm else None)


def load_sb3_checkpoint(path: str | os.PathLike) -> tuple[nn.Module, tuple | None, dict]:
    """Load an SB3 PPO checkpoint: ``(actor module, (mean, var, clip) or None, run record)``; the
    record is the run's ``config.json`` (``{"train": ..., "env": ...}``, ``{}`` without one).

    ``path`` is a run folder (``model.zip``, optional ``vecnormalize.pkl`` and ``config.json``) or a
    ``.zip``. The normaliser is read from the pickled ``VecNormalize`` (its ``obs_rms``; for a Dict
    space the ``"policy"`` entry) without building an env.
    """
    from stable_baselines3 import PPO

    model_zip, norm_path = _find_checkpoint(Path(path))
    try:
        model = PPO.load(model_zip, device="cpu")
    except Exception as exc:  # SB3 raises assorted errors on a bad zip
        raise InvalidBundle(f"{model_zip}: not loadable as an SB3 PPO model: {exc}") from exc
    obs_space = model.policy.observation_space
    key = None
    if hasattr(obs_space, "spaces"):  # Dict observation: the actor's group
        actor_keys = tuple(getattr(model.policy, "actor_keys", ("policy",)))
        if len(actor_keys) != 1:
            raise InvalidBundle(
                f"{model_zip}: the actor reads {list(actor_keys)}; a bundle takes one "
                "observation vector (the env's 'policy' group)"
            )
        key = actor_keys[0]
    normalizer = None
    if norm_path is not None:
        with open(norm_path, "rb") as f:
            vecnorm = pickle.load(f)
        rms = vecnorm.obs_rms if getattr(vecnorm, "norm_obs", True) else None
        if isinstance(rms, dict):
            keys = getattr(vecnorm, "norm_obs_keys", None) or list(rms)
            rms = rms.get(key) if key in keys else None
        if rms is not None:
            normalizer = (
                np.asarray(rms.mean),
                np.asarray(rms.var),
                float(vecnorm.clip_obs),
                float(getattr(vecnorm, "epsilon", 1e-8)),
            )
    config = {}
    if (model_zip.parent / "config.json").is_file():
        config = json.loads((model_zip.parent / "config.json").read_text())
        config = config if isinstance(config, dict) else {}
        config = config if "train" in config else {"train": config}
    actor = Sb3Actor(model.policy, obs_key=key)
    actor.eval()
    return actor, normalizer, config


def _export_onnx(module: nn.Module, obs_dim: int, input_name: str, output_name: str) -> bytes:
    buf = io.BytesIO()
    dummy = torch.zeros(1, obs_dim, dtype=torch.float32)
    with torch.no_grad():
        torch.onnx.export(
            module,
            (dummy,),
            buf,
            input_names=[input_name],
            output_names=[output_name],
            dynamic_axes={input_name: {0: "batch"}, output_name: {0: "batch"}},
            opset_version=ONNX_OPSET,
            dynamo=False,
        )
    return buf.getvalue()


def compare_onnx_torch(
    module: nn.Module,
    onnx_path: str | os.PathLike,
    obs: np.ndarray,
    input_name: str = "obs",
    output_name: str = "action",
) -> float:
    """Largest |onnxruntime - torch| over a batch of observations ``(N, obs_dim)``."""
    x = np.asarray(obs, dtype=np.float32)
    with torch.no_grad():
        ref = module(torch.from_numpy(x)).numpy()
    (out,) = onnx_session(onnx_path).run([output_name], {input_name: x})
    return float(np.max(np.abs(out - ref)))


def export_policy(
    actor: nn.Module | str | os.PathLike,
    obs_normalizer: tuple | None,
    metadata: BundleMetadata | dict | None,
    out_dir: str | os.PathLike,
    *,
    clip=None,
    check_samples: int = 256,
    seed: int = 0,
    action_offset: str | None = None,
) -> Path:
    """Write a policy bundle (``policy.onnx`` + ``metadata.json`` [+ ``clip.npz``]) into
    ``out_dir``.

    Args:
        actor: a torch module mapping a normalised observation ``(N, obs_dim)`` to the action ``(N,
            29)``, or the path of an SB3 PPO checkpoint (run folder or ``model.zip``; its
            ``vecnormalize.pkl`` is used when ``obs_normalizer`` is None).
        obs_normalizer: ``(mean, var, clip)`` or ``(mean, var, clip, epsilon)`` of the observation,
        or None.
        metadata: the bundle metadata (None with a checkpoint: built from its ``config.json``
            (``train.scenes``, one scene, and ``train.state_estimation``) and the G1 defaults).
        clip: a :class:`~meshmimic_envs.clips.Clip` to bundle (the robot then needs no scene
        folder).
        check_samples: random observations for the onnxruntime-vs-torch check (normal, scale 1
            around the normaliser's mean and std when there is one).
        action_offset: ``"reference"`` for a residual actor (its offset is baked in, see
            :class:`ResidualActor`); None: from the checkpoint's run config, else ``"default"``.

    Raises:
        InvalidBundle: bad metadata, a checkpoint that does not load, or an ONNX graph that
            disagrees with torch by more than :data:`EXPORT_TOLERANCE`.
    """
    source = ""
    env_cfg = None
    if not isinstance(actor, nn.Module):
        source = str(actor)
        actor, ckpt_norm, config = load_sb3_checkpoint(actor)
        env_cfg = run_env_cfg(config) if config else None
        if action_offset is None:
            action_offset = "default" if env_cfg is None else env_cfg.action_offset
        obs_normalizer = obs_normalizer if obs_normalizer is not None else ckpt_norm
        if metadata is None:
            train = config.get("train", {})
            scenes = train.get("scenes") or ([train["scene"]] if train.get("scene") else [])
            if env_cfg is not None:
                metadata = g1_metadata(
                    terms=tuple(t.term for t in env_cfg.observations["policy"].values()),
                    history_steps=env_cfg.history_steps,
                    future_steps=env_cfg.future_steps,
                    clip_id=str(env_cfg.scene or ""),
                    source=source,
                    action_limit=env_cfg.action_limit,
                    anchor_body=env_cfg.anchor_body,
                )
            else:
                metadata = g1_metadata(
                    state_estimation=bool(train.get("state_estimation", True)),
                    clip_id=str(scenes[0]) if len(scenes) == 1 else "",
                    source=source,
                )
    if metadata is None:
        raise InvalidBundle("export_policy: metadata is required for a torch actor")
    if isinstance(metadata, dict):
        metadata = BundleMetadata.from_json(metadata, "metadata")
    if env_cfg is not None:  # the run's own env config, as the bundle's actions mean it
        bundle_env = env_cfg.copy()
        bundle_env.action_offset = "default"  # a residual offset is baked in below
        if [t.term for t in bundle_env.observations["policy"].values()] == list(
            metadata.observation_terms
        ):
            metadata.env_config = bundle_env.to_dict()
    check_metadata(metadata, where="metadata")
    mean = var = norm_clip = None
    eps = 1e-8
    if obs_normalizer is not None:
        mean, var, norm_clip, *rest = obs_normalizer
        eps = float(rest[0]) if rest else eps
        mean, var = np.asarray(mean, dtype=np.float64), np.asarray(var, dtype=np.float64)
        if mean.shape != (metadata.observation_dim,) or var.shape != mean.shape:
            raise InvalidBundle(
                f"obs_normalizer mean/var have shapes {mean.shape}/{var.shape}, expected "
                f"({metadata.observation_dim},) (metadata observation_dim)"
            )
    module = NormalizedActor(actor, mean, var, norm_clip, eps).eval()
    action_offset = action_offset or "default"
    if action_offset == "reference":
        module = ResidualActor(module, metadata).eval()
        metadata.source = f"{metadata.source or source} (residual actor, reference offset baked in)"
    elif action_offset != "default":
        raise InvalidBundle(
            f"export_policy: action_offset must be 'default' or 'reference', got {action_offset!r}"
        )
    onnx_bytes = _export_onnx(
        module, metadata.observation_dim, metadata.onnx_input, metadata.onnx_output
    )

    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((check_samples, metadata.observation_dim))
    if mean is not None:
        obs = mean + obs * np.sqrt(var + eps)
    tmp = Path(out_dir).with_name(f".{Path(out_dir).name}.check.onnx")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    try:
        tmp.write_bytes(onnx_bytes)
        diff = compare_onnx_torch(module, tmp, obs, metadata.onnx_input, metadata.onnx_output)
    finally:
        tmp.unlink(missing_ok=True)
    if not diff <= EXPORT_TOLERANCE:
        raise InvalidBundle(
            f"{out_dir}: onnxruntime differs from torch by {diff:.3g} > {EXPORT_TOLERANCE}"
        )
    metadata.export_check = {"max_abs_diff": diff, "samples": check_samples, "opset": ONNX_OPSET}
    metadata.normalization = {"baked": mean is not None, "clip": norm_clip, "epsilon": eps}
    if source and not metadata.source:
        metadata.source = source
    return write_bundle(out_dir, onnx_bytes, metadata, clip=clip)


def export_reference_replay(
    clip,
    out_dir: str | os.PathLike,
    *,
    clip_id: str = "",
    state_estimation: bool = True,
    bundle_clip: bool = True,
    **metadata_overrides,
) -> Path:
    """A bundle of the reference-replay policy of ``clip`` (PD targets = the clip's joint
    positions).

    It needs no training, so the whole deploy path (bundle, observation builder, controller, DDS)
    can be run end to end. The clip is bundled unless ``bundle_clip=False`` (then ``clip_id`` must
    name a scene).
    """
    meta = g1_metadata(
        state_estimation=state_estimation,
        clip_id=clip_id or getattr(clip, "terrain_id", ""),
        source=f"reference replay of {clip_id or 'a clip'}",
        **metadata_overrides,
    )
    check_metadata(meta, where="metadata")
    return export_policy(
        ReferenceReplayActor(meta), None, meta, out_dir, clip=clip if bundle_clip else None
    )
