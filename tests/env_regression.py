"""Recorded trajectories of the tracking env, the reference of ``tests/test_env_regression.py``.

``python tests/env_regression.py`` (re)writes ``tests/data/env_regression.npz`` from the env as it
is: for each case (scene, variant), a seeded reset, then :data:`STEPS` steps of seeded random
actions (autoreset by a plain ``reset()`` when an episode ends, a ``reset(options={"frame": 10})``
half way), recording every observation, reward, info entry and end flag. The file is written by
the env before issue 15's refactor (the package of commit f723fe0) on the scenes as they are now
(re-recorded so when the scenes were rebuilt: ``git archive f723fe0 meshmimic_envs``, this
script with ``PYTHONPATH`` on that copy); the test replays the same seeds and actions with the
current env and asks for bit-equal arrays. Rewrite it only where a change alters the MDP or the
scenes on purpose, and say so in the commit."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

CASES = (
    ("CB2", {}),
    ("Walk1", {}),
    ("JB1", {"state_estimation": False}),
)
"""(scene, MeshMimicEnv keyword arguments): training settings (noise and randomisation on)."""
STEPS = 48
PATH = Path(__file__).parent / "data" / "env_regression.npz"


def case_key(scene: str, kwargs: dict) -> str:
    return scene + "".join(f"_{k}={v}" for k, v in sorted(kwargs.items()))


def actions(seed: int, steps: int = STEPS) -> np.ndarray:
    """Seeded actions of ``case`` (float32, within the action space)."""
    rng = np.random.default_rng(seed)
    return np.clip(0.4 * rng.standard_normal((steps, 29)), -5, 5).astype(np.float32)


def rollout(env, seed: int, acts: np.ndarray) -> dict[str, np.ndarray]:
    """The recorded arrays of one case: ``obs_<group> (S+resets, n)`` (every observation, reset ones
    included, in order), ``reward (S,)``, ``terminated``, ``truncated``, ``frame``, and
    ``info_<key> (S,)`` for every scalar info entry of a step."""
    obs, _ = env.reset(seed=seed)
    out: dict[str, list] = {f"obs_{g}": [v] for g, v in obs.items()}
    steps: dict[str, list] = {}
    for k, a in enumerate(acts):
        if k == len(acts) // 2:
            obs, _ = env.reset(options={"frame": 10})
            for g, v in obs.items():
                out[f"obs_{g}"].append(v)
        obs, reward, term, trunc, info = env.step(a)
        for g, v in obs.items():
            out[f"obs_{g}"].append(v)
        row = {"reward": reward, "terminated": term, "truncated": trunc}
        row.update({f"info_{k2}": v for k2, v in info.items() if np.isscalar(v)})
        for key, v in row.items():
            steps.setdefault(key, []).append(v)
        if term or trunc:
            obs, _ = env.reset()
            for g, v in obs.items():
                out[f"obs_{g}"].append(v)
    arrays = {k: np.asarray(v) for k, v in out.items()}
    arrays.update({k: np.asarray(v) for k, v in steps.items()})
    return arrays


def record_all(make_env) -> dict[str, np.ndarray]:
    """``{"<case>/<array>": array}`` of every case, ``make_env(scene, **kwargs)`` building envs."""
    out = {}
    for i, (scene, kwargs) in enumerate(CASES):
        env = make_env(scene, **kwargs)
        for key, v in rollout(env, seed=100 + i, acts=actions(i)).items():
            out[f"{case_key(scene, kwargs)}/{key}"] = v
        env.close()
    return out


def main() -> None:
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    arrays = record_all(lambda scene, **kw: MeshMimicEnv(scene=scene, **kw))
    PATH.parent.mkdir(parents=True, exist_ok=True)
    tmp = PATH.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(PATH)
    size = PATH.stat().st_size / 1e3
    print(f"wrote {PATH} ({size:.0f} kB, {len(arrays)} arrays)", file=sys.stderr)


if __name__ == "__main__":
    main()
