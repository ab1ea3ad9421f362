"""Terrain core: primitives, exact SDF, heights, files, climbing boxes, MuJoCo composition."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import trimesh

from meshmimic_envs import assets
from meshmimic_envs.errors import InvalidTerrain, NameNotFound
from meshmimic_envs.terrain import (
    Box,
    Terrain,
    box_from_mesh,
    compose_scene,
    height_grid,
    platform,
    ramp,
    sample_heights,
    steps,
)


def _fd_grad(f, p: np.ndarray, h: float = 1e-6) -> np.ndarray:
    out = np.zeros_like(p)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        out[:, k] = (f(p + e) - f(p - e)) / (2 * h)
    return out


def _away_from_kinks(terrain: Terrain, p: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Points where the SDF is smooth at scale h: the finite-difference gradient has unit norm."""
    g = _fd_grad(lambda q: terrain.sdf(q)[0], p, h)
    return np.abs(np.linalg.norm(g, axis=1) - 1.0) < 1e-6


UNIT = Box(center=(0, 0, 0.5), half_extents=(0.5, 0.5, 0.5))


def test_box_sdf_known_answers():
    t = Terrain.from_boxes([UNIT], ground=False)
    p = np.array(
        [
            [0, 0, 0.5],  # centre: depth 0.5
            [2, 0, 0.5],  # 1.5 in front of the +x face
            [1.5, 1.5, 0.5],  # edge distance sqrt(1^2 + 1^2)
            [1.5, 1.5, 2.0],  # corner distance sqrt(3)
            [0.4, 0, 0.5],
        ]
    )  # 0.1 inside the +x face
    d, g = t.sdf(p)
    np.testing.assert_allclose(d, [-0.5, 1.5, math.sqrt(2), math.sqrt(3), -0.1], atol=1e-12)
    np.testing.assert_allclose(g[1], [1, 0, 0])
    np.testing.assert_allclose(g[3], np.ones(3) / math.sqrt(3))
    np.testing.assert_allclose(g[4], [1, 0, 0])


def test_rotated_box_and_ground_vs_trimesh_and_finite_differences():
    box = Box(center=(0.3, -0.2, 0.4), half_extents=(0.6, 0.25, 0.4), yaw=0.7)
    t = Terrain.from_boxes([box], ground=False)
    rng = np.random.default_rng(0)
    p = rng.uniform([-1.5, -1.5, -0.5], [1.5, 1.5, 1.5], (3000, 3))
    d, g = t.sdf(p)
    ref = -trimesh.proximity.signed_distance(box.to_mesh(), p)  # trimesh: positive inside
    assert np.abs(d - ref).max() < 1e-3  # the bound (1 mm); it is exact to round-off
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-12)
    smooth = _away_from_kinks(t, p)
    assert smooth.mean() > 0.9
    fd = _fd_grad(lambda q: t.sdf(q)[0], p[smooth])
    np.testing.assert_allclose(g[smooth], fd, atol=1e-5)
    # with the ground: min(z, box)
    tg = Terrain.from_boxes([box], ground=True)
    np.testing.assert_allclose(tg.sdf(p)[0], np.minimum(d, p[:, 2]), atol=1e-12)


def test_convex_ramp_sdf_exact_and_gradient():
    wedge = ramp(start_xy=(0.0, 0.0), length=2.0, width=1.0, height=0.5, yaw=0.3)
    t = Terrain(name="ramp", meshes=(wedge,), ground=False)
    rng = np.random.default_rng(1)
    p = rng.uniform([-1, -1.5, -0.3], [2.5, 2.0, 1.0], (2000, 3))
    d, g = t.sdf(p)
    ref = -trimesh.proximity.signed_distance(wedge, p)
    assert np.abs(d - ref).max() < 1e-6
    smooth = _away_from_kinks(t, p)
    fd = _fd_grad(lambda q: t.sdf(q)[0], p[smooth])
    np.testing.assert_allclose(g[smooth], fd, atol=1e-5)


def test_nonconvex_mesh_sdf_sign_by_winding_number():
    a = trimesh.creation.box(extents=(1, 1, 1))
    b = trimesh.creation.box(
        extents=(1, 1, 1), transform=trimesh.transformations.translation_matrix([0.7, 0.7, 0])
    )
    ell = trimesh.boolean.union([a, b], engine="manifold")
    assert not ell.is_convex
    t = Terrain(name="L", meshes=(ell,), ground=False)
    p = np.random.default_rng(2).uniform(-1.2, 1.8, (1500, 3))
    d, _ = t.sdf(p)
    ref = -trimesh.proximity.signed_distance(ell, p)
    assert np.abs(d - ref).max() < 1e-6


