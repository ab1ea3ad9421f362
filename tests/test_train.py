"""Training: asymmetric policies, tiny trainings, save/load and fine-tune, evaluation, bench, CLI.

Runs on a small real env of the same observation contract (``tests/train_toy_env.py``); the
MeshMimic env itself is exercised by ``tests/test_train_meshmimic.py`` when a scene is built.
"""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import torch as th
import train_toy_env
from stable_baselines3 import PPO

from meshmimic_envs.errors import InvalidConfig, MeshMimicError, NameNotFound
from meshmimic_envs.train.config import PPOCfg, TrainCfg, load_train_cfg
from meshmimic_envs.train.evaluate import METRICS, evaluate, tracking_errors_m
from meshmimic_envs.train.policy import KeySelectExtractor
from meshmimic_envs.train.train import build_model, load_init, make_vec_env, train

TOY = train_toy_env.TOY_ENV_ID


def tiny_cfg(tmp_path, **kw) -> TrainCfg:
    base = dict(
        env_id=TOY,
        timesteps=256,
        num_envs=2,
        vec_env="dummy",
        net_arch=(32, 32),
        ppo=PPOCfg(n_steps=64, batch_size=64),
        checkpoint_every=128,
        eval_episodes=1,
        video=False,
        out=str(tmp_path / "run"),
    )
    base.update(kw)
    cfg = TrainCfg(**base)
    cfg.off_policy.learning_starts = 64
    return cfg


def obs_batch(venv, n=8, seed=0):
    rng = np.random.default_rng(seed)
    return {
        k: rng.normal(size=(n, *s.shape)).astype(np.float32)
        for k, s in venv.observation_space.spaces.items()
    }


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_actor_ignores_critic_observations(tmp_path, algo):
    """Changing only ``critic`` keeps the actions (not the values); ``policy`` moves both."""
    cfg = tiny_cfg(tmp_path, algo=algo)
    venv = make_vec_env(cfg)
    model = build_model(cfg, venv)
    obs = obs_batch(venv)
    other_critic = dict(obs, critic=obs["critic"] + 3.0)
    other_policy = dict(obs, policy=obs["policy"] + 3.0)
    a0 = model.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(model.predict(other_critic, deterministic=True)[0], a0)
    assert not np.allclose(model.predict(other_policy, deterministic=True)[0], a0)
    pol = model.policy
    with th.no_grad():
        t = {k: th.as_tensor(v) for k, v in obs.items()}
        tc = {k: th.as_tensor(v) for k, v in other_critic.items()}
        if algo == "ppo":
            v0, v1 = pol.predict_values(t), pol.predict_values(tc)
        else:
            act = th.as_tensor(a0)
            v0, v1 = pol.critic(t, act)[0], pol.critic(tc, act)[0]
    assert not th.allclose(v0, v1), "the critic must read the privileged observations"
    venv.close()


def test_network_inputs_are_the_selected_keys(tmp_path):
    """Actor input = |policy| = 6; critic input = |critic| = 4 (``critic_obs`` "critic"), or
    |policy| + |critic| = 10 ("policy+critic"); MLP widths as given."""
    cfg = tiny_cfg(tmp_path, net_arch=(512, 256, 128))
    venv = make_vec_env(cfg)
    m = build_model(cfg, venv).policy.mlp_extractor
    assert m.policy_net[0].in_features == 6 and m.value_net[0].in_features == 4
    cfg.critic_obs = "policy+critic"
    assert build_model(cfg, venv).policy.mlp_extractor.value_net[0].in_features == 10
    assert [lay.out_features for lay in m.policy_net if hasattr(lay, "out_features")] == [
        512,
        256,
        128,
    ]
    venv.close()
    cfg = tiny_cfg(tmp_path, asymmetric=False)
    venv = make_vec_env(cfg)
    assert build_model(cfg, venv).policy.mlp_extractor.value_net[0].in_features == 6
    venv.close()


def test_key_select_extractor_unknown_key():
    import gymnasium as gym

    space = gym.spaces.Dict({"policy": gym.spaces.Box(-1, 1, (3,))})
    with pytest.raises(
        NameNotFound, match="unknown observation key 'critic'.*valid choices: policy"
    ):
        KeySelectExtractor(space, ("policy", "critic"))


