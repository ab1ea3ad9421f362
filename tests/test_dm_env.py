"""The scenes as ``dm_env.Environment`` s, checked with dm_env's own ``EnvironmentTestMixin``.

Skipped where the ``dm`` extra (dm-env, dm-tree) is not installed.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("dm_env")
pytest.importorskip("tree", reason="dm_env.test_utils needs dm-tree")
import dm_env  # noqa: E402
from absl.testing import absltest  # noqa: E402
from dm_env import specs, test_utils  # noqa: E402

from meshmimic_envs.clips.kinematics import clip_from_qpos  # noqa: E402
from meshmimic_envs.envs.dm_env_adapter import DmEnv, make_dm_env, space_to_spec  # noqa: E402
from meshmimic_envs.robots import g1  # noqa: E402

CLIP_FRAMES = 30  # a 29-step clip: the time-out ends each episode inside the mixin's sequence


@pytest.fixture(scope="module")
def flat_scene_id(tmp_path_factory):
    """``MeshMimic-DmFlat-v0``: a real scene folder (flat ground, a short walking clip)."""
    from meshmimic_envs.envs.registration import register_scene
    from meshmimic_envs.scenes.scene import Scene, save_scene
    from meshmimic_envs.terrain import Terrain

    qpos = np.tile(g1.default_qpos(), (CLIP_FRAMES, 1))
    qpos[:, 0] = 0.3 * np.arange(CLIP_FRAMES) / 50.0
    knee = 7 + g1.joint_index("left_knee_joint")
    qpos[:, knee] += 0.2 * np.sin(np.linspace(0, 2 * np.pi, CLIP_FRAMES))
    clip = clip_from_qpos(qpos, 50, terrain_id="flat", source="synthetic test motion")
    folder = save_scene(
        Scene(name="DmFlat", terrain=Terrain(name="flat"), clip=clip, card={"licence": "CC0"}),
        tmp_path_factory.mktemp("scenes") / "DmFlat",
    )
    ids = register_scene(scene_dir=folder, name="DmFlat")
    yield ids[0]
    for env_id in ids:
        gym.registry.pop(env_id, None)


@pytest.fixture(scope="class")
def _env_id(request, flat_scene_id):
    request.cls.env_id = flat_scene_id


@pytest.mark.usefixtures("_env_id")
class TestDmEnvContract(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's interface contract: FIRST/MID/LAST, specs, reset after LAST, step on a fresh env."""

    env_id = ""

    def make_object_under_test(self):
        return make_dm_env(self.env_id, seed=0, play=True)

    def make_action_sequence(self):
        # 70 steps of the default pose: two time-outs (29 steps each) and the resets after them
        for _ in range(70):
            yield np.zeros(self.environment.action_spec().shape, np.float32)


def test_specs_come_from_the_gymnasium_spaces(flat_scene_id):
    env = make_dm_env(flat_scene_id, seed=0)
    gym_env = env.gym_env
    obs_spec, act_spec = env.observation_spec(), env.action_spec()
    assert set(obs_spec) == {"policy", "critic"}
    for key, spec in obs_spec.items():
        assert isinstance(spec, specs.Array) and not isinstance(spec, specs.BoundedArray)
        assert spec.shape == gym_env.observation_space[key].shape and spec.dtype == np.float32
    assert isinstance(act_spec, specs.BoundedArray) and act_spec.shape == (29,)
    np.testing.assert_array_equal(act_spec.minimum, gym_env.action_space.low)
    np.testing.assert_array_equal(act_spec.maximum, gym_env.action_space.high)
    env.close()


def test_timesteps_match_the_gymnasium_env(flat_scene_id):
    """The same seed gives the same observations and rewards through both APIs, and the clip's
    end is a truncation (discount 1), a fall a termination (discount 0)."""
    dm = make_dm_env(flat_scene_id, seed=3)
    gym_env = gym.make(flat_scene_id)
    ts = dm.reset()
    obs, _ = gym_env.reset(seed=3)
    assert ts.first() and ts.reward is None and ts.discount is None
    np.testing.assert_array_equal(ts.observation["policy"], obs["policy"])
    rng = np.random.default_rng(0)
    steps = 0
    while True:
        action = rng.uniform(-0.3, 0.3, 29).astype(np.float32)
        ts = dm.step(action)
        obs, reward, terminated, truncated, _ = gym_env.step(action)
        steps += 1
        assert ts.reward == pytest.approx(reward, rel=1e-12)
        np.testing.assert_array_equal(ts.observation["critic"], obs["critic"])
        if terminated or truncated:
            assert ts.last() and ts.discount == (0.0 if terminated else 1.0)
            break
        assert ts.mid() and ts.discount == 1.0
    assert steps <= CLIP_FRAMES - 1
    assert dm.step(np.zeros(29, np.float32)).first()  # a step after LAST resets
    # start frame and play mode pass through to the env
    dm2 = make_dm_env(flat_scene_id, play=True, reset_options={"frame": 20})
    dm2.reset()
    assert dm2.gym_env.unwrapped.frame == 20
    count = 0
    while not dm2.step(np.zeros(29, np.float32)).last():
        count += 1
    assert count + 1 == CLIP_FRAMES - 1 - 20  # the clip ends 9 steps later
    for env in (dm, dm2, gym_env):
        env.close()


def test_physics_is_dm_control_over_the_live_data(flat_scene_id):
    pytest.importorskip("dm_control")
    env = make_dm_env(flat_scene_id, seed=0, play=True)
    env.reset()
    for _ in range(3):
        env.step(np.full(29, 0.1, np.float32))
    data = env.gym_env.unwrapped.data
    physics = env.physics
    knee = physics.named.data.qpos["robot/left_knee_joint"]
    model = env.gym_env.unwrapped.model
    import mujoco

    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "robot/left_knee_joint")
    adr = model.jnt_qposadr[jid]
    np.testing.assert_array_equal(np.ravel(knee), data.qpos[adr : adr + 1])
    assert physics.data.time == pytest.approx(data.time) and data.time > 0
    physics.named.data.qpos["robot/left_knee_joint"] = 0.5  # the same memory, not a copy
    assert data.qpos[adr] == 0.5
    env.close()


def test_bad_space_is_refused():
    from meshmimic_envs.errors import InvalidConfig

    with pytest.raises(InvalidConfig, match="valid kinds: Box, Dict, Discrete"):
        space_to_spec(gym.spaces.MultiBinary(3), "x")
    assert isinstance(DmEnv, type) and issubclass(DmEnv, dm_env.Environment)
