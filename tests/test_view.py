"""``meshmimic view``: the playback data (clip, rollouts, contact labels, human motion) and the
browser view itself, opened in a real headless Chromium (SwiftShader WebGL) and judged from the
pixels of its screenshots."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.scenes import load_scene
from meshmimic_envs.view.playback import scene_playback

REPO = Path(__file__).resolve().parents[1]
WALK1_BUNDLE = REPO / "assets" / "policies" / "walk1-nostateest"
SHOTS = (
    Path(os.environ.get("MESHMIMIC_VIEW_SHOTS", ""))
    if os.environ.get("MESHMIMIC_VIEW_SHOTS")
    else None
)


@pytest.fixture(scope="module")
def cb2():
    return load_scene("CB2")


# -- the data the viewer draws ---------------------------------------------------------------


def test_scene_playback_poses_the_clip_and_its_contacts(cb2):
    from meshmimic_envs.clips import qpos_from_clip

    pb = scene_playback(cb2, starts=[0, 100], spacing=1.5)
    q = qpos_from_clip(cb2.clip)
    assert pb.qpos.shape == (2, cb2.clip.num_frames, pb.model.nq)
    np.testing.assert_array_equal(pb.qpos[1, 0], q[100])  # robot 1 starts at clip frame 100
    np.testing.assert_array_equal(pb.qpos[1, -1], q[-1])  # and holds the clip's last frame
    assert list(pb.length) == [cb2.clip.num_frames, cb2.clip.num_frames - 100]
    np.testing.assert_allclose(pb.offsets[:, 1], [0.0, 1.5])
    # contact labels follow each robot's clip frame
    np.testing.assert_array_equal(pb.contact_state(7)[1], cb2.clip.contacts[107])
    # the pelvis drawn is the clip's pelvis
    xpos, _ = pb.body_poses()
    pelvis = cb2.clip.body_index("pelvis")
    np.testing.assert_allclose(xpos[0, 50, 1], cb2.clip.body_pos_w[50, pelvis], atol=1e-9)


def test_bad_start_frames_name_the_valid_range(cb2):
    with pytest.raises(InvalidConfig, match=r"outside the clip's frames 0\.\.225"):
        scene_playback(cb2, starts=[0, 400])


def test_human_motion_is_resampled_to_the_clip_frames(cb2):
    from meshmimic_envs.view.playback import human_track

    h = human_track(cb2, cb2.clip.num_frames, cb2.clip.fps)
    assert h.positions.shape == (cb2.clip.num_frames, len(h.parts), 3)
    assert {"pelvis", "head", "left_toe"} <= set(h.parts) and len(h.bones) >= 14
    # the climber's pelvis rises onto the box (the human's own 47 cm box, before augmentation)
    pelvis = h.parts.index("pelvis")
    assert h.positions[-1, pelvis, 2] - h.positions[0, pelvis, 2] > 0.3


def test_robots_stand_clear_of_each_others_terrain(cb2):
    from meshmimic_envs.view.playback import lateral_axis, terrain_width

    pb = scene_playback(cb2, starts=[0, 100, 200])
    axis = lateral_axis(cb2.clip)  # CB2 climbs along x: the robots stand side by side along y
    assert axis == 1
    width = terrain_width(pb.model, axis)
    assert 0.3 < width < 5.0
    np.testing.assert_allclose(np.diff(pb.offsets[:, axis]), max(1.2, round(width + 0.5, 2)))
    assert not pb.offsets[:, 1 - axis].any()


def test_rollout_of_the_walk1_bundle_records_rewards_and_ghost():
    from meshmimic_envs.view.rollout import load_policy_source, rollout_playback

    bundle = load_policy_source(WALK1_BUNDLE)
    pb = rollout_playback(bundle, starts=[50, 150], seconds=0.4)  # both in one batched env
    assert pb.num_robots == 2 and pb.num_frames == 21  # 20 steps at 50 Hz after the start state
    assert list(pb.ref_frame[:, 0]) == [50, 150] and list(pb.ref_frame[:, -1]) == [70, 170]
    assert pb.terminated == [None, None]  # the trained policy walks
    # the ghost is the reference: the robot starts in it and stays within 20 cm of it
    np.testing.assert_allclose(pb.ghost_qpos[0, 0], pb.qpos[0, 0], atol=1e-6)
    assert np.abs(pb.qpos[:, :, :3] - pb.ghost_qpos[:, :, :3]).max() < 0.2
    assert len(pb.rewards) >= 5, sorted(pb.rewards)
    r = np.stack(list(pb.rewards.values()))
    assert np.isnan(r[:, :, 0]).all() and np.isfinite(r[:, :, 1:]).all()


def test_batched_rollouts_end_each_robot_on_its_own(tmp_path):
    """Robots of one batch that end at different steps: each is recorded up to its own end and
    the ones still running go on (robot 1 runs out of clip after 20 steps, robot 0 does not)."""
    from meshmimic_envs.view.rollout import load_policy_source, rollout_playback

    bundle = load_policy_source(WALK1_BUNDLE)
    last = load_scene("Walk1").clip.num_frames - 1
    pb = rollout_playback(bundle, starts=[300, last - 20], seconds=0.8)
    assert list(pb.length) == [41, 21] and pb.num_frames == 41
    assert pb.ref_frame[1, 20] == last and (pb.ref_frame[1, 20:] == last).all()  # held
    np.testing.assert_array_equal(
        pb.qpos[1, 21:], np.broadcast_to(pb.qpos[1, 20], (20, pb.model.nq))
    )
    r = np.stack(list(pb.rewards.values()))  # (terms, N, T)
    assert np.isfinite(r[:, 0, 1:]).all() and np.isnan(r[:, 1, 21:]).all()


def test_policy_that_is_neither_bundle_nor_run_is_refused(tmp_path):
    from meshmimic_envs.view.rollout import load_policy_source

    with pytest.raises(InvalidConfig, match="not a policy bundle"):
        load_policy_source(tmp_path)


# -- what the browser is sent: decimated meshes, a cached payload ---------------------------


def test_lite_faces_share_the_budget():
    from meshmimic_envs.view.lite import LITE_MIN_FACES, lite_faces

    got = lite_faces({"torso": 40_000, "hand": 8_000, "wrist": 1_000, "tiny": 100}, budget=4_910)
    # scale 0.1: the torso 4,000, the hand 800; the wrist floored, the tiny mesh kept whole
    assert got == {"torso": 4_000, "hand": 800, "wrist": LITE_MIN_FACES, "tiny": 100}
    assert lite_faces({"a": 500}, budget=10_000) == {"a": 500}  # never more than it has


def test_decimated_meshes_keep_their_bounding_boxes():
    """Every G1 visual mesh decimated for the viewer keeps its extent (each side of its bounding
    box within 12 % of its largest extent and 2 cm), and all of them hold about a tenth of
    mjlab's 393,270 triangles."""
    import trimesh

    from meshmimic_envs.robots.g1 import g1_spec
    from meshmimic_envs.view.lite import LITE_BUDGET, lite_mesh_folder

    folder, sources = lite_mesh_folder(g1_spec())
    faces, worst = 0, []
    for src in sources:
        full = trimesh.load(src, force="mesh")
        lite = trimesh.load(folder / (src.stem + ".stl"), force="mesh")
        assert len(lite.faces) <= len(full.faces)
        faces += len(lite.faces)
        moved = float(np.abs(full.bounds - lite.bounds).max())
        worst.append((moved / full.extents.max(), moved, src.stem))
        assert moved <= min(0.12 * full.extents.max(), 0.02), (src.stem, moved, full.extents)
    assert LITE_BUDGET <= faces <= 45_000, faces  # one mesh (pelvis contour) stops at 8,906
    assert max(worst)[0] > 0.0  # decimated, not copied