def test_tiny_ppo_training_writes_the_run_dir_and_round_trips(tmp_path):
    cfg = tiny_cfg(tmp_path, video=True)
    run = train(cfg)
    for name in (
        "model.zip",
        "vecnormalize.pkl",
        "config.json",
        "monitor.csv",
        "progress.csv",
        "eval.json",
        "eval.md",
        "eval.mp4",
        "checkpoints/model_128_steps.zip",
        "checkpoints/model_vecnormalize_128_steps.pkl",
    ):
        assert (run / name).is_file(), name
    assert list((run / "tb").glob("events.out.tfevents.*"))
    record = json.loads((run / "config.json").read_text())
    assert record["status"] == "trained" and record["num_timesteps"] >= 256
    assert load_train_cfg(run) == cfg
    progress = (run / "progress.csv").read_text().splitlines()[0]
    assert "tracking/reward_track" in progress and "train/value_loss" in progress
    ev = json.loads((run / "eval.json").read_text())
    assert set(ev) >= {
        "success_rate",
        "mpkpe_mm",
        "torso_pos_error_mm",
        "ee_pos_error_mm",
        "episode_length",
        "return",
    }
    assert "| run | success_rate | mpkpe_mm |" in (run / "eval.md").read_text()

    # save/load round trip: the loaded policy acts as the trained one on the same observations
    loaded = PPO.load(run / "model.zip")
    venv = make_vec_env(cfg)
    fresh = build_model(cfg, venv)
    obs = obs_batch(venv)
    fresh.set_parameters(str(run / "model.zip"))
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], fresh.predict(obs, deterministic=True)[0]
    )
    # fine-tune start: the weights and the per-key observation statistics of the init run
    cfg2 = tiny_cfg(tmp_path, init=str(run), out=str(tmp_path / "tuned"))
    load_init(fresh, venv, cfg2)
    for (k, a), b in zip(
        loaded.policy.state_dict().items(), fresh.policy.state_dict().values(), strict=True
    ):
        assert th.equal(a, b), k
    import pickle

    with open(run / "vecnormalize.pkl", "rb") as f:
        stats = pickle.load(f).obs_rms
    for key in ("policy", "critic"):
        np.testing.assert_array_equal(venv.obs_rms[key].mean, stats[key].mean)
    venv.close()
    with pytest.raises(InvalidConfig, match="trained with 'ppo', cannot fine-tune with 'sac'"):
        cfg3 = tiny_cfg(tmp_path, algo="sac", init=str(run))
        venv = make_vec_env(cfg3)
        load_init(build_model(cfg3, venv), venv, cfg3)
    with pytest.raises(InvalidConfig, match="no model.zip"):
        load_init(fresh, venv, tiny_cfg(tmp_path, init=str(tmp_path)))


@pytest.mark.parametrize("algo", ["sac", "td3", "tqc", "recurrentppo"])
def test_tiny_training_other_algorithms(tmp_path, algo):
    pytest.importorskip("sb3_contrib") if algo in ("tqc", "recurrentppo") else None
    run = train(
        tiny_cfg(
            tmp_path,
            algo=algo,
            timesteps=128 if algo == "recurrentppo" else 160,
            checkpoint_every=0,
        )
    )
    ev = json.loads((run / "eval.json").read_text())
    assert ev["algo"] == algo and ev["episode_length"] >= 1


def test_tracking_errors_known_answer():
    """All three toy bodies offset by (0.03, 0.04, 0) from the reference: every error is 0.05 m."""
    env = train_toy_env.ToyTrackEnv(play=True)
    env.reset(seed=0)
    env.pos = env.ref_pos[env.frame] + np.array([0.03, 0.04])
    err = tracking_errors_m(env)
    assert err == pytest.approx({"mpkpe": 0.05, "torso_pos": 0.05, "ee_pos": 0.05})


