"""The eight built scenes: complete cards, clips in the G1's limits, exact rebuilds, user data."""

import json

import gymnasium as gym
import pytest

import meshmimic_envs  # noqa: F401  (registers the envs)
from meshmimic_envs.errors import NameNotFound
from meshmimic_envs.robots import g1
from meshmimic_envs.scenes import SCENES, build_scene, datasets_root, load_scene, recipe_from_files
from meshmimic_envs.terrain import Box, Terrain

CARD_KEYS = (
    "name",
    "description",
    "captured",
    "motion_origin",
    "source",
    "licence",
    "build",
    "clip",
    "terrain",
    "metrics",
)


@pytest.mark.parametrize("name", list(SCENES))
def test_scene_is_built_small_and_carded(name):
    folder = datasets_root() / name
    card = json.loads((folder / "scene.json").read_text())
    assert all(k in card for k in CARD_KEYS), sorted(set(CARD_KEYS) - set(card))
    assert card["build"]["command"] == f"meshmimic build-scene {name}"
    assert card["licence"] and card["source"]
    assert card["motion_origin"] == (
        "captured" if SCENES[name].captured else "authored, not captured"
    )
    m = card["metrics"]
    assert m["fps"] == 50.0 and m["frames"] == card["clip"]["frames"]  # metrics of the shipped clip
    assert m["penetration_max_m"] <= 0.01 and m["penetration_frames_over_1cm"] == 0
    assert m["contact_preservation"] >= 0.95
    assert m["joint_limit_violation_frames"] == 0 and m["velocity_limit_violation_frames"] == 0
    # issue 20's goals for what the physics sees: the clip replayed in its own env model, a foot in
    # stance within 5 mm of the terrain (retarget.metrics.stance_metrics)
    st = m["robot_stance"]
    assert st["stance_steps"] > 0 and m["warnings"] == []
    assert st["stance_speed_mean_cm_s"] <= 4.0 and st["stance_fast_fraction"] <= 0.10
    assert st["penetration_max_cm"] <= 1.0
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    assert size < 5 * 2**20, f"{name} is {size / 2**20:.1f} MiB"
    scene = load_scene(name)
    scene.clip.validate(joint_limits=g1.joint_limits())
    assert scene.clip.fps == 50.0 and scene.clip.terrain_id == name
    assert scene.clip.joint_names == g1.JOINT_NAMES


def test_card_stance_measure_is_the_committed_clip_in_its_env_model():
    """The card's robot-side stance figures are those of the committed clip replayed in the env's
    own MuJoCo model (JB2: the running stance on the platform counts)."""
    from meshmimic_envs.clips.kinematics import qpos_from_clip
    from meshmimic_envs.envs.tracking import MeshMimicEnv
    from meshmimic_envs.retarget.metrics import stance_metrics

    scene = load_scene("JB2")
    env = MeshMimicEnv(scene="JB2")
    got = stance_metrics(qpos_from_clip(scene.clip), scene.clip.fps, env.model)
    card = scene.card["metrics"]["robot_stance"]
    for key in ("stance_steps", "stance_speed_mean_cm_s", "stance_fast_fraction"):
        assert got[key] == pytest.approx(card[key], rel=1e-9, abs=1e-12), key
    assert got["stance_frames_fraction"][0] > 0.2  # the left foot, on the platform and the ground
    env.close()


def test_sv1_rebuild_is_exact(tmp_path):
    """``meshmimic build-scene SV1`` (authored) writes the committed files again, byte for byte: the
    default suite's authored rebuild (tests/test_rebuild.py checks every scene under -m slow)."""
    from test_rebuild import _rebuild_and_compare

    _rebuild_and_compare("SV1", tmp_path)


def test_user_motion_and_terrain_become_an_env(tmp_path):
    """A user's motion file and mesh (build-scene --motion --terrain --name) -> MeshMimic-X-v0."""
    from meshmimic_envs.human import load_climb

    motion = load_climb(2).slice(0, 121)  # 1 s of walking on the floor before the boxes
    motion_file = motion.save(tmp_path / "walk.npz")
    Terrain.from_boxes(
        [Box(center=(-0.45, 0.23, 0.235), half_extents=(0.5, 0.5, 0.235))], name="box"
    ).save(tmp_path / "terrain_in")
    recipe = recipe_from_files(
        motion=str(motion_file),
        terrain=str(tmp_path / "terrain_in" / "terrain.obj"),
        name="UserWalk",
    )
    folder = build_scene(recipe, out_root=tmp_path / "datasets")
    card = json.loads((folder / "scene.json").read_text())
    assert card["build"]["command"].startswith("meshmimic build-scene --motion ")
    env = gym.make("MeshMimic-UserWalk-v0")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert len(load_scene(folder).terrain.boxes) == 1
    env.close()


def test_unknown_scene_lists_the_eight():
    with pytest.raises(
        NameNotFound, match="valid choices: Walk1, JB1, JB2, CB1, CB2, SV1, SV2, JCD1"
    ):
        build_scene("CB3")


def test_build_scene_cli_needs_a_target(capsys):
    from meshmimic_envs.cli import main

    assert main(["build-scene"]) == 2
    assert "name a scene (Walk1, JB1" in capsys.readouterr().err
