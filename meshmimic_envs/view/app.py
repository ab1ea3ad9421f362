"""The browser view: a viser server drawing a :class:`~meshmimic_envs.view.playback.Playback`.

The MuJoCo world (terrain and the N robots, batched) is mjviser's :class:`ViserMujocoScene`; this
module adds what a tracking dataset needs on top: the reference ghost, the human stick figure, the
contact labels, the termination marks, the timeline (play, pause, scrub, speed) and the reward
plots. Everything is served on one port; open ``http://localhost:<port>/``.
"""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np

from meshmimic_envs.view.playback import CONTACT_BODIES, Playback

ROBOT_RGBA = (0.25, 0.45, 0.75, 1.0)
"""The robot's colour (steel blue): the test tells it from the terrain by hue."""
TERRAIN_RGBA = (0.80, 0.62, 0.40, 1.0)
"""The terrain solids' colour (sand)."""
GHOST_RGB, GHOST_OPACITY = (60, 200, 90), 0.35
"""The reference ghost (see-through green)."""
HUMAN_RGB = (220, 50, 190)
"""The human stick figure (magenta)."""
CONTACT_RGB = (230, 30, 30)
"""A contact label's marker (red)."""
TERMINATED_STROKE = "#d62728"
"""The reward plots' termination point (red)."""
SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")


def _uint8(rgb) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) if isinstance(c, float) else int(c) for c in rgb[:3])


def recolour(model: mujoco.MjModel) -> None:
    """Robot geoms steel blue and terrain solids sand (the G1's own light greys vanish against the
    viewer's white background); the floor plane keeps its grid."""
    for g in range(model.ngeom):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        if model.geom_bodyid[g] == 0:
            model.geom_matid[g], model.geom_rgba[g] = -1, TERRAIN_RGBA
        elif model.geom_group[g] <= 2 and model.geom_rgba[g, 3] > 0:
            model.geom_matid[g], model.geom_rgba[g] = -1, ROBOT_RGBA


def _speed_up_mjviser() -> None:
    """mjviser's ``_can_merge_vertices`` builds a Python set of every vertex colour of every body
    mesh (60 % of building the G1 scene, about 5 s on a loaded 2-core machine). When all colours
    are equal (every body here, after :func:`recolour`) its answer is True: say so without the set,
    and leave any other mesh to the original."""
    from mjviser import conversions

    original = conversions._can_merge_vertices
    if getattr(original, "_meshmimic_fast", False):
        return

    def can_merge_vertices(mesh) -> bool:
        import trimesh

        if isinstance(mesh.visual, trimesh.visual.ColorVisuals):
            vc = mesh.visual.vertex_colors
            if vc is not None and len(vc) and bool((vc == vc[0]).all()):
                return True
        return original(mesh)

    can_merge_vertices._meshmimic_fast = True
    conversions._can_merge_vertices = can_merge_vertices


def start_server(host: str = "127.0.0.1", port: int = 8080):
    """A viser server serving the (still empty) page: started first, so that a browser loads
    viser's client while the world is built (:class:`ViewApp` ``server=``)."""
    import viser

    server = viser.ViserServer(host=host, port=port, verbose=False)
    server.gui.configure_theme(control_width="medium", show_share_button=False)
    return server


def overview_camera(
    xpos: np.ndarray, offsets: np.ndarray, root: int
) -> tuple[np.ndarray, np.ndarray]:
    """``(position, look_at)`` of a camera that sees every robot (``xpos (N, T, nbody, 3)``, as
    drawn): behind the motion's start and to its side, raised 25 degrees, looking at the centre
    of the robots' roots over the clip, far enough back for the row of robots (they stand side by
    side across the picture)."""
    roots = xpos[:, :, root]  # (N, T, 3)
    look_at = roots.reshape(-1, 3).mean(0)
    look_at[2] = 0.6
    across = offsets[-1, :2] - offsets[0, :2]
    across = across / max(np.linalg.norm(across), 1e-9)
    width = np.ptp(roots[..., :2] @ across) + 1.5
    travel = roots[:, -1, :2] - roots[:, 0, :2]
    moving = np.abs(travel).sum() > 0.3
    heading = np.arctan2(*travel.mean(0)[::-1]) if moving else 0.0
    azimuth = heading - np.deg2rad(35.0)
    distance = max(3.5, 0.9 * width + 1.5)
    el = np.deg2rad(25.0)
    direction = np.array([np.cos(el) * np.cos(azimuth), np.cos(el) * np.sin(azimuth), 0.0])
    position = look_at - distance * direction + (0.0, 0.0, distance * np.sin(el))
    return position, look_at