def test_evaluate_success_and_errors(tmp_path):
    """A trained toy run evaluates; a run dir without config or model is refused with its path."""
    run = train(tiny_cfg(tmp_path, eval_episodes=0))
    res = evaluate(run, episodes=2)
    assert len(res["per_episode"]) == 2 and 0.0 <= res["success_rate"] <= 1.0
    # play mode is deterministic: two episodes of the deterministic policy are identical
    assert res["per_episode"][0] == res["per_episode"][1]
    with pytest.raises(InvalidConfig, match="no config.json"):
        evaluate(tmp_path, episodes=1)
    with pytest.raises(InvalidConfig, match="episodes must be >= 1"):
        evaluate(run, episodes=0)


def test_config_validation():
    with pytest.raises(InvalidConfig, match="unknown algorithm 'a2c'; valid choices: ppo, sac"):
        TrainCfg(env_id=TOY, algo="a2c")
    with pytest.raises(InvalidConfig, match=r"batch_size \(100\) must divide n_steps \* num_envs"):
        TrainCfg(env_id=TOY, ppo=PPOCfg(n_steps=64, batch_size=100))
    with pytest.raises(InvalidConfig, match="num_envs must be >= 1"):
        TrainCfg(env_id=TOY, num_envs=0)


def test_unknown_scene_names_the_registered_ones(tmp_path):
    cfg = tiny_cfg(tmp_path, env_id=None, scenes=("NoSuchScene",))
    with pytest.raises(MeshMimicError, match="NoSuchScene"):
        make_vec_env(cfg)


def test_multiclip_env_samples_every_scene(tmp_path):
    import gymnasium as gym

    from meshmimic_envs.train.multiclip import MultiClipEnv

    env = MultiClipEnv(
        [gym.make("MeshMimic-Toy-v0"), gym.make("MeshMimic-ToyWindy-v0")], names=["Toy", "ToyWindy"]
    )
    seen = set()
    env.reset(seed=0)
    for _ in range(20):
        seen.add(env.reset()[1]["clip_index"])
    assert seen == {0, 1}
    obs, *_, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and info["clip_index"] == env.current
    assert env.body_pos_w.shape == (3, 3)  # the active scene's arrays, for the evaluation
    small = train_toy_env.ToyTrackEnv()
    small.observation_space = gym.spaces.Dict({"policy": gym.spaces.Box(-1, 1, (2,))})
    with pytest.raises(InvalidConfig, match="the spaces of 'b'"):
        MultiClipEnv([train_toy_env.ToyTrackEnv(), small], names=["a", "b"])
    # a generic run over both scenes trains through the same path
    run = train(
        tiny_cfg(
            tmp_path,
            env_id=None,
            scenes=("Toy", "ToyWindy"),
            imports=("train_toy_env",),
            eval_episodes=0,
        )
    )
    assert (run / "model.zip").is_file()


def test_pretrain_then_finetune(tmp_path):
    from meshmimic_envs.train.config import PretrainCfg
    from meshmimic_envs.train.pretrain import pretrain

    base = tiny_cfg(tmp_path, env_id=None, imports=("train_toy_env",), checkpoint_every=0)
    summary = pretrain(
        PretrainCfg(
            scenes=("Toy", "ToyWindy"),
            generic_timesteps=128,
            finetune_timesteps=128,
            base=base,
            out=str(tmp_path / "pt"),
        )
    )
    assert set(summary["scenes"]) == {"Toy", "ToyWindy"}
    table = (tmp_path / "pt" / "summary.md").read_text()
    for scene in ("Toy", "ToyWindy"):
        tuned = tmp_path / "pt" / "finetune" / scene
        assert load_train_cfg(tuned).init == str(tmp_path / "pt" / "generic")
        # the summary holds the numbers each evaluation wrote, not just their names
        for which, folder in (("finetuned", tuned), ("generic", tmp_path / "pt" / "generic")):
            got = summary["scenes"][scene][which]
            if which == "generic":
                folder = folder / f"eval_{scene}"
            written = json.loads((folder / "eval.json").read_text())
            assert got == {k: written[k] for k in METRICS}
            # toy bodies move rigidly with the mass and an episode ends past 0.5 m of error
            assert 0.0 < got["mpkpe_mm"] < 600.0 and 0.0 <= got["success_rate"] <= 1.0
            assert 1 <= got["episode_length"] <= 100  # the toy clip's 100 frames
            row = f"| {scene} | {which} | {got['success_rate']:.3g} | {got['mpkpe_mm']:.3g} |"
            assert row in table


