"""Convex decomposition: convex components pass through, coacd for the rest, cached by mesh hash."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import trimesh

from meshmimic_envs.errors import InvalidTerrain
from meshmimic_envs.terrain import Box, Terrain, compose_scene, decompose_convex
from meshmimic_envs.terrain.decompose import is_convex_solid, mesh_hash


def _ell() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=(1, 1, 0.5))
    b = trimesh.creation.box(
        extents=(1, 1, 0.5), transform=trimesh.transformations.translation_matrix([0.7, 0.7, 0])
    )
    return trimesh.boolean.union([a, b], engine="manifold")


def test_convex_components_skip_coacd(tmp_path):
    boxes = trimesh.util.concatenate(
        [Box(center=(2 * i, 0, 0.3), half_extents=(0.4, 0.3, 0.3)).to_mesh() for i in range(3)]
    )
    pieces = decompose_convex(boxes, cache_dir=tmp_path)
    assert len(pieces) == 3  # split into its components, each already convex
    assert not list(tmp_path.iterdir())  # nothing went through coacd, nothing cached
    assert sum(p.volume for p in pieces) == pytest.approx(3 * 0.8 * 0.6 * 0.6)


def test_nonconvex_mesh_through_coacd_and_cache(tmp_path):
    ell = _ell()
    assert not is_convex_solid(ell)
    pieces = decompose_convex(ell, cache_dir=tmp_path)
    assert len(pieces) >= 2 and all(is_convex_solid(p, 1e-3) for p in pieces)
    assert sum(p.volume for p in pieces) == pytest.approx(ell.volume, rel=0.02)
    cached = list(tmp_path.glob("*.npz"))
    assert len(cached) == 1 and cached[0].stem == mesh_hash(ell, salt="coacd threshold=0.05")
    again = decompose_convex(ell, cache_dir=tmp_path)  # read back from the cache
    assert [len(p.faces) for p in again] == [len(p.faces) for p in pieces]
    # the pieces become mesh geoms under terrain/ that hold a dropped body up
    spec = compose_scene(
        Terrain(name="ell", meshes=(ell,)),
        robot=False,
        coacd_cache_dir=tmp_path,
        collision_dir=tmp_path / "collision",
    )
    assert len(list((tmp_path / "collision").glob("solid_0_*.obj"))) == len(pieces)
    body = spec.worldbody.add_body(name="probe", pos=[0.0, 0.0, 0.8])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05, 0, 0], mass=1.0)
    model = spec.compile()
    data = mujoco.MjData(model)
    for _ in range(300):
        mujoco.mj_step(model, data)
    assert abs(data.body("probe").xpos[2] - 0.30) < 0.01  # on the L's top (0.25 m) + radius


def test_decompose_bad_input():
    with pytest.raises(InvalidTerrain, match="empty or has non-finite"):
        decompose_convex(trimesh.Trimesh())
    bad = trimesh.creation.box()
    bad.vertices[0] = np.nan
    with pytest.raises(InvalidTerrain, match="non-finite"):
        decompose_convex(bad)


def test_collision_dir_rewrites_only_changed_pieces(tmp_path):
    t = Terrain.from_boxes([Box(center=(0, 0, 0.2), half_extents=(0.3, 0.3, 0.2))])
    compose_scene(t, robot=False, collision_dir=tmp_path)
    piece = tmp_path / "box_0.obj"
    stamp = piece.stat().st_mtime_ns
    compose_scene(t, robot=False, collision_dir=tmp_path)  # same pieces: nothing rewritten
    assert piece.stat().st_mtime_ns == stamp
    assert trimesh.load(piece, force="mesh").volume == pytest.approx(0.6 * 0.6 * 0.4)
