"""MeshMimicEnv: the Gymnasium contract over every registered id, known answers of the tracking MDP,
kinematic replay, sampling, randomisation, registration and the scene folder."""

# ruff: noqa: F811
# (the env_* fixtures imported from envs_fixtures are redefined as test arguments)

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from envs_fixtures import TEST_IDS, env_scene_dir, env_squat, env_test_ids  # noqa: F401
from gymnasium.utils.env_checker import check_env

import meshmimic_envs  # noqa: F401  (registers the ids)
from meshmimic_envs.envs.config import SamplingCfg, tracking_cfg
from meshmimic_envs.envs.registration import env_ids, register_envs
from meshmimic_envs.envs.sampling import StartFrameSampler
from meshmimic_envs.envs.tracking import MeshMimicEnv
from meshmimic_envs.errors import InvalidClip, InvalidConfig, InvalidDataset, NameNotFound
from meshmimic_envs.robots import g1
from meshmimic_envs.scenes import (
    CANONICAL_SCENES,
    SceneNotBuilt,
    list_scenes,
    load_scene,
    save_scene,
)
from meshmimic_envs.scenes.scene import scene_folder


def _built_ids() -> list[str]:
    """Registered MeshMimic ids of the canonical scenes that are built, at collection time (a
    user's own scenes under datasets/ are not the suite's)."""
    built = set(list_scenes()) & set(CANONICAL_SCENES)
    return [i for i in gym.registry if i.startswith("MeshMimic-") and i.split("-")[1] in built]


ALL_IDS = _built_ids() + list(TEST_IDS)
SCENE_IDS = [i for i in ALL_IDS if "-NoStateEst-" not in i]  # one per scene (same physics, clip)
EXP_TERMS = (
    "anchor_pos_error_exp",
    "anchor_ori_error_exp",
    "body_pos_error_exp",
    "body_ori_error_exp",
    "body_lin_vel_error_exp",
    "body_ang_vel_error_exp",
)


def _make(env_id):
    return gym.make(env_id).unwrapped


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# ------------------------------------------------------------------ every registered id
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_env_contract(env_id, env_test_ids):
    env = _make(env_id)
    check_env(env, skip_render_check=True)
    twin = _make(env_id)
    env.action_space.seed(3)
    acts = [env.action_space.sample() * 0.2 for _ in range(12)]
    o1, _ = env.reset(seed=7)
    o2, _ = twin.reset(seed=7)
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])
    total = 0
    for a in acts:
        r1 = env.step(a)
        r2 = twin.step(a)
        for k in r1[0]:
            np.testing.assert_array_equal(r1[0][k], r2[0][k])  # seeded determinism
        assert r1[1:4] == r2[1:4]
        obs, reward, term, trunc, info = r1
        assert env.observation_space.contains(obs)
        parts = [v for k, v in info.items() if k.startswith("reward_")]
        assert len(parts) == len(env.cfg.rewards)
        assert reward == pytest.approx(sum(parts), abs=1e-12)  # reward = sum of weighted terms
        assert {"error_body_pos", "error_anchor_pos", "error_joint_pos"} <= set(info)
        total += 1
        if term or trunc:
            env.reset()
            twin.reset()
    for group, layout in env.observation_structure.items():  # slices tile the group exactly
        spans = sorted((s.start, s.stop) for s in layout.values())
        assert spans[0][0] == 0
        assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))
        assert spans[-1][1] == env.observation_space[group].shape[0]
    assert total == len(acts)


