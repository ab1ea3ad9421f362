"""MeshMimicEnv's fast step: the physics is exactly ``mj_step`` x decimation, the sensor readout
equals the formulas it replaces, and the per-step terms equal their direct NumPy definitions."""

# ruff: noqa: F811
# (the env_* fixtures imported from envs_fixtures are redefined as test arguments)

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from envs_fixtures import env_scene_dir, env_squat  # noqa: F401

from meshmimic_envs.envs.frames import mat_to_6d, quat_angle, quat_mul, quat_to_mat
from meshmimic_envs.envs.readout import READOUT_BLOCKS, ReadoutSpec, add_readout_sensors
from meshmimic_envs.errors import NameNotFound


def _raw_twin(env):
    """A second ``MjData`` of the env's model holding the env's state (for plain ``mj_step``)."""
    raw = mujoco.MjData(env.model)
    raw.qpos[:], raw.qvel[:], raw.ctrl[:] = env.data.qpos, env.data.qvel, env.data.ctrl
    raw.qacc_warmstart[:], raw.time = env.data.qacc_warmstart, env.data.time
    return raw


def test_step_physics_is_mj_step_times_decimation(env_squat):
    """The split step (``mj_step2`` first, ``mj_step1`` last) gives the same state, bit for bit,
    as ``mj_step(model, data, decimation)`` from the same state, also after ``set_state``."""
    env, rng = env_squat, np.random.default_rng(1)
    env.reset(seed=2)
    env.randomizer.next_push_time = np.inf  # pushes: test_push_step_matches_mj_step_after_push
    for k in range(25):
        if k == 12:
            env.set_state(env.ref.qpos[5], env.ref.qvel[5], frame=5)
        raw = _raw_twin(env)
        env.step(rng.uniform(-0.3, 0.3, 29).astype(np.float32))
        raw.ctrl[:] = env.data.ctrl
        mujoco.mj_step(env.model, raw, env.cfg.decimation)
        np.testing.assert_array_equal(raw.qpos, env.data.qpos)
        np.testing.assert_array_equal(raw.qvel, env.data.qvel)


def test_push_step_matches_mj_step_after_push(env_squat):
    env = env_squat
    env.reset(seed=5)
    env.step(np.zeros(29, np.float32))
    env.randomizer.next_push_time = env.data.time  # push in the next step
    state = _raw_twin(env)
    rng_state = env.np_random.bit_generator.state
    env.step(np.zeros(29, np.float32))
    # the same push drawn from the same generator state, then plain mj_step
    rng = np.random.default_rng()
    rng.bit_generator.state = rng_state
    env.randomizer.next_push_time = state.time
    assert env.randomizer.maybe_push(state, rng, env.root_qvel)
    state.ctrl[:] = env.data.ctrl
    mujoco.mj_step(env.model, state, env.cfg.decimation)
    np.testing.assert_array_equal(state.qpos, env.data.qpos)
    np.testing.assert_array_equal(state.qvel, env.data.qvel)


