"""Known answers of the committed policy bundles (``assets/policies/*``, issue 16).

Each bundle's ONNX actor drives its own env (``MeshMimicEnv(cfg=metadata.env_config, play=True)``:
frame 0's reference state, no noise, no randomisation) with the deterministic policy, the setting of
the bundles' READMEs and of docs/training.md. MuJoCo and the ONNX graph are deterministic, so the
step at which each bundle's episode ends from frame 0 is an exact figure: a changed bundle, a
changed observation contract (term order, sizes, normalisation), a changed clip or a changed MDP
moves it. The bundles' recorded observation layout is also compared with the env's, term by term.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import meshmimic_envs  # noqa: F401  (registers the ids)
from meshmimic_envs.scenes import list_scenes

ROOT = Path(__file__).resolve().parents[1]
POLICIES = ROOT / "assets" / "policies"

# bundle -> (steps from frame 0 until the episode ends, the term that ends it, the first 3 joints of
# the first action (from frame 0's reference state), the pelvis's xy displacement at the end (m)).
# The steps are the bundles' READMEs' figures (`meshmimic eval --bundle B`: "falls at frame N from
# frame 0"); the Walk1 frame-0 bundle reaches the clip's end (601 frames: 600 steps, then the
# time-out); CB2's is the eighth session's bundle, trained on the clip rebuilt at the end of the
# seventh session (sha256 9e25c7c5; the bundle before it ended at 57 by bad_ee_pos_z); JCD1's the
# ninth session's play-mode stage (the bundle before it fell at 62). The first
# action reads every observation term but the (zero) last action; the displacement moves by
# centimetres when one observation term is perturbed (base_ang_vel_b's components reversed: the
# sixth session's CB2 bundle -0.277 -> -0.254 m at the same fall step), so it is pinned to 1 cm.
FRAME0 = {
    "walk1-nostateest-frame0": (600, "time_out", [0.4749, 0.3850, -0.1918], [13.042, 0.600]),
    "walk1-nostateest": (56, "bad_ee_pos_z", [0.5411, -0.0580, 0.0020], [0.494, 0.542]),
    "cb2-nostateest": (89, "bad_anchor_pos_z", [0.6571, 0.1700, 0.3819], [-0.690, -0.148]),
    "cb1-nostateest": (110, "bad_anchor_pos_z", [-0.6101, -0.4068, 0.0232], [-1.026, 0.209]),
    "jb1-nostateest": (64, "bad_ee_pos_z", [0.1976, 0.2237, -0.0173], [-0.145, 0.022]),
    "jb2-nostateest": (14, "bad_ee_pos_z", [-0.2710, 0.6893, -0.0747], [0.456, 0.035]),
    "sv1-nostateest": (22, "bad_ee_pos_z", [-1.1538, -0.1094, 0.5902], [0.763, 0.158]),
    "sv2-nostateest": (19, "bad_ee_pos_z", [-0.4613, 0.7641, 0.2560], [0.877, -0.020]),
    "jcd1-nostateest": (64, "bad_ee_pos_z", [0.3084, 0.1055, 0.2616], [-0.011, -0.134]),
}


def _committed() -> list[str]:
    return sorted(p.name for p in POLICIES.glob("*") if (p / "policy.onnx").is_file())


def _bundle_and_env(name: str):
    from meshmimic_envs.deploy.bundle import load_bundle
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    bundle = load_bundle(POLICIES / name)
    if bundle.metadata.env_config.get("scene") not in list_scenes():
        pytest.skip(f"scene of {name} not built")
    return bundle, MeshMimicEnv(cfg=bundle.metadata.env_config, play=True)


def rollout_from_frame0(name: str, max_steps: int | None = None) -> dict:
    """The bundle's play-mode episode from frame 0 (at most ``max_steps``): steps, the termination
    term that ended it (None if ``max_steps`` ended it), the first action, the pelvis's world xy
    displacement (m)."""
    from meshmimic_envs.train.eval_policies import BundleActor

    bundle, env = _bundle_and_env(name)
    actor = BundleActor(bundle)
    obs, _ = env.reset(seed=0)
    first_action = actor.predict(obs)[0][0]
    start_xy = env.unwrapped.data.qpos[:2].copy()  # the pelvis (free joint), world m
    steps, ended_by = 0, None
    while max_steps is None or steps < max_steps:
        action, _ = actor.predict(obs)
        obs, _, terminated, truncated, info = env.step(action[0])
        steps += 1
        if terminated or truncated:
            ended_by = [k for k, v in info.items() if k.startswith("termination_") and v]
            ended_by = ended_by[0].removeprefix("termination_") if ended_by else "?"
            break
    moved = env.unwrapped.data.qpos[:2] - start_xy
    env.close()
    return {
        "steps": steps,
        "ended_by": ended_by,
        "frame": info["frame"],
        "first_action": first_action,
        "moved_xy": moved,
    }


def test_every_committed_bundle_has_a_known_answer():
    assert sorted(FRAME0) == _committed()  # a new bundle needs its row here


@pytest.mark.parametrize("name", sorted(FRAME0))
def test_bundle_observation_layout_is_the_envs(name):
    """The bundle's recorded policy terms and slices are the env's ``observation_structure``."""
    bundle, env = _bundle_and_env(name)
    env_terms = {k: [s.start, s.stop] for k, s in env.observation_structure["policy"].items()}
    assert bundle.metadata.observation_terms == env_terms
    assert bundle.metadata.observation_dim == env.observation_space["policy"].shape[0]
    assert bundle.metadata.onnx_input and bundle.session.get_inputs()[0].shape[-1] == (
        bundle.metadata.observation_dim
    )
    env.close()


@pytest.mark.parametrize("name", sorted(FRAME0))
def test_bundle_from_frame0_ends_where_recorded(name):
    """Exact: the step its episode ends from frame 0 and the failure term (the terrain bundles lose
    an end effector's height, ``bad_ee_pos_z``: |z_ref - z| > 0.25 m; CB2's and CB1's their
    anchor's height, ``bad_anchor_pos_z``)."""
    steps, ended_by, first_action, moved_xy = FRAME0[name]
    out = rollout_from_frame0(name)
    assert (out["steps"], out["ended_by"]) == (steps, ended_by)
    assert out["frame"] == steps  # play mode starts at frame 0: one frame a step
    np.testing.assert_allclose(out["first_action"][:3], first_action, atol=2e-4)
    # 12 s of walking amplifies round-off more than 0.3-1.2 s of a terrain bundle's episode
    np.testing.assert_allclose(out["moved_xy"], moved_xy, atol=0.1 if steps > 100 else 0.01)


def test_walk1_frame0_bundle_walks_its_clip():
    """The whole clip (12 s, 600 steps) from frame 0, and forward along +x (the robot drifts from
    the reference's world path without the torso position, so only a coarse distance is
    pinned). About 1.5 s on 2 loaded cores, so it runs in the default suite."""
    out = rollout_from_frame0("walk1-nostateest-frame0")
    assert out["steps"] == 600 and out["ended_by"] == "time_out"
    assert np.isfinite(out["moved_xy"]).all()
    assert 8.0 < out["moved_xy"][0] < 18.0  # measured 13.0 m: walked forward, did not stand