class ViewApp:
    """Serve ``playback`` on ``host:port`` (0: a free port) and keep its timeline.

    The timeline runs in a thread of its own at about 60 Hz: playing advances ``speed * fps``
    frames a second of wall time (so 1x plays at the clip's rate); :meth:`set_frame` scrubs.
    The same calls the GUI makes are public, so tests and scripts drive the view without a mouse.
    """

    def __init__(
        self,
        playback: Playback,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        frame: int = 0,
        playing: bool = True,
        speed: float = 1.0,
        loop: bool = True,
        human_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
        shadows: bool = False,
        environment_map: bool = False,
        server=None,
    ):
        from mjviser import ViserMujocoScene

        self.playback = pb = playback
        self._lock = threading.RLock()
        self._frame, self.playing, self.speed, self.loop = int(frame), playing, float(speed), loop
        self.human_offset = np.asarray(human_offset, dtype=float)
        recolour(pb.model)
        _speed_up_mjviser()
        # a server started before the world was built (start_server) has the page loading
        # in the browser meanwhile; the scene's messages reach it as they are queued
        self.server = server if server is not None else start_server(host, port)
        scene_api = self.server.scene
        if not environment_map:  # mjviser's constructor asks for an HDRI: skip it
            scene_api.configure_environment_map = lambda *a, **k: None
        try:
            self.scene = ViserMujocoScene(self.server, pb.model, num_envs=pb.num_robots)
        finally:
            scene_api.__dict__.pop("configure_environment_map", None)
        if not environment_map:
            # no image-based lighting: a software WebGL skips its prefiltering pass
            scene_api.configure_environment_map(None)
        # no shadow pass by default: a software WebGL draws about twice as fast
        scene_api.configure_default_lights(cast_shadow=shadows)
        self._xpos, self._xmat = pb.body_poses("robot")
        self._xpos = self._xpos + pb.offsets[:, None, None, :]
        self._ghost = self._add_ghost() if pb.ghost_qpos is not None else None
        self._add_terrain_copies()
        self._human = None
        self._contacts = self._add_contact_marks()
        self._ended = self._add_termination_marks()
        self._gui()
        self.render()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="view-timeline", daemon=True)
        self._thread.start()

    # -- public API ---------------------------------------------------------------------------

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}/"

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def frame(self) -> int:
        return self._frame

    def set_frame(self, frame: int) -> None:
        """Show ``frame`` (clamped to the timeline) now."""
        with self._lock:
            self._frame = int(np.clip(frame, 0, self.playback.num_frames - 1))
            self.render()

    def play(self, speed: float | None = None) -> None:
        if speed is not None:
            self.speed = float(speed)
        self.playing = True
        self._sync_play_button()

    def pause(self) -> None:
        self.playing = False
        self._sync_play_button()

    def clients(self) -> int:
        return len(self.server.get_clients())

    def wait_for_client(self, timeout: float = 30.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.clients():
                return True
            time.sleep(0.02)
        return False

    def show_human(self) -> None:
        """Draw the human stick figure (call once ``playback.human`` is filled)."""
        h = self.playback.human
        if h is None or self._human is not None:
            return
        with self._lock:
            self._human = self.server.scene.add_line_segments(
                "/fixed_bodies/human",
                points=self._human_segments(self._frame),
                colors=HUMAN_RGB,
                thickness=0.025,
            )
            self.render()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()

    # -- drawing ------------------------------------------------------------------------------

    def render(self) -> None:
        """Send the current frame's poses, ghost, human, contact and termination marks."""
        with self._lock:
            pb, i = self.playback, self._frame
            self.scene.update_from_arrays(self._xpos[:, i], self._xmat[:, i])
            if self._ghost is not None:
                self._draw_ghost(i)
            if self._human is not None:
                self._human.points = self._human_segments(i)
            for (k, c), handle in self._contacts.items():
                holds = bool(pb.contact_state(i)[k, c])
                handle.visible = holds
                if holds:
                    handle.position = self._contact_position(k, c, i)
            for k, handle in self._ended.items():
                end = pb.terminal_frame(k)
                handle.visible = i >= end
                handle.position = self._xpos[k, end, self._root] + (0.0, 0.0, 0.55)
            if getattr(self, "_timeline", None) is not None and self._timeline.value != i:
                self._setting_timeline = True
                self._timeline.value = i
                self._setting_timeline = False
            if getattr(self, "_time_label", None) is not None:
                self._time_label.content = self._status(i)

    def _add_ghost(self) -> dict[int, object]:
        from mjviser.conversions import get_body_name, is_fixed_body, merge_geoms

        pb, m = self.playback, self.playback.model
        gx, gm = pb.body_poses("ghost")
        self._gxpos = gx + pb.offsets[:, None, None, :]
        from viser import transforms as vtf

        self._gquat = vtf.SO3.from_matrix(gm).wxyz  # (N, T, nbody, 4)
        geoms: dict[int, list[int]] = {}
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if is_fixed_body(m, b) or m.geom_group[g] > 2 or m.geom_rgba[g, 3] == 0:
                continue
            geoms.setdefault(b, []).append(g)
        handles = {}
        n = pb.num_robots
        for b, ids in geoms.items():
            mesh = merge_geoms(m, ids)
            handles[b] = self.server.scene.add_batched_meshes_simple(
                f"/fixed_bodies/ghost/{get_body_name(m, b)}",
                mesh.vertices,
                mesh.faces,
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (n, 1)),
                batched_positions=np.zeros((n, 3)),
                batched_colors=GHOST_RGB,
                opacity=GHOST_OPACITY,
                cast_shadow=False,
                receive_shadow=False,
            )
        return handles

    def _draw_ghost(self, i: int) -> None:
        for b, handle in self._ghost.items():
            handle.batched_positions = self._gxpos[:, i, b].astype(np.float32)
            handle.batched_wxyzs = self._gquat[:, i, b].astype(np.float32)

    def _add_terrain_copies(self) -> None:
        """The terrain again under each robot drawn shifted (robot 0 stands on the world's)."""
        pb = self.playback
        folder = pb.scene_folder
        if pb.num_robots < 2 or folder is None or not (folder / "terrain.obj").is_file():
            return
        import trimesh

        mesh = trimesh.load(folder / "terrain.obj", force="mesh")
        if len(mesh.faces) == 0:
            return
        for k in range(1, pb.num_robots):
            self.server.scene.add_mesh_simple(
                f"/fixed_bodies/terrain_copy_{k}",
                mesh.vertices,
                mesh.faces,
                color=_uint8(TERRAIN_RGBA),
                position=pb.offsets[k],
            )

    @property
    def _root(self) -> int:
        return int(self.scene._tracked_body_id or 1)

    def _body_id(self, name: str) -> int:
        m = self.playback.model
        for prefix in ("robot/", ""):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, prefix + name)
            if b >= 0:
                return b
        return -1

    def _add_contact_marks(self) -> dict[tuple[int, int], object]:
        pb = self.playback
        self._contact_body = [self._body_id(CONTACT_BODIES.get(c, "")) for c in pb.contact_names]
        marks = {}
        for k in range(pb.num_robots):
            for c, name in enumerate(pb.contact_names):
                if self._contact_body[c] < 0:
                    continue
                frame = self.server.scene.add_frame(
                    f"/fixed_bodies/contact_{k}_{name}", show_axes=False, visible=False
                )
                self.server.scene.add_icosphere(
                    f"/fixed_bodies/contact_{k}_{name}/mark", radius=0.045, color=CONTACT_RGB
                )
                self.server.scene.add_label(
                    f"/fixed_bodies/contact_{k}_{name}/label",
                    name.replace("_", " "),
                    position=(0.0, 0.0, 0.08),
                    font_screen_scale=0.8,
                )
                marks[(k, c)] = frame
        return marks

    def _contact_position(self, k: int, c: int, i: int) -> np.ndarray:
        b = self._contact_body[c]
        xpos = self._gxpos if self._ghost is not None else self._xpos
        return xpos[k, i, b]

    def _add_termination_marks(self) -> dict[int, object]:
        pb = self.playback
        marks = {}
        for k in range(pb.num_robots):
            if pb.terminated[k] is None:
                continue
            marks[k] = self.server.scene.add_label(
                f"/fixed_bodies/terminated_{k}",
                f"robot {k} terminated at frame {pb.terminal_frame(k)}: {pb.terminated[k]}",
                visible=False,
                anchor="bottom-center",
            )
        return marks

    def _human_segments(self, i: int) -> np.ndarray:
        h = self.playback.human  # at clip frames: follow robot 0's reference
        p = h.positions[min(int(self.playback.ref_frame[0, i]), len(h.positions) - 1)]
        return p[h.bones] + self.human_offset + self.playback.offsets[0]

    # -- GUI ----------------------------------------------------------------------------------

    def _gui(self) -> None:
        pb, gui = self.playback, self.server.gui
        self._setting_timeline = False
        gui.add_markdown(f"**{pb.title}**")
        self._time_label = gui.add_html(self._status(self._frame))
        self._timeline = gui.add_slider(
            "Frame", min=0, max=max(pb.num_frames - 1, 1), step=1, initial_value=self._frame
        )
        self._play_button = gui.add_button("Pause" if self.playing else "Play")
        speed = gui.add_button_group("Speed", options=SPEEDS)
        loop = gui.add_checkbox("Loop", initial_value=self.loop)

        @self._timeline.on_update
        def _(_) -> None:
            if not self._setting_timeline:
                self.set_frame(int(self._timeline.value))

        @self._play_button.on_click
        def _(_) -> None:
            self.pause() if self.playing else self.play()

        @speed.on_click
        def _(event) -> None:
            self.speed = float(event.target.value.rstrip("x"))

        @loop.on_update
        def _(_) -> None:
            self.loop = bool(loop.value)

        if pb.rewards:
            with gui.add_folder("Reward terms"):
                for k in range(pb.num_robots):
                    self._reward_plot(k)
        if pb.num_robots > 1:  # a camera on all the robots, not one tracked robot
            self.scene.camera_tracking_enabled = False
        self.scene.create_visualization_gui(camera_distance=4.0, camera_elevation=18.0)
        if pb.num_robots > 1:
            position, look_at = overview_camera(self._xpos, pb.offsets, self._root)

            @self.server.on_client_connect
            def _(client) -> None:  # after mjviser's own handler
                client.camera.position, client.camera.look_at = position, look_at

    def _reward_plot(self, k: int) -> None:
        """Robot ``k``'s reward terms against time up to its last frame, with a red point at the
        frame where its episode terminated."""
        import viser

        pb, gui = self.playback, self.server.gui
        m = int(pb.length[k])
        t = np.arange(m) / pb.fps
        names = sorted(pb.rewards)
        # frame 0 is the start state (no step yet): drawn as the first step's value
        values = [pb.rewards[n][k, :m].copy() for n in names]
        for v in values:
            v[~np.isfinite(v)] = v[np.isfinite(v)][0] if np.isfinite(v).any() else 0.0
        series = [viser.uplot.Series(label="t (s)")] + [
            viser.uplot.Series(label=n, stroke=_colour(j), width=1.5) for j, n in enumerate(names)
        ]
        data = [t, *values]
        end = pb.terminal_frame(k)
        if end is not None:
            low = float(min(v.min() for v in values))
            series.append(
                viser.uplot.Series(
                    label=f"terminated (frame {end})",
                    stroke=TERMINATED_STROKE,
                    width=0,
                    points={"show": True, "size": 11, "fill": TERMINATED_STROKE, "filter": (end,)},
                )
            )
            data.append(np.full(m, low))
        gui.add_markdown(
            f"**robot {k}** (start frame {pb.ref_frame[k, 0]}): "
            + (
                f"terminated at {end / pb.fps:.2f} s (frame {end}): {pb.terminated[k]}"
                if end is not None
                else f"ran {(m - 1) / pb.fps:.2f} s, not terminated"
            )
        )
        gui.add_uplot(
            tuple(data),
            tuple(series),
            scales={"x": viser.uplot.Scale(time=False)},  # seconds, not dates
            aspect=1.6,
        )

    def _sync_play_button(self) -> None:
        button = getattr(self, "_play_button", None)
        if button is not None:
            button.label = "Pause" if self.playing else "Play"

    def _status(self, i: int) -> str:
        pb = self.playback
        held = (
            [pb.contact_names[c] for c in np.flatnonzero(pb.contact_state(i)[0])]
            if pb.contacts is not None
            else []
        )
        parts = [
            f"{i / pb.fps:.2f} s / {(pb.num_frames - 1) / pb.fps:.2f} s",
            f"frame {i}/{pb.num_frames - 1}",
            f"clip frame {pb.ref_frame[0, i]}",
        ]
        if held:
            parts.append("contacts: " + ", ".join(held))
        for k in range(pb.num_robots):
            end = pb.terminal_frame(k)
            if end is not None and i >= end:
                parts.append(f"robot {k} terminated ({pb.terminated[k]})")
        return f'<span style="font-size:0.85em">{" | ".join(parts)}</span>'

    # -- timeline thread ----------------------------------------------------------------------

    def _run(self) -> None:
        last = time.perf_counter()
        carry = 0.0
        while not self._stop.wait(1.0 / 60.0):
            now = time.perf_counter()
            dt, last = now - last, now
            if not self.playing:
                carry = 0.0
                continue
            carry += dt * self.speed * self.playback.fps
            steps = int(carry)
            if steps <= 0:
                continue
            carry -= steps
            nxt = self._frame + steps
            if nxt >= self.playback.num_frames:
                if self.loop:
                    nxt %= self.playback.num_frames
                else:
                    nxt = self.playback.num_frames - 1
                    self.pause()
            self.set_frame(nxt)


def _colour(j: int) -> str:
    palette = (
        "#1f77b4",
        "#ff7f0e",
        "#2ca02c",
        "#d62728",
        "#9467bd",
        "#8c564b",
        "#e377c2",
        "#7f7f7f",
        "#bcbd22",
        "#17becf",
    )
    return palette[j % len(palette)]
