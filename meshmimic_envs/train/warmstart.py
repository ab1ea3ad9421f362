"""Warm-start a ``-NoStateEst`` policy from a run trained with state estimation.

A ``-NoStateEst`` policy reads the same ``policy`` terms minus ``ref_anchor_pos_b`` and
``base_lin_vel_b`` (the torso position and base velocity a real G1 only has from motion capture; see
``meshmimic_envs.envs.config.policy_terms``). Training one from scratch repeats all the samples the
state-estimation run needed. :func:`drop_state_estimation` instead writes an ``--init`` folder for
``meshmimic train``: the same networks with those input columns removed, so the new actor computes
exactly what the old one computed when the two terms sit at their running mean (their normalised
value 0). A critic that reads ``policy`` then ``critic`` (``TrainCfg.critic_obs`` ``policy+critic``,
runs before 2026-12-19) loses the same columns of its ``policy`` part and keeps the privileged ones;
one that reads ``critic`` alone (the default since) keeps its first layer: that group always holds
the two terms.

What is changed, per file of the run folder:

- ``model.zip``: the first-layer weights of the actor (``mlp_extractor.policy_net.0.weight``) and of
  the critic (``mlp_extractor.value_net.0.weight``), and their Adam moments;
- ``vecnormalize.pkl``: the ``policy`` running mean and variance;
- ``config.json``: ``env_id`` gets ``-NoStateEst``, ``state_estimation`` becomes false and the
  recorded env config (``env``) loses the two terms.

Then fine-tune: ``meshmimic train --env-id <the new env_id> --init OUT ...``. The fine-tune learns
to do without the two terms; on Walk1 the warm start walked about as far as its source in play mode
(docs/training.md).
"""

from __future__ import annotations

import io
import json
import os
import pickle
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np

from meshmimic_envs.atomic import atomic_dir
from meshmimic_envs.envs import contract
from meshmimic_envs.envs.config import apply_state_estimation
from meshmimic_envs.envs.registration import env_id as make_id
from meshmimic_envs.envs.registration import parse_env_id
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.train.config import cfg_to_dict, env_record, run_env_cfgs
from meshmimic_envs.train.train import build_model, make_vec_env, save_run

ACTOR_FIRST_LAYER = "mlp_extractor.policy_net.0.weight"
CRITIC_FIRST_LAYER = "mlp_extractor.value_net.0.weight"


def no_state_est_env_id(env_id: str) -> str:
    """``MeshMimic-Walk1-v0`` -> ``MeshMimic-Walk1-NoStateEst-v0`` (a legacy variant id, e.g.
    ``MeshMimic-Walk1-GentleResidual-v0``, gives the current id of its scene; its presets are
    ``env_kwargs``, see :func:`~meshmimic_envs.train.config.migrate_env_id`).

    Raises:
        InvalidConfig: the id is no MeshMimic id or already names a ``-NoStateEst`` env.
    """

    parsed = parse_env_id(env_id)
    if not parsed.state_estimation:
        raise InvalidConfig(f"env_id {env_id!r}: expected a state-estimation id (not -NoStateEst)")
    return make_id(parsed.scene, state_estimation=False)


def state_estimation_columns(state_estimation_terms=None) -> tuple[np.ndarray, int]:
    """``(keep, obs_dim)``: the indices of the ``policy`` observation kept by a ``-NoStateEst``
    policy, and the state-estimation observation width (the contract's default layout)."""
    drop_terms = tuple(state_estimation_terms or contract.STATE_ESTIMATION_TERMS)
    layout = contract.policy_layout()
    obs_dim = contract.observation_dim()
    drop = np.zeros(obs_dim, dtype=bool)
    for name in drop_terms:
        drop[slice(*layout[name])] = True
    return np.flatnonzero(~drop), obs_dim