def test_climbing_boxes_become_box_primitives():
    for i in range(5):
        files = assets.climb_box_files(i)
        t = Terrain.from_mesh_files(files)
        assert t.name == f"mocap_climb_seq_{i}"
        for path in files:
            mesh = trimesh.load(path, force="mesh")
            if mesh.bounds[1, 2] <= 1e-6:
                continue  # seq 4's ground slab: dropped
            solo = [Terrain(name="one", boxes=(b,), ground=False) for b in t.boxes]
            solo += [Terrain(name="one", meshes=(m,), ground=False) for m in t.meshes]
            d = np.min([np.abs(s.sdf(mesh.vertices)[0]) for s in solo], axis=0)
            assert d.max() < 1e-6  # every OBJ vertex is a vertex of one recognised solid
        if i < 4:
            assert len(t.boxes) == len(files) and not t.meshes
    t4 = Terrain.from_mesh_files(assets.climb_box_files(4))
    assert (
        len(t4.boxes) == 1 and len(t4.meshes) == 1
    )  # platform + the tilted ramp; ground slab dropped
    assert t4.metadata["dropped_below_ground"]
    # box1 of sequence 0 is rotated about z: recognised with its yaw
    b = box_from_mesh(trimesh.load(assets.climb_box_files(0)[0], force="mesh"))
    assert b is not None and abs(b.yaw) > 0.05 and abs(b.top_height - 0.95) < 1e-6


def test_box_from_mesh_rejects_non_boxes():
    tilted = trimesh.creation.box(
        extents=(1, 2, 0.5), transform=trimesh.transformations.rotation_matrix(0.3, [1, 0, 0])
    )
    assert box_from_mesh(tilted) is None
    assert box_from_mesh(ramp(start_xy=(0, 0), length=1, width=1, height=0.3)) is None
    assert box_from_mesh(trimesh.creation.icosphere()) is None


def test_heights_boxes_ramp_and_ground():
    t = Terrain(
        name="mix",
        boxes=(UNIT, platform(center_xy=(3, 0), size_xy=(1, 1), height=0.3, yaw=0.5)),
        meshes=(ramp(start_xy=(-3, 0), length=2.0, width=1.0, height=0.5),),
    )
    xy = np.array(
        [[0, 0], [0.49, -0.49], [0.51, 0], [3, 0], [-2, 0], [-1.0 - 1e-9, 0.2], [-3.5, 0], [9, 9]]
    )
    np.testing.assert_allclose(sample_heights(t, xy), [1, 1, 0, 0.3, 0.25, 0.5, 0, 0], atol=1e-9)
    np.testing.assert_allclose(t.top_height(xy), sample_heights(t, xy))
    grid = height_grid((0, 0), (1.0, 1.0), (11, 11))
    assert grid.shape == (121, 2)
    assert sample_heights(Terrain(name="nog", boxes=(UNIT,), ground=False), [[5, 5]])[0] == -np.inf


def test_heights_agree_with_sdf_zero_crossing():
    t = Terrain.from_mesh_files(assets.climb_box_files(4))
    xy = np.random.default_rng(3).uniform([-1.5, -3.5], [1.5, 3.5], (500, 2))
    h = sample_heights(t, xy)
    d, _ = t.sdf(np.c_[xy, h])
    assert np.abs(d).max() < 1e-7
    above, _ = t.sdf(np.c_[xy, h + 1e-3])
    assert (above > 0).all()


def test_steps_layout():
    s = steps(
        num_steps=4,
        rise=0.15,
        run=0.3,
        width=1.2,
        start_xy=(1.0, 0.0),
        yaw=math.pi / 2,
        landing=0.5,
    )
    t = Terrain.from_boxes(s, name="stairs")
    along = np.array([[1.0, 0.15 + 0.3 * k] for k in range(4)] + [[1.0, 1.4]])
    np.testing.assert_allclose(sample_heights(t, along), [0.15, 0.30, 0.45, 0.60, 0.60], atol=1e-12)
    with pytest.raises(InvalidTerrain, match="rise, run, width > 0"):
        steps(num_steps=2, rise=-0.1, run=0.3, width=1.0)


