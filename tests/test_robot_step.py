"""The compiled robot step (``envs/robot_step.py``): physics and MDP in one numba call per robot
or per worker's chunk give the floats of the Python path bit for bit (single env and batch, with
pushes on the Python path between compiled steps, residual actions, play, ``-NoStateEst``), and
the batch's vector ``info`` built from arrays equals the key-by-key form."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from meshmimic_envs.envs import mjcall
from meshmimic_envs.envs.config import tracking_cfg
from meshmimic_envs.envs.tracking import MeshMimicEnv
from meshmimic_envs.envs.vector import MeshMimicVectorEnv

pytestmark = pytest.mark.skipif(not mjcall.available(), reason="libmujoco not found")


def _cfg(**kwargs):
    cfg = tracking_cfg(scene="CB2", **kwargs)
    cfg.randomization.push_interval_s = (0.04, 0.2)  # pushes every 2-10 steps: both paths
    return cfg


def _python_path(monkeypatch, **kwargs) -> MeshMimicEnv:
    with monkeypatch.context() as m:
        m.setenv("MESHMIMIC_COMPILED_STEP", "0")
        env = MeshMimicEnv(**kwargs)
    assert env._compiled is None
    return env


def _same_step(got, want):
    assert list(got[0]) == list(want[0])
    for k in got[0]:
        assert got[0][k].tobytes() == want[0][k].tobytes(), k
    assert got[1:4] == want[1:4]
    assert [type(v) for v in got[1:4]] == [type(v) for v in want[1:4]]
    assert list(got[4].items()) == list(want[4].items())
    assert [type(v) for v in got[4].values()] == [type(v) for v in want[4].values()]


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"play": True}, {"state_estimation": False}, {"action_offset": "reference"}],
    ids=["train", "play", "nostateest", "residual"],
)
def test_compiled_single_env_equals_the_python_path_bit_for_bit(monkeypatch, kwargs):
    cfg = _cfg(**kwargs)
    fast = MeshMimicEnv(cfg=cfg)
    slow = _python_path(monkeypatch, cfg=cfg)
    assert fast._compiled is not None
    rng = np.random.default_rng(2)
    fast.reset(seed=5), slow.reset(seed=5)
    ends = pushes = 0
    for _ in range(120):
        a = rng.uniform(-1.5, 1.5, 29).astype(np.float32)
        pushes += fast.data.time >= fast.randomizer.next_push_time
        got, want = fast.step(a), slow.step(a)
        _same_step(got, want)
        assert fast.data.qpos.tobytes() == slow.data.qpos.tobytes()
        assert fast.action.tobytes() == slow.action.tobytes()
        if got[2] or got[3]:
            ends += 1
            seed = None if ends % 2 else 100 + ends  # a seeded reset: a new generator
            (o1, i1), (o2, i2) = fast.reset(seed=seed), slow.reset(seed=seed)
            _same_step((o1, 0, 0, 0, i1), (o2, 0, 0, 0, i2))
    assert ends > 0
    if not kwargs.get("play"):
        assert pushes > 0
    assert fast.np_random.random() == slow.np_random.random()


@pytest.mark.parametrize("threads", [1, 2])
def test_compiled_batch_equals_single_python_envs(monkeypatch, threads):
    """Five robots on ``threads`` shared models, pushes on the Python path between compiled
    steps, next-step autoreset: every observation, reward and flag of five single envs on the
    Python path."""
    n, cfg = 5, _cfg()
    venv = MeshMimicVectorEnv(n, cfg=cfg, threads=threads)
    assert venv._ptr is not None
    singles = [_python_path(monkeypatch, cfg=cfg) for _ in range(n)]
    obs, _ = venv.reset(seed=11)
    want = [env.reset(seed=11 + i)[0] for i, env in enumerate(singles)]
    for k in obs:
        assert obs[k].tobytes() == np.stack([w[k] for w in want]).tobytes()
    rng = np.random.default_rng(4)
    ended = [False] * n
    resets = 0
    for _ in range(60):
        a = rng.uniform(-1.5, 1.5, (n, 29))
        obs, r, te, tr, _ = venv.step(a)
        for i, env in enumerate(singles):
            if ended[i]:
                o, rr, t1, t2 = env.reset()[0], 0.0, False, False
                ended[i] = False
                resets += 1
            else:
                o, rr, t1, t2, _ = env.step(a[i])
                ended[i] = t1 or t2
            for k in o:
                assert obs[k][i].tobytes() == o[k].tobytes(), (i, k)
            assert (r[i], te[i], tr[i]) == (rr, t1, t2)
    assert resets > 0
    venv.close()


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_info_from_arrays_equals_the_key_by_key_form(mode):
    """:meth:`_vector_info_parts` (the stepped robots' columns from the MDP's arrays) equals
    Gymnasium's key-by-key form of the robots' dicts: keys in first-appearance order (a reset
    robot 0 first, or a stepped one), dtypes, values, masks."""
    venv = MeshMimicVectorEnv(4, scene="CB2", threads=2, autoreset_mode=mode)
    venv.reset(seed=0)
    rng = np.random.default_rng(1)
    firsts = set()
    for _ in range(80):
        a = rng.uniform(-1.5, 1.5, (4, 29))
        *_, parts, _ = venv._step_batch(a, mode == AutoresetMode.SAME_STEP)
        dicts = venv._info_dicts(parts)
        got, want = venv._vector_info_parts(parts), venv._vector_info_general(dicts)
        assert list(got) == list(want)
        for k in got:
            assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k
        if len({tuple(i) for i in dicts}) > 1:
            firsts.add(tuple(dicts[0]) == ("frame", "start_frame"))
    if mode == AutoresetMode.NEXT_STEP:
        assert firsts == {True, False}  # both orders of the two groups were met
    venv.close()


def test_disableflags_address_is_the_models_field():
    env = MeshMimicEnv(scene="CB2")
    addr = mjcall.disableflags_address(env.model)
    old = env.model.opt.disableflags
    import ctypes

    ctypes.c_int.from_address(addr).value = old | int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    assert env.model.opt.disableflags == old | int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
    env.model.opt.disableflags = old
    assert ctypes.c_int.from_address(addr).value == old


def test_out_of_range_and_nan_actions_take_the_checked_path(monkeypatch):
    """The single env's fast path (an unchecked float array, range checked in the compiled call):
    an action beyond the limit is clipped as ``check_action`` clips it, a NaN raises and leaves
    the env as it was."""
    from meshmimic_envs.errors import InvalidAction

    fast = MeshMimicEnv(scene="CB2")
    slow = _python_path(monkeypatch, scene="CB2")
    fast.reset(seed=1), slow.reset(seed=1)
    a = np.full(29, 7.5, np.float32)  # beyond the limit of 5
    _same_step(fast.step(a), slow.step(a))
    assert fast.action.max() == 5.0
    before = fast.data.qpos.copy(), fast.action.copy(), fast.frame
    bad = a.copy()
    bad[3] = np.nan
    with pytest.raises(InvalidAction, match="non-finite"):
        fast.step(bad)
    assert fast.data.qpos.tobytes() == before[0].tobytes()
    assert fast.action.tobytes() == before[1].tobytes() and fast.frame == before[2]
    a = np.linspace(-1, 1, 29)
    _same_step(fast.step(a), slow.step(a))


def test_compiled_multi_scene_batch_equals_the_python_path(monkeypatch):
    """Robots of two scenes on one worker (two models in its chunk: two compiled calls a step)
    step as on the Python path."""
    from meshmimic_envs.train.multiclip import multi_scene_vector_env

    kwargs = [{"scene": "CB2"}, {"scene": "Walk1"}]

    def rollout(flag):
        monkeypatch.setenv("MESHMIMIC_COMPILED_STEP", flag)
        venv = multi_scene_vector_env(kwargs, 4, threads=1)
        compiled = venv._ptr is not None
        if compiled:
            assert [g[2] for g in venv._chunk_groups[0]] == [[0, 2], [1, 3]]
        venv.reset(seed=3)
        rng, out = np.random.default_rng(0), []
        for _ in range(50):
            o, r, te, tr, _ = venv.step(rng.uniform(-1.5, 1.5, (4, 29)))
            out.append((o["policy"].tobytes(), o["critic"].tobytes(), r.tobytes(), te, tr))
        venv.close()
        return compiled, out

    (fast, got), (slow, want) = rollout("1"), rollout("0")
    assert fast and not slow
    for g, w in zip(got, want, strict=True):
        assert g[:3] == w[:3] and np.array_equal(g[3], w[3]) and np.array_equal(g[4], w[4])
