"""Body surface proxy: points on the capsules, outward normals, signed distance known answers."""

from __future__ import annotations

import numpy as np
import pytest

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.human.motion import HumanMotion
from meshmimic_envs.human.surface import (
    BODY_CAPSULES,
    SURFACE_BONES,
    Capsules,
    body_surface_points,
    capsules,
    standing_height,
)
from meshmimic_envs.motions.jump import author_jump_onto_box


@pytest.fixture(scope="module")
def motion():
    return author_jump_onto_box(0.4).motion


def _own_distance(caps, points, ids):
    """(T, N) distance of each point to its own capsule's surface."""
    a, b = caps.start[:, ids], caps.end[:, ids]
    ab = b - a
    s = np.clip(np.sum((points - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12), 0, 1)
    return np.linalg.norm(points - a - s[..., None] * ab, axis=-1) - caps.radius[ids]


def test_points_on_capsules_with_outward_normals(motion):
    pts, nrm, ids = body_surface_points(motion, None, 20)
    assert pts.shape == (motion.num_frames, 20 * len(BODY_CAPSULES), 3) == nrm.shape
    assert ids.shape == (pts.shape[1],) and set(ids) == set(range(len(SURFACE_BONES)))
    caps = capsules(motion)
    np.testing.assert_allclose(_own_distance(caps, pts, ids), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=-1), 1.0, atol=1e-12)
    # The normal is the gradient of the capsule's distance: a step eps along it adds eps (outward).
    eps = 1e-4
    np.testing.assert_allclose(_own_distance(caps, pts + eps * nrm, ids), eps, atol=1e-8)
    np.testing.assert_allclose(_own_distance(caps, pts - eps * nrm, ids), -eps, atol=1e-8)


def test_single_frame_and_translation(motion):
    pts, nrm, ids = body_surface_points(motion, 5, 8)
    assert pts.shape == (8 * len(BODY_CAPSULES), 3)
    shifted = motion.transformed(translation=(1.0, -2.0, 0.5))
    pts2, nrm2, _ = body_surface_points(shifted, 5, 8)
    np.testing.assert_allclose(pts2, pts + [1.0, -2.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(nrm2, nrm, atol=1e-12)


def test_signed_distance_known_answer():
    # A thigh capsule: hip (0, 0.1, 0.9), knee (0, 0.1, 0.5), radius 0.075. The point 0.2 m in
    # front of its middle, (0.2, 0.1, 0.7), is 0.2 - 0.075 = 0.125 m away; on the axis: -0.075;
    # 0.1 m above the hip end: 0.1 - 0.075 = 0.025. Frame 2 moves capsule and points by +1 m in x.
    start = np.array([[[0.0, 0.1, 0.9]], [[1.0, 0.1, 0.9]]])
    end = np.array([[[0.0, 0.1, 0.5]], [[1.0, 0.1, 0.5]]])
    caps = Capsules(("left_thigh",), start, end, np.array([0.075]))
    pts = np.array([[0.2, 0.1, 0.7], [0.0, 0.1, 0.7], [0.0, 0.1, 1.0]])
    d = caps.signed_distance(np.stack([pts, pts + [1.0, 0, 0]]))
    np.testing.assert_allclose(d, [[0.125, -0.075, 0.025]] * 2, atol=1e-12)
    np.testing.assert_allclose(caps.lowest_z(), [[0.425], [0.425]])


def test_standing_person_touches_the_floor(motion):
    caps = capsules(motion.slice(0, 10))  # standing still before the jump
    assert caps.lowest_z().min() == pytest.approx(0.0, abs=5e-3)
    assert 1.6 < standing_height(motion.slice(0, 10)) < 1.85


def test_errors(motion):
    with pytest.raises(InvalidConfig, match="points_per_bone"):
        body_surface_points(motion, None, 0)
    partial = HumanMotion(motion.joint_names, motion.positions, motion.fps, {"pelvis": "pelvis"})
    with pytest.raises(NameNotFound, match="body part"):
        capsules(partial)