@pytest.mark.parametrize("env_id", SCENE_IDS)
def test_kinematic_replay_tracks_perfectly_without_penetration(env_id, env_test_ids):
    env = _make(env_id)
    worst = dict.fromkeys(EXP_TERMS, 1.0)
    mean = dict.fromkeys(EXP_TERMS, 0.0)
    deepest, where = 0.0, None
    for frame in range(env.ref.num_frames):
        env.set_reference_state(frame)
        terms = env.reward_terms()
        for k in EXP_TERMS:
            worst[k] = min(worst[k], terms[k])
            mean[k] += terms[k] / env.ref.num_frames
        depth = env.terrain_penetration()
        if depth > deepest:
            deepest, where = depth, frame
        assert not any(v for k, v in env.termination_terms().items() if k != "time_out")
    # exp(-err/std^2) is 1 at zero error: poses and velocities match exactly (the clip's body
    # velocities are MuJoCo's velocity kinematics of the same qpos/qvel the replay sets)
    for k in EXP_TERMS:
        assert worst[k] > 1.0 - 1e-6, (k, worst[k])
    assert deepest <= 0.01, (
        f"{env_id}: the clip penetrates the terrain by {deepest * 100:.2f} cm at frame {where} "
        f"(MuJoCo collision geoms of the robot against the floor and terrain)"
    )


# ------------------------------------------------------------------ known answers
def _reference_state(env, frame=20):
    env.set_reference_state(frame)
    return env.ref.qpos[frame].copy(), env.ref.qvel[frame].copy()


def test_translation_changes_only_the_global_torso_term(env_squat):
    env = env_squat
    qpos, qvel = _reference_state(env)
    qpos[0] += 0.3  # 0.3 m along x
    env.set_state(qpos, qvel)
    terms = env.reward_terms()
    assert terms["anchor_pos_error_exp"] == pytest.approx(math.exp(-0.09 / 0.3**2))  # exp(-1)
    # the body terms compare with the reference re-anchored to the torso: invariant to xy
    # translation
    for k in ("body_pos_error_exp", "body_ori_error_exp", "anchor_ori_error_exp"):
        assert terms[k] == pytest.approx(1.0, abs=1e-9)
    obs = env.observe()
    sl = env.observation_structure["critic"]["ref_anchor_pos_b"]
    expected = np.array([-0.3, 0.0, 0.0]) @ env.body_mat_w[env.anchor]  # R_a^T (p^ref_a - p_a)
    np.testing.assert_allclose(obs["critic"][sl], expected, atol=1e-6)


def test_yaw_rotation_changes_only_the_torso_orientation_term(env_squat):
    env = env_squat
    qpos, qvel = _reference_state(env, 0)
    qvel[:] = 0.0
    yaw = 0.5
    qpos[3:7] = [
        math.cos(yaw / 2),
        0.0,
        0.0,
        math.sin(yaw / 2),
    ]  # the clip's root is upright, yaw 0
    env.set_state(qpos, qvel)
    terms = env.reward_terms()
    # the pelvis turns by 0.5 rad about z, the torso with it: angle^2 = 0.25 rad^2, std 0.4
    assert terms["anchor_ori_error_exp"] == pytest.approx(math.exp(-0.25 / 0.16), rel=1e-6)
    assert terms["body_pos_error_exp"] == pytest.approx(1.0, abs=1e-9)
    assert terms["body_ori_error_exp"] == pytest.approx(1.0, abs=1e-9)


def test_height_scan_sees_the_box(env_squat):
    env = env_squat
    qpos, qvel = _reference_state(env, 0)
    qpos[:2] = (1.0, 0.0)  # over the box centre: box x 0.75..1.25, y -0.6..0.6, top 0.3 m
    env.set_state(qpos, qvel)
    obs = env.observe()["critic"][env.observation_structure["critic"]["height_scan"]].reshape(
        11, 11
    )
    torso_z = env.body_pos_w[env.anchor, 2]
    heights = torso_z - obs  # rows y, columns x; offsets -0.5..0.5 m by 0.1 m
    expected = np.zeros((11, 11))
    expected[:, 3:8] = 0.3  # x = 0.8 .. 1.2 m lie on the box
    np.testing.assert_allclose(heights, expected, atol=1e-5)