def test_scene_payload_is_reused_and_invalidated(cb2, tmp_path, monkeypatch):
    """The converted geometry is written once under MESHMIMIC_CACHE, read back for the same
    world, rebuilt for a changed one (a new key) and for a damaged file; it holds every visual
    triangle of the G1 and none of its hidden collision geoms."""
    pytest.importorskip("mjviser")
    from meshmimic_envs.view.app import recolour
    from meshmimic_envs.view.scene import payload_path, scene_payload

    model = scene_playback(cb2).model  # the decimated meshes from the usual cache
    recolour(model)
    monkeypatch.setenv("MESHMIMIC_CACHE", str(tmp_path))
    first = scene_payload(model)
    assert not first.from_cache
    assert payload_path(first.key).is_file() and payload_path(first.key).parent == tmp_path / "view"
    again = scene_payload(model)
    assert again.from_cache and again.key == first.key
    assert [g.glb for g in again.bodies] == [g.glb for g in first.bodies]
    assert [g.name for g in again.fixed] == [g.name for g in first.fixed]
    np.testing.assert_array_equal(again.bodies[3].vertices, first.bodies[3].vertices)
    # every visual triangle of the robot, no collision capsule (group 3)
    drawn = sum(len(g.faces) * len(g.body_ids) for g in first.bodies)
    assert drawn == int(model.mesh_facenum.sum())
    assert all(g.group_id < 3 for g in first.bodies + first.fixed)
    assert len(first.fixed) >= 1  # CB2's box

    model.geom_rgba[int(np.flatnonzero(model.geom_bodyid == 0)[-1])] = (0.1, 0.9, 0.1, 1.0)
    changed = scene_payload(model)
    assert changed.key != first.key and not changed.from_cache
    assert len(list((tmp_path / "view").glob("scene-*.npz"))) == 2

    payload_path(changed.key).write_bytes(b"not an npz")
    assert not scene_payload(model).from_cache  # rebuilt
    assert scene_payload(model).from_cache