def _torch_bytes(obj) -> bytes:
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _slice_model_zip(
    src: Path, dst: Path, keep: np.ndarray, obs_dim: int, critic_reads_policy: bool = True
) -> None:
    import torch

    with zipfile.ZipFile(src) as zin:
        names = zin.namelist()
        for needed in ("policy.pth", "policy.optimizer.pth"):
            if needed not in names:
                raise InvalidConfig(f"{src}: not an SB3 PPO checkpoint (no {needed}; has {names})")
        params = torch.load(io.BytesIO(zin.read("policy.pth")), map_location="cpu")
        for key in (ACTOR_FIRST_LAYER, CRITIC_FIRST_LAYER):
            if key not in params:
                raise InvalidConfig(
                    f"{src}: policy.pth has no {key} (an AsymmetricActorCriticPolicy with an MLP "
                    f"is needed; it has {sorted(params)[:8]}...)"
                )
        actor_w, critic_w = params[ACTOR_FIRST_LAYER], params[CRITIC_FIRST_LAYER]
        if actor_w.shape[1] != obs_dim or critic_w.shape[1] < obs_dim:
            raise InvalidConfig(
                f"{src}: the actor reads {actor_w.shape[1]} inputs and the critic "
                f"{critic_w.shape[1]}; a state-estimation policy reads {obs_dim} (the env's "
                "default layout)"
            )
        if actor_w.shape == critic_w.shape:
            raise InvalidConfig(f"{src}: actor and critic first layers have the same shape")
        columns = {tuple(actor_w.shape): keep}
        params[ACTOR_FIRST_LAYER] = actor_w[:, keep].clone()
        if critic_reads_policy:
            critic_keep = np.concatenate([keep, np.arange(obs_dim, critic_w.shape[1])])
            columns[tuple(critic_w.shape)] = critic_keep
            params[CRITIC_FIRST_LAYER] = critic_w[:, critic_keep].clone()
        optim = torch.load(io.BytesIO(zin.read("policy.optimizer.pth")), map_location="cpu")
        for state in optim.get("state", {}).values():  # Adam moments of those two weights
            for k, v in list(state.items()):
                cols = columns.get(tuple(v.shape)) if torch.is_tensor(v) else None
                if cols is not None:
                    state[k] = v[:, cols].clone()
        with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
            for name in names:
                if name == "policy.pth":
                    zout.writestr(name, _torch_bytes(params))
                elif name == "policy.optimizer.pth":
                    zout.writestr(name, _torch_bytes(optim))
                else:
                    zout.writestr(name, zin.read(name))


def _slice_vecnormalize(src: Path, dst: Path, keep: np.ndarray, obs_dim: int) -> None:
    with open(src, "rb") as f:
        vn = pickle.load(f)
    rms = getattr(vn, "obs_rms", None)
    if not isinstance(rms, dict) or "policy" not in rms:
        raise InvalidConfig(f"{src}: no 'policy' observation statistics (a Dict VecNormalize)")
    policy = rms["policy"]
    if policy.mean.shape != (obs_dim,):
        raise InvalidConfig(
            f"{src}: 'policy' statistics have shape {policy.mean.shape}, expected ({obs_dim},)"
        )
    policy.mean, policy.var = policy.mean[keep].copy(), policy.var[keep].copy()
    space = getattr(vn, "observation_space", None)
    if isinstance(space, gym.spaces.Dict) and "policy" in space.spaces:
        box = space["policy"]
        spaces = dict(space.spaces)
        spaces["policy"] = gym.spaces.Box(box.low[keep], box.high[keep], dtype=box.dtype)
        vn.observation_space = gym.spaces.Dict(spaces)
    # SB3 pickles a VecNormalize without its venv; __getstate__ expects these attributes
    for name, default in (("venv", None), ("class_attributes", {}), ("returns", None)):
        vn.__dict__.setdefault(name, default)
    with open(dst, "wb") as f:
        pickle.dump(vn, f)


