"""The serialisable env config: terms by registry key, JSON round trip, presets as make kwargs, two
ids per scene, legacy ids and old run records migrated."""

import json

import gymnasium as gym
import numpy as np
import pytest

import meshmimic_envs  # noqa: F401  (registers the ids)
from meshmimic_envs.envs import contract
from meshmimic_envs.envs.config import (
    GENTLE_SCALE,
    ObsTermCfg,
    RewardTermCfg,
    TrackingCfg,
    resolve_cfg,
    tracking_cfg,
)
from meshmimic_envs.envs.registration import env_id, env_ids, parse_env_id
from meshmimic_envs.envs.terms import registry
from meshmimic_envs.envs.terms import rewards as rew
from meshmimic_envs.errors import InvalidConfig, NameNotFound

CANONICAL_IDS = [
    "MeshMimic-CB1-v0",
    "MeshMimic-CB1-NoStateEst-v0",
    "MeshMimic-CB2-v0",
    "MeshMimic-CB2-NoStateEst-v0",
    "MeshMimic-JB1-v0",
    "MeshMimic-JB1-NoStateEst-v0",
    "MeshMimic-JB2-v0",
    "MeshMimic-JB2-NoStateEst-v0",
    "MeshMimic-JCD1-v0",
    "MeshMimic-JCD1-NoStateEst-v0",
    "MeshMimic-SV1-v0",
    "MeshMimic-SV1-NoStateEst-v0",
    "MeshMimic-SV2-v0",
    "MeshMimic-SV2-NoStateEst-v0",
    "MeshMimic-Walk1-v0",
    "MeshMimic-Walk1-NoStateEst-v0",
]
"""Written out by hand (not with the helper under test)."""


def test_registered_ids_are_exactly_two_per_scene():
    ours = sorted(k for k in gym.registry if k.startswith("MeshMimic-"))
    assert set(CANONICAL_IDS) <= set(ours)
    # no variant ids: every registered id is one of the two forms
    for k in ours:
        assert k.endswith("-NoStateEst-v0") or k.count("-") == 2, k
    for variant in ("Gentle", "Residual", "GentleResidual"):
        assert not [k for k in ours if f"-{variant}" in k]


def test_env_id_function_against_the_written_list():
    scenes = ["CB1", "CB2", "JB1", "JB2", "JCD1", "SV1", "SV2", "Walk1"]
    made = [i for s in scenes for i in (env_id(s), env_id(s, state_estimation=False))]
    assert made == CANONICAL_IDS
    assert [i for s in scenes for i in env_ids(s)] == CANONICAL_IDS
    for i in CANONICAL_IDS:
        parsed = parse_env_id(i)
        assert parsed.env_id == i and not parsed.legacy and parsed.kwargs == {}


@pytest.mark.parametrize(
    ("legacy", "current", "kwargs"),
    [
        ("MeshMimic-Walk1-Gentle-v0", "MeshMimic-Walk1-v0", {"gentle": True}),
        ("MeshMimic-Walk1-Residual-v0", "MeshMimic-Walk1-v0", {"action_offset": "reference"}),
        (
            "MeshMimic-Walk1-GentleResidual-NoStateEst-v0",
            "MeshMimic-Walk1-NoStateEst-v0",
            {"gentle": True, "action_offset": "reference"},
        ),
        (
            "meshmimic_envs:MeshMimic-CB2-Gentle-NoStateEst-v0",
            "MeshMimic-CB2-NoStateEst-v0",
            {"gentle": True},
        ),
    ],
)
def test_legacy_ids_parse_to_the_current_id_and_kwargs(legacy, current, kwargs):
    parsed = parse_env_id(legacy)
    assert parsed.legacy and parsed.env_id == current and parsed.kwargs == kwargs


def test_parse_env_id_refuses_other_ids():
    with pytest.raises(InvalidConfig, match="not a MeshMimic id"):
        parse_env_id("Humanoid-v5")


