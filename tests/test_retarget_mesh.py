"""MeshRetarget numerics: Laplacian energy and gradients (finite differences), metrics and
penetration correction on analytic cases, contact labels."""

from __future__ import annotations

import numpy as np
import pytest

from meshmimic_envs.retarget import RetargetCfg, retarget_metrics
from meshmimic_envs.retarget.contacts import clean_labels, human_contact_labels
from meshmimic_envs.retarget.interaction_mesh import (
    build_interaction_mesh,
    laplacian_energy,
    laplacian_energy_grad,
)
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.retarget.mapping import KEYPOINT_PARTS
from meshmimic_envs.retarget.penetration import correct_penetration
from meshmimic_envs.robots import g1
from meshmimic_envs.terrain import Box, Terrain


def _default_clearance() -> float:
    """Lowest collision surface of the default stance above the floor: the foot capsules' end
    spheres (radius 1 cm) sit 1.3-1.4 cm up, so about 3 mm clear."""
    from meshmimic_envs.retarget.contacts import end_effector_clearance

    c = float(end_effector_clearance(g1.default_qpos()[None], Terrain.flat()).min())
    assert 0.002 < c < 0.005
    return c


DEFAULT_CLEARANCE = _default_clearance()


@pytest.fixture(scope="module")
def mesh_case():
    rng = np.random.default_rng(3)
    keypoints = rng.uniform([-0.3, -0.3, 0.1], [0.3, 0.3, 1.3], size=(len(KEYPOINT_PARTS), 3))
    terrain = np.c_[rng.uniform(-1, 1, size=(40, 2)), np.zeros(40)]
    terrain[:10, 2] = 0.4  # a box top
    return build_interaction_mesh(keypoints, terrain), keypoints


def test_laplacian_rows_sum_to_zero_and_energy_vanishes_on_the_human(mesh_case):
    mesh, keypoints = mesh_case
    np.testing.assert_allclose(
        mesh.laplacian.sum(axis=1), 0.0, atol=1e-12
    )  # L 1 = 0: translation-free
    assert laplacian_energy(mesh, keypoints) == pytest.approx(0.0, abs=1e-20)
    assert mesh.simplices.shape[1] == 4
    assert set(np.unique(mesh.simplices)) == set(
        range(len(mesh.vertices_human))
    )  # QJ keeps every vertex


def test_laplacian_energy_gradient_matches_finite_differences(mesh_case):
    mesh, keypoints = mesh_case
    x = keypoints + np.random.default_rng(0).normal(scale=0.05, size=keypoints.shape)
    grad = laplacian_energy_grad(mesh, x)
    fd = np.zeros_like(x)
    h = 1e-6
    for k in range(x.shape[0]):
        for a in range(3):
            e = np.zeros_like(x)
            e[k, a] = h
            fd[k, a] = (laplacian_energy(mesh, x + e) - laplacian_energy(mesh, x - e)) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)
    # the residual Jacobian kron(L_K, I3) is the exact derivative of the (linear) residual
    jac = mesh.residual_jacobian()
    d = np.random.default_rng(1).normal(size=x.shape)
    np.testing.assert_allclose(
        mesh.residual(x + d).ravel() - mesh.residual(x).ravel(), jac @ d.ravel(), atol=1e-12
    )


def test_energy_gradient_in_joint_space_matches_finite_differences(mesh_case):
    """dE/dq = J_X^T dE/dX with MuJoCo's keypoint Jacobians (root free joint included)."""
    mesh, _ = mesh_case
    kin = G1Kinematics()
    q = g1.default_qpos()
    q[7:] += np.random.default_rng(2).normal(scale=0.1, size=29)

    def energy(qq):
        kin.set(qq)
        return laplacian_energy(mesh, kin.keypoints())

    kin.set(q)
    x = kin.keypoints()
    grad_q = kin.keypoint_jacobian(x).T @ laplacian_energy_grad(mesh, x).ravel()
    fd = np.zeros(kin.nv)
    h = 1e-6
    for i in range(kin.nv):
        e = np.zeros(kin.nv)
        e[i] = h
        fd[i] = (energy(kin.integrate(q, e)) - energy(kin.integrate(q, -e))) / (2 * h)
    np.testing.assert_allclose(grad_q, fd, rtol=1e-5, atol=1e-7)


