"""Authored motions: contacts held, no box penetration, rigid bones, ballistic flight, apex."""

from __future__ import annotations

import numpy as np
import pytest

from meshmimic_envs.errors import InvalidConfig, NameNotFound
from meshmimic_envs.human.motion import BODY_PARTS
from meshmimic_envs.human.surface import SURFACE_BONES, body_surface_points, capsules
from meshmimic_envs.motions.ik import two_bone_ik
from meshmimic_envs.motions.jump import author_jump_onto_box
from meshmimic_envs.motions.plan import EFFECTORS, GRAVITY, ContactPlan
from meshmimic_envs.motions.skeleton import ANKLE_HEIGHT, HAND_RADIUS
from meshmimic_envs.motions.vault import author_safety_vault
from meshmimic_envs.scenes.recipes import AUTHORED_SOURCES, SCENES, AuthoredJump, AuthoredVault
from meshmimic_envs.scenes.sources import author

# The authored motions, as the scene recipes give them (the recipes hold their parameters), plus
# the default-skeleton jump onto JCD1's 0.2 m box (the JCD1 scene authors its own jump on the
# captured subject's skeleton, tests/test_jcd1_splice.py).
AUTHORED = {n: r.motion for n, r in SCENES.items() if isinstance(r.motion, AUTHORED_SOURCES)}
AUTHORED["JCD1_jump"] = AuthoredJump(box_height=0.2)

BONES = [
    ("pelvis", "spine"),
    ("spine", "head"),
    ("spine", "left_shoulder"),
    ("pelvis", "left_hip"),
] + [
    (f"{s}_{a}", f"{s}_{b}")
    for s in ("left", "right")
    for a, b in (
        ("hip", "knee"),
        ("knee", "ankle"),
        ("ankle", "toe"),
        ("shoulder", "elbow"),
        ("elbow", "hand"),
    )
]


def test_authored_scenes_are_the_known_ones():
    assert sorted(AUTHORED) == ["JB1", "JCD1_jump", "SV1", "SV2"]
    assert AUTHORED["SV2"] == AuthoredVault(
        box_height=0.6, hand="right", approach_speed=2.8, box_depth=0.3
    )


@pytest.fixture(scope="module", params=sorted(AUTHORED))
def authored(request):
    return request.param, author(AUTHORED[request.param])


def test_format(authored):
    name, (m, plan) = authored
    assert m.fps == 120.0 and m.joint_names == BODY_PARTS
    assert m.parts == {p: p for p in BODY_PARTS}
    assert m.source.startswith("authored, not captured")
    pelvis = m.part("pelvis")
    assert np.linalg.norm(pelvis[0, :2]) < 0.1  # starts near the origin
    assert pelvis[-1, 0] > pelvis[0, 0] + 0.5  # moves along +x
    assert np.all(m.part("head")[:, 2] > pelvis[:, 2])  # z up
    again = ContactPlan.from_json(plan.to_json())
    assert again == plan
    np.testing.assert_array_equal(
        again.contact_mask(np.arange(10) * 0.3), plan.contact_mask(np.arange(10) * 0.3)
    )


def test_bone_lengths_constant(authored):
    _, (m, _) = authored
    for a, b in BONES:
        length = np.linalg.norm(m.part(a) - m.part(b), axis=1)
        assert np.ptp(length) < 1e-3, (a, b, np.ptp(length))