def test_config_round_trips_through_json():
    for cfg in (
        tracking_cfg(scene="Walk1"),
        tracking_cfg(scene="CB2", state_estimation=False, play=True),
        tracking_cfg(scene="Walk1", gentle=True, action_offset="reference"),
        tracking_cfg(scene_dir="/some/folder"),
    ):
        data = json.loads(json.dumps(cfg.to_dict()))
        assert data["schema_version"] == 1
        back = TrackingCfg.from_dict(data)
        assert back == cfg
        assert back.to_dict() == data
        # the terms are named, and resolve to the same functions
        for k, t in cfg.rewards.items():
            assert data["rewards"][k]["term"] == t.term and back.rewards[k].func is t.func


def test_config_json_names_terms_and_their_params():
    data = tracking_cfg(scene="Walk1").to_dict()
    assert data["rewards"]["body_pos_error_exp"] == {
        "term": "body_pos_error_exp",
        "weight": 1.0,
        "params": {"std": 0.3},
    }
    assert data["terminations"]["time_out"] == {"term": "time_out", "params": {}, "time_out": True}
    assert list(data["observations"]["policy"]) == list(contract.POLICY_TERMS)
    assert data["observations"]["policy"]["base_lin_vel_b"]["noise"] == 0.5


def test_unknown_term_and_field_errors_list_the_valid_names():
    with pytest.raises(
        NameNotFound, match="unknown reward term 'body_pos_err'.*body_pos_error_exp"
    ):
        RewardTermCfg(term="body_pos_err", weight=1.0)
    data = tracking_cfg(scene="Walk1").to_dict()
    data["rewards"]["body_pos_error_exp"]["term"] = "nope"
    with pytest.raises(NameNotFound, match="valid choices: anchor_pos_error_exp"):
        TrackingCfg.from_dict(data)
    data = tracking_cfg(scene="Walk1").to_dict()
    data["decimatoin"] = 4
    with pytest.raises(NameNotFound, match="TrackingCfg field 'decimatoin'.*decimation"):
        TrackingCfg.from_dict(data)
    data = tracking_cfg(scene="Walk1").to_dict()
    data["schema_version"] = 99
    with pytest.raises(InvalidConfig, match="schema_version is 99"):
        TrackingCfg.from_dict(data)


def test_terms_given_by_function_are_named_by_the_registry():
    t = RewardTermCfg(func=rew.action_rate_l2, weight=-0.1)
    assert t.term == "action_rate_l2"
    with pytest.raises(InvalidConfig, match="not in the term registry"):
        RewardTermCfg(func=lambda env: 0.0, weight=1.0)

    def my_term(env) -> float:
        return 1.0

    registry.register("reward", "test_my_term", my_term)
    try:
        t = RewardTermCfg(func=my_term, weight=2.0)
        assert (
            TrackingCfg.from_dict(
                {**tracking_cfg(scene="Walk1").to_dict(), "rewards": {"x": t.to_dict()}}
            )
            .rewards["x"]
            .func
            is my_term
        )
        with pytest.raises(InvalidConfig, match="already registered"):
            registry.register("reward", "test_my_term", lambda env: 0.0)
    finally:
        registry._REGISTRY["reward"].pop("test_my_term")


def test_changing_a_term_key_changes_its_function():
    t = ObsTermCfg(term="joint_vel")
    t.term = "joint_pos_rel"
    assert t.func is registry.get("observation", "joint_pos_rel")


def test_presets_are_make_kwargs_and_resolve_to_recorded_configs():
    base = gym.make("MeshMimic-Walk1-v0").unwrapped
    env = gym.make("MeshMimic-Walk1-v0", gentle=True, action_offset="reference").unwrapped
    assert env.cfg.action_offset == "reference"
    np.testing.assert_allclose(
        env.cfg.sampling.joint_pos_noise, GENTLE_SCALE * base.cfg.sampling.joint_pos_noise
    )
    assert env.cfg == resolve_cfg(scene="Walk1", gentle=True, action_offset="reference")
    # the recorded config rebuilds the same env, play applied on top
    again = gym.make("MeshMimic-Walk1-v0", cfg=env.cfg.to_dict(), play=True).unwrapped
    assert again.cfg.play and not again.cfg.randomization.enabled
    assert again.cfg.sampling.joint_pos_noise == env.cfg.sampling.joint_pos_noise
    with pytest.raises(InvalidConfig, match="either cfg= or the presets"):
        resolve_cfg(cfg=env.cfg, gentle=True)
    for e in (base, env, again):
        e.close()