def test_readout_equals_the_numpy_formulas(env_squat):
    env = env_squat
    env.reset(seed=3)
    for _ in range(5):
        env.step(env.action_space.sample() * 0.2)
    d, ids, a = env.data, env.body_ids, env.anchor
    pos, mat = d.xpos[ids], d.xmat[ids].reshape(-1, 3, 3)
    np.testing.assert_array_equal(env.body_pos_w, pos)
    np.testing.assert_array_equal(env.body_quat_w, d.xquat[ids])
    np.testing.assert_array_equal(env.body_ang_vel_w, d.cvel[ids, :3])
    r = pos - d.subtree_com[env.root_body]  # v at the origin: v_com + w x (p - c)
    np.testing.assert_allclose(
        env.body_lin_vel_w, d.cvel[ids, 3:] + np.cross(d.cvel[ids, :3], r), atol=1e-12
    )
    ra = mat[a]
    np.testing.assert_allclose(env.body_pos_b, (pos - pos[a]) @ ra, atol=1e-12)
    np.testing.assert_allclose(env.body_ori_b, mat_to_6d(ra.T @ mat).ravel(), atol=1e-12)
    ref_a = env.ref.body_pos_w[env.frame, a]
    np.testing.assert_allclose(env.ref_anchor_pos_b, (ref_a - pos[a]) @ ra, atol=1e-12)
    ref_mat = env.ref.anchor_mat[env.frame]
    np.testing.assert_allclose(env.ref_anchor_ori_b, mat_to_6d(ra.T @ ref_mat), atol=1e-12)
    root_mat = d.xmat[env.root_body].reshape(3, 3)
    np.testing.assert_allclose(env.root_lin_vel_b, d.qvel[:3] @ root_mat, atol=1e-12)
    np.testing.assert_array_equal(env.joint_pos, d.qpos[env.joint_qpos])


def test_step_errors_equal_their_definitions(env_squat):
    """Known formulas, written out: re-anchored reference (xy and yaw of the robot torso), the
    mean squared errors, the orientation angles, the action change and the joint-limit excess."""
    env = env_squat
    env.reset(seed=6)
    for _ in range(4):
        env.step(env.action_space.sample() * 0.3)
    f, a, ref = env.frame, env.anchor, env.ref
    p, q = env.body_pos_w, env.body_quat_w
    ra, rr = quat_to_mat(q[a]), ref.anchor_mat[f]
    m = ra @ rr.T
    dyaw = np.arctan2(m[1, 0], m[0, 0])
    rz = np.array([[np.cos(dyaw), -np.sin(dyaw), 0], [np.sin(dyaw), np.cos(dyaw), 0], [0, 0, 1]])
    ref_pos = ref.body_pos_w[f]
    rel_pos = (ref_pos - ref_pos[a]) @ rz.T + [p[a, 0], p[a, 1], ref_pos[a, 2]]
    qz = np.array([np.cos(dyaw / 2), 0, 0, np.sin(dyaw / 2)])
    rel_quat = quat_mul(np.broadcast_to(qz, ref.body_quat_w[f].shape), ref.body_quat_w[f])
    np.testing.assert_allclose(env.ref_rel_body_pos_w, rel_pos, atol=1e-12)
    e = env.errors
    assert e["anchor_pos"] == pytest.approx(np.sum((ref_pos[a] - p[a]) ** 2), abs=1e-12)
    anchor_angle = quat_angle(ref.body_quat_w[f, a][None], q[a][None])[0]
    assert e["anchor_ori"] == pytest.approx(anchor_angle**2, abs=1e-9)
    assert e["body_pos"] == pytest.approx(np.mean(np.sum((rel_pos - p) ** 2, 1)), abs=1e-12)
    assert e["body_ori"] == pytest.approx(np.mean(quat_angle(rel_quat, q) ** 2), abs=1e-9)
    d_lin = ref.body_lin_vel_w[f] - env.body_lin_vel_w
    assert e["body_lin_vel"] == pytest.approx(np.mean(np.sum(d_lin**2, 1)), rel=1e-12)
    d_ang = ref.body_ang_vel_w[f] - env.body_ang_vel_w
    assert e["body_ang_vel"] == pytest.approx(np.mean(np.sum(d_ang**2, 1)), rel=1e-12)
    assert e["joint_pos"] == pytest.approx(np.mean((ref.joint_pos[f] - env.joint_pos) ** 2))
    assert e["joint_vel"] == pytest.approx(np.mean((ref.joint_vel[f] - env.joint_vel) ** 2))
    da = env.action - env.prev_action
    assert env.reward_terms()["action_rate_l2"] == pytest.approx(da @ da, rel=1e-12)
    lo, hi = env.soft_joint_limits.T
    excess = np.maximum(env.joint_pos - hi, 0) + np.maximum(lo - env.joint_pos, 0)
    assert env.reward_terms()["joint_pos_limits"] == pytest.approx(excess.sum(), abs=1e-12)