def test_contacts_held(authored):
    """In each contact the foot's lowest proxy point is on its surface within 1 cm, the foot does
    not slide, and a hand's wrist rests HAND_RADIUS above its contact point."""
    _, (m, plan) = authored
    times = np.arange(m.num_frames) / m.fps
    caps = capsules(m)
    low = caps.lowest_z()
    shown = [c for c in plan.contacts if c.end >= times[0] and c.start <= times[-1]]
    # only the vault's run-up strides before its first frame are not in the motion
    assert all(c.end < 0 and c.effector.endswith("foot") for c in plan.contacts if c not in shown)
    assert {c.effector for c in shown} == {c.effector for c in plan.contacts}
    for c in shown:
        sel = (times >= c.start) & (times <= c.end)
        assert sel.sum() >= 2, c
        if c.effector.endswith("foot"):
            side = c.effector.split("_")[0]
            foot_low = low[sel, SURFACE_BONES.index(f"{side}_foot")]
            np.testing.assert_allclose(foot_low, c.position[2], atol=0.01)
            toe = m.part(f"{side}_toe")[sel]
            assert np.ptp(toe, axis=0).max() < 1e-6  # the toe joint is pinned (heel rises about it)
            if not c.heel_rise:
                ankle = m.part(f"{side}_ankle")[sel]
                np.testing.assert_allclose(ankle[:, 2], c.position[2] + ANKLE_HEIGHT, atol=1e-6)
        else:
            wrist = m.part(c.effector)[sel]
            target = np.broadcast_to(np.array(c.position) + [0, 0, HAND_RADIUS], wrist.shape)
            np.testing.assert_allclose(wrist, target, atol=2e-3)


def test_no_box_penetration(authored):
    """No proxy point lies inside a box, except hands (and the supporting forearm) touching the top
    and feet standing on it (which the contact test holds to the top within 1 cm)."""
    _, (m, plan) = authored
    pts, _, ids = body_surface_points(m, None, 24)
    times = np.arange(m.num_frames) / m.fps
    mask = plan.contact_mask(times)
    for box in plan.boxes:
        lo, hi = np.asarray(box.min_corner), np.asarray(box.max_corner)
        depth = np.min(np.minimum(pts - lo, hi - pts), axis=-1)  # > 0 inside
        for k, eff in enumerate(EFFECTORS):
            bones = [SURFACE_BONES.index(eff)]
            if eff.endswith("hand"):
                bones.append(SURFACE_BONES.index(eff.replace("hand", "forearm")))
                near = mask[:, k] | plan.contact_mask(times + 0.15)[:, k]
                near |= plan.contact_mask(times - 0.15)[:, k]
            else:
                near = mask[:, k]
            depth[near[:, None] & np.isin(ids, bones)[None]] = -1.0
        assert depth.max() < 2e-3, (
            f"{SURFACE_BONES[ids[np.argmax(depth.max(0))]]} {depth.max():.4f} m"
        )
        # the feet never enter the box volume below its top
        feet = np.isin(ids, [SURFACE_BONES.index("left_foot"), SURFACE_BONES.index("right_foot")])
        below_top = pts[..., 2] < box.top - 0.01
        inside = np.all((pts > lo) & (pts < hi), axis=-1)
        assert not np.any(inside & below_top & feet[None])


def test_ballistic_flight(authored):
    """Pelvis z'' = -g (central differences) inside every flight; constant horizontal speed."""
    _, (m, plan) = authored
    dt = 1.0 / m.fps
    pelvis = m.part("pelvis")
    times = np.arange(m.num_frames) * dt
    assert plan.flights
    for t0, t1 in plan.flights:
        idx = np.nonzero((times > t0 + dt) & (times < t1 - dt))[0]
        assert len(idx) >= 3
        acc = (pelvis[idx + 1] - 2 * pelvis[idx] + pelvis[idx - 1]) / dt**2
        np.testing.assert_allclose(acc[:, 2], -GRAVITY, atol=1e-6)
        np.testing.assert_allclose(acc[:, :2], 0.0, atol=1e-6)
        assert not plan.contact_mask(times[idx]).any()