def test_terminations_fire_at_their_thresholds(env_squat):
    env = env_squat
    qpos, qvel = _reference_state(env)
    qpos[2] += 0.2
    env.set_state(qpos, qvel)
    assert not env.termination_terms()["bad_anchor_pos_z"]
    qpos[2] += 0.1  # 0.3 m > 0.25 m: torso and end effectors both too high
    env.set_state(qpos, qvel)
    t = env.termination_terms()
    assert t["bad_anchor_pos_z"] and t["bad_ee_pos_z"]
    qpos, qvel = _reference_state(env)
    qpos[3:7] = [
        math.cos(0.6),
        math.sin(0.6),
        0.0,
        0.0,
    ]  # 1.2 rad roll: |cos(1.2) - 1| = 0.64 < 0.8
    env.set_state(qpos, qvel)
    assert not env.termination_terms()["bad_anchor_ori"]
    qpos[3:7] = [
        math.cos(0.8),
        math.sin(0.8),
        0.0,
        0.0,
    ]  # 1.6 rad roll: |cos(1.6) - 1| = 1.03 > 0.8
    env.set_state(qpos, qvel)
    assert env.termination_terms()["bad_anchor_ori"]


def test_episode_truncates_at_the_clip_end(env_squat):
    env = env_squat
    last = env.ref.num_frames - 2
    env.reset(seed=0, options={"frame": last, "noise": False})
    env.set_reference_state(last)
    _, _, terminated, truncated, info = env.step(np.zeros(29, np.float32))
    assert truncated and not terminated and info["termination_time_out"]
    with pytest.raises(InvalidConfig, match="reset frame"):
        env.reset(options={"frame": env.ref.num_frames})


def test_pd_targets_and_action_space(env_squat):
    env = env_squat
    env.reset(seed=1)
    a = np.linspace(-1, 1, 29).astype(np.float32)
    env.step(a)
    ctrl = env.data.ctrl[env.ctrl_index]
    np.testing.assert_allclose(ctrl, env.default_joint_pos + g1.ACTION_SCALE * a, atol=1e-6)
    assert env.action_space.shape == (29,) and env.model.opt.timestep == 0.005
    assert env.dt == pytest.approx(0.02)  # 4 substeps of 5 ms: 50 Hz control, 200 Hz physics
    obs = env.observe()
    np.testing.assert_allclose(
        obs["critic"][env.observation_structure["critic"]["last_action"]], a, atol=1e-6
    )


def test_no_state_estimation_variant_drops_two_terms(env_scene_dir):
    full = MeshMimicEnv(scene_dir=env_scene_dir, play=True)
    blind = MeshMimicEnv(scene_dir=env_scene_dir, state_estimation=False, play=True)
    dropped = set(full.observation_structure["policy"]) - set(blind.observation_structure["policy"])
    assert dropped == {"ref_anchor_pos_b", "base_lin_vel_b"}
    assert (
        blind.observation_space["policy"].shape[0] == full.observation_space["policy"].shape[0] - 6
    )
    assert blind.observation_structure["critic"] == full.observation_structure["critic"]
    # 11 frames (5 past, now, 5 future) x 29 joints; 11 x 11 height samples
    assert full.observation_structure["policy"]["ref_joint_pos"] == slice(0, 319)
    hs = full.observation_structure["critic"]["height_scan"]
    assert hs.stop - hs.start == 121


def test_play_mode_has_no_noise_or_randomisation(env_scene_dir):
    env = MeshMimicEnv(scene_dir=env_scene_dir, play=True)
    friction = env.model.geom_friction[:, 0].copy()
    o1, info = env.reset(seed=0)
    o2, _ = env.reset(seed=1)
    assert info["start_frame"] == 0
    np.testing.assert_array_equal(o1["policy"], o2["policy"])  # no start noise, no obs noise
    np.testing.assert_array_equal(env.model.geom_friction[:, 0], friction)
    np.testing.assert_array_equal(env.default_joint_pos, g1.DEFAULT_JOINT_POS)
    # policy == critic on the shared terms without noise
    for name, sl in env.observation_structure["policy"].items():
        np.testing.assert_array_equal(
            o1["policy"][sl], o1["critic"][env.observation_structure["critic"][name]]
        )


