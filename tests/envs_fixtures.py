"""Fixtures of the env tests (tests/test_envs.py): small scene folders and their registered test
ids.

Imported by the test module (``from envs_fixtures import *``); every fixture is named ``env_*``.
"""

from __future__ import annotations

import pytest

from meshmimic_envs.envs.registration import register_scene
from meshmimic_envs.envs.testing import make_test_scene

TEST_SCENE = "EnvTestSquat"
TEST_IDS = (f"MeshMimic-{TEST_SCENE}-v0", f"MeshMimic-{TEST_SCENE}-NoStateEst-v0")


@pytest.fixture(scope="session")
def env_scene_dir(tmp_path_factory):
    """A scene folder: the G1 squatting (2 s at 50 Hz) beside a 0.3 m box on flat ground."""
    return make_test_scene(
        tmp_path_factory.mktemp("env_scenes") / TEST_SCENE, motion="squat", seconds=2.0
    )


@pytest.fixture(scope="session")
def env_test_ids(env_scene_dir):
    """Registers the test scene as ``MeshMimic-EnvTestSquat-v0`` (+ ``-NoStateEst-v0``); returns the
    ids."""
    return register_scene(scene_dir=env_scene_dir, name=TEST_SCENE)


@pytest.fixture(scope="session")
def env_squat(env_scene_dir):
    """One shared training env of the test scene (tests reset it with a seed before use)."""
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    env = MeshMimicEnv(scene_dir=env_scene_dir)
    yield env
    env.close()