@pytest.mark.parametrize("height", [0.2, 0.4])
def test_jump_apex_clears_box(height):
    m, plan = author_jump_onto_box(box_height=height)
    box = plan.boxes[0]
    times = np.arange(m.num_frames) / m.fps
    t0, t1 = plan.flights[0]
    flight = (times >= t0) & (times <= t1)
    # Apex of the pelvis: takeoff 0.97 m, landing height + 0.08 m.
    assert m.part("pelvis")[flight, 2].max() == pytest.approx(height + 0.90 + 0.08, abs=1e-3)
    # Every foot point above the box footprint during the flight is above its top.
    pts, _, ids = body_surface_points(m, None, 24)
    feet = np.isin(ids, [SURFACE_BONES.index("left_foot"), SURFACE_BONES.index("right_foot")])
    fp = pts[flight][:, feet]
    over = (fp[..., 0] > box.min_corner[0]) & (fp[..., 0] < box.max_corner[0])
    assert np.all(fp[..., 2][over] > box.top - 1e-3)
    # The landing is on the box top, beyond its front face.
    land = [c for c in plan.contacts if c.start == t1]
    assert len(land) == 2 and all(c.position[2] == height for c in land)
    assert all(box.min_corner[0] + 0.15 < c.position[0] < box.max_corner[0] - 0.15 for c in land)


def test_vault_plan_and_mirror():
    left, plan_l = author_safety_vault(hand="left")
    right, plan_r = author_safety_vault(hand="right")
    assert [c.effector for c in plan_l.contacts if "hand" in c.effector] == ["left_hand"]
    assert [c.effector for c in plan_r.contacts if "hand" in c.effector] == ["right_hand"]
    np.testing.assert_allclose(right.part("right_hand"), left.part("left_hand") * [1, -1, 1])
    box = plan_l.boxes[0]
    hand = next(c for c in plan_l.contacts if c.effector == "left_hand")
    assert hand.position[2] == box.top and box.min_corner[0] < hand.position[0] < box.max_corner[0]
    # The pelvis passes over the box above its top; the landing is beyond it.
    pelvis = left.part("pelvis")
    over = (pelvis[:, 0] > box.min_corner[0]) & (pelvis[:, 0] < box.max_corner[0])
    assert pelvis[over, 2].min() > box.top + 0.3
    land = [c for c in plan_l.contacts if c.start == plan_l.flights[-1][1]]
    assert len(land) == 2 and all(c.position[0] > box.max_corner[0] + 0.2 for c in land)


def test_two_bone_ik_known_answer():
    # A 3-4-5 triangle: root at 0, target 5 m along x, pole +z; l1 = 3, l2 = 4:
    # a = (9 - 16 + 25) / 10 = 1.8, b = sqrt(9 - 3.24) = 2.4 -> mid (1.8, 0, 2.4).
    mid, end = two_bone_ik(
        np.zeros((1, 3)), np.array([[5.0, 0, 0]]), 3.0, 4.0, np.array([[0.0, 0, 1]])
    )
    np.testing.assert_allclose(mid[0], [1.8, 0, 2.4], atol=1e-4)
    np.testing.assert_allclose(end[0], [5.0, 0, 0], atol=1e-4)
    # Out of reach: the chain is straight and the bone lengths hold.
    mid, end = two_bone_ik(
        np.zeros((1, 3)), np.array([[10.0, 0, 0]]), 3.0, 4.0, np.array([[0.0, 0, 1]])
    )
    assert np.linalg.norm(mid[0]) == pytest.approx(3.0) and np.linalg.norm(
        end[0] - mid[0]
    ) == pytest.approx(4.0)


def test_bad_parameters():
    with pytest.raises(InvalidConfig, match="box_height"):
        author_jump_onto_box(box_height=1.5)
    with pytest.raises(NameNotFound, match="unknown hand 'both'.*left, right"):
        author_safety_vault(hand="both")
    with pytest.raises(NameNotFound, match="unknown hand 'both'.*left, right"):
        AuthoredVault(box_height=0.55, hand="both", approach_speed=2.5)
    with pytest.raises(InvalidConfig, match="unknown authored motion source.*AuthoredJump"):
        author(SCENES["CB1"].motion)
    with pytest.raises(InvalidConfig, match="not a contact plan JSON"):
        ContactPlan.from_json('{"name": "x"}')