def _still(num: int, dz: float = 0.0, vx: float = 0.0, fps: float = 30.0) -> np.ndarray:
    q = np.tile(g1.default_qpos(), (num, 1))
    q[:, 2] += dz
    q[:, 0] += vx * np.arange(num) / fps
    return q


def test_metrics_known_answers():
    flat = Terrain.flat()
    contacts = np.zeros((10, 4), dtype=bool)
    contacts[:, :2] = True
    m = retarget_metrics(_still(10), 30.0, flat, contacts, seconds_per_frame=0.01)
    assert m["penetration_max_m"] == 0.0 and m["penetration_frames_over_1cm"] == 0.0
    assert m["foot_sliding_fraction"] == 0.0 and m["foot_sliding_mean_speed_mps"] == pytest.approx(
        0, abs=1e-12
    )
    assert m["contact_preservation"] == 1.0 and m["seconds_per_frame"] == 0.01
    # sunk 3 cm: the foot spheres go 3 cm - clearance deep
    m = retarget_metrics(_still(10, dz=-0.03), 30.0, flat, contacts)
    assert m["penetration_max_m"] == pytest.approx(0.03 - DEFAULT_CLEARANCE, abs=1e-6)
    assert m["penetration_frames_over_1cm"] == 1.0
    # gliding at 10 cm/s: every contact frame slides at 0.1 m/s
    m = retarget_metrics(_still(10, vx=0.1), 30.0, flat, contacts)
    assert m["foot_sliding_fraction"] == 1.0 and m["foot_sliding_mean_speed_mps"] == pytest.approx(
        0.1
    )
    # lifted 5 cm: the human's foot contacts are lost
    m = retarget_metrics(_still(10, dz=0.05), 30.0, flat, contacts)
    assert m["contact_preservation"] == 0.0
    # a joint beyond its limit, and a jump faster than the velocity limit
    q = _still(3)
    lim = g1.joint_limits()
    q[1, 7 + 3] = lim[3, 1] + 0.1
    m = retarget_metrics(q, 30.0, flat, contacts[:3])
    assert m["joint_limit_violation_frames"] == pytest.approx(1 / 3)
    assert m["joint_limit_violation_max_rad"] == pytest.approx(0.1)
    assert m["velocity_limit_violation_frames"] == 1.0


def test_penetration_correction_lifts_by_the_smallest_offset():
    flat = Terrain.flat()
    q = _still(5, dz=-0.05)
    tol = 0.005
    out, offsets = correct_penetration(q, flat.sdf, tolerance=tol, sigma=0.0)
    # lowest sphere 5 cm - clearance deep; it must come up to -tol
    np.testing.assert_allclose(
        offsets, np.tile([0.0, 0.0, 0.05 - DEFAULT_CLEARANCE - tol], (5, 1)), atol=1e-4
    )
    m = retarget_metrics(out, 30.0, flat, np.zeros((5, 4), dtype=bool))
    assert m["penetration_max_m"] <= tol + 1e-4
    # smoothing never leaves a frame short of its own offset
    q2 = _still(9)
    q2[4, 2] -= 0.05
    out2, offsets2 = correct_penetration(q2, flat.sdf, tolerance=tol, sigma=2.0)
    assert offsets2[4, 2] >= 0.05 - DEFAULT_CLEARANCE - tol - 1e-4
    assert offsets2[3, 2] > 0  # spread to neighbours
    clear = out2.copy()
    assert (
        retarget_metrics(clear, 30.0, flat, np.zeros((9, 4), dtype=bool))["penetration_max_m"]
        <= tol + 1e-4
    )


def test_penetration_correction_pushes_sideways_out_of_a_wall():
    """A wall face at x = 0.2 m (from 0.3 m up): the forward hands poke into it; the fix moves the
    root back."""
    wall = Terrain.from_boxes(
        [Box(center=(0.7, 0.0, 0.9), half_extents=(0.5, 1.0, 0.6))], ground=False
    )
    q = _still(1)
    depth = retarget_metrics(q, 30.0, wall, np.zeros((1, 4), dtype=bool))["penetration_max_m"]
    assert depth > 0.01
    out, offsets = correct_penetration(q, wall.sdf, tolerance=0.005, sigma=0.0)
    np.testing.assert_allclose(offsets[0], [-(depth - 0.005), 0.0, 0.0], atol=2e-3)
    assert (
        retarget_metrics(out, 30.0, wall, np.zeros((1, 4), dtype=bool))["penetration_max_m"]
        <= 0.0051
    )