def test_bench_local_pool_and_ray_missing(tmp_path, monkeypatch):
    from meshmimic_envs.train.bench import bench
    from meshmimic_envs.train.config import BenchCfg

    base = tiny_cfg(
        tmp_path,
        env_id=None,
        num_envs=1,
        imports=("train_toy_env",),
        checkpoint_every=0,
        ppo=PPOCfg(n_steps=64, batch_size=64),
    )
    cfg = BenchCfg(
        scenes=("Toy",),
        algos=("ppo", "sac"),
        seeds=(0,),
        timesteps=192,
        base=base,
        workers=1,  # one spawned worker runs both trials: one start-up cost
        out=str(tmp_path / "bench"),
    )
    result = bench(cfg)
    rows = result["trials"]
    assert [(r["algo"], r["seed"]) for r in rows] == [("ppo", 0), ("sac", 0)]
    assert all("error" not in r for r in rows), rows
    assert all(r["episodes"] >= 1 and "eval_mpkpe_mm" in r for r in rows)
    md = (tmp_path / "bench" / "results.md").read_text()
    assert "| Toy | ppo | 1 |" in md and "| Toy | sac | 1 |" in md
    assert (tmp_path / "bench" / "curves_Toy.png").stat().st_size > 1000
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(MeshMimicError, match=r"needs Ray: pip install 'ray\[default\]'"):
        bench(
            BenchCfg(
                scenes=("Toy",),
                algos=("ppo",),
                seeds=(0,),
                timesteps=64,
                base=base,
                backend="ray",
                out=str(tmp_path / "ray"),
            )
        )


def test_cli_train_and_eval(tmp_path, capsys):
    from meshmimic_envs.cli import main

    out = tmp_path / "cli"
    rc = main(
        [
            "train",
            "--env-id",
            TOY,
            "--timesteps",
            "128",
            "--num-envs",
            "1",
            "--out",
            str(out),
            "--net-arch",
            "16,16",
            "--eval-episodes",
            "1",
            "--no-video",
            "--set",
            "ppo.n_steps=64",
            "--set",
            "ppo.batch_size=32",
            "--set",
            'vec_env="dummy"',
        ]
    )
    assert rc == 0 and (out / "model.zip").is_file()
    cfg = load_train_cfg(out)
    assert cfg.ppo.n_steps == 64 and cfg.net_arch == (16, 16)
    capsys.readouterr()
    assert main(["eval", str(out), "--episodes", "1"]) == 0
    printed = capsys.readouterr().out
    assert '"success_rate"' in printed and '"mpkpe_mm"' in printed
    assert main(["train", "--env-id", TOY, "--out", str(out), "--set", "nope=1"]) == 2
    assert "unknown config field 'nope'" in capsys.readouterr().err


def test_cli_bench_ray_missing(tmp_path, capsys, monkeypatch):
    from meshmimic_envs.cli import main

    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    rc = main(
        [
            "bench",
            "--scenes",
            "Toy",
            "--algos",
            "ppo",
            "--seeds",
            "0",
            "--timesteps",
            "64",
            "--backend",
            "ray",
            "--out",
            str(tmp_path / "b"),
            "--import",
            "train_toy_env",
        ]
    )
    assert rc == 2 and "pip install 'ray[default]'" in capsys.readouterr().err


def test_time_limit_stops_and_still_saves(tmp_path):
    run = train(tiny_cfg(tmp_path, timesteps=100_000, time_limit_min=0.0, eval_episodes=0))
    record = json.loads((run / "config.json").read_text())
    assert record["num_timesteps"] < 1000 and (run / "model.zip").is_file()


def test_zero_action_baseline_and_run_plot(tmp_path):
    """Zero action on the toy env drifts under its constant pull and fails before the clip ends."""
    from meshmimic_envs.train.curves import plot_run, read_monitor, read_progress
    from meshmimic_envs.train.evaluate import zero_action_baseline

    cfg = tiny_cfg(tmp_path, eval_episodes=0)
    base = zero_action_baseline(cfg, episodes=3, play=True)
    assert base["success_rate"] == 0.0 and 1 <= base["episode_length"] < 99
    run = train(cfg)
    mon, prog = read_monitor(run / "monitor.csv"), read_progress(run / "progress.csv")
    assert mon["timesteps"][-1] == mon["length"].sum() and "time/total_timesteps" in prog
    assert "tracking/episode_tracking_reward" in prog  # per-episode sums (0 here: no exp terms)
    png = plot_run(run, tmp_path / "learning.png", baseline=base)
    assert png.stat().st_size > 5000