def test_state_estimation_field_is_what_the_env_reads():
    cfg = tracking_cfg(scene="Walk1")  # with the two terms in the policy group
    cfg.state_estimation = False
    env = gym.make("MeshMimic-Walk1-v0", cfg=cfg).unwrapped
    nse = gym.make("MeshMimic-Walk1-NoStateEst-v0").unwrapped
    expected = contract.observation_dim(contract.policy_term_names(state_estimation=False))
    assert env.observation_space["policy"].shape == (expected,)
    assert env.observation_space == nse.observation_space
    assert list(env.cfg.observations["policy"]) == list(nse.cfg.observations["policy"])
    assert "ref_anchor_pos_b" in cfg.observations["policy"]  # the caller's config is not changed
    env.close()
    nse.close()


def test_policy_terms_follow_the_contract():
    for se in (True, False):
        cfg = tracking_cfg(scene="Walk1", state_estimation=se)
        assert tuple(cfg.observations["policy"]) == contract.policy_term_names(state_estimation=se)
    critic = tuple(tracking_cfg(scene="Walk1").observations["critic"])
    assert critic == contract.POLICY_TERMS + contract.CRITIC_PRIVILEGED_TERMS


def test_env_layout_matches_the_contract_sizes():
    env = gym.make("MeshMimic-Walk1-v0").unwrapped
    layout = contract.policy_layout()
    for name, sl in env.observation_structure["policy"].items():
        assert [sl.start, sl.stop] == layout[name], name
    env.close()


@pytest.mark.parametrize("scene", ["Walk1", "CB2"])
def test_max_episode_steps_is_the_clip_length_and_agrees_with_the_env(scene):
    from meshmimic_envs.envs.registration import max_episode_steps
    from meshmimic_envs.scenes.scene import datasets_root

    env = gym.make(env_id(scene), play=True)
    last = env.unwrapped.ref.num_frames - 1
    assert env.spec.max_episode_steps == last == max_episode_steps(datasets_root() / scene)
    assert gym.spec(env_id(scene, state_estimation=False)).max_episode_steps == last
    # from 3 frames before the end, the env's own truncation ends the episode (TimeLimit agrees)
    env.reset(seed=0, options={"frame": last - 3})
    u = env.unwrapped
    results = [env.step((u.ref.joint_pos[u.frame] - u.nominal_joint_pos) / u.action_scale)]
    results += [env.step((u.ref.joint_pos[u.frame] - u.nominal_joint_pos) / u.action_scale)]
    results += [env.step((u.ref.joint_pos[u.frame] - u.nominal_joint_pos) / u.action_scale)]
    assert [r[3] for r in results] == [False, False, True] and not any(r[2] for r in results)
    assert results[-1][4]["termination_time_out"]
    env.close()


def test_train_cfg_records_and_migrates_the_env_config(tmp_path):
    from meshmimic_envs.train.config import TrainCfg, env_record, run_env_cfgs
    from meshmimic_envs.train.evaluate import run_play_env_cfgs

    cfg = TrainCfg(scenes=("Walk1",), state_estimation=False, env_kwargs={"gentle": True})
    (rec,) = env_record(cfg)
    assert rec == resolve_cfg(scene="Walk1", state_estimation=False, gentle=True).to_dict()
    # an old command line: the variant id becomes the current id plus its presets
    old = TrainCfg(env_id="MeshMimic-Walk1-GentleResidual-NoStateEst-v0", scenes=("Walk1",))
    assert old.env_id == "MeshMimic-Walk1-NoStateEst-v0"
    assert old.env_kwargs == {"gentle": True, "action_offset": "reference"}
    (migrated,) = run_env_cfgs(
        {"train": {"env_id": "MeshMimic-Walk1-GentleResidual-NoStateEst-v0"}}
    )
    assert migrated.action_offset == "reference" and not migrated.state_estimation
    # eval reads the recorded config, not the registry: an id nobody registered does not matter
    run = tmp_path / "run"
    run.mkdir()
    record = {"train": {"env_id": "Nobody-Registered-This-v0"}, "env": [rec]}
    (run / "config.json").write_text(json.dumps(record))
    (back,) = run_play_env_cfgs(run)
    assert back.to_dict() == rec
    (other,) = run_play_env_cfgs(run, scene="CB2")
    assert other.scene == "CB2" and other.sampling == back.sampling
