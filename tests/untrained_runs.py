"""An untrained SB3 run folder for the tests that export or roll out a run (deploy, residual, view).

Imported by the test modules (``from untrained_runs import untrained_run``).
"""

from __future__ import annotations

import json
from pathlib import Path


def untrained_run(venv, run: Path, train: dict, *, net_arch: dict | None = None):
    """An untrained PPO (the asymmetric actor-critic, 8 steps a rollout) on ``venv``, saved as a
    ``meshmimic train`` run folder ``run``: ``model.zip`` and ``config.json`` holding
    ``{"train": train}``. Returns the model."""
    from stable_baselines3 import PPO

    from meshmimic_envs.train.policy import AsymmetricActorCriticPolicy

    model = PPO(
        AsymmetricActorCriticPolicy,
        venv,
        n_steps=8,
        batch_size=8,
        device="cpu",
        seed=0,
        policy_kwargs={"net_arch": net_arch or {"pi": [32, 32], "vf": [16]}},
    )
    run.mkdir(parents=True, exist_ok=True)
    model.save(run / "model.zip")
    (run / "config.json").write_text(json.dumps({"train": train}))
    return model