@pytest.mark.slow
def test_bench_on_a_local_ray_instance(tmp_path):
    """The same trials as Ray tasks (a local Ray instance; about 2 minutes on 2 loaded cores)."""
    pytest.importorskip("ray")
    from meshmimic_envs.train.bench import bench
    from meshmimic_envs.train.config import BenchCfg

    base = tiny_cfg(
        tmp_path, env_id=None, num_envs=1, imports=("train_toy_env",), checkpoint_every=0
    )
    result = bench(
        BenchCfg(
            scenes=("Toy", "ToyWindy"),
            algos=("ppo",),
            seeds=(0,),
            timesteps=128,
            base=base,
            backend="ray",
            out=str(tmp_path / "ray"),
        )
    )
    assert [(r["scene"], r["algo"]) for r in result["trials"]] == [
        ("Toy", "ppo"),
        ("ToyWindy", "ppo"),
    ]
    assert all("error" not in r and r["episodes"] >= 1 for r in result["trials"])


def test_kl_adaptive_learning_rate(tmp_path):
    """rsl_rl's rule: /1.5 above 2 x desired, x1.5 below desired / 2, unchanged between, clamped."""
    from meshmimic_envs.train.curves import read_progress
    from meshmimic_envs.train.train import KLAdaptiveLR

    s = KLAdaptiveLR(1e-3, desired_kl=0.01)
    assert s.update(0.05) == pytest.approx(1e-3 / 1.5)
    assert s.update(0.01) == pytest.approx(1e-3 / 1.5)
    assert s.update(0.001) == pytest.approx(1e-3) and s(0.5) == pytest.approx(1e-3)
    assert KLAdaptiveLR(1.1e-5, 0.01).update(1.0) == 1e-5
    run = train(
        tiny_cfg(
            tmp_path,
            timesteps=512,
            eval_episodes=0,
            checkpoint_every=0,
            ppo=PPOCfg(n_steps=64, batch_size=64, desired_kl=1e-6),
        )
    )
    lr = read_progress(run / "progress.csv")["train/learning_rate"]
    lr = lr[np.isfinite(lr)]  # the first dump comes before the first update
    assert lr[0] == pytest.approx(3e-4) and lr[-1] < lr[0]  # KL far above 2e-6: the rate falls
    assert PPO.load(run / "model.zip").learning_rate.lr <= lr[-1]  # the schedule is saved


@pytest.mark.parametrize(
    "lr0, desired, expected",
    [
        (1e-3, 1e-6, 1e-3 / 1.5**9),  # every minibatch after the first is far above 2 x desired
        (1e-4, 100.0, 1e-4 * 1.5**9),  # and far below desired / 2
    ],
)
def test_kl_adaptive_rate_moves_every_minibatch(tmp_path, lr0, desired, expected):
    """rsl_rl adapts the rate at every minibatch, before its step, on the KL from the rollout's
    policy: 2 minibatches x 5 epochs an update, the first one's KL is exactly 0 (no step yet, the
    rate stays), the other 9 each move it by 1.5. The rule of before (once per update, on SB3's
    last-epoch mean) ends the first update at the rate it started with."""
    from meshmimic_envs.train.curves import read_progress

    run = train(
        tiny_cfg(
            tmp_path,
            timesteps=256,
            eval_episodes=0,
            checkpoint_every=0,
            ppo=PPOCfg(n_steps=64, batch_size=64, desired_kl=desired, learning_rate=lr0),
        )
    )
    log = read_progress(run / "progress.csv")
    first = np.flatnonzero(np.isfinite(log["train/learning_rate"]))[0]
    assert log["train/learning_rate"][first] == pytest.approx(lr0)
    assert log["train/learning_rate_end"][first] == pytest.approx(expected)
    assert log["train/kl_minibatch_mean"][first] > 0