def test_policy_observation_is_the_critic_prefix_plus_noise(env_squat):
    env = env_squat
    obs, _ = env.reset(seed=8)
    pol, crit = env.observation_structure["policy"], env.observation_structure["critic"]
    for name, span in pol.items():
        diff = obs["policy"][span] - obs["critic"][crit[name]]
        noise = env.cfg.observations["policy"][name].noise
        assert np.all(np.abs(diff) <= noise + 1e-6), name  # U(-noise, noise), 0 for no noise
    assert obs["policy"].dtype == obs["critic"].dtype == np.float32
    assert obs["policy"].base is None and obs["critic"].base is None  # fresh arrays


def test_readout_sensors_name_the_missing_body():
    spec = mujoco.MjSpec()
    body = spec.worldbody.add_body(name="torso")
    body.add_joint(name="j", type=mujoco.mjtJoint.mjJNT_HINGE)
    body.add_geom(size=[0.1, 0, 0])  # a sphere: mass and inertia
    bad = ReadoutSpec(
        anchor_body="torso",
        root_body="torso",
        tracked_bodies=("torso", "tail"),
        end_effectors=(),
        joints=("j",),
    )
    with pytest.raises(NameNotFound, match="unknown body 'tail'"):
        add_readout_sensors(spec, bad)
    good = ReadoutSpec(
        anchor_body="torso",
        root_body="torso",
        tracked_bodies=("torso",),
        end_effectors=(),
        joints=("j",),
        contact_bodies=("torso",),
    )
    add_readout_sensors(spec, good)
    model = spec.compile()
    # per block: anchor pos, quat (1 each), anchor and root axes (3 each), no end effector, the
    # joint three times (1 each), body pos, lin vel, ang vel (1 each), quat twice, pos_b, 2 axes,
    # one contact sensor (found + force: 4 numbers, acceleration stage)
    assert model.nsensor == 1 + 1 + 3 + 3 + 0 + 3 + 3 + 2 + 1 + 2 + 1
    assert model.nsensordata == 3 + 4 + 9 + 9 + 0 + 3 + 9 + 8 + 3 + 6 + 4
    assert model.sensor_needstage[-1] == mujoco.mjtStage.mjSTAGE_ACC
    assert len(READOUT_BLOCKS) == 15


def _undesired_bodies_in_contact(env, data) -> int:
    """The definition: robot bodies (the pelvis's tree) other than feet and hands that have a geom
    in at least one contact of ``data``."""
    m = env.model
    robot = set(np.flatnonzero(m.body_rootid == env.root_body).tolist())
    allowed = {m.body(env.prefix + b).id for b in env.cfg.allowed_contact_bodies}
    bodies = {int(m.geom_bodyid[g]) for g in data.contact.geom.ravel()}
    return len((bodies & robot) - allowed)


def test_contact_sensors_count_the_last_substeps_contacts(env_squat):
    """``undesired_contact_count`` (contact sensors, acceleration stage of the last substep)
    equals the count over the contacts of the last substep before its integration, taken on a
    twin stepped with plain MuJoCo; after ``set_state`` it equals the scan of the current
    contacts."""
    env, rng = env_squat, np.random.default_rng(3)
    env.reset(seed=4)
    env.randomizer.next_push_time = np.inf
    qpos = env.ref.qpos[0].copy()
    qpos[2] -= 0.3  # pelvis low: knees, hips and hands on the floor
    env.set_state(qpos, frame=0)
    assert env.undesired_contact_count == env.count_undesired_contacts() > 0
    counts = []
    for _ in range(30):
        raw = _raw_twin(env)
        a = rng.uniform(-1.0, 1.0, 29).astype(np.float32)
        env.step(a)
        raw.ctrl[:] = env.data.ctrl
        mujoco.mj_step(env.model, raw, env.cfg.decimation - 1)
        mujoco.mj_step1(env.model, raw)  # the last substep's contacts, before its integration
        counts.append(_undesired_bodies_in_contact(env, raw))
        assert env.undesired_contact_count == counts[-1]
        assert env.reward_terms()["undesired_contacts"] == counts[-1]
    assert max(counts) > 0


