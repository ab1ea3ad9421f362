"""The bundle's metadata in the ONNX file itself (mjlab / BeyondMimic key names and formats), read
back by our loader; the recorded env config; the committed Walk1 bundle and its schema-1 form."""

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import pytest

from meshmimic_envs.deploy.bundle import (
    ONNX_FILE,
    ONNX_METADATA_KEYS,
    load_bundle,
    onnx_session,
    parse_onnx_metadata,
)
from meshmimic_envs.deploy.export import export_reference_replay
from meshmimic_envs.errors import InvalidBundle
from meshmimic_envs.robots import g1

WALK1_BUNDLE = Path(__file__).resolve().parents[1] / "assets" / "policies" / "walk1-nostateest"
WALK1_GRAPH_SHA256 = "bbdfadb6a7dd908ee503d655459dbe9eb252fc48df6c57d932afa966010f3c6d"
"""sha256 of the committed policy.onnx's graph (every weight and op) as trained, before its
metadata_props were added: adding them must leave it unchanged."""
MJLAB_KEYS = {
    "joint_names",
    "joint_stiffness",
    "joint_damping",
    "default_joint_pos",
    "action_scale",
    "anchor_body_name",
    "body_names",
    "observation_names",
}
"""The keys mjlab's exporter and BeyondMimic's deploy code read (written out, not imported)."""


def _props(path) -> dict[str, str]:
    return {p.key: p.value for p in onnx.load(str(path)).metadata_props}


@pytest.fixture(scope="module")
def replay_bundle(tmp_path_factory):
    from meshmimic_envs.scenes import load_scene

    out = tmp_path_factory.mktemp("bundle") / "walk1"
    return export_reference_replay(load_scene("Walk1").clip, out, clip_id="Walk1")


def test_exported_onnx_carries_the_mjlab_keys_in_their_format(replay_bundle):
    props = _props(replay_bundle / ONNX_FILE)
    assert MJLAB_KEYS <= set(props) and set(ONNX_METADATA_KEYS) == MJLAB_KEYS
    for key in MJLAB_KEYS - {"anchor_body_name"}:  # comma-separated, no spaces, no brackets
        assert "," in props[key] and " " not in props[key] and "[" not in props[key], key
    assert props["joint_names"].split(",") == list(g1.JOINT_NAMES)
    np.testing.assert_array_equal([float(v) for v in props["joint_stiffness"].split(",")], g1.KP)
    np.testing.assert_array_equal([float(v) for v in props["joint_damping"].split(",")], g1.KD)
    np.testing.assert_array_equal(
        [float(v) for v in props["default_joint_pos"].split(",")], g1.DEFAULT_JOINT_POS
    )
    np.testing.assert_array_equal(
        [float(v) for v in props["action_scale"].split(",")], g1.ACTION_SCALE
    )
    assert props["anchor_body_name"] == "torso_link"
    assert props["body_names"].split(",") == list(g1.TRACKED_BODIES)
    meta = json.loads((replay_bundle / "metadata.json").read_text())
    assert props["observation_names"].split(",") == list(meta["observation_terms"])
    assert json.loads(props["meshmimic_metadata"]) == meta  # the sidecar, whole
    # our loader reads the same values back
    parsed = parse_onnx_metadata(props)
    assert parsed["joint_names"] == list(g1.JOINT_NAMES)
    assert parsed["observation_names"] == list(meta["observation_terms"])


def test_loader_refuses_onnx_metadata_that_disagrees(replay_bundle, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(replay_bundle, bad)
    model = onnx.load(str(bad / ONNX_FILE))
    for p in model.metadata_props:
        if p.key == "joint_stiffness":
            p.value = ",".join(["1.0"] * 29)
    onnx.save(model, str(bad / ONNX_FILE))
    with pytest.raises(InvalidBundle, match="metadata_props 'joint_stiffness'"):
        load_bundle(bad)


def test_an_onnx_file_alone_loads_from_its_own_metadata(replay_bundle, tmp_path):
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(replay_bundle / ONNX_FILE, alone / ONNX_FILE)
    bundle = load_bundle(alone)
    assert bundle.metadata == load_bundle(replay_bundle).metadata


def test_bundle_env_config_rebuilds_the_env(replay_bundle):
    from meshmimic_envs.envs.tracking import MeshMimicEnv

    meta = load_bundle(replay_bundle).metadata
    env = MeshMimicEnv(cfg=meta.env_config, play=True)
    assert env.observation_space["policy"].shape == (meta.observation_dim,)
    layout = {k: [v.start, v.stop] for k, v in env.observation_structure["policy"].items()}
    assert layout == meta.observation_terms
    env.close()


def test_committed_walk1_bundle_has_the_props_and_unchanged_weights():
    model = onnx.load(str(WALK1_BUNDLE / ONNX_FILE))
    assert hashlib.sha256(model.graph.SerializeToString()).hexdigest() == WALK1_GRAPH_SHA256
    assert MJLAB_KEYS <= {p.key for p in model.metadata_props}
    meta = load_bundle(WALK1_BUNDLE).metadata
    assert meta.schema_version == 2 and meta.clip_id == "Walk1"
    env = meta.env_config
    assert env["scene"] == "Walk1" and env["state_estimation"] is False
    assert env["action_offset"] == "default"  # the residual offset is inside the graph


def test_schema_1_form_of_the_committed_bundle_still_loads(tmp_path):
    """The committed bundle as it was written before schema 2: no env_config, no metadata_props."""
    old = tmp_path / "v1"
    shutil.copytree(WALK1_BUNDLE, old)
    data = json.loads((old / "metadata.json").read_text())
    del data["env_config"]
    data["schema_version"] = 1
    (old / "metadata.json").write_text(json.dumps(data))
    model = onnx.load(str(old / ONNX_FILE))
    del model.metadata_props[:]
    onnx.save(model, str(old / ONNX_FILE))
    v1, v2 = load_bundle(old), load_bundle(WALK1_BUNDLE)
    assert v1.metadata.schema_version == 2  # migrated on reading
    assert v1.metadata.env_config == v2.metadata.env_config
    x = np.random.default_rng(0).standard_normal((8, v2.metadata.observation_dim))
    x = x.astype(np.float32)
    (a,) = onnx_session(old / ONNX_FILE).run(["action"], {"obs": x})
    (b,) = v2.session.run(["action"], {"obs": x})
    np.testing.assert_array_equal(a, b)