def test_training_randomises_friction_com_offsets_and_pushes(env_squat):
    env, cfg = env_squat, env_squat.cfg.randomization
    env.reset(seed=0)
    geoms = env.randomizer.robot_geoms
    f1 = env.model.geom_friction[geoms, 0].copy()
    com1 = env.model.body_ipos[env.body_ids[env.anchor]].copy()
    env.reset(seed=1)
    assert not np.allclose(env.model.geom_friction[geoms, 0], f1)
    assert cfg.friction_range[0] <= env.model.geom_friction[geoms[0], 0] <= cfg.friction_range[1]
    assert not np.allclose(env.model.body_ipos[env.body_ids[env.anchor]], com1)
    offsets = env.default_joint_pos - g1.DEFAULT_JOINT_POS
    assert np.all(np.abs(offsets) <= cfg.joint_offset) and np.any(offsets != 0)
    env.randomizer.next_push_time = env.data.time  # push now
    v = env.data.qvel[env.root_qvel].copy()
    assert env.randomizer.maybe_push(env.data, env.np_random, env.root_qvel)
    dv = env.data.qvel[env.root_qvel] - v
    assert np.all(np.abs(dv) <= np.concatenate([cfg.push_lin_vel, cfg.push_ang_vel])) and np.any(
        dv != 0
    )
    assert env.randomizer.next_push_time >= env.data.time + cfg.push_interval_s[0]


def test_policy_noise_has_beyondmimic_levels(env_squat):
    env = env_squat
    env.reset(seed=0)
    layout = env.observation_structure["policy"]
    clean = env.observe()["critic"]
    draws = np.stack([env.observe()["policy"] for _ in range(200)])
    cs = env.observation_structure["critic"]
    for name, level in (
        ("ref_anchor_pos_b", 0.25),
        ("base_ang_vel_b", 0.2),
        ("joint_pos_rel", 0.01),
        ("ref_joint_pos", 0.0),
        ("last_action", 0.0),
    ):
        dev = np.abs(draws[:, layout[name]] - clean[cs[name]])
        assert dev.max() <= level + 1e-6
        if level:
            assert dev.max() > 0.8 * level


