"""Fitting primitives to noisy clouds, Chamfer distance, normals, the terrain CLI and bad clouds."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from meshmimic_envs import assets
from meshmimic_envs.cli import main as cli_main
from meshmimic_envs.errors import InvalidTerrain
from meshmimic_envs.terrain import (
    Box,
    FitCfg,
    Terrain,
    chamfer_distance,
    fit_terrain,
    ramp,
    sample_heights,
    steps,
)
from meshmimic_envs.terrain.fit import half_density_edges
from meshmimic_envs.terrain.normals import estimate_normals, orient_normals
from meshmimic_envs.terrain.readers import load_points_file


def _noisy(terrain: Terrain, n: int, noise: float, outliers: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n_out = int(outliers * n)
    pts = terrain.surface_points(n - n_out, rng=rng) + rng.normal(scale=noise, size=(n - n_out, 3))
    lo, hi = terrain.ground_area()
    out = rng.uniform(np.r_[lo, -0.3], np.r_[hi, terrain.bounds()[1, 2] + 0.3], size=(n_out, 3))
    return np.concatenate([pts, out])


def test_chamfer_known_answers():
    a = np.stack(np.meshgrid(*[np.arange(4.0)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    assert chamfer_distance(a, a) == 0.0
    # every point's nearest neighbour is its copy shifted by 0.1 m (the grid spacing is 1 m)
    assert chamfer_distance(a, a + [0, 0, 0.1]) == pytest.approx(0.1)
    # one extra far point in b: 0.5 * (0 + (0 * 64 + 10) / 65)
    b = np.concatenate([a, [[3, 3, 13]]])
    assert chamfer_distance(a, b) == pytest.approx(0.5 * 10 / 65)
    assert chamfer_distance(a, b) == chamfer_distance(b, a)
    with pytest.raises(InvalidTerrain, match="a must have shape"):
        chamfer_distance(np.zeros((0, 3)), a)
    with pytest.raises(InvalidTerrain, match="b holds NaN"):
        chamfer_distance(a, np.full((3, 3), np.nan))


def test_half_density_edge_of_a_blurred_uniform():
    rng = np.random.default_rng(0)
    u = rng.uniform(-0.5, 0.7, 20000) + rng.normal(scale=0.02, size=20000)
    lo, hi = half_density_edges(u, 0.01)
    assert abs(lo + 0.5) < 0.01 and abs(hi - 0.7) < 0.01
    # the raw extremes are biased outwards by the noise
    assert u.min() < -0.54 and u.max() > 0.74


def test_normals_oriented_outwards_on_a_box():
    t = Terrain.from_boxes(
        [Box(center=(0, 0, 0.5), half_extents=(0.6, 0.4, 0.5), yaw=0.3)], ground=False
    )
    pts, true_n = t.surface_points(6000, rng=1, return_normals=True)
    n = orient_normals(pts, estimate_normals(pts, k=16))
    agree = (n * true_n).sum(axis=1)
    assert np.mean(agree > 0.9) > 0.9  # off only along the edges, where PCA blends two faces
    assert np.mean(agree < -0.5) < 0.01


def test_fit_climbing_scene_from_noisy_cloud_with_outliers():
    truth = Terrain.from_mesh_files(assets.climb_box_files(1))
    cloud = _noisy(truth, 30000, noise=0.02, outliers=0.10, seed=0)
    fitted = fit_terrain(cloud, cfg=FitCfg(name="seq1"))
    assert fitted.ground and len(fitted.boxes) == 2 and not fitted.meshes
    assert fitted.metadata["outliers_removed"] > 0.5 * 3000
    a = truth.surface_points(40000, rng=1, ground=False)
    b = fitted.surface_points(40000, rng=2, ground=False)
    assert chamfer_distance(a, b) < 0.015
    for box in truth.boxes:  # top heights within 1 cm at each true top's centre
        assert abs(sample_heights(fitted, [box.center[:2]])[0] - box.top_height) < 0.01
    assert len(fitted.planes) >= 6  # ground, 2 tops, walls: the fitted polygons are kept
    assert all(p.area > 0.01 for p in fitted.planes)


def test_fit_procedural_steps_and_ramp():
    stairs = steps(num_steps=3, rise=0.15, run=0.4, width=1.0, start_xy=(0.0, 0.0))
    wedge = ramp(start_xy=(0.0, 1.5), length=1.6, width=1.0, height=0.4)
    truth = Terrain(name="stairs+ramp", boxes=stairs, meshes=(wedge,))
    cloud = _noisy(truth, 24000, noise=0.01, outliers=0.05, seed=3)
    fitted = fit_terrain(cloud, cfg=FitCfg(noise=0.01))
    assert len(fitted.boxes) == 3 and len(fitted.meshes) == 1
    xy = np.array([[0.2, 0.0], [0.6, 0.0], [1.0, 0.0], [0.8, 1.5], [1.4, 1.5], [3.0, 3.0]])
    np.testing.assert_allclose(sample_heights(fitted, xy), sample_heights(truth, xy), atol=0.01)
    a = truth.surface_points(30000, rng=1, ground=False)
    b = fitted.surface_points(30000, rng=2, ground=False)
    assert chamfer_distance(a, b) < 0.012


def test_fit_with_given_normals_and_rotated_box():
    box = Box(center=(0.2, -0.1, 0.3), half_extents=(0.7, 0.35, 0.3), yaw=0.6)
    truth = Terrain.from_boxes([box])
    pts, nrm = truth.surface_points(15000, rng=4, return_normals=True)
    fitted = fit_terrain(
        pts + np.random.default_rng(5).normal(scale=0.005, size=pts.shape),
        nrm,
        cfg=FitCfg(noise=0.005),
    )
    (got,) = fitted.boxes
    assert abs(got.top_height - 0.6) < 0.005
    assert abs(math.remainder(got.yaw - box.yaw, math.pi / 2)) < math.radians(1.0)
    assert np.abs(np.sort(got.half_extents[:2]) - [0.35, 0.7]).max() < 0.01


def test_fit_bad_clouds():
    with pytest.raises(InvalidTerrain, match="points is empty"):
        fit_terrain(np.zeros((0, 3)))
    with pytest.raises(InvalidTerrain, match="shape \\(N, 3\\)"):
        fit_terrain(np.zeros((10, 2)))
    cloud = np.random.default_rng(0).uniform(size=(500, 3))
    cloud[7, 1] = np.nan
    with pytest.raises(InvalidTerrain, match="NaN or inf in 1 rows \\(first: \\[7\\]\\)"):
        fit_terrain(cloud)
    with pytest.raises(InvalidTerrain, match="degenerate"):
        fit_terrain(np.tile([1.0, 2.0, 3.0], (500, 1)))
    with pytest.raises(InvalidTerrain, match="degenerate"):
        fit_terrain(np.c_[np.linspace(0, 1, 500), np.linspace(0, 2, 500), np.zeros(500)])
    with pytest.raises(InvalidTerrain, match="too few"):
        fit_terrain(np.random.default_rng(0).uniform(size=(50, 3)))
    with pytest.raises(InvalidTerrain, match="normals must be finite with shape"):
        fit_terrain(np.random.default_rng(0).uniform(size=(500, 3)), normals=np.ones((3, 3)))
    with pytest.raises(InvalidTerrain, match="no planar surface"):
        fit_terrain(np.random.default_rng(0).normal(size=(3000, 3)))  # a blob, no faces


def test_cli_fit_and_info(tmp_path, capsys):
    truth = Terrain.from_boxes(
        [Box(center=(0, 0, 0.25), half_extents=(0.5, 0.5, 0.25))], name="cube"
    )
    pts = truth.surface_points(8000, rng=0) + np.random.default_rng(1).normal(
        scale=0.005, size=(8000, 3)
    )
    np.save(tmp_path / "cloud.npy", pts)
    np.savetxt(tmp_path / "cloud.xyz", pts)
    trimesh.PointCloud(pts).export(tmp_path / "cloud.ply")
    for ext in ("xyz", "ply"):  # every format reads back the same points
        np.testing.assert_allclose(load_points_file(tmp_path / f"cloud.{ext}"), pts, atol=1e-6)
    for ext in ("npy",):
        out = tmp_path / f"fit_{ext}"
        assert (
            cli_main(
                [
                    "terrain",
                    "fit",
                    str(tmp_path / f"cloud.{ext}"),
                    "--out",
                    str(out),
                    "--noise",
                    "0.005",
                ]
            )
            == 0
        )
        assert (out / "terrain.obj").is_file() and (out / "primitives.json").is_file()
        cfg = json.loads((out / "fit_config.json").read_text())
        assert cfg["cfg"]["noise"] == 0.005
        back = Terrain.load(out)
        assert len(back.boxes) == 1 and abs(back.boxes[0].top_height - 0.5) < 0.005
    capsys.readouterr()
    assert cli_main(["terrain", "info", str(tmp_path / "fit_npy")]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["name"] == "cloud" and len(info["boxes"]) == 1 and info["union_mesh"]["watertight"]
    assert cli_main(["terrain", "info", str(assets.climb_box_files(0)[0])]) == 0
    (tmp_path / "cloud.pcd").write_text("x")
    assert (
        cli_main(["terrain", "fit", str(tmp_path / "cloud.pcd"), "--out", str(tmp_path / "o")]) == 2
    )
    assert "unknown point-cloud format '.pcd'" in capsys.readouterr().err
    np.save(tmp_path / "flat.npy", np.zeros((5, 2)))
    assert (
        cli_main(["terrain", "fit", str(tmp_path / "flat.npy"), "--out", str(tmp_path / "o")]) == 2
    )
    assert "flat.npy: points must have shape (N, 3)" in capsys.readouterr().err
