"""Policy rollouts for the viewer: a policy bundle (or a training run, exported to one first) run in
the play env from N start frames, recorded as a :class:`~meshmimic_envs.view.playback.Playback`.

The env is the bundle's own (``MeshMimicEnv(cfg=metadata.env_config, play=True)``; on another
scene, that scene's ``MeshMimic-<scene>-v0`` or ``-NoStateEst-v0``, ``play=True``); its action is
the bundle's output as the deploy controller sends it (``target = default pose + action_scale *
action``: a residual policy's offset is baked into its ONNX graph). ``N`` single envs run one
after the other; at 50 Hz a 10 s rollout is 500 steps (about 0.3 s here).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.view.playback import Playback, check_starts, side_by_side


def load_policy_source(path: str | Path):
    """A :class:`~meshmimic_envs.deploy.bundle.PolicyBundle` from a bundle folder
    (``policy.onnx`` + ``metadata.json``) or a training run folder (``model.zip`` +
    ``config.json``: exported to a temporary bundle with ``export_policy``)."""
    from meshmimic_envs.deploy.bundle import METADATA_FILE, ONNX_FILE, load_bundle

    folder = Path(path)
    if (folder / ONNX_FILE).is_file() or (folder / METADATA_FILE).is_file():
        return load_bundle(folder)
    if (folder / "model.zip").is_file():
        from meshmimic_envs.deploy.export import export_policy

        out = Path(tempfile.mkdtemp(prefix="meshmimic-view-"))
        return load_bundle(export_policy(folder, None, None, out / "bundle"))
    raise InvalidConfig(
        f"--policy {folder}: not a policy bundle ({ONNX_FILE} + {METADATA_FILE}) nor a training "
        "run (model.zip + config.json)"
    )


def policy_env_id(bundle, scene: str | None = None) -> str:
    from meshmimic_envs.envs.registration import env_id

    meta = bundle.metadata
    return env_id(scene or meta.clip_id, state_estimation=meta.state_estimation)


def rollout_playback(
    bundle,
    *,
    scene: str | None = None,
    starts: list[int] = (0,),
    seconds: float | None = None,
    spacing: float = 1.2,
) -> Playback:
    """Run ``bundle`` from each start frame until the episode ends (termination or the clip's end)
    or ``seconds`` pass; the reference at each step is the ghost."""
    import gymnasium as gym

    import meshmimic_envs  # noqa: F401  (registers the env ids)

    meta = bundle.metadata
    env_id = policy_env_id(bundle, scene)
    if meta.env_config and scene in (None, meta.clip_id):  # the bundle's own MDP, as exported
        from meshmimic_envs.envs.tracking import MeshMimicEnv

        env = MeshMimicEnv(cfg=meta.env_config, play=True)
    else:
        env = gym.make(env_id, play=True).unwrapped
    try:
        starts = check_starts(list(starts), env.ref.num_frames)
        max_steps = None if seconds is None else max(1, int(round(seconds * env.ref.fps)))
        runs = [_rollout(env, bundle, s, max_steps) for s in starts]
    finally:
        env.close()
    n, t = len(runs), max(len(r["qpos"]) for r in runs)
    qpos = np.empty((n, t, env.model.nq))
    ghost = np.empty_like(qpos)
    ref = np.empty((n, t), dtype=int)
    terms = sorted({k for r in runs for k in r["rewards"]})
    rewards = {k: np.full((n, t), np.nan) for k in terms}
    for k, r in enumerate(runs):
        m = len(r["qpos"])
        qpos[k, :m], qpos[k, m:] = r["qpos"], r["qpos"][-1]
        ghost[k, :m], ghost[k, m:] = r["ghost"], r["ghost"][-1]
        ref[k, :m], ref[k, m:] = r["ref"], r["ref"][-1]
        for term, values in r["rewards"].items():
            rewards[term][k, 1 : len(values) + 1] = values  # frame 0 is the start state
    from meshmimic_envs.scenes import load_scene

    scene_obj = load_scene(scene or bundle.metadata.clip_id)
    clip = scene_obj.clip  # the reference's contact labels
    from meshmimic_envs.view.playback import world_model

    model = world_model(scene_obj)  # the env's world with light meshes: the same qpos layout
    if model.nq != env.model.nq:
        model = env.model
    return Playback(
        model=model,
        fps=float(clip.fps),
        qpos=qpos,
        length=np.array([len(r["qpos"]) for r in runs]),
        ref_frame=ref,
        ghost_qpos=ghost,
        contacts=np.asarray(clip.contacts, dtype=bool),
        contact_names=tuple(clip.contact_names),
        rewards=rewards,
        terminated=[r["terminated"] for r in runs],
        offsets=side_by_side(n, spacing if n > 1 else 0.0),
        title=f"{bundle.folder.name} on {env_id}",
        scene_folder=scene_obj.folder,
    )


def _rollout(env, bundle, start: int, max_steps: int | None) -> dict:
    obs, _ = env.reset(seed=0, options={"frame": start})
    qs, ghosts, refs = [env.data.qpos.copy()], [env.ref.qpos[env.frame].copy()], [env.frame]
    rewards: dict[str, list[float]] = {}
    terminated = None
    steps = 0
    while max_steps is None or steps < max_steps:
        obs, _, term, trunc, info = env.step(bundle.act(obs["policy"]))
        steps += 1
        qs.append(env.data.qpos.copy())
        ghosts.append(env.ref.qpos[env.frame].copy())
        refs.append(env.frame)
        for key, value in info.items():
            if key.startswith("reward_"):
                rewards.setdefault(key.removeprefix("reward_"), []).append(float(value))
        if term:
            hit = [
                k.removeprefix("termination_")
                for k, v in info.items()
                if k.startswith("termination_") and bool(v)
            ]
            terminated = ", ".join(hit) or "terminated"
        if term or trunc:
            break
    return {
        "qpos": np.array(qs),
        "ghost": np.array(ghosts),
        "ref": np.array(refs),
        "rewards": {k: np.array(v) for k, v in rewards.items()},
        "terminated": terminated,
    }