def test_save_load_round_trip(tmp_path):
    t = Terrain(
        name="mix",
        boxes=(Box(center=(0, 0, 0.3), half_extents=(0.5, 0.4, 0.3), yaw=0.2),),
        meshes=(ramp(start_xy=(1, 0), length=1.0, width=0.8, height=0.4),),
        metadata={"k": 1},
    )
    t.save(tmp_path / "t")
    assert (tmp_path / "t" / "terrain.obj").is_file() and (
        tmp_path / "t" / "primitives.json"
    ).is_file()
    obj = trimesh.load(tmp_path / "t" / "terrain.obj", force="mesh")
    assert obj.is_watertight
    p = np.random.default_rng(4).uniform(-2, 2, (500, 3))
    for src in (tmp_path / "t", tmp_path / "t" / "primitives.json", tmp_path / "t" / "terrain.obj"):
        back = Terrain.load(src)
        assert back.name == "mix" and back.boxes == t.boxes and back.metadata == {"k": 1}
        np.testing.assert_allclose(back.sdf(p)[0], t.sdf(p)[0], atol=1e-12)
    assert len(Terrain.load(tmp_path / "t").planes) == len(t.planes)


def test_union_mesh_and_surface_points():
    t = Terrain.from_mesh_files(assets.climb_box_files(0))
    m = t.mesh()
    assert m.is_watertight and m.volume <= sum(b.volume for b in t.boxes) + 1e-9
    pts, nrm = t.surface_points(4000, rng=0, return_normals=True)
    assert pts.shape == (4000, 3) and nrm.shape == (4000, 3)
    d, _ = t.sdf(pts)
    assert np.abs(d).max() < 1e-9  # on the terrain's surface, not buried in another box
    lo, hi = t.ground_area()
    assert (pts[:, :2] >= lo - 1e-9).all() and (pts[:, :2] <= hi + 1e-9).all()
    assert ((pts[:, 2] > 0.01).mean() > 0.2) and ((pts[:, 2] < 1e-9).mean() > 0.2)


def test_resized_changes_one_box_height():
    t = Terrain.from_mesh_files(assets.climb_box_files(1))
    r = t.resized(1, height=0.3)
    assert abs(r.boxes[1].top_height - 0.3) < 1e-12 and abs(r.boxes[1].bottom_height) < 1e-12
    assert r.boxes[0] == t.boxes[0] and abs(t.boxes[1].top_height - 0.18) < 1e-6
    s = t.resized(0, scale=(1.0, 1.0, 0.5))
    assert abs(s.boxes[0].top_height - 0.475) < 1e-6
    with pytest.raises(NameNotFound, match="box index 7"):
        t.resized(7, height=1.0)


def test_bad_inputs(tmp_path):
    bad = tmp_path / "scene.fbx"
    bad.write_text("x")
    with pytest.raises(InvalidTerrain, match="unknown mesh format '.fbx'"):
        Terrain.from_mesh_files([bad])
    with pytest.raises(InvalidTerrain, match="no such file"):
        Terrain.from_mesh_files([tmp_path / "missing.obj"])
    open_box = trimesh.creation.box(extents=(1, 1, 1))
    open_box.update_faces(np.arange(len(open_box.faces)) > 1)  # remove one face's two triangles
    open_box.export(tmp_path / "open.obj")
    t = Terrain.from_mesh_files(
        [tmp_path / "open.obj"], ground=False
    )  # one missing face: hole filled
    assert len(t.boxes) == 1
    sheet = trimesh.Trimesh(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.1], [2, 0, 0.3]],
        [[0, 1, 2], [1, 3, 2], [1, 4, 3]],
    )
    sheet.export(tmp_path / "sheet.obj")
    with pytest.raises(InvalidTerrain, match="sheet.obj.*at least 4|sheet.obj.*not watertight"):
        Terrain.from_mesh_files([tmp_path / "sheet.obj"])
    (tmp_path / "nan.obj").write_text(
        "v 0 0 nan\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n"
    )
    with pytest.raises(InvalidTerrain, match="nan.obj"):
        Terrain.from_mesh_files([tmp_path / "nan.obj"])
    with pytest.raises(InvalidTerrain, match="half_extents must be > 0"):
        Box(center=(0, 0, 0), half_extents=(1, 0, 1))
    with pytest.raises(InvalidTerrain, match="shape \\(N, 3\\)"):
        Terrain.flat().sdf(np.zeros((4, 2)))
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "primitives.json").write_text('{"schema_version": 1, "name": "x"}')
    with pytest.raises(InvalidTerrain, match="missing field 'boxes'"):
        Terrain.load(tmp_path / "bad")


