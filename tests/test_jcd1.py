"""JCD1 as built: a jump (flight) onto the 20 cm box, the climb onto the 60 cm box, a descent with
one supporting hand; the card says which seconds are authored, captured or edited."""

import json

import numpy as np
import pytest

from meshmimic_envs.scenes import datasets_root, load_scene

FPS = 50.0


@pytest.fixture(scope="module")
def scene():
    return load_scene("JCD1")


def _ankle_z(clip):
    idx = [clip.body_names.index(f"{s}_ankle_roll_link") for s in ("left", "right")]
    return clip.body_pos_w[:, idx, 2]  # (T, 2)


def _runs(mask):
    """(start, stop) index pairs of the True runs of a 1-D mask."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return list(zip(edges[::2], edges[1::2], strict=True))


def test_boxes_are_20_and_60_cm_where_the_capture_has_them(scene):
    from meshmimic_envs.assets import climb_box_files
    from meshmimic_envs.terrain import Terrain

    captured = Terrain.from_mesh_files(climb_box_files(1))
    tops = sorted(round(b.top_height, 6) for b in scene.terrain.boxes)
    assert tops == [0.2, 0.6]
    for built, cap in zip(scene.terrain.boxes, captured.boxes, strict=True):
        np.testing.assert_allclose(built.footprint(), cap.footprint(), atol=1e-9)  # not moved


def test_flight_phase_before_the_first_box_contact(scene):
    clip = scene.clip
    feet = clip.contacts[:, :2]
    z = _ankle_z(clip)
    on_box = feet & (z > 0.15)  # a foot in contact above the ground: on the 0.2 m box
    first = int(np.argmax(on_box.any(axis=1)))
    assert on_box[first].any() and first > 0
    airborne = ~clip.contacts[:first].any(axis=1)  # no foot and no hand touches anything
    runs = _runs(airborne)
    assert runs, "no flight before the first box contact"
    start, stop = runs[-1]
    assert stop == first  # the flight ends in the landing on the box
    assert (stop - start) / FPS >= 0.25  # about 0.35 s of ballistic flight
    assert np.all(feet[:start][-5:]) and np.all(z[:start][-5:] < 0.15)  # took off from the ground
    # the robot's feet rise by more than the box height between takeoff and landing
    assert z[start:stop].max(axis=0).min() > 0.2 + z[start - 1].max()


def test_exactly_one_hand_supports_the_descent(scene):
    clip = scene.clip
    z = _ankle_z(clip)
    feet = clip.contacts[:, :2]
    on_top = np.all(z > 0.5, axis=1) & np.all(feet, axis=1)  # standing on the 60 cm box
    first_top, last_top = np.flatnonzero(on_top)[[0, -1]]
    on_floor = np.all(z < 0.15, axis=1) & (np.arange(len(z)) > last_top)
    floor = int(np.argmax(on_floor))
    assert floor > last_top + 1.0 * FPS  # the descent takes a while (sitting, sliding down)
    left, right = clip.contacts[:, 2], clip.contacts[:, 3]
    assert left[last_top:floor].sum() / FPS >= 1.0  # the left hand supports the descent
    assert not right[first_top:].any()  # the right hand never touches once on top
    assert right[:first_top].sum() / FPS > 1.0  # (it does help in the climb up)


def test_human_contact_labels_have_one_hand_in_the_descent():
    """The retargeter's own labels of the edited human motion (retarget/contacts.py)."""
    from meshmimic_envs.retarget import RetargetCfg
    from meshmimic_envs.retarget.contacts import human_contact_labels
    from meshmimic_envs.retarget.mapping import height_ratio, human_keypoints, scale_keypoints
    from meshmimic_envs.retarget.retarget import to_solve_rate
    from meshmimic_envs.scenes.build import source_motion_and_terrain
    from meshmimic_envs.scenes.recipes import scene_recipe

    recipe = scene_recipe("JCD1")
    motion, terrain, report = source_motion_and_terrain(recipe)
    cfg = RetargetCfg(**{"solve_fps": FPS, **recipe.retarget})
    motion = to_solve_rate(motion, cfg.solve_fps)
    keypoints = scale_keypoints(
        human_keypoints(motion), height_ratio(motion, cfg.robot_height), "feet", terrain
    )
    labels = human_contact_labels(keypoints, FPS, terrain, cfg)
    edited = next(p for p in report["motion_edits"]["motion_parts"] if "arm edited" in p["origin"])
    lo, hi = (int(round(s * FPS)) for s in edited["seconds"])
    assert not labels[lo:hi, 3].any()  # right hand: never in contact while edited
    assert labels[lo:hi, 2].sum() / FPS >= 1.0  # left hand: the support
    assert labels[: int(5 * FPS), 3].any()  # the unedited climb up uses the right hand


def test_card_says_what_is_authored_captured_and_edited(scene):
    card = json.loads((datasets_root() / "JCD1" / "scene.json").read_text())
    parts = card["motion_parts"]
    assert [p["origin"] for p in parts] == [
        "authored, not captured",
        "cross-fade",
        "captured",
        "captured, right arm edited",
        "captured",
    ]
    bounds = [p["seconds"] for p in parts]
    # the human motion's end, at 120 Hz, is within one clip frame of the 50 Hz clip's
    assert bounds[0][0] == 0.0
    assert bounds[-1][1] == pytest.approx(card["clip"]["duration_s"], abs=1 / FPS)
    assert all(a[1] == b[0] for a, b in zip(bounds, bounds[1:], strict=False))
    assert "authored, not captured" in card["source"] and "CC0-1.0" in card["licence"]
    assert "Apache-2.0" in card["licence"] and "right" in card["notes"]
    edits = card["build_report"]["motion_edits"]
    assert edits["prepend_jump"]["max_foot_speed_in_blend"] < 0.1  # feet stay put in the blend
    assert edits["prepend_jump"]["max_foot_penetration"] == 0.0
    assert edits["free_arm"]["min_clearance_m"] > 0.1


# The rebuild of JCD1, byte for byte: tests/test_rebuild.py (-m slow).