# ------------------------------------------------------------------ start-state sampling
def test_adaptive_sampling_weights_failing_bins():
    cfg = SamplingCfg(kernel_size=2, kernel_decay=0.5, uniform_ratio=0.1, failure_ema=0.5)
    s = StartFrameSampler(501, 50.0, cfg)  # 10 s: 10 bins of 50 frames
    assert s.num_bins == 10
    np.testing.assert_allclose(s.probabilities, 0.1)
    for _ in range(3):
        s.record(275, failed=True)  # bin 5
    p = s.probabilities
    assert (
        p.argmax() == 5 and p[4] > p[3] and p[6] == pytest.approx(p[3])
    )  # the bin before shares weight
    assert p.min() > 0 and p.sum() == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    frames = np.array([s.sample(rng) for _ in range(2000)])
    assert frames.min() >= 0 and frames.max() <= 499
    assert np.mean(frames // 50 == 5) > 0.3
    s.record(275, failed=False)
    assert s.failure_rate[5] < 0.875 + 1e-12  # the EMA decays on success


def test_start_frames_are_numpys_choice_draws():
    """``sample`` draws its bin as ``rng.choice(num_bins, p=probabilities)`` would (the same
    uniform draw and bin; its cdf is cached until the failure rates change), then the frame."""
    s = StartFrameSampler(501, 50.0, SamplingCfg())
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    for k in range(300):
        if k % 7 == 0:
            s.record(int(a.integers(0, 500)), failed=bool(k % 3))  # the rates change
            b.integers(0, 500)
        frame = s.sample(a)
        bin_ = int(b.choice(s.num_bins, p=s.probabilities))
        lo = bin_ * s.frames_per_bin
        assert frame == int(b.integers(lo, min(lo + s.frames_per_bin, 500)))
    s.failure_rate[:] = 0.0  # written in place (a restored sampler): the cdf follows
    s.failure_rate[2] = 1.0
    for _ in range(50):
        bin_ = int(b.choice(s.num_bins, p=s.probabilities))
        lo = bin_ * s.frames_per_bin
        assert s.sample(a) == int(b.integers(lo, min(lo + s.frames_per_bin, 500)))


# ------------------------------------------------------------------ registration and scenes
KNOWN_IDS = (
    "MeshMimic-Walk1-v0",
    "MeshMimic-Walk1-NoStateEst-v0",
    "MeshMimic-JB1-v0",
    "MeshMimic-JB1-NoStateEst-v0",
    "MeshMimic-JB2-v0",
    "MeshMimic-JB2-NoStateEst-v0",
    "MeshMimic-CB1-v0",
    "MeshMimic-CB1-NoStateEst-v0",
    "MeshMimic-CB2-v0",
    "MeshMimic-CB2-NoStateEst-v0",
    "MeshMimic-SV1-v0",
    "MeshMimic-SV1-NoStateEst-v0",
    "MeshMimic-SV2-v0",
    "MeshMimic-SV2-NoStateEst-v0",
    "MeshMimic-JCD1-v0",
    "MeshMimic-JCD1-NoStateEst-v0",
)
"""The ids of the eight scenes, written out (two a scene: the variants BeyondMimic registers)."""


def test_every_canonical_scene_is_registered_with_its_variant():
    scenes = {"Walk1", "JB1", "JB2", "CB1", "CB2", "SV1", "SV2", "JCD1"}
    assert set(CANONICAL_SCENES) == scenes
    ours = sorted(
        i for i in gym.registry if i.startswith("MeshMimic-") and i.split("-")[1] in scenes
    )
    assert ours == sorted(KNOWN_IDS)  # these and no others (no legacy variant ids)
    for env_id in KNOWN_IDS:
        assert gym.registry[env_id].entry_point == "meshmimic_envs.envs.tracking:MeshMimicEnv"
        kwargs = gym.registry[env_id].kwargs  # by name, or by folder (after a rebuild)
        scene = kwargs.get("scene") or os.path.basename(kwargs["scene_dir"])
        assert scene == env_id.split("-")[1]
        assert kwargs["state_estimation"] == ("-NoStateEst-" not in env_id)
    assert env_ids("CB2") == ("MeshMimic-CB2-v0", "MeshMimic-CB2-NoStateEst-v0")


def test_unbuilt_scene_names_the_folder_and_the_build_command(tmp_path, monkeypatch):
    monkeypatch.setenv("MESHMIMIC_DATASETS", str(tmp_path))
    with pytest.raises(SceneNotBuilt, match=r"JB2.*meshmimic build-scene JB2"):
        gym.make("MeshMimic-JB2-v0")
    with pytest.raises(SceneNotBuilt, match=str(tmp_path / "CB2")):
        gym.make("meshmimic_envs:MeshMimic-CB2-v0")
    with pytest.raises(NameNotFound, match="valid choices: CB1, CB2"):
        load_scene("NoSuchScene")


@pytest.fixture
def registry_restored():
    """Gymnasium's registry as it was before the test (register_envs() over another datasets root
    registers the canonical scenes again, unbuilt: max_episode_steps None)."""
    saved = dict(gym.registry)
    yield
    gym.registry.clear()
    gym.registry.update(saved)


def test_registration_lists_folders_without_reading_clips(tmp_path, monkeypatch, registry_restored):
    bad = tmp_path / "MyScene"
    bad.mkdir()
    (bad / "scene.json").write_text("{}")
    (bad / "clip.npz").write_bytes(b"not a zip")  # registration must not open it
    monkeypatch.setenv("MESHMIMIC_DATASETS", str(tmp_path))
    ids = register_envs()
    assert "MeshMimic-MyScene-v0" in ids and "MeshMimic-MyScene-NoStateEst-v0" in gym.registry
    with pytest.raises(InvalidClip, match="not a readable clip"):
        gym.make("MeshMimic-MyScene-v0")
    gym.registry.pop("MeshMimic-MyScene-v0")
    gym.registry.pop("MeshMimic-MyScene-NoStateEst-v0")
    odd = tmp_path / "My Scene"  # no valid id: skipped with a warning, never an import error
    odd.mkdir()
    (odd / "scene.json").write_text("{}")
    (odd / "clip.npz").write_bytes(b"")
    with pytest.warns(UserWarning, match="'My Scene' not registered"):
        register_envs()
    for env_id in ("MeshMimic-MyScene-v0", "MeshMimic-MyScene-NoStateEst-v0"):
        gym.registry.pop(env_id, None)


def test_import_registers_without_loading_physics_or_clips():
    code = (
        "import sys, gymnasium as gym, meshmimic_envs\n"
        "assert 'MeshMimic-CB2-NoStateEst-v0' in gym.registry\n"
        "heavy = [m for m in ('mujoco', 'meshmimic_envs.clips.clip', 'meshmimic_envs.terrain',"
        " 'meshmimic_envs.envs.tracking') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]


def test_make_by_module_prefix_and_kwargs(env_test_ids):
    env = gym.make(f"meshmimic_envs:{env_test_ids[1]}")
    assert "base_lin_vel_b" not in env.unwrapped.observation_structure["policy"]
    env.close()


def test_scene_round_trip_and_atomic_replace(env_scene_dir, tmp_path):
    scene = load_scene(env_scene_dir)
    assert scene.name == "EnvTestSquat" and scene.clip.fps == 50.0 and len(scene.terrain.boxes) == 1
    out = save_scene(scene, tmp_path / "Copy")
    (out / "stale.txt").write_text("left by an older build")
    save_scene(scene, out)  # replaces the folder as a whole
    assert not (out / "stale.txt").exists()
    again = load_scene(out)
    np.testing.assert_array_equal(again.clip.body_pos_w, scene.clip.body_pos_w)
    assert json.loads((out / "scene.json").read_text())["name"] == "EnvTestSquat"
    assert sorted(p.name for p in out.iterdir()) == [
        "clip.npz",
        "collision",
        "primitives.json",
        "scene.json",
        "terrain.obj",
    ]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folders left
    assert (out.stat().st_mode & 0o755) == 0o755 & ~_umask()  # not the private mode of mkdtemp


def test_bad_inputs_raise_with_names(env_scene_dir, tmp_path):
    with pytest.raises(InvalidConfig, match="needs scene"):
        MeshMimicEnv()
    with pytest.raises(InvalidConfig, match="render_mode 'human'"):
        MeshMimicEnv(scene_dir=env_scene_dir, render_mode="human")
    with pytest.raises(InvalidDataset, match="not a scene folder"):
        scene_folder(tmp_path)
    cfg = tracking_cfg(scene_dir=env_scene_dir)
    cfg.tracked_bodies = (*cfg.tracked_bodies, "tail_link")
    with pytest.raises(InvalidClip, match="body_names lacks 'tail_link'"):
        MeshMimicEnv(cfg=cfg)


def test_cfg_variant_by_key(env_scene_dir):
    cfg = tracking_cfg(scene_dir=env_scene_dir, play=True)
    del cfg.rewards["undesired_contacts"]
    cfg.rewards["action_rate_l2"].weight = -0.5
    env = MeshMimicEnv(cfg=cfg)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.ones(29, np.float32))
    assert "reward_undesired_contacts" not in info
    assert info["reward_action_rate_l2"] == pytest.approx(-0.5 * 29)  # ||1 - 0||^2 = 29


# ------------------------------------------------------------------ rendering (headless, EGL)
def test_rgb_array_render_headless(env_scene_dir):
    code = textwrap.dedent(f"""
        import numpy as np
        from meshmimic_envs.envs.tracking import MeshMimicEnv
        env = MeshMimicEnv(scene_dir={str(env_scene_dir)!r}, play=True, render_mode="rgb_array",
                           width=160, height=120)
        env.reset(seed=0)
        a = env.render()
        q = env.ref.qpos[0].copy(); q[1] += 0.4
        env.set_state(q)
        b = env.render()
        assert a.shape == (120, 160, 3) and a.dtype == np.uint8 and a.std() > 5, (a.shape, a.std())
        assert np.abs(a.astype(int) - b).mean() > 1.0  # robot moved off its ghost
        print("ok")
    """)
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    run = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0 and "ok" in run.stdout, run.stderr[-2000:]


def test_body_velocities_match_finite_differences(env_squat):
    import mujoco

    env = env_squat
    env.reset(seed=4)
    for _ in range(3):
        env.step(env.action_space.sample() * 0.2)
    m, d = env.model, env.data
    h = 1e-6
    q = d.qpos.copy()
    mujoco.mj_integratePos(m, q, d.qvel, h)  # q(t + h) along the current velocity
    probe = mujoco.MjData(m)
    probe.qpos[:] = q
    mujoco.mj_kinematics(m, probe)
    fd = (probe.xpos[env.body_ids] - d.xpos[env.body_ids]) / h  # velocity of the body origins
    np.testing.assert_allclose(env.body_lin_vel_w, fd, atol=1e-4)
    root_lin_vel_w = d.qvel[env.root_qvel][:3]  # the pelvis carries the free joint
    np.testing.assert_allclose(env.body_lin_vel_w[0], root_lin_vel_w, atol=1e-12)


def test_joint_limit_penalty_counts_radians_beyond_the_soft_range(env_squat):
    env = env_squat
    qpos, qvel = _reference_state(env)
    assert env.reward_terms()["joint_pos_limits"] == 0.0
    j = g1.joint_index("left_knee_joint")
    qpos[7 + j] = env.soft_joint_limits[j, 1] + 0.1  # 0.1 rad past 90 % of the knee's range
    env.set_state(qpos, qvel)
    assert env.reward_terms()["joint_pos_limits"] == pytest.approx(0.1, abs=1e-9)


def test_fast_height_scan_matches_exact_heights_away_from_edges(env_squat):
    from meshmimic_envs.terrain import sample_heights

    env, rng = env_squat, np.random.default_rng(0)
    terrain = env.scene.terrain
    qpos, qvel = _reference_state(env, 0)
    checked = 0
    for _ in range(20):
        yaw = rng.uniform(-np.pi, np.pi)
        qpos[:2] = rng.uniform([0.3, -0.8], [1.7, 0.8])  # around the box (x 0.75..1.25, y +-0.6)
        qpos[3:7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        env.set_state(qpos, qvel)
        pts = env.scan_points_xy()
        exact = sample_heights(terrain, pts)
        # a point whose 3 cm neighbourhood (per axis) is flat reads exactly; near an edge it may
        # read the height across the edge
        shifts = [(dx, dy) for dx in (-0.03, 0, 0.03) for dy in (-0.03, 0, 0.03)]
        flat = np.all([np.isclose(sample_heights(terrain, pts + d), exact) for d in shifts], axis=0)
        np.testing.assert_allclose(env.scan_heights()[flat], exact[flat], atol=1e-9)
        # the critic's term (the step kernel's) is the torso height above those same cells
        scan = env.observe()["critic"][env.observation_structure["critic"]["height_scan"]]
        np.testing.assert_allclose(scan, env.anchor_z - env.scan_heights(), atol=1e-6)
        checked += flat.sum()
    assert checked > 2000


def test_clip_at_another_rate_is_resampled_to_the_control_rate(tmp_path):
    from meshmimic_envs.clips.kinematics import clip_from_qpos
    from meshmimic_envs.envs.testing import motion_qpos
    from meshmimic_envs.scenes import Scene
    from meshmimic_envs.terrain import Terrain

    qpos = motion_qpos("squat", seconds=2.0, fps=30.0)  # 61 frames at 30 Hz
    clip = clip_from_qpos(qpos, 30.0)
    scene = Scene(name="Squat30", terrain=Terrain.flat(), clip=clip)
    folder = save_scene(scene, tmp_path / "Squat30")
    env = MeshMimicEnv(scene_dir=folder, play=True)
    assert env.ref.fps == 50.0 and env.ref.num_frames == 101  # 2 s at 50 Hz
    env.set_reference_state(50)  # t = 1 s, the deepest point of the squat: frame 30 at 30 Hz
    np.testing.assert_allclose(env.ref.qpos[50, 7:], qpos[30, 7:], atol=1e-9)