def test_fused_default_terms_equal_the_term_functions(env_scene_dir):
    """The fast path (terms/fused.py, the default term functions in one call per group) gives the
    rewards, info and terminations of the term-by-term loop, bit for bit, with changed weights,
    stds and thresholds too; a config with other functions takes the loop."""
    import functools

    from meshmimic_envs.envs.config import tracking_cfg
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    def cfg(generic: bool):
        c = tracking_cfg(scene_dir=env_scene_dir)
        c.rewards["body_pos_error_exp"].weight = 0.7
        c.rewards["anchor_ori_error_exp"].params["std"] = 0.5
        c.terminations["bad_anchor_pos_z"].params["threshold"] = 0.1  # some terminations
        if generic:  # the same functions behind partial(): not the defaults' objects
            for t in (*c.rewards.values(), *c.terminations.values()):
                t.func = functools.partial(t.func)
        return c

    fast, loop = MeshMimicEnv(cfg=cfg(False)), MeshMimicEnv(cfg=cfg(True))
    assert fast.term_manager.fused and not loop.term_manager.fused
    rng = np.random.default_rng(0)
    fast.reset(seed=1), loop.reset(seed=1)
    ends = 0
    for _ in range(120):
        a = rng.uniform(-1.0, 1.0, 29).astype(np.float32)
        obs_f, r_f, term_f, trunc_f, info_f = fast.step(a)
        obs_l, r_l, term_l, trunc_l, info_l = loop.step(a)
        assert (r_f, term_f, trunc_f) == (r_l, term_l, trunc_l)
        assert list(info_f) == list(info_l) and info_f == info_l
        for k in obs_f:
            np.testing.assert_array_equal(obs_f[k], obs_l[k])
        if term_f or trunc_f:
            ends += 1
            fast.reset(), loop.reset()
    assert ends > 0


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"play": True}, {"state_estimation": False}, {"action_offset": "reference"}],
    ids=["train", "play", "nostateest", "residual"],
)
def test_one_call_step_equals_the_parts_bit_for_bit(env_scene_dir, kwargs):
    """The default MDP's one-call step (``terms/fused.step_mdp``: the step kernel, rewards,
    terminations and both observation groups with their noise) gives the observations, rewards,
    flags, ``info`` (values and types) and random stream of the parts run one after another
    (``_fused_step`` None: the step kernel, then the fused terms, then the observation
    manager)."""
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    one = MeshMimicEnv(scene_dir=env_scene_dir, **kwargs)
    parts = MeshMimicEnv(scene_dir=env_scene_dir, **kwargs)
    assert one._fused_step is not None
    parts._fused_step = None
    rng = np.random.default_rng(3)
    one.reset(seed=4), parts.reset(seed=4)
    ends = 0
    for _ in range(80):
        a = rng.uniform(-1.5, 1.5, 29)
        got, want = one.step(a), parts.step(a)
        assert list(got[0]) == list(want[0])
        for k in got[0]:
            assert got[0][k].tobytes() == want[0][k].tobytes(), k
        assert got[1:4] == want[1:4]
        assert list(got[4].items()) == list(want[4].items())
        assert [type(v) for v in got[4].values()] == [type(v) for v in want[4].values()]
        assert one.step_quantities == parts.step_quantities and one.errors == parts.errors
        if got[2] or got[3]:
            ends += 1
            one.reset(), parts.reset()
    assert ends > 0
    assert one.np_random.random() == parts.np_random.random()
