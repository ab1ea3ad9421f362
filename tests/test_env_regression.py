"""The tracking env replays the trajectories recorded before issue 15's refactor, bit for bit
(``tests/env_regression.py`` wrote ``tests/data/env_regression.npz``; 3 scenes, training settings,
seeded actions, resets included)."""

from __future__ import annotations

import numpy as np
import pytest
from env_regression import CASES, PATH, actions, case_key, rollout

from meshmimic_envs.envs.tracking import MeshMimicEnv


@pytest.fixture(scope="module")
def recorded():
    with np.load(PATH) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("case", range(len(CASES)), ids=[case_key(*c) for c in CASES])
def test_env_replays_the_recorded_trajectories_bit_for_bit(case, recorded):
    scene, kwargs = CASES[case]
    env = MeshMimicEnv(scene=scene, **kwargs)
    got = rollout(env, seed=100 + case, acts=actions(case))
    key = case_key(scene, kwargs)
    want = {k.split("/", 1)[1]: v for k, v in recorded.items() if k.startswith(key + "/")}
    assert sorted(got) == sorted(want)
    for name, value in want.items():
        np.testing.assert_array_equal(got[name], value, err_msg=f"{key}: {name}")
