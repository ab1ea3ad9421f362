"""``meshmimic export mjlab``: the mjlab scene folder (real files, MuJoCo parsing, known answers),
and the deploy side's translation of an mjlab tracking ONNX into a policy bundle."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import trimesh

from meshmimic_envs.clips.kinematics import clip_from_qpos, qpos_from_clip
from meshmimic_envs.clips.mjlab_motion import import_mjlab_motion
from meshmimic_envs.errors import InvalidBundle, NameNotFound
from meshmimic_envs.export.mjlab import (
    MJLAB_FPS,
    MjlabSceneExists,
    check_mjlab_scene,
    compare_contact_heights,
    export_mjlab_scene,
    terrain_geoms,
)
from meshmimic_envs.robots import g1
from meshmimic_envs.scenes import Scene, load_scene, save_scene
from meshmimic_envs.terrain import Box, Terrain


@pytest.fixture(scope="module")
def cb2_export(tmp_path_factory):
    out = tmp_path_factory.mktemp("mjlab") / "CB2"
    export_mjlab_scene("CB2", out, command="test")
    return out


def test_cb2_folder_files_and_motion(cb2_export):
    files = sorted(p.name for p in cb2_export.iterdir())
    assert files == ["mjlab_scene.json", "motion.npz", "scene.json", "terrain.xml"]
    scene = load_scene("CB2")
    assert (cb2_export / "scene.json").read_bytes() == (scene.folder / "scene.json").read_bytes()
    back = import_mjlab_motion(cb2_export / "motion.npz")
    assert back.fps == MJLAB_FPS == scene.clip.fps
    np.testing.assert_allclose(back.joint_pos, scene.clip.joint_pos, atol=1e-6)
    np.testing.assert_allclose(back.body_pos_w, scene.clip.body_pos_w, atol=1e-6)
    doc = check_mjlab_scene(cb2_export)
    assert doc["num_frames"] == scene.clip.num_frames == 226
    start = doc["start_pose"]
    np.testing.assert_allclose(start["qpos"], qpos_from_clip(scene.clip)[0], atol=1e-12)
    assert list(start["joint_pos"]) == list(g1.JOINT_NAMES)
    assert start["root_pos"][2] == pytest.approx(scene.clip.body_pos_w[0, 0, 2])


def test_cb2_terrain_xml_is_the_env_terrain(cb2_export):
    """terrain.xml compiles with MuJoCo to the floor and CB2's two boxes (the 60 cm box and the
    95 cm one), equal to the geoms MeshMimicEnv builds."""
    from meshmimic_envs.terrain import compose_scene

    m = mujoco.MjModel.from_xml_path(str(cb2_export / "terrain.xml"))
    names = [m.geom(i).name for i in range(m.ngeom)]
    assert names == ["floor", "box_0", "box_1"]
    tops = sorted(m.geom_pos[i, 2] + m.geom_size[i, 2] for i in (1, 2))
    np.testing.assert_allclose(tops, [0.6, 0.95], atol=1e-9)
    env_model = compose_scene(load_scene("CB2").terrain).compile()
    for i, name in ((1, "terrain/box_0"), (2, "terrain/box_1")):
        g = env_model.geom(name)
        np.testing.assert_allclose(m.geom_pos[i], g.pos, atol=1e-12)
        np.testing.assert_allclose(m.geom_size[i], g.size, atol=1e-12)
        np.testing.assert_allclose(m.geom_quat[i], g.quat, atol=1e-12)
        np.testing.assert_allclose(m.geom_friction[i], g.friction, atol=1e-12)
        assert m.geom_condim[i] == g.condim == 3
    floor = env_model.geom("floor")
    assert m.geom_type[0] == floor.type == mujoco.mjtGeom.mjGEOM_PLANE


def test_refusals_and_atomic_overwrite(cb2_export, tmp_path, monkeypatch):
    with pytest.raises(MjlabSceneExists, match="--overwrite"):
        export_mjlab_scene("CB2", cb2_export)
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(MjlabSceneExists, match="not an mjlab scene folder"):
        export_mjlab_scene("CB2", other, overwrite=True)
    assert (other / "keep.txt").read_text() == "mine"
    with pytest.raises(NameNotFound, match="valid choices"):
        export_mjlab_scene("NoSuchScene", tmp_path / "x")

    import meshmimic_envs.export.mjlab as mod

    before = (cb2_export / "mjlab_scene.json").read_text()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(mod, "terrain_mjcf", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        export_mjlab_scene("CB2", cb2_export, overwrite=True)
    assert (cb2_export / "mjlab_scene.json").read_text() == before
    assert not [p for p in cb2_export.parent.iterdir() if p.name.startswith(".CB2-")]


def _wedge() -> trimesh.Trimesh:
    """A convex ramp 1 m long, 0.8 m wide, rising to 0.3 m (not a box)."""
    v = np.array(
        [[2, -0.4, 0], [3, -0.4, 0], [3, -0.4, 0.3], [2, 0.4, 0], [3, 0.4, 0], [3, 0.4, 0.3]],
        dtype=float,
    )
    return trimesh.convex.convex_hull(v)


def test_user_scene_with_a_mesh_solid_and_resampling(tmp_path):
    """A user's scene folder: a box and a convex ramp mesh, a 25 Hz clip -> meshes/*.obj that
    terrain.xml loads, and the motion at 50 Hz."""
    terrain = Terrain.from_boxes(
        [Box(center=(0.0, 1.0, 0.2), half_extents=(0.3, 0.3, 0.2))], name="Ramp", meshes=[_wedge()]
    )
    t = np.arange(26) / 25.0
    q = np.tile(g1.default_qpos(), (len(t), 1))
    q[:, 0] = 0.5 * t
    clip = clip_from_qpos(q, 25.0, terrain_id="Ramp", source="test")
    folder = save_scene(
        Scene(name="Ramp", terrain=terrain, clip=clip, card={"name": "Ramp"}), tmp_path / "Ramp"
    )
    out = export_mjlab_scene(folder, tmp_path / "Ramp-mjlab")
    doc = json.loads((out / "mjlab_scene.json").read_text())
    kinds = {g["name"]: g["type"] for g in doc["geoms"]}
    assert kinds == {"box_0": "box", "solid_0_0": "mesh"}
    assert (out / "meshes" / "solid_0_0.obj").is_file()
    m = mujoco.MjModel.from_xml_path(str(out / "terrain.xml"))
    gid = m.geom("solid_0_0").id
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    adr, n = m.mesh_vertadr[m.geom_dataid[gid]], m.mesh_vertnum[m.geom_dataid[gid]]
    local = m.mesh_vert[adr : adr + n]
    world = local @ d.geom_xmat[gid].reshape(3, 3).T + d.geom_xpos[gid]
    np.testing.assert_allclose(world.min(axis=0), [2, -0.4, 0], atol=1e-6)
    np.testing.assert_allclose(world.max(axis=0), [3, 0.4, 0.3], atol=1e-6)
    geoms, meshes = terrain_geoms(terrain)
    assert len(meshes["solid_0_0"][0]) == n
    assert doc["fps"] == 50.0 and doc["num_frames"] == 51  # 25 Hz, 26 frames -> 50 Hz, 51 frames
    with np.load(out / "motion.npz") as z:
        assert z["joint_pos"].shape == (51, 29)
        np.testing.assert_allclose(z["body_pos_w"][-1, 0, 0], 0.5, atol=1e-6)


def test_cli_export_mjlab(tmp_path, capsys):
    from meshmimic_envs.cli import main

    assert main(["export", "mjlab", "--scene", "JB1", "--out", str(tmp_path / "jb1")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["scene"] == "JB1" and summary["geoms"] == ["box_0"]
    assert "motion.npz" in summary["files"]
    assert main(["export", "mjlab", "--scene", "JB1", "--out", str(tmp_path / "jb1")]) != 0


def test_compare_contact_heights_known_answers():
    ours = {"frames": 3, "contacts": [[0, "a", 0.600, -0.001], [1, "a", 0.950, -0.002]]}
    same = {"frames": 3, "contacts": [[0, "a", 0.6004, -0.0011], [1, "a", 0.9502, -0.002]]}
    r = compare_contact_heights(ours, same)
    assert r["ok"] and r["shared_contacts"] == 2
    assert r["max_height_diff_m"] == pytest.approx(0.0004)
    off = {"frames": 3, "contacts": [[0, "a", 0.602, -0.001], [1, "a", 0.950, -0.002]]}
    assert not compare_contact_heights(ours, off)["ok"]  # 2 mm
    missing = {"frames": 3, "contacts": [[0, "a", 0.600, -0.001]]}
    r = compare_contact_heights(ours, missing)
    assert not r["ok"] and r["only_one_stack"] == 1  # a 2 mm penetration one stack misses
    edge = {
        "frames": 3,
        "contacts": ours["contacts"] + [[2, "b", 0.0, -0.0001], [2, "c", 0, 0.005]],
    }
    r = compare_contact_heights(ours, edge)
    assert r["ok"] and r["only_one_stack"] == 2  # touching at 0.1 mm, 5 mm apart inside a margin
    assert not compare_contact_heights(ours, {**ours, "margin": 0.01})["ok"]  # other margins


@pytest.mark.slow
def test_cb2_reference_contacts_on_the_boxes():
    """The kinematic replay of CB2 touches only the 60 cm and 95 cm box tops (the clip's feet on
    the floor hover above it by a fraction of a millimetre)."""
    from meshmimic_envs.export.mjlab import reference_contact_heights

    r = reference_contact_heights("CB2")
    assert r["frames"] == 226
    heights = np.array([c[2] for c in r["contacts"]])
    assert len(heights) > 20
    near = np.minimum(np.abs(heights - 0.6), np.abs(heights - 0.95))
    assert near.max() < 0.01


# ---------------------------------------------------------------- deploy: mjlab ONNX -> bundle
def _fake_mjlab_onnx(path, terms=None):
    """An ONNX with mjlab's tracking export interface (obs, time_step -> actions + motion) and its
    comma-separated metadata (3 decimals)."""
    import onnx
    import torch

    names = terms or [
        "command",
        "motion_anchor_pos_b",
        "motion_anchor_ori_b",
        "base_lin_vel",
        "base_ang_vel",
        "joint_pos",
        "joint_vel",
        "actions",
    ]

    class Net(torch.nn.Module):
        def __init__(self):
            super().__init__()
            torch.manual_seed(0)
            self.lin = torch.nn.Linear(160, 29)
            self.register_buffer("motion", torch.randn(10, 29))

        def forward(self, obs, time_step):
            i = torch.clamp(time_step.long().squeeze(-1), max=9)
            return self.lin(torch.tanh(obs)), self.motion[i]

    net = Net().eval()
    torch.onnx.export(
        net,
        (torch.zeros(1, 160), torch.zeros(1, 1)),
        str(path),
        input_names=["obs", "time_step"],
        output_names=["actions", "joint_pos"],
        opset_version=17,
        dynamo=False,
    )
    model = onnx.load(str(path))

    def csv(values):
        return ",".join(f"{v:.3f}" if not isinstance(v, str) else v for v in values)

    props = {
        "joint_names": csv(list(g1.JOINT_NAMES)),
        "joint_stiffness": csv(g1.KP),
        "joint_damping": csv(g1.KD),
        "default_joint_pos": csv(g1.DEFAULT_JOINT_POS),
        "action_scale": csv(g1.ACTION_SCALE),
        "observation_names": ",".join(names),
        "observation_terms_scale": ",".join(["1.000"] * len(names)),
        "observation_terms_history_length": ",".join(["0.000"] * len(names)),
        "anchor_body_name": "torso_link",
    }
    for k, v in props.items():
        e = onnx.StringStringEntryProto()
        e.key, e.value = k, v
        model.metadata_props.append(e)
    onnx.save(model, str(path))
    return net


def test_bundle_from_mjlab_onnx(tmp_path):
    import torch

    from meshmimic_envs.deploy.bundle import load_bundle
    from meshmimic_envs.deploy.mjlab_policy import bundle_from_mjlab

    net = _fake_mjlab_onnx(tmp_path / "m.onnx")
    out = bundle_from_mjlab(tmp_path / "m.onnx", tmp_path / "bundle", clip_id="CB2")
    b = load_bundle(out)
    meta = b.metadata
    assert meta.observation_dim == 160 and meta.history_steps == meta.future_steps == 0
    assert list(meta.observation_terms) == [
        "ref_joint_pos",
        "ref_joint_vel",
        "ref_anchor_pos_b",
        "ref_anchor_ori_b",
        "base_lin_vel_b",
        "base_ang_vel_b",
        "joint_pos_rel",
        "joint_vel",
        "last_action",
    ]
    assert meta.observation_terms["last_action"] == [131, 160]
    np.testing.assert_array_equal(meta.array("kp"), g1.KP)  # the exact constants, not 3 decimals
    np.testing.assert_array_equal(meta.array("action_scale"), g1.ACTION_SCALE)
    assert meta.export_check["max_abs_diff"] == 0.0
    obs = np.random.default_rng(1).normal(size=160).astype(np.float32)
    with torch.no_grad():
        want = net(torch.from_numpy(obs)[None], torch.zeros(1, 1))[0][0].numpy()
    np.testing.assert_allclose(b.act(obs), want, atol=1e-5)


def test_bundle_from_mjlab_refuses_unknown_terms(tmp_path):
    from meshmimic_envs.deploy.mjlab_policy import bundle_from_mjlab

    terms = ["command", "motion_anchor_pos_b", "height_scan"]
    _fake_mjlab_onnx(tmp_path / "m.onnx", terms=terms)
    with pytest.raises(InvalidBundle, match="height_scan"):
        bundle_from_mjlab(tmp_path / "m.onnx", tmp_path / "bundle")
    assert not (tmp_path / "bundle").exists()