def _settle_height(spec: mujoco.MjSpec, body: str, seconds: float = 1.5) -> float:
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    return float(data.body(body).xpos[2]), float(np.abs(data.body(body).cvel).max())


def test_body_dropped_on_box_rests_at_box_height():
    t = Terrain.from_mesh_files(assets.climb_box_files(0))
    top = t.boxes[1].top_height  # 0.47 m
    for shape in ("sphere", "box"):
        spec = compose_scene(t, robot=False)
        body = spec.worldbody.add_body(name="probe", pos=[*t.boxes[1].center[:2], top + 0.3])
        body.add_freejoint()
        if shape == "sphere":
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05, 0, 0], mass=1.0)
        else:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.05], mass=1.0)
        z, speed = _settle_height(spec, "probe")
        assert abs(z - (top + 0.05)) < 3e-3, (
            shape,
            z,
        )  # resting on the top face (MuJoCo's soft contact)
        assert speed < 1e-2


def test_body_dropped_on_tilted_ramp_and_mesh_solid_collides():
    t = Terrain(
        name="r",
        meshes=(
            ramp(start_xy=(0, 0), length=2.0, width=1.0, height=0.5),
            trimesh.creation.icosphere(subdivisions=1, radius=0.3).apply_translation([4, 0, 0.3]),
        ),
    )
    spec = compose_scene(t, robot=False)
    names = [g.name for g in spec.geoms]
    assert "floor" in names and any(n.startswith("terrain/solid_0") for n in names)
    body = spec.worldbody.add_body(name="probe", pos=[4, 0, 1.0])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.05], mass=1.0)
    z, _ = _settle_height(spec, "probe", 0.5)
    assert z > 0.5  # caught by the sphere solid's convex piece, not fallen through to the floor


def test_compose_scene_with_g1_prefixes():
    t = Terrain.from_mesh_files(assets.climb_box_files(4))
    spec = compose_scene(t)
    model = spec.compile()
    assert model.joint("robot/left_hip_pitch_joint") is not None
    assert model.body("robot/pelvis") is not None
    assert model.geom("terrain/box_0").type == mujoco.mjtGeom.mjGEOM_BOX
    tilted = model.geom("terrain/solid_0")  # the tilted ramp: a box geom with a pitch quaternion
    assert tilted.type == mujoco.mjtGeom.mjGEOM_BOX and abs(tilted.quat[1]) > 0.05
    assert model.opt.timestep == 0.005 and model.nu == 29


def test_large_mesh_sdf_through_rtree_matches_trimesh():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5).apply_translation([0, 0, 0.6])
    assert len(sphere.faces) > 2000  # the rtree path
    t = Terrain(name="ball", meshes=(sphere,), ground=False)
    p = np.random.default_rng(5).uniform(-1, 1.5, (400, 3))
    d, g = t.sdf(p)
    np.testing.assert_allclose(d, -trimesh.proximity.signed_distance(sphere, p), atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-9)


def test_scaled_terrain_scales_solids_about_the_origin_and_refuses_bad_factors():
    box = Box(center=(1.0, -0.5, 0.2), half_extents=(0.3, 0.2, 0.2), yaw=0.4)
    ramp = trimesh.creation.box(extents=(0.4, 0.4, 0.2))
    ramp.apply_translation((2.0, 0.0, 0.1))
    t = Terrain.from_boxes([box], meshes=[ramp], metadata={"source": "test"})
    s = t.scaled(0.5, metadata_key="person_scale")
    np.testing.assert_allclose(s.boxes[0].center, (0.5, -0.25, 0.1))
    np.testing.assert_allclose(s.boxes[0].half_extents, (0.15, 0.1, 0.1))
    assert s.boxes[0].yaw == 0.4 and s.ground
    np.testing.assert_allclose(s.meshes[0].bounds, 0.5 * ramp.bounds)
    np.testing.assert_allclose(t.meshes[0].bounds, ramp.bounds)  # the original is untouched
    assert s.metadata == {"source": "test", "person_scale": 0.5}
    assert max(p.offset for p in s.planes) == pytest.approx(max(p.offset for p in t.planes) / 2)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(InvalidTerrain, match="factor must be > 0"):
            t.scaled(bad)
