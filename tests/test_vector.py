"""The batched env (``envs/vector.py``): N robots reproduce N single envs bit for bit under
Gymnasium's autoreset rules; it is a valid Gymnasium ``VectorEnv``; bad actions raise and leave it
usable; pickle and deepcopy step like the original."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import meshmimic_envs  # noqa: F401  (registers the ids)
from meshmimic_envs.envs.tracking import MeshMimicEnv
from meshmimic_envs.envs.vector import MeshMimicVectorEnv, make_robots
from meshmimic_envs.errors import InvalidAction

N, STEPS = 3, 40


def _actions(seed=0, steps=STEPS, n=N):
    rng = np.random.default_rng(seed)
    return (0.5 * rng.standard_normal((steps, n, 29))).astype(np.float32)


def _single_rollout(envs, seeds, acts, mode):
    """What N single envs give under ``mode``'s autoreset (the reference of the batch)."""
    obs = [env.reset(seed=s)[0] for env, s in zip(envs, seeds, strict=True)]
    ended = [False] * len(envs)
    out = [{g: np.stack([o[g] for o in obs]) for g in obs[0]}]
    steps = []
    for a in acts:
        rows = []
        for i, env in enumerate(envs):
            if mode == AutoresetMode.NEXT_STEP and ended[i]:
                o, _ = env.reset()
                ended[i] = False
                rows.append((o, 0.0, False, False))
                continue
            o, r, te, tr, _ = env.step(a[i])
            if te or tr:
                if mode == AutoresetMode.NEXT_STEP:
                    ended[i] = True
                else:
                    o, _ = env.reset()
            rows.append((o, r, te, tr))
        out.append({g: np.stack([r[0][g] for r in rows]) for g in rows[0][0]})
        steps.append([r[1:] for r in rows])
    return out, np.array(steps)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("threads", [1, 2])
def test_batch_reproduces_single_envs_bit_for_bit(mode, threads):
    seeds = [7, 8, 9]
    acts = _actions()
    singles = [MeshMimicEnv(scene="CB2") for _ in range(N)]
    want_obs, want_steps = _single_rollout(singles, seeds, acts, mode)
    venv = MeshMimicVectorEnv(N, scene="CB2", threads=threads, autoreset_mode=mode)
    obs, _ = venv.reset(seed=seeds)
    got_obs, got_steps = [obs], []
    for a in acts:
        obs, r, te, tr, info = venv.step(a)
        got_obs.append(obs)
        got_steps.append(list(zip(r, te, tr, strict=True)))
        if mode == AutoresetMode.SAME_STEP and (te | tr).any():
            assert info["_final_obs"].tolist() == (te | tr).tolist()
    assert np.asarray(want_steps)[:, :, 1:].any(), "no episode ended: the test checks no reset"
    np.testing.assert_array_equal(np.array(got_steps, dtype=float), want_steps.astype(float))
    for g, w in zip(got_obs, want_obs, strict=True):
        for k in w:
            np.testing.assert_array_equal(g[k], w[k])
    venv.close()