def test_contact_labels_near_and_slow():
    cfg = RetargetCfg()
    kp = np.zeros((12, len(KEYPOINT_PARTS), 3))
    kp[:, :, 2] = 1.0
    ia, it = KEYPOINT_PARTS.index("left_ankle"), KEYPOINT_PARTS.index("left_toe")
    kp[:, ia, 2], kp[:, it, 2] = 0.08, 0.02  # left foot down, still
    ir = KEYPOINT_PARTS.index("right_toe")
    kp[:, ir, 2] = 0.02
    kp[:, ir, 0] = np.arange(12) * 0.05  # right toe low but 1.5 m/s fast: not a contact
    ih = KEYPOINT_PARTS.index("left_hand")
    kp[6:, ih, 2] = 0.03  # left hand on the surface from frame 6
    labels = human_contact_labels(kp, 30.0, Terrain.flat(), cfg)
    assert labels[:, 0].all() and not labels[:, 1].any() and not labels[:, 3].any()
    assert not labels[:5, 2].any() and labels[7:, 2].all()
    blip = np.zeros((7, 1), dtype=bool)
    blip[3] = True
    assert not clean_labels(blip).any()
    gap = np.ones((7, 1), dtype=bool)
    gap[3] = False
    assert clean_labels(gap).all()


def test_penetration_correction_through_a_tsdf_matches_the_exact_sdf():
    """The paper's variant: the same correction on a TSDF (2 cm voxels) of a box terrain."""
    from meshmimic_envs.retarget.retarget import correction_sdf

    box = Terrain.from_boxes([Box(center=(0.0, 0.0, 0.1), half_extents=(0.5, 0.5, 0.1))])
    q = _still(3, dz=0.2 - 0.03)  # standing 3 cm into the 20 cm box top
    kin = G1Kinematics()
    sdf = correction_sdf(box, q, RetargetCfg(penetration_tsdf_voxel=0.02), kin)
    _, off_tsdf = correct_penetration(q, sdf, tolerance=0.005, sigma=0.0, kin=kin)
    _, off_exact = correct_penetration(q, box.sdf, tolerance=0.005, sigma=0.0, kin=kin)
    np.testing.assert_allclose(off_exact[:, 2], 0.03 - DEFAULT_CLEARANCE - 0.005, atol=1e-4)
    np.testing.assert_allclose(off_tsdf, off_exact, atol=3e-3)


def test_hand_contact_preservation_needs_the_hand_near_and_still():
    """A box top 5 mm under the default pose's left hand: a human left-hand contact is kept while
    the robot's hand rests on it, and lost when the hand slides along it at 0.5 m/s (> 0.3 m/s),
    though it stays 5 mm above the top (OmniRetarget's distance-only test would keep it)."""
    kin = G1Kinematics()
    kin.set(g1.default_qpos())
    idx = kin.hand_points[0]
    low = float((kin.collision_points()[idx, 2] - kin.point_radius[idx]).min())
    top = low - 0.005
    box = Box(center=(0.8, 0.22, top / 2), half_extents=(0.7, 0.05, top / 2))  # x 0.1..1.5 m
    terrain = Terrain.from_boxes([box], name="hand_rest")
    contacts = np.zeros((10, 4), dtype=bool)
    contacts[:, 2] = True
    still = retarget_metrics(_still(10), 30.0, terrain, contacts)
    assert still["contact_preservation_hands"] == 1.0 and still["contact_preservation"] == 1.0
    slow = retarget_metrics(_still(10, vx=0.2), 30.0, terrain, contacts)
    assert slow["contact_preservation_hands"] == 1.0  # 0.2 m/s: slow enough to count as resting
    sliding = retarget_metrics(_still(10, vx=0.5), 30.0, terrain, contacts)
    assert sliding["contact_preservation_hands"] == 0.0 and sliding["contact_preservation"] == 0.0
    # the feet keep OmniRetarget's distance-only test (their sliding has its own metric)
    contacts[:, :2] = True
    sliding = retarget_metrics(_still(10, vx=0.5), 30.0, Terrain.flat(), contacts)
    assert sliding["contact_preservation_feet"] == 1.0 and sliding["foot_sliding_fraction"] == 1.0
