"""A capsule's surface between its spheres: the retargeter's nearest-axis-point rows and correction
against MuJoCo's own capsule distance (``mj_geomDistance`` in the env model)."""

from __future__ import annotations

import numpy as np
import pytest

from meshmimic_envs.retarget import RetargetCfg
from meshmimic_envs.retarget.interaction_mesh import build_interaction_mesh
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.metrics import robot_stance, scene_model
from meshmimic_envs.retarget.penetration import correct_penetration
from meshmimic_envs.retarget.sqp import FrameGoals, build_frame_qp, solve_frame
from meshmimic_envs.robots import g1
from meshmimic_envs.terrain import Box, Terrain

DEPTH = 0.006  # how far the post enters the capsule, m


@pytest.fixture(scope="module")
def post_case():
    """The G1 in its default pose 30 cm up, and a 2 mm thin post entering its left foot4 capsule
    (r = 1 cm, spheres 46.5 mm apart) by DEPTH midway between two spheres, where no sphere
    reaches it."""
    kin = G1Kinematics()
    q = g1.default_qpos()
    q[2] += 0.3
    kin.set(q)
    cap = kin.capsule_names.index("left_foot4_collision")
    geom = kin.capsule_geom[cap]
    axis = kin.data.geom_xmat[geom].reshape(3, 3)[:, 2]
    mid = kin.data.geom_xpos[geom] + axis * kin.capsule_half[cap] / 4  # between spheres 3 and 4
    top = mid[2] - kin.capsule_radius[cap] + DEPTH
    post = Box(center=(mid[0], mid[1], top / 2), half_extents=(0.001, 0.001, top / 2))
    terrain = Terrain.from_boxes([post], ground=False, name="post")
    return kin, q, cap, terrain, scene_model(terrain)


def _mujoco_depth(q, model) -> float:
    """Deepest penetration of any robot collision geom into the terrain in the env model, m."""
    return float(robot_stance(np.atleast_2d(q), 30.0, model)["penetration"].max())


def test_nearest_axis_point_sees_what_the_spheres_miss(post_case):
    kin, q, cap, terrain, model = post_case
    kin.set(q)
    clear = np.asarray(terrain.sdf(kin.collision_points())[0]) - kin.point_radius
    # the nearest sphere centre is 23 mm from the post sideways: 23 - 1 - 10 = 12 mm clear
    assert clear.min() > 0.01
    assert kin.capsule_gap[cap] == pytest.approx(0.01)  # spacing 46.5 mm > 2 r: the whole radius
    pts, dist, grad = kin.capsule_closest_points(terrain.sdf, np.array([cap]))
    assert dist[0] - kin.capsule_radius[cap] == pytest.approx(-DEPTH, abs=2e-4)
    np.testing.assert_allclose(grad[0], [0.0, 0.0, 1.0], atol=1e-6)  # out through the post's top
    assert _mujoco_depth(q, model) == pytest.approx(DEPTH, abs=2e-4)  # MuJoCo agrees


def test_correction_with_capsules_clears_the_capsule_itself(post_case):
    kin, q, _, terrain, model = post_case
    tol = 0.001
    spheres, off_spheres = correct_penetration(q[None], terrain.sdf, tolerance=tol, sigma=0.0)
    capsules, off_caps = correct_penetration(
        q[None], terrain.sdf, tolerance=tol, sigma=0.0, kin=kin, capsules=True
    )
    assert np.all(off_spheres == 0.0)  # the spheres see nothing to correct
    assert _mujoco_depth(spheres[0], model) == pytest.approx(DEPTH, abs=2e-4)
    assert off_caps[0, 2] == pytest.approx(DEPTH - tol, abs=3e-4)  # lifted to the tolerance
    assert _mujoco_depth(capsules[0], model) <= tol + 2e-4


@pytest.mark.parametrize("capsules", [True, False])
def test_sqp_row_for_the_nearest_axis_point(post_case, capsules):
    kin, q, cap, terrain, model = post_case
    kin.set(q)
    # the robot's own keypoints as the human's: the mesh energy is zero where the robot stands
    mesh = build_interaction_mesh(
        kin.keypoints(), terrain.surface_points(40, np.random.default_rng(0))
    )
    cfg = RetargetCfg(capsule_closest_points=capsules)
    qp = build_frame_qp(
        kin, q, None, mesh, terrain, cfg, goals=FrameGoals(), trust_region=0.1, dt=1 / 30
    )
    rows = [n for n in qp.g_names if "nearest point" in n]
    want = f"non-penetration {kin.capsule_names[cap]} nearest point (clearance -0.6 cm)"
    assert (want in rows) == capsules and (capsules or not rows)
    out = solve_frame(
        kin,
        q,
        None,
        mesh,
        terrain,
        cfg,
        goals=FrameGoals(),
        iters=5,
        trust_region=0.1,
        dt=1 / 30,
        frame=0,
    )
    if capsules:
        assert _mujoco_depth(out, model) <= 5e-4  # out of the post within half a mm
    else:
        assert _mujoco_depth(out, model) > DEPTH - 1e-3  # the spheres never see it
