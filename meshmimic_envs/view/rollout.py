"""Policy rollouts for the viewer: a policy bundle (or a training run, exported to one first) run in
the play env from N start frames, recorded as a :class:`~meshmimic_envs.view.playback.Playback`.

The env is the bundle's own (``MeshMimicEnv(cfg=metadata.env_config, play=True)``; on another
scene, that scene's ``MeshMimic-<scene>-v0`` or ``-NoStateEst-v0``, ``play=True``); its action is
the bundle's output as the deploy controller sends it (``target = default pose + action_scale *
action``: a residual policy's offset is baked into its ONNX graph). The ``N`` robots run
together in the batched env (:class:`~meshmimic_envs.envs.vector.MeshMimicVectorEnv`, built by
``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``), each from its own start
frame; at 50 Hz a 10 s rollout is 500 steps.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

import meshmimic_envs  # noqa: F401  (registers the env ids)
from meshmimic_envs.envs.registration import env_id
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.scenes import load_scene
from meshmimic_envs.view.playback import (
    Playback,
    auto_spacing,
    check_starts,
    lateral_axis,
    side_by_side,
    world_model,
)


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

    meta = bundle.metadata
    return env_id(scene or meta.clip_id, state_estimation=meta.state_estimation)


def rollout_playback(
    bundle,
    *,
    scene: str | None = None,
    starts: list[int] = (0,),
    seconds: float | None = None,
    spacing: float | None = None,
    threads: int | None = None,
) -> Playback:
    """Run ``bundle`` from each start frame, all robots together in the batched env, until each
    episode ends (termination or the clip's end) or ``seconds`` pass; the reference at each
    step is the ghost. Robots are drawn ``spacing`` m apart along y (default
    :func:`~meshmimic_envs.view.playback.auto_spacing`)."""
    starts = list(starts)
    venv = make_rollout_env(bundle, scene, num_envs=len(starts), threads=threads)
    try:
        base = venv.unwrapped
        starts = check_starts(starts, base.envs[0].ref.num_frames)
        max_steps = None if seconds is None else max(1, int(round(seconds * base.envs[0].ref.fps)))
        runs = _rollout_batch(venv, bundle, starts, max_steps)
        nq = base.envs[0].model.nq
    finally:
        venv.close()
    n, t = len(runs), max(len(r["qpos"]) for r in runs)
    qpos = np.empty((n, t, nq))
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

    scene_obj = load_scene(scene or bundle.metadata.clip_id)
    clip = scene_obj.clip  # the reference's contact labels
    model = world_model(scene_obj)  # the env's world with light meshes: the same qpos layout
    if model.nq != nq:
        raise InvalidConfig(
            f"the viewer's world of {scene_obj.name} has nq={model.nq}, the env's {nq}"
        )
    axis = lateral_axis(clip)
    if spacing is None:
        spacing = auto_spacing(model, axis)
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
        offsets=side_by_side(n, spacing if n > 1 else 0.0, axis),
        title=f"{bundle.folder.name} on {policy_env_id(bundle, scene)}",
        scene_folder=scene_obj.folder,
    )


def make_rollout_env(bundle, scene: str | None, *, num_envs: int, threads: int | None = None):
    """The batched play env of ``bundle`` (``MeshMimicVectorEnv``, autoreset off): the bundle's
    own MDP as exported on its own scene, else ``gymnasium.make_vec`` of the scene's id."""
    from gymnasium.vector import AutoresetMode

    meta = bundle.metadata
    kwargs = dict(play=True, autoreset_mode=AutoresetMode.DISABLED, threads=threads)
    if meta.env_config and scene in (None, meta.clip_id):
        from meshmimic_envs.envs.vector import MeshMimicVectorEnv

        return MeshMimicVectorEnv(num_envs, cfg=meta.env_config, **kwargs)
    import gymnasium as gym

    return gym.make_vec(
        policy_env_id(bundle, scene),
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        **kwargs,
    )


def _rollout_batch(venv, bundle, starts: list[int], max_steps: int | None) -> list[dict]:
    """Step every robot together; robot ``k`` starts at clip frame ``starts[k]`` and is recorded
    until its episode ends (then it is reset to its start and no longer recorded)."""
    base = venv.unwrapped
    n = len(starts)

    def reset(robots) -> dict:
        obs = None
        for k in robots:  # one start frame each
            mask = np.arange(n) == k
            obs, _ = venv.reset(seed=[0] * n, options={"reset_mask": mask, "frame": starts[k]})
        return obs

    obs = reset(range(n))
    envs = base.envs
    runs = [
        {
            "qpos": [e.data.qpos.copy()],
            "ghost": [e.ref.qpos[e.frame].copy()],
            "ref": [e.frame],
            "rewards": {},
            "terminated": None,
        }
        for e in envs
    ]
    alive = np.ones(n, bool)
    steps = 0
    while alive.any() and (max_steps is None or steps < max_steps):
        actions = np.stack([bundle.act(o) for o in obs["policy"]])
        obs, _, term, trunc, info = venv.step(actions)
        steps += 1
        for k in np.flatnonzero(alive):
            run, e = runs[k], envs[k]
            run["qpos"].append(e.data.qpos.copy())
            run["ghost"].append(e.ref.qpos[e.frame].copy())
            run["ref"].append(e.frame)
            for key, values in info.items():
                if key.startswith("reward_"):
                    run["rewards"].setdefault(key.removeprefix("reward_"), []).append(
                        float(values[k])
                    )
            if term[k]:
                hit = [
                    key.removeprefix("termination_")
                    for key, values in info.items()
                    if key.startswith("termination_") and bool(values[k])
                ]
                run["terminated"] = ", ".join(hit) or "terminated"
        ended = alive & (term | trunc)
        alive &= ~ended
        if ended.any() and alive.any():  # keep the ended robots valid while the rest go on
            obs = reset(np.flatnonzero(ended))
    return [
        {
            "qpos": np.array(r["qpos"]),
            "ghost": np.array(r["ghost"]),
            "ref": np.array(r["ref"]),
            "rewards": {k: np.array(v) for k, v in r["rewards"].items()},
            "terminated": r["terminated"],
        }
        for r in runs
    ]