def test_view_app_reads_its_scene_from_the_cache(cb2, tmp_path, monkeypatch):
    """Two viewers of one scene: the second reads the geometry the first converted; what is
    not needed for the first frame (contact labels) is sent only when deferred."""
    pytest.importorskip("mjviser")
    from meshmimic_envs.view.app import ViewApp

    playbacks = [scene_playback(cb2), scene_playback(cb2)]
    monkeypatch.setenv("MESHMIMIC_CACHE", str(tmp_path))
    for k, pb in enumerate(playbacks):
        app = ViewApp(pb, port=0, playing=False)
        try:
            assert app.scene.payload.from_cache == (k == 1)
            assert {g.group_id for g in app.scene._mesh_groups} == {2}  # no collision geoms
            assert not app.overlays._contacts  # no client has shown the scene yet
            app.add_deferred()
            assert len(app.overlays._contacts) == len(cb2.clip.contact_names)
        finally:
            app.close()


def _checkbox(app, label: str):
    handles = app.server.gui._gui_input_handle_from_uuid.values()
    return next(h for h in handles if getattr(h, "label", None) == label)


def test_collision_groups_are_drawn_when_their_checkbox_is_ticked(cb2, tmp_path, monkeypatch):
    """Geom group 3 (the G1's collision capsules) is not sent at the start; ticking "G3" in the
    Groups tab converts and sends it, posed like the robot's bodies."""
    pytest.importorskip("mjviser")
    from meshmimic_envs.view.app import ViewApp

    monkeypatch.setenv("MESHMIMIC_CACHE", str(tmp_path))
    pb = scene_playback(cb2)
    app = ViewApp(pb, port=0, playing=False)
    try:
        app.add_deferred()  # the Groups tab
        assert not [mg for mg in app.scene._mesh_groups if mg.group_id == 3]
        _checkbox(app, "G3").value = True
        late = [mg for mg in app.scene._mesh_groups if mg.group_id == 3]
        capsules = int((pb.model.geom_group == 3).sum())
        assert capsules > 20 and late, "no collision geoms drawn after ticking G3"
        assert all(mg.handle.visible for mg in late)
        assert (
            sum(len(mg.body_ids) for mg in late)
            >= len({int(b) for b in pb.model.geom_bodyid[pb.model.geom_group == 3]}) - 1
        )  # identical bodies may share a batched mesh
        pelvis = next(mg for mg in late if 1 in mg.body_ids)
        # placed at the shown frame's pelvis (mjviser's tracking offset applied to both)
        robot = next(mg for mg in app.scene._mesh_groups if mg.group_id == 2 and 1 in mg.body_ids)
        k, j = list(pelvis.body_ids).index(1), list(robot.body_ids).index(1)
        np.testing.assert_allclose(
            pelvis.handle.batched_positions[k], robot.handle.batched_positions[j], atol=1e-6
        )
        _checkbox(app, "G3").value = False
        assert not any(mg.handle.visible for mg in late)
    finally:
        app.close()