def test_make_vec_vector_entry_point_is_a_gymnasium_vector_env():
    venv = gym.make_vec("MeshMimic-CB2-v0", num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, MeshMimicVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    assert obs["policy"].shape == (2, venv.single_observation_space["policy"].shape[0])
    obs, r, te, tr, info = venv.step(venv.action_space.sample())
    assert r.shape == te.shape == tr.shape == (2,)
    rewards = sum(v for k, v in info.items() if k.startswith("reward_"))
    np.testing.assert_allclose(rewards, r, rtol=1e-12)
    assert info["_frame"].all()
    no_se = gym.make_vec("MeshMimic-CB2-NoStateEst-v0", num_envs=2)
    assert isinstance(no_se.unwrapped, MeshMimicVectorEnv)
    assert no_se.single_observation_space["policy"].shape[0] == (
        venv.single_observation_space["policy"].shape[0] - 6
    )
    venv.close()
    no_se.close()


def test_bad_actions_raise_and_leave_the_batch_usable():
    venv = MeshMimicVectorEnv(2, scene="CB2", threads=2)
    ref = MeshMimicVectorEnv(2, scene="CB2", threads=1)
    venv.reset(seed=1)
    ref.reset(seed=1)
    for bad, match in (
        (np.zeros(29), "shape"),
        (np.zeros((2, 12)), "shape"),
        (np.full((2, 29), np.nan), "non-finite"),
        (np.zeros((2, 29), bool), "dtype"),
    ):
        with pytest.raises(InvalidAction, match=match):
            venv.step(bad)
    big = np.full((2, 29), 1e6)  # clipped to the action space
    a, b = venv.step(big), ref.step(np.full((2, 29), 5.0))
    np.testing.assert_array_equal(a[0]["critic"], b[0]["critic"])
    venv.close()
    ref.close()


def _same_steps(a, b, acts):
    for x in acts:
        oa, ra, ta, ua, _ = a.step(x)
        ob, rb, tb, ub, _ = b.step(x)
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(ta | ua, tb | ub)


def test_pickle_and_deepcopy_step_like_the_original():
    venv = MeshMimicVectorEnv(2, scene="CB2", threads=2)
    venv.reset(seed=4)
    acts = _actions(1, 30, 2)
    for x in acts[:5]:
        venv.step(x)
    for clone in (pickle.loads(pickle.dumps(venv)), copy.deepcopy(venv)):
        twin = copy.deepcopy(venv)
        _same_steps(twin, clone, acts[5:])
        clone.close()
        twin.close()
    venv.close()


def test_robots_share_one_compiled_model_per_worker():
    """Robot i steps on worker i % threads's model, writing its own randomised fields into it
    first; the copies keep the sharing. (Bit-equality with robots alone on their models:
    ``test_batch_reproduces_single_envs_bit_for_bit``, whose three robots share two models.)"""
    venv = MeshMimicVectorEnv(4, scene="CB2", threads=2)
    envs = venv.envs
    assert len({id(e.model) for e in envs}) == 2
    assert envs[0].model is envs[2].model and envs[1].model is envs[3].model
    assert envs[0].ref is envs[3].ref and envs[0].data is not envs[2].data
    venv.reset(seed=0)
    friction = [e.randomizer.friction[0] for e in envs]
    assert len(set(friction)) == 4  # each robot's own episode draw
    venv.step(np.zeros((4, 29)))
    for e in envs[2:]:  # the last robot each worker stepped: its values are in the model
        np.testing.assert_array_equal(
            e.model.geom_friction[e.randomizer.robot_geoms, 0], e.randomizer.friction
        )
        np.testing.assert_array_equal(
            e.model.body_ipos[e.randomizer.torso_body], e.randomizer.torso_ipos
        )
    clone = pickle.loads(pickle.dumps(venv))
    assert len({id(e.model) for e in clone.envs}) == 2
    # robots of different kwargs never share (a play robot beside training ones)
    mixed = make_robots([{"scene": "CB2"}, {"scene": "CB2", "play": True}, {"scene": "CB2"}], 1)
    assert mixed[0].model is mixed[2].model and mixed[1].model is not mixed[0].model
    assert mixed[1].cfg.play and not mixed[2].cfg.play
    _same_steps(copy.deepcopy(venv), clone, _actions(2, 8, 4))
    clone.close()
    venv.close()


def test_single_env_pickle_deepcopy_and_bad_actions():
    env = gym.make("MeshMimic-Walk1-v0")
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step(rng.normal(0, 0.3, 29))
    copies = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    for _ in range(30):
        a = rng.normal(0, 0.3, 29)
        want = env.step(a)
        for c in copies:
            got = c.step(a)
            for k in want[0]:
                np.testing.assert_array_equal(got[0][k], want[0][k])
            assert got[1:4] == want[1:4]
        if want[2] or want[3]:
            r = [e.reset()[0]["critic"] for e in (env, *copies)]
            np.testing.assert_array_equal(r[0], r[1])
            np.testing.assert_array_equal(r[0], r[2])
    base = env.unwrapped
    before = base.data.qpos.copy()
    for bad in (0.0, np.zeros(12), np.full(29, np.inf), np.array(["x"] * 29)):
        with pytest.raises(InvalidAction):
            env.step(bad)
    np.testing.assert_array_equal(base.data.qpos, before)
    _, reward, *_ = env.step(np.zeros(29))
    assert np.isfinite(reward) and -100 < reward < 100
    env.reset()


def test_sb3_adapter_equals_dummy_vec_env_of_single_envs():
    """SB3's view of the batch (``train.batched_vec_env``) is SB3's ``DummyVecEnv`` of single envs
    step for step: observations, rewards, dones, terminal observations, time-limit flags."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from meshmimic_envs.train.train import batched_vec_env

    batched = batched_vec_env(MeshMimicVectorEnv(N, scene="CB2", threads=2))
    dummy = DummyVecEnv([lambda: gym.make("MeshMimic-CB2-v0") for _ in range(N)])
    for v in (batched, dummy):
        v.seed(11)
    got, want = batched.reset(), dummy.reset()
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])
    ended = 0
    for a in _actions(2):
        go, gr, gd, gi = batched.step(a)
        wo, wr, wd, wi = dummy.step(a)
        np.testing.assert_array_equal(gr, wr)
        np.testing.assert_array_equal(gd, wd)
        for k in wo:
            np.testing.assert_array_equal(go[k], wo[k])
        for i in np.flatnonzero(wd):
            ended += 1
            assert gi[i]["TimeLimit.truncated"] == wi[i]["TimeLimit.truncated"]
            for k in wo:
                np.testing.assert_array_equal(
                    gi[i]["terminal_observation"][k], wi[i]["terminal_observation"][k]
                )
    assert ended
    batched.close()
    dummy.close()


def test_vector_info_equals_the_key_by_key_form():
    """The vector ``info`` (robots grouped by their key tuples: stepped robots and next-step
    resets differ) equals Gymnasium's key-by-key form: keys in first-appearance order, dtypes,
    values and masks."""
    venv = MeshMimicVectorEnv(N, scene="CB2", threads=1)
    venv.reset(seed=0)
    mixed = 0
    for a in _actions(seed=5, steps=60):
        *_, infos, _ = venv.step_robots(a)
        got, want = venv._vector_info(infos), venv._vector_info_general(infos)
        assert list(got) == list(want)
        for k in got:
            assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k
        mixed += len({tuple(i) for i in infos}) > 1
    assert mixed > 0
    venv.close()