def drop_state_estimation(run: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Write into ``out`` (atomically) an ``--init`` folder for a ``-NoStateEst`` fine-tune of the
    state-estimation run folder ``run`` (``model.zip``, ``config.json``, optional
    ``vecnormalize.pkl``); returns ``out``. See the module docstring.

    Raises:
        InvalidConfig: ``run`` is not a state-estimation PPO run with the env's default layout.
    """
    run, out = Path(run), Path(out)
    if not (run / "model.zip").is_file():
        raise InvalidConfig(f"{run}: no model.zip (expected a `meshmimic train` run folder)")
    config_path = run / "config.json"
    if not config_path.is_file():
        raise InvalidConfig(f"{config_path}: missing (expected a `meshmimic train` run folder)")
    config = json.loads(config_path.read_text())
    train = config.get("train")
    if not isinstance(train, dict):
        raise InvalidConfig(f"{config_path}: no 'train' section")
    if train.get("algo", "ppo") != "ppo":
        raise InvalidConfig(f"{config_path}: algo {train.get('algo')!r}; only 'ppo' runs")
    if train.get("state_estimation") is False:
        raise InvalidConfig(f"{config_path}: already a -NoStateEst run (state_estimation false)")

    envs = run_env_cfgs(config, where=str(config_path))  # before the train section changes
    if train.get("env_id"):
        parsed = parse_env_id(str(train["env_id"]))  # a legacy id: its presets to env_kwargs
        train["env_kwargs"] = {**parsed.kwargs, **(train.get("env_kwargs") or {})}
        train["env_id"] = no_state_est_env_id(parsed.env_id)
    train["state_estimation"] = False
    if envs is not None:
        for env in envs:
            env.state_estimation = False
            apply_state_estimation(env)
        config["env"] = [env.to_dict() for env in envs]
    config["warm_start"] = {
        "from": str(run),
        "dropped_policy_terms": list(contract.STATE_ESTIMATION_TERMS),
    }
    keep, obs_dim = state_estimation_columns()
    with atomic_dir(out) as tmp:
        _slice_model_zip(
            run / "model.zip",
            tmp / "model.zip",
            keep,
            obs_dim,
            critic_reads_policy=train.get("critic_obs", "policy+critic") == "policy+critic",
        )
        if (run / "vecnormalize.pkl").is_file():
            _slice_vecnormalize(run / "vecnormalize.pkl", tmp / "vecnormalize.pkl", keep, obs_dim)
        (tmp / "config.json").write_text(json.dumps(config, indent=2))
    return out


# ------------------------------------------------------------------- the other way: add the terms
def _widen_model_zip(src: Path, dst: Path, keep: np.ndarray, obs_dim: int, space) -> None:
    """The actor's first layer (and its Adam moments) from ``len(keep)`` to ``obs_dim`` inputs,
    the old columns at ``keep``, zeros elsewhere, and the saved observation space ``space`` (so
    that ``PPO.load`` builds the wider network); everything else as it is."""
    import torch
    from stable_baselines3.common.save_util import load_from_zip_file, save_to_zip_file

    try:
        data, params, variables = load_from_zip_file(src, device="cpu")
    except Exception as exc:  # SB3 raises several types for a file that is not its zip
        raise InvalidConfig(f"{src}: not an SB3 checkpoint ({exc})") from exc
    policy, optim = params.get("policy"), params.get("policy.optimizer")
    if policy is None or optim is None or ACTOR_FIRST_LAYER not in policy:
        raise InvalidConfig(f"{src}: not an SB3 PPO checkpoint with an MLP actor")
    actor_w = policy[ACTOR_FIRST_LAYER]
    if actor_w.shape[1] != len(keep):
        raise InvalidConfig(
            f"{src}: the actor reads {actor_w.shape[1]} inputs; a -NoStateEst policy of the "
            f"env's default layout reads {len(keep)}"
        )

    def widen(w):
        out = torch.zeros((w.shape[0], obs_dim), dtype=w.dtype)
        out[:, torch.as_tensor(keep)] = w
        return out

    policy[ACTOR_FIRST_LAYER] = widen(actor_w)
    for state in optim.get("state", {}).values():  # Adam moments of that weight
        for k, v in list(state.items()):
            if torch.is_tensor(v) and tuple(v.shape) == tuple(actor_w.shape):
                state[k] = widen(v)
    if space is not None:
        data["observation_space"] = space
    save_to_zip_file(dst, data=data, params=params, pytorch_variables=variables)


def _widen_vecnormalize(src: Path, dst: Path, keep: np.ndarray, obs_dim: int):
    """``policy`` statistics widened to ``obs_dim``: the added terms take the ``critic`` group's
    statistics at the same indices (the critic group starts with every policy term, noise-free).
    Returns the widened observation space."""
    with open(src, "rb") as f:
        vn = pickle.load(f)
    rms = getattr(vn, "obs_rms", None)
    if not isinstance(rms, dict) or "policy" not in rms or "critic" not in rms:
        raise InvalidConfig(f"{src}: no 'policy' and 'critic' statistics (a Dict VecNormalize)")
    policy, critic = rms["policy"], rms["critic"]
    if policy.mean.shape != (len(keep),) or critic.mean.shape[0] < obs_dim:
        raise InvalidConfig(
            f"{src}: 'policy' statistics have shape {policy.mean.shape}, expected "
            f"({len(keep)},) and a critic group of at least {obs_dim}"
        )
    mean, var = critic.mean[:obs_dim].copy(), critic.var[:obs_dim].copy()
    mean[keep], var[keep] = policy.mean, policy.var
    policy.mean, policy.var = mean, var
    space = getattr(vn, "observation_space", None)
    if isinstance(space, gym.spaces.Dict) and "policy" in space.spaces:
        box, cbox = space["policy"], space["critic"]
        low, high = cbox.low[:obs_dim].copy(), cbox.high[:obs_dim].copy()
        low[keep], high[keep] = box.low, box.high
        spaces = dict(space.spaces)
        spaces["policy"] = gym.spaces.Box(low, high, dtype=box.dtype)
        vn.observation_space = gym.spaces.Dict(spaces)
    for name, default in (("venv", None), ("class_attributes", {}), ("returns", None)):
        vn.__dict__.setdefault(name, default)
    with open(dst, "wb") as f:
        pickle.dump(vn, f)
    return vn.observation_space


def add_state_estimation(run: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Write into ``out`` (atomically) an ``--init`` folder for a state-estimation fine-tune
    (``MeshMimic-<Scene>-v0``) of the ``-NoStateEst`` PPO run folder ``run``; returns ``out``.

    The inverse of :func:`drop_state_estimation`: the actor's first layer gets zero columns for
    ``ref_anchor_pos_b`` and ``base_lin_vel_b``, so the new actor computes exactly what the old one
    computed whatever the two terms hold, and the fine-tune learns to use them (the paper's
    ablation: the torso position for path-dependent scenes). Their ``policy`` statistics are the
    run's ``critic`` statistics of the same terms; the critic (which reads the ``critic`` group
    alone) and everything else are kept. Then ``meshmimic train --scene S --init OUT ...`` without
    ``--no-state-est``.

    Raises:
        InvalidConfig: ``run`` is not a ``-NoStateEst`` PPO run whose critic reads the critic group
            alone, or its layout is not the env's default.
    """
    run, out = Path(run), Path(out)
    config_path = run / "config.json"
    if not (run / "model.zip").is_file() or not config_path.is_file():
        raise InvalidConfig(f"{run}: no model.zip or config.json (a `meshmimic train` run folder)")
    config = json.loads(config_path.read_text())
    train = config.get("train")
    if not isinstance(train, dict):
        raise InvalidConfig(f"{config_path}: no 'train' section")
    if train.get("algo", "ppo") != "ppo":
        raise InvalidConfig(f"{config_path}: algo {train.get('algo')!r}; only 'ppo' runs")
    if train.get("state_estimation", True) is not False:
        raise InvalidConfig(f"{config_path}: not a -NoStateEst run (state_estimation is not false)")
    if train.get("critic_obs", "policy+critic") != "critic":
        raise InvalidConfig(
            f"{config_path}: critic_obs {train.get('critic_obs', 'policy+critic')!r}; only a "
            "critic that reads the 'critic' group alone is kept as it is"
        )
    envs = run_env_cfgs(config, where=str(config_path))
    if train.get("env_id"):
        parsed = parse_env_id(str(train["env_id"]))
        train["env_kwargs"] = {**parsed.kwargs, **(train.get("env_kwargs") or {})}
        train["env_id"] = make_id(parsed.scene, state_estimation=True)
    train["state_estimation"] = True
    if envs is not None:
        from meshmimic_envs.envs.config import tracking_cfg

        for env in envs:
            env.state_estimation = True
            fresh = tracking_cfg(state_estimation=True).observations["policy"]
            old = env.observations["policy"]
            env.observations["policy"] = {k: old.get(k, t) for k, t in fresh.items()}
        config["env"] = [env.to_dict() for env in envs]
    config["warm_start"] = {
        "from": str(run),
        "added_policy_terms": list(contract.STATE_ESTIMATION_TERMS),
    }
    keep, obs_dim = state_estimation_columns()
    with atomic_dir(out) as tmp:
        space = None
        if (run / "vecnormalize.pkl").is_file():
            space = _widen_vecnormalize(
                run / "vecnormalize.pkl", tmp / "vecnormalize.pkl", keep, obs_dim
            )
        _widen_model_zip(run / "model.zip", tmp / "model.zip", keep, obs_dim, space)
        (tmp / "config.json").write_text(json.dumps(config, indent=2))
    return out


# ----------------------------------------------------------------------------- from a bundle
BUNDLE_ACTOR_PREFIX = "actor.actor.policy."
"""Prefix of the SB3 actor's tensors in an ONNX bundle written by ``meshmimic export-policy``."""


def bundle_actor_weights(bundle: str | os.PathLike) -> dict[str, np.ndarray]:
    """The actor tensors of an exported PPO bundle's ``policy.onnx``, by their SB3 names
    (``mlp_extractor.policy_net.{0,2,4}.{weight,bias}``, ``action_net.{weight,bias}``), plus
    ``obs_mean`` and ``obs_var`` (the baked-in ``VecNormalize`` statistics of ``policy``:
    ``var = 1 / inv_std^2 - eps``) and ``residual`` (1.0 when the graph adds the reference offset,
    i.e. the actor was trained with residual actions).

    Raises:
        InvalidConfig: no ``policy.onnx``, or a graph without the exported actor's tensors.
    """
    import onnx
    from onnx import numpy_helper

    path = Path(bundle) / "policy.onnx" if Path(bundle).is_dir() else Path(bundle)
    if not path.is_file():
        raise InvalidConfig(f"--init-bundle {bundle}: no policy.onnx")
    model = onnx.load(str(path))
    init = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    out: dict[str, np.ndarray] = {}
    for name, value in init.items():
        if name.startswith(BUNDLE_ACTOR_PREFIX):
            out[name.removeprefix(BUNDLE_ACTOR_PREFIX)] = value
    need = ("mlp_extractor.policy_net.0.weight", "action_net.weight")
    if any(k not in out for k in need) or "actor.mean" not in init or "actor.inv_std" not in init:
        raise InvalidConfig(
            f"{path}: not a bundle exported from an SB3 PPO run (needs the tensors "
            f"{', '.join(need)}, actor.mean, actor.inv_std; has {sorted(init)[:6]}...)"
        )
    meta_path = path.parent / "metadata.json"
    eps = 1e-8
    if meta_path.is_file():
        eps = float(json.loads(meta_path.read_text()).get("normalization", {}).get("epsilon", eps))
    out["obs_mean"] = init["actor.mean"].astype(np.float64)
    out["obs_var"] = np.maximum(1.0 / init["actor.inv_std"].astype(np.float64) ** 2 - eps, 0.0)
    out["residual"] = np.array(float("offset.default" in init))
    return out


def init_from_bundle(bundle: str | os.PathLike, cfg, out: str | os.PathLike) -> Path:
    """Write into ``out`` (atomically) an ``--init`` folder for ``meshmimic train`` whose actor is
    the exported actor of ``bundle`` (an ONNX bundle of ``meshmimic export-policy``; the SB3 run
    it came from need not exist) and whose ``policy`` observation statistics are the bundle's
    baked-in ones; the critic, the action std (``cfg.ppo.log_std_init``) and the ``critic``
    statistics are fresh. ``cfg`` is the :class:`~meshmimic_envs.train.config.TrainCfg` of the
    fine-tune (algorithm ppo, same network widths, same observation layout). The bundle's actor
    acts on the same normalised observations, so in play mode the warm start does what the bundle
    does (tested against onnxruntime).

    Raises:
        InvalidConfig: not PPO, a residual bundle for a non-residual config (or the reverse), or
            network shapes that do not match ``cfg``.
    """
    import dataclasses

    import torch

    if cfg.algo != "ppo":
        raise InvalidConfig(f"--init-bundle: only PPO runs start from a bundle, not {cfg.algo!r}")
    weights = bundle_actor_weights(bundle)
    residual = bool(weights.pop("residual"))
    cfg_residual = cfg.env_kwargs.get("action_offset", "default") == "reference"
    if residual != cfg_residual:
        raise InvalidConfig(
            f"--init-bundle {bundle}: its actor was trained with "
            f"{'residual' if residual else 'default-relative'} actions, the run's env uses "
            f"action_offset={cfg.env_kwargs.get('action_offset', 'default')!r}"
        )
    mean, var = weights.pop("obs_mean"), weights.pop("obs_var")
    small = dataclasses.replace(  # one env is enough to build the networks (minibatch: no warning)
        cfg,
        num_envs=1,
        vec_env="dummy",
        init=None,
        tensorboard=False,
        ppo=dataclasses.replace(cfg.ppo, batch_size=cfg.ppo.n_steps),
    )
    venv = make_vec_env(small)
    try:
        model = build_model(small, venv)
        state = model.policy.state_dict()
        for name, value in weights.items():
            if name not in state or tuple(state[name].shape) != value.shape:
                got = None if name not in state else tuple(state[name].shape)
                raise InvalidConfig(
                    f"--init-bundle {bundle}: tensor {name} has shape {value.shape}, the run's "
                    f"network {got} (same --net-arch and observation layout needed)"
                )
            state[name] = torch.as_tensor(np.array(value), dtype=state[name].dtype)
        model.policy.load_state_dict(state)
        rms = venv.obs_rms["policy"]
        if rms.mean.shape != mean.shape:
            raise InvalidConfig(
                f"--init-bundle {bundle}: {mean.shape[0]} policy inputs, the run's env has "
                f"{rms.mean.shape[0]}"
            )
        rms.mean, rms.var, rms.count = mean.copy(), var.copy(), 1e6
        with atomic_dir(out) as tmp:
            save_run(model, venv, tmp)
            record = {
                "train": cfg_to_dict(small),
                "env": env_record(small),
                "status": "warm start",
                "warm_start": {"from_bundle": str(bundle)},
            }
            (tmp / "config.json").write_text(json.dumps(record, indent=2, default=str))
    finally:
        venv.close()
    return Path(out)


__all__ = [
    "add_state_estimation",
    "bundle_actor_weights",
    "drop_state_estimation",
    "init_from_bundle",
    "no_state_est_env_id",
    "state_estimation_columns",
]