def test_frame_poses_are_one_message_a_mesh_group_and_equal_mjvisers(cb2, tmp_path, monkeypatch):
    """A played frame sends each visible robot mesh group's poses in one scene message (mjviser's
    path sends two), nothing when the frame shown does not change, and the same poses as
    mjviser's ``update_from_arrays`` (float32), with one tracked robot and with two robots."""
    pytest.importorskip("mjviser")
    from viser import _messages

    from meshmimic_envs.view.app import ViewApp

    monkeypatch.setenv("MESHMIMIC_CACHE", str(tmp_path))
    for starts in ((0,), (0, 100)):
        app = ViewApp(scene_playback(cb2, starts=starts), port=0, playing=False)
        try:
            api, sent = app.server.scene, []
            queue = api._queue_scene_message

            def record(message, queue=queue, sent=sent):
                sent.append(message)
                return queue(message)

            api._queue_scene_message = record
            groups = {mg.handle.name: mg for mg in app.scene._mesh_groups}
            assert len(groups) > 10
            last = app.playback.num_frames - 1
            for frame in (0, 37, 38, last // 2, last):
                poses = {}
                for fast in (False, True):
                    app.fast_poses = fast
                    app.set_frame(0 if frame else 1)  # from another frame: everything moves
                    sent.clear()
                    app.set_frame(frame)
                    moved = [
                        m
                        for m in sent
                        if isinstance(m, _messages.SceneNodeUpdateMessage) and m.name in groups
                    ]
                    if fast:  # at most one message a group, what changed of both arrays in it
                        assert len(moved) == len({m.name for m in moved}) <= len(groups)
                        assert len(moved) >= len(groups) // 2
                        assert sum(len(m.updates) == 2 for m in moved) >= len(moved) // 2
                    poses[fast] = {
                        n: (mg.handle.batched_positions.copy(), mg.handle.batched_wxyzs.copy())
                        for n, mg in groups.items()
                    }
                for n in groups:
                    np.testing.assert_allclose(poses[True][n][0], poses[False][n][0], atol=1e-5)
                    np.testing.assert_allclose(poses[True][n][1], poses[False][n][1], atol=1e-6)
                sent.clear()
                app.set_frame(frame)  # the same frame again: no pose message
                assert not [m for m in sent if getattr(m, "name", None) in groups]
        finally:
            app.close()


def test_playing_sends_no_faster_than_the_page_draws_and_keeps_the_clock(
    cb2, tmp_path, monkeypatch
):
    """A playing timeline sends a frame's poses only once the page has reported drawing the
    batch sent ``PACE_AHEAD`` sends before (else every ``PACE_WAIT_S``), while its clock still
    advances at the clip's rate (frames are skipped); pausing shows the frame reached."""
    pytest.importorskip("mjviser")
    from viser import _messages

    from meshmimic_envs.view.app import PACE_AHEAD, PACE_WAIT_S, ViewApp

    monkeypatch.setenv("MESHMIMIC_CACHE", str(tmp_path))
    app = ViewApp(scene_playback(cb2), port=0, playing=False)
    try:
        fps = app.playback.fps
        for reports in (0, 8):  # a page that never reports, one that draws 8 frames a second
            app.loop = False
            app.set_frame(0)
            s0, t0 = app.sends, time.perf_counter()
            app.play(1.0)
            for _ in range(reports):
                time.sleep(1.0 / max(reports, 1))
                app._drawn.value = app.drawn() + 1  # what the page's report sets
            time.sleep(1.0 if not reports else 0.0)
            sends, elapsed, frame = app.sends - s0, time.perf_counter() - t0, app.frame
            app.pause()
            # the clock: the clip's rate, whatever was sent (a timeline thread starved of CPU
            # catches up at its next step)
            assert frame >= 0.5 * fps * elapsed - 5, (frame, elapsed)
            assert frame <= fps * elapsed + 2
            # the sends: one a report, PACE_AHEAD ahead, or one a PACE_WAIT_S without reports
            bound = reports + PACE_AHEAD + 1 + (0 if reports else elapsed / PACE_WAIT_S)
            assert 1 <= sends <= bound, (sends, bound, reports)
            assert sends < 0.5 * fps * elapsed  # an unpaced timeline sends at every step
        # paused: the frame reached is on the page (showing it again sends no pose)
        api, sent = app.server.scene, []
        queue = api._queue_scene_message
        api._queue_scene_message = lambda m: (sent.append(m), queue(m))[1]
        app.set_frame(app.frame)
        groups = {mg.handle.name for mg in app.scene._mesh_groups}
        assert not [
            m for m in sent if isinstance(m, _messages.SceneNodeUpdateMessage) and m.name in groups
        ]
    finally:
        app.close()


def test_joint_limits_without_compiling_equal_the_compiled_model():
    from meshmimic_envs.robots import g1

    np.testing.assert_array_equal(g1.joint_limits(), g1.joint_limits(g1.g1_model(actuators=False)))


# -- the first frame from the cache, before the world is built -------------------------------


def test_first_frame_is_recorded_shown_and_taken_over(cb2, tmp_path, monkeypatch):
    """A built view records its first frame; a later start shows it with viser alone (the same
    nodes at the same poses) and the full view takes those handles over instead of sending the
    geometry again; a first frame naming another payload is removed, not taken over."""
    pytest.importorskip("mjviser")
    from meshmimic_envs.view.app import ViewApp, start_server
    from meshmimic_envs.view.first import first_key, first_path, load_first, show

    monkeypatch.setenv("MESHMIMIC_CACHE", str(tmp_path))
    key = first_key(cb2.folder, [0, 100], None)
    assert key != first_key(cb2.folder, [0], None) != first_key(cb2.folder, [0], 2.0)
    assert load_first(key) is None
    app = ViewApp(scene_playback(cb2, starts=[0, 100]), port=0, playing=False, first_key=key)
    try:
        full = {mg.handle.name: mg.handle for mg in app.scene._mesh_groups}
        full_fixed = {h.name for h in app.scene._fixed_geom_handles.values()}
    finally:
        app.close()
    assert first_path(key).is_file()
    first = load_first(key)
    assert set(first.batched) == set(full) and set(full_fixed) <= set(first.fixed)
    assert len(first.copies) == 1 and first.copy_mesh is not None  # robot 1's terrain copy
    name = next(iter(full))
    np.testing.assert_allclose(first.batched[name][0], full[name].batched_positions)

    for stale in (False, True):
        server = start_server(port=0)
        shown = show(server, load_first(key))
        if stale:  # as if the world's payload had changed since the first frame was recorded
            shown.first.payload_key = "0" * 24
        assert set(first.batched) <= set(shown.handles)
        app = ViewApp(scene_playback(cb2, starts=[0, 100]), server=server, shown=shown)
        try:
            adopted = [
                mg.handle is shown.handles.get(mg.handle.name) for mg in app.scene._mesh_groups
            ]
            assert all(adopted) if not stale else not any(adopted)
            assert app.panel is shown.panel and shown.attached
            app.set_frame(120)  # the panel answers the app
            assert app.panel._timeline.value == 120
        finally:
            app.close()


def test_first_frame_needs_no_world_libraries(cb2, tmp_path):
    """The cached first frame goes out before trimesh, scipy, mjviser, torch or a MuJoCo compile
    are loaded (the seconds of the world's build come after it)."""
    pytest.importorskip("mjviser")
    from meshmimic_envs.view.app import ViewApp
    from meshmimic_envs.view.first import first_key

    pb = scene_playback(cb2)  # the decimated meshes from the usual cache
    os.environ["MESHMIMIC_CACHE"] = str(tmp_path)
    try:
        ViewApp(pb, port=0, playing=False, first_key=first_key(cb2.folder, [0], None)).close()
    finally:
        del os.environ["MESHMIMIC_CACHE"]
    probe = """
import sys
from meshmimic_envs.view.app import start_server
from meshmimic_envs.view.first import first_key, load_first, show
from meshmimic_envs.scenes.scene import scene_folder
server = start_server(port=0)
first = load_first(first_key(scene_folder("CB2"), [0], None))
assert first is not None, "no cached first frame"
show(server, first)
server.stop()
heavy = sorted({m.split(".")[0] for m in sys.modules} & {"trimesh", "scipy", "mjviser", "torch"})
print("HEAVY", heavy)
"""
    env = {**os.environ, "MESHMIMIC_CACHE": str(tmp_path), "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, "-c", probe], env=env, check=True, capture_output=True, text=True
    ).stdout
    assert "HEAVY []" in out, out


# -- the browser view ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def chromium():
    """Debian's chromium, installed here when missing (the test's own setup)."""
    pytest.importorskip("viser")
    pytest.importorskip("mjviser")
    from meshmimic_envs.view.browser import BrowserUnavailable, find_chromium

    try:
        return find_chromium()
    except BrowserUnavailable:
        if shutil.which("apt-get") is None or os.geteuid() != 0:
            pytest.skip("no chromium and no apt-get to install it")
        subprocess.run(["apt-get", "update", "-qq"], check=False, capture_output=True)
        subprocess.run(
            ["apt-get", "install", "-y", "-qq", "chromium"], check=False, capture_output=True
        )
        try:
            return find_chromium()
        except BrowserUnavailable as exc:
            pytest.skip(str(exc))


def _masks(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(robot, terrain) pixels of the 3D view: steel-blue robot, sand terrain, outside the
    control panel (right), the software-WebGL notice (top left) and the axes gizmo."""
    img = image.astype(int)
    h, w, _ = img.shape
    view = np.zeros((h, w), dtype=bool)
    view[:, : w - 360] = True
    view[:170, :330] = False
    view[h - 90 :, :90] = False
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    robot = (b > r + 40) & (b > g + 10) & view
    terrain = (r > b + 40) & (g > b + 15) & (r > 120) & view
    return robot, terrain


WAIT_S = 420.0
"""How long a browser test waits for a picture: a software WebGL on 2 cores loaded with 25 jobs took
up to 160 s for the first frame (docs/benchmarks.md, "Viewer"); a wait, not a speed check."""


def _wait_for(browser, check, timeout: float, name: str):
    end = time.monotonic() + timeout
    while True:
        image = browser.screenshot()
        if check(image) or time.monotonic() > end:
            if SHOTS is not None:
                SHOTS.mkdir(parents=True, exist_ok=True)
                from PIL import Image

                Image.fromarray(image).save(SHOTS / f"{name}.png")
            return image
        time.sleep(0.5)


def _drawn(image) -> bool:
    robot, terrain = _masks(image)
    return robot.sum() > 300 and terrain.sum() > 300


def _settled(browser, app, check, name: str) -> np.ndarray:
    """A screenshot that passes ``check`` once the page has everything (the deferred elements
    sent) and stopped changing (two screenshots in a row differ in under 0.2 % of their pixels:
    no camera still moving, no mesh still loading), within :data:`WAIT_S`."""
    end = time.monotonic() + WAIT_S
    while not app._deferred.is_set() and time.monotonic() < end:
        time.sleep(0.1)
    last = None
    while True:
        image = _wait_for(browser, check, max(end - time.monotonic(), 0.0), name)
        if last is not None and _changed(image, last) < 0.002 and check(image):
            return image
        if time.monotonic() > end:
            return image
        last = image
        time.sleep(0.3)


def _changed(image: np.ndarray, other: np.ndarray) -> float:
    """The fraction of pixels that changed clearly (by more than 40 in a channel)."""
    return float((np.abs(image.astype(int) - other).max(-1) > 40).mean())


def test_browser_view_draws_robot_and_terrain_and_scrubs(cb2, chromium):
    """The viewer in headless Chromium: the robot and the boxes are on screen (not a blank
    canvas), and dragging the page's frame slider to another frame changes the picture."""
    from meshmimic_envs.view.app import ViewApp
    from meshmimic_envs.view.browser import HeadlessBrowser

    app = ViewApp(scene_playback(cb2), port=0, playing=False)
    try:
        with HeadlessBrowser(app.url, width=900, height=600) as browser:
            assert app.wait_for_client(WAIT_S)
            first = _settled(browser, app, _drawn, "view_frame0")
            robot, terrain = _masks(first)
            assert robot.sum() > 300, f"robot not drawn: {robot.sum()} steel-blue pixels"
            assert terrain.sum() > 300, f"terrain not drawn: {terrain.sum()} sand pixels"
            assert browser.evaluate("document.querySelectorAll('canvas').length") >= 1

            # scrub on the page: a click at 2/3 of the "Frame" slider's track
            box = browser.evaluate(_SLIDER_BOX)
            assert box, "no frame slider on the page"
            x, y = box["x"] + box["width"] * 2 / 3, box["y"] + box["height"] / 2
            for kind in ("mousePressed", "mouseReleased"):
                browser.call(
                    "Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1
                )
            end = time.monotonic() + WAIT_S
            while app.frame == 0 and time.monotonic() < end:
                time.sleep(0.1)
            assert 100 < app.frame < 200, f"the slider click set frame {app.frame}"

            second = _wait_for(
                browser, lambda im: _drawn(im) and _changed(im, first) > 0.01, WAIT_S, "view_2"
            )
            fraction = _changed(second, first)
            assert fraction > 0.01, f"scrubbing changed {fraction:.2%} of the pixels"
            assert _drawn(second)
    finally:
        app.close()


def _robot_blobs(image: np.ndarray, min_pixels: int = 150) -> int:
    """Separate steel-blue figures in the 3D view (limbs joined by a small dilation)."""
    from scipy import ndimage

    robot, _ = _masks(image)
    labels, n = ndimage.label(ndimage.binary_dilation(robot, iterations=3))
    sizes = ndimage.sum(robot, labels, index=np.arange(1, n + 1))
    return int((sizes >= min_pixels).sum())


def test_browser_view_shows_several_robots_and_their_reward_plots(cb2, chromium):
    """Three robots from start frames 0, 100 and 200 side by side, all on screen at once (three
    separate steel-blue figures in one screenshot), and one reward plot per robot, the third
    marking the frame where its episode terminated."""
    from meshmimic_envs.view.app import ViewApp
    from meshmimic_envs.view.browser import HeadlessBrowser

    pb = scene_playback(cb2, starts=[0, 100, 200])
    t = np.arange(pb.num_frames) / pb.fps
    valid = np.arange(pb.num_frames)[None] < pb.length[:, None]  # (3, T)
    # known reward curves; robot 2 (26 frames: clip frames 200..225) "terminated" at its end
    pb.rewards = {
        "anchor_pos_error_exp": np.where(valid, np.exp(-t)[None], np.nan),
        "action_rate_l2": np.where(valid, -0.01, np.nan),
    }
    pb.terminated = [None, None, "bad_anchor_pos_z"]
    app = ViewApp(pb, port=0, playing=False)
    try:  # wide enough for the row of robots beside the control panel
        with HeadlessBrowser(app.url, width=1280, height=720) as browser:
            assert app.wait_for_client(WAIT_S)
            image = _settled(browser, app, lambda im: _robot_blobs(im) == 3, "view_three")
            assert _robot_blobs(image) == 3, f"{_robot_blobs(image)} robots on screen, not 3"
            assert _drawn(image)
            end = time.monotonic() + WAIT_S
            while browser.evaluate("document.querySelectorAll('.uplot').length") < 3:
                assert time.monotonic() < end, "fewer than 3 reward plots on the page"
                time.sleep(0.5)
            text = browser.evaluate("document.body.innerText")
            assert "terminated (frame 25)" in text, "no termination mark in robot 2's plot"
            assert "robot 2 (start frame 200): terminated at 0.50 s (frame 25)" in text
    finally:
        app.close()


_SLIDER_BOX = """(() => {
  const label = [...document.querySelectorAll('label, p, div')]
      .find(e => e.childElementCount === 0 && e.textContent.trim() === 'Frame');
  if (!label) return null;
  let node = label;
  for (let i = 0; i < 6 && node; i++, node = node.parentElement) {
    const track = node.querySelector('.mantine-Slider-track');
    if (track) { const r = track.getBoundingClientRect();
      return {x: r.x, y: r.y, width: r.width, height: r.height}; }
  }
  return null;
})()"""


@pytest.mark.slow
def test_rollout_of_a_training_run_folder(tmp_path):
    """A run folder (model.zip + config.json) is exported to a bundle and rolled out."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv
    from untrained_runs import untrained_run

    from meshmimic_envs.view.rollout import load_policy_source, rollout_playback

    env_id = "MeshMimic-Walk1-NoStateEst-v0"
    venv = DummyVecEnv([lambda: gym.make(env_id, play=True)])
    run = tmp_path / "run"
    train = {"scenes": ["Walk1"], "env_id": env_id, "state_estimation": False}
    untrained_run(venv, run, train, net_arch={"pi": [16], "vf": [16]})
    bundle = load_policy_source(run)
    assert not bundle.metadata.state_estimation
    pb = rollout_playback(bundle, starts=[100], seconds=0.2)
    assert pb.num_frames == 11 and pb.rewards


def test_browser_shows_the_cached_first_frame_before_the_world(cb2, chromium, tmp_path):
    """The first frame sent from the cache alone (no world built, no ViewApp) draws the robot
    and the terrain in the browser."""
    from meshmimic_envs.view.app import ViewApp, start_server
    from meshmimic_envs.view.browser import HeadlessBrowser
    from meshmimic_envs.view.first import first_key, load_first, show

    pb = scene_playback(cb2)
    os.environ["MESHMIMIC_CACHE"] = str(tmp_path)
    try:
        key = first_key(cb2.folder, [0], None)
        ViewApp(pb, port=0, playing=False, first_key=key).close()
        server = start_server(port=0)
        shown = show(server, load_first(key), playing=False)
    finally:
        del os.environ["MESHMIMIC_CACHE"]
    try:
        url = f"http://127.0.0.1:{server.get_port()}/"
        with HeadlessBrowser(url, width=900, height=600) as browser:
            assert shown.wait(WAIT_S, WAIT_S), "the page did not report its camera"
            image = _wait_for(browser, _drawn, WAIT_S, "view_first")
            robot, terrain = _masks(image)
            assert robot.sum() > 300 and terrain.sum() > 300, (robot.sum(), terrain.sum())
    finally:
        server.stop()


def test_served_page_carries_the_renderer_script(cb2, tmp_path, monkeypatch):
    """The page is viser's with the software-renderer script first in its head, the server's
    mode written into it; a bad mode names the valid ones."""
    pytest.importorskip("viser")
    import urllib.request

    from meshmimic_envs.view.app import start_server
    from meshmimic_envs.view.client import PAGE_SCRIPT, client_root, page_html

    monkeypatch.setenv("MESHMIMIC_CACHE", str(tmp_path))
    html = page_html("full")
    head = html[: html.index("</head>")]
    assert PAGE_SCRIPT in head and head.index(PAGE_SCRIPT) < head.index("<script", 20) + 200
    assert 'window.__MESHMIMIC_VIEW__={"renderer": "full"}' in head
    assert client_root("full") == client_root("full") != client_root("auto")  # one per page
    with pytest.raises(InvalidConfig, match="valid choices: auto, software, full"):
        page_html("gpu")
    server = start_server(port=0, renderer="software")
    try:
        url = f"http://127.0.0.1:{server.get_port()}/"
        with urllib.request.urlopen(url, timeout=30) as r:
            served = r.read().decode()
    finally:
        server.stop()
    assert '__MESHMIMIC_VIEW__={"renderer": "software"}' in served
    assert "__meshmimicView" in served


_VIEW_INFO = "JSON.stringify(window.__meshmimicView || null)"


def test_software_renderer_mode_on_a_software_webgl(cb2, chromium):
    """Headless Chromium has no GPU: the page picks the software-renderer mode by itself (its
    WebGL renderer string names llvmpipe or SwiftShader), draws without multisampling, with the
    diffuse materials and the finite grid, and still shows the robot and the terrain;
    ``?renderer=full`` gives viser's own picture, which shows them too."""
    import json

    from meshmimic_envs.view.app import ViewApp
    from meshmimic_envs.view.browser import HeadlessBrowser

    app = ViewApp(scene_playback(cb2), port=0, playing=False, frame=100)
    try:
        with HeadlessBrowser(app.url, width=900, height=600) as browser:
            assert app.wait_for_client(WAIT_S)
            image = _settled(browser, app, _drawn, "view_software")
            info = json.loads(browser.evaluate(_VIEW_INFO))
            assert info["mode"] == "software" and info["chosenBy"] == "auto", info
            assert re.search("llvmpipe|swiftshader", info["webglRenderer"], re.I), info
            assert info["antialias"] is False, info
            assert info["materials"] >= 2 and info["grids"] >= 1, info  # robot, terrain, floor
            robot, terrain = _masks(image)
            assert robot.sum() > 300 and terrain.sum() > 300, (robot.sum(), terrain.sum())

            browser.navigate(app.url + "?renderer=full")
            end = time.monotonic() + WAIT_S
            while (json.loads(browser.evaluate(_VIEW_INFO) or "null") or {}).get("mode") != "full":
                assert time.monotonic() < end, "the page did not reload in full mode"
                time.sleep(0.2)
            full = _wait_for(browser, _drawn, WAIT_S, "view_full")
            info = json.loads(browser.evaluate(_VIEW_INFO))
            assert info["chosenBy"] == "url" and info["antialias"] is True, info
            assert info["materials"] == 0 and info["grids"] == 0, info
            assert _drawn(full)
    finally:
        app.close()
