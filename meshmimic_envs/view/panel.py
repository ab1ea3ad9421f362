"""The viewer's control panel: the title and status line, the timeline (frame slider, play/pause,
speed, loop), mjviser's camera controls, and (deferred) the reward plots and mjviser's
visualization and group tabs.

During playback the slider and the status line are sent at most :data:`PANEL_HZ` times a
second: every GUI update re-renders the panel's React tree in the browser, which a software
WebGL page pays for on the same core that draws the 3D view. A paused or scrubbed view shows
the exact frame.
"""

from __future__ import annotations

import time

import numpy as np

SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
TERMINATED_STROKE = "#d62728"
"""The reward plots' termination point (red)."""
CAMERA_DISTANCE, CAMERA_AZIMUTH, CAMERA_ELEVATION = 4.0, 120.0, 18.0
"""mjviser's camera for one robot (m, degrees): tracking the robot from behind its left."""
CAMERA_FOV = 60.0
"""The vertical field of view (degrees) mjviser gives a new client."""
PANEL_HZ = 8.0
"""The most times a second the slider and status line follow a playing timeline."""
PALETTE = (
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


class Panel:
    """The GUI of a :class:`~meshmimic_envs.view.app.ViewApp`: its timeline widgets are made
    first (``server``, with the title, the status line and the timeline's first state: before
    the world is built, see :mod:`.first`), then :meth:`attach` binds them to the app (they call
    its ``set_frame``, ``play``, ``pause`` and set its ``speed`` and ``loop``; clicks before that
    are ignored) and adds mjviser's camera controls."""

    def __init__(
        self,
        server,
        *,
        title: str,
        status: str,
        num_frames: int,
        frame: int = 0,
        playing: bool = True,
        loop: bool = True,
    ):
        self.app = None
        self.server, gui = server, server.gui
        self._setting_timeline = False
        self._last_sent = -np.inf
        gui.add_markdown(f"**{title}**")
        self._time_label = gui.add_html(status)
        self._timeline = gui.add_slider(
            "Frame", min=0, max=max(num_frames - 1, 1), step=1, initial_value=frame
        )
        self._play_button = gui.add_button("Pause" if playing else "Play")
        speed = gui.add_button_group("Speed", options=SPEEDS)
        loop_box = gui.add_checkbox("Loop", initial_value=loop)

        @self._timeline.on_update
        def _(_) -> None:
            if self.app is not None and not self._setting_timeline:
                self.app.set_frame(int(self._timeline.value))

        @self._play_button.on_click
        def _(_) -> None:
            if self.app is not None:
                self.app.pause() if self.app.playing else self.app.play()

        @speed.on_click
        def _(event) -> None:
            if self.app is not None:
                self.app.speed = float(event.target.value.rstrip("x"))

        @loop_box.on_update
        def _(_) -> None:
            if self.app is not None:
                self.app.loop = bool(loop_box.value)

        self._tabs = gui.add_tab_group()
        self._scene_tab = self._tabs.add_tab("Scene")

    def attach(self, app, camera: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Bind the widgets to ``app`` and add mjviser's camera controls; ``camera``:
        ``(position, look_at)`` of every new client's camera instead of mjviser's."""
        if app.playback.num_robots > 1:  # a camera on all the robots, not one tracked robot
            app.scene.camera_tracking_enabled = False
        callbacks = app.server._client_connect_cb  # viser keeps no public way to chain them
        before = len(callbacks)
        with self._scene_tab:
            app.scene.create_scene_gui(
                camera_distance=CAMERA_DISTANCE,
                camera_azimuth=CAMERA_AZIMUTH,
                camera_elevation=CAMERA_ELEVATION,
            )
        self.camera = camera if camera is not None else mjviser_camera(app.scene)
        """``(position, look_at)`` of a new client's camera."""
        # also as the page's initial camera: a camera message that reaches a client before its
        # camera controls exist is dropped there, the initial pose is applied when they mount
        initial = app.server.initial_camera
        initial.position, initial.look_at = self.camera
        initial.fov = np.deg2rad(CAMERA_FOV)
        if camera is not None and len(callbacks) == before + 1:
            # mjviser's handler sets the camera of each new client; viser runs connect
            # handlers on a thread pool in no fixed order, so ours runs in the same call, after
            mjviser_handler = callbacks.pop()
            position, look_at = camera

            def cameras(client) -> None:
                mjviser_handler(client)
                client.camera.position, client.camera.look_at = position, look_at

            app.server.on_client_connect(cameras)
        self.app = app

    def add_deferred(self) -> None:
        """What the first frame does not need: the reward plots and mjviser's visualization
        and group tabs (about 150 widgets)."""
        app, pb, gui = self.app, self.app.playback, self.app.server.gui
        with self._tabs.add_tab("Visualization"):
            app.scene.create_overlay_gui()
        with self._tabs.add_tab("Groups"):
            app.scene.create_groups_gui()
        if pb.rewards:
            with gui.add_folder("Reward terms"):
                for k in range(pb.num_robots):
                    self._reward_plot(k)

    def show(self, i: int, *, exact: bool) -> None:
        """The slider and the status line at frame ``i`` (throttled unless ``exact``)."""
        now = time.monotonic()
        if not exact and now - self._last_sent < 1.0 / PANEL_HZ:
            return
        self._last_sent = now
        if self._timeline.value != i:
            self._setting_timeline = True
            self._timeline.value = i
            self._setting_timeline = False
        self._time_label.content = self.status(i)

    def sync_play_button(self) -> None:
        self._play_button.label = "Pause" if self.app.playing else "Play"

    def status(self, i: int) -> str:
        return status_line(self.app.playback, i)

    def _reward_plot(self, k: int) -> None:
        """Robot ``k``'s reward terms against time up to its last frame, with a red point at the
        frame where its episode terminated."""
        import viser

        pb, gui = self.app.playback, self.app.server.gui
        m = int(pb.length[k])
        t = np.arange(m) / pb.fps
        names = sorted(pb.rewards)
        # frame 0 is the start state (no step yet): drawn as the first step's value
        values = [pb.rewards[n][k, :m].copy() for n in names]
        for v in values:
            v[~np.isfinite(v)] = v[np.isfinite(v)][0] if np.isfinite(v).any() else 0.0
        series = [viser.uplot.Series(label="t (s)")] + [
            viser.uplot.Series(label=n, stroke=PALETTE[j % len(PALETTE)], width=1.5)
            for j, n in enumerate(names)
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


def status_line(pb, i: int) -> str:
    """The status line at frame ``i`` of the playback ``pb`` (time, frame, clip frame, the
    contacts that hold, the robots that terminated), as HTML."""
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


def mjviser_camera(scene) -> tuple[np.ndarray, np.ndarray]:
    """``(position, look_at)`` where mjviser's ``create_scene_gui`` puts a new client's camera
    (its formula, for :data:`CAMERA_DISTANCE` and the angles)."""
    az, el = np.deg2rad(CAMERA_AZIMUTH), np.deg2rad(CAMERA_ELEVATION)
    direction = np.array([-np.cos(el) * np.cos(az), -np.cos(el) * np.sin(az), np.sin(el)])
    tracking = scene.camera_tracking_enabled
    look_at = np.zeros(3) if tracking else scene.mj_model.stat.center.copy()
    return direction * CAMERA_DISTANCE, look_at
