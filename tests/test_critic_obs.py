"""``TrainCfg.critic_obs``: what the critic reads, the layout of older runs, and fine-tunes that
keep the layout their weights were trained in."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")

from meshmimic_envs.errors import InvalidConfig  # noqa: E402
from meshmimic_envs.train.config import load_train_cfg, train_cfg_from_dict  # noqa: E402
from meshmimic_envs.train.train import build_model, make_vec_env, train  # noqa: E402
from tests.test_train import tiny_cfg  # noqa: E402


def test_records_without_the_field_read_as_the_old_layout():
    assert train_cfg_from_dict({"scenes": ["Walk1"]}).critic_obs == "policy+critic"
    assert train_cfg_from_dict({"scenes": ["Walk1"], "critic_obs": "critic"}).critic_obs == "critic"
    with pytest.raises(InvalidConfig, match="critic_obs.*valid choices: critic, policy\\+critic"):
        train_cfg_from_dict({"scenes": ["Walk1"], "critic_obs": "both"})


def test_fine_tune_of_a_legacy_run_keeps_its_critic_layout(tmp_path):
    src = tiny_cfg(tmp_path, critic_obs="policy+critic", eval_episodes=0)
    src_dir = train(src)
    record = json.loads((src_dir / "config.json").read_text())
    del record["train"]["critic_obs"]  # as a run written before the field
    (src_dir / "config.json").write_text(json.dumps(record))
    ft = tiny_cfg(tmp_path, init=str(src_dir), eval_episodes=0, out=str(tmp_path / "ft"))
    assert ft.critic_obs == "critic"  # the default, before train() reads the source
    run = train(ft)
    assert load_train_cfg(run).critic_obs == "policy+critic"


def test_ppo_uses_fused_adam_with_sb3s_eps(tmp_path):
    cfg = tiny_cfg(tmp_path)
    venv = make_vec_env(cfg)
    opt = build_model(cfg, venv).policy.optimizer
    assert opt.defaults["eps"] == 1e-5 and opt.defaults["fused"] is True
    venv.close()
