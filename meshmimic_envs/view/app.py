"""The browser view: a viser server drawing a :class:`~meshmimic_envs.view.playback.Playback`.

The MuJoCo world (terrain and the N robots, batched) is :class:`~.scene.ViewScene`, mjviser's
scene with its geometry cached on disk and sent once; :mod:`.overlays` adds what a tracking
dataset needs on top (the reference ghost, the human stick figure, the contact labels, the
termination marks) and :mod:`.panel` the timeline (play, pause, scrub, speed) and the reward
plots. Everything is served on one port; open ``http://localhost:<port>/``.

What the first frame does not need (the labels, the reward plots, mjviser's visualization tabs)
is sent once a browser has shown the scene (its first camera report) or
:data:`DEFER_S` seconds after it connected, whichever comes first.
"""

from __future__ import annotations

import threading
import time

import mujoco
import numpy as np

from meshmimic_envs.view import trace
from meshmimic_envs.view.client import Renderer
from meshmimic_envs.view.overlays import CONTACT_RGB, GHOST_OPACITY, GHOST_RGB, HUMAN_RGB, Overlays
from meshmimic_envs.view.panel import SPEEDS, TERMINATED_STROKE, Panel, status_line
from meshmimic_envs.view.playback import Playback

ROBOT_RGBA = (0.25, 0.45, 0.75, 1.0)
"""The robot's colour (steel blue): the test tells it from the terrain by hue."""
TERRAIN_RGBA = (0.80, 0.62, 0.40, 1.0)
"""The terrain solids' colour (sand)."""
DEFER_S = 2.0
"""Seconds after a browser connects when the deferred elements are sent at the latest."""
PACE_AHEAD = 2
"""Pose batches a playing timeline sends ahead of the page's drawn-frame reports: one a frame
drawn, with two on the way (the round trip is two or three frames on a slow page)."""
PACE_WAIT_S = 0.25
"""While playing, poses are sent once a page has reported drawing the previous ones (see
:class:`ViewApp`), or this long after the last send when none has."""
__all__ = [
    "CONTACT_RGB",
    "GHOST_OPACITY",
    "GHOST_RGB",
    "HUMAN_RGB",
    "ROBOT_RGBA",
    "SPEEDS",
    "TERMINATED_STROKE",
    "TERRAIN_RGBA",
    "ViewApp",
    "overview_camera",
    "recolour",
    "start_server",
]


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


def start_server(host: str = "127.0.0.1", port: int = 8080, renderer: Renderer = "auto"):
    """A viser server serving the (still empty) page: started first, so that a browser loads
    viser's client while the world is built (:class:`ViewApp` ``server=``). The page is viser's
    with the software-renderer script in front (:mod:`.client`; ``renderer``: its mode)."""
    from unittest import mock

    import viser
    import viser.infra

    from meshmimic_envs.view.client import client_root

    trace("viser imported")
    root, base = client_root(renderer), viser.infra.WebsockServer

    class _Served(base):  # viser's server, serving our page (viser hard-codes its folder)
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **{**kwargs, "http_server_root": root})

    with mock.patch.object(viser.infra, "WebsockServer", _Served):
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
    While playing, a frame's poses are sent only while fewer than :data:`PACE_AHEAD` sends
    wait for the page's report of drawing them (the page reports each frame it drew after
    applying a batch of scene updates, :mod:`.client`), or
    :data:`PACE_WAIT_S` after the last send: a page that draws 20 frames a second gets about 20
    updates a second, each of the clip's frame due then, instead of 50 of which it would apply
    all and draw 20 (``paced=False``: every timeline step, for the benchmark).
    The same calls the GUI makes are public, so tests and scripts drive the view without a mouse.
    ``cache=False`` converts the scene's geometry again instead of reading it from the cache.
    ``renderer``: the page's software-renderer mode (:mod:`.client`; with ``server=``, that
    server's).
    ``shown``: a first frame already on the page (:func:`.first.show`), whose handles and panel
    are taken over; ``first_key``: record this view's first frame under that key.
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
        renderer: Renderer = "auto",
        server=None,
        cache: bool = True,
        shown=None,
        first_key: str | None = None,
    ):
        from meshmimic_envs.view.scene import ClipPoses, ViewScene, scene_payload

        self.playback = pb = playback
        self._lock = threading.RLock()
        self._frame, self.playing, self.speed, self.loop = int(frame), playing, float(speed), loop
        recolour(pb.model)
        # a server started before the world was built (start_server) has the page loading
        # in the browser meanwhile; the scene's messages reach it as they are queued
        self.server = server if server is not None else start_server(host, port, renderer)
        payload = scene_payload(pb.model, cache=cache)
        adopt = {}
        if shown is not None:  # a cached first frame on the page (.first): take it over
            if shown.first.payload_key == payload.key and shown.first.num_frames == pb.num_frames:
                adopt = shown.handles
            else:  # not this world's: the full view sends its own
                for name, handle in shown.handles.items():
                    if not name.startswith("/fixed_bodies/"):  # removed with their frame
                        handle.remove()
        scene_api = self.server.scene
        if not environment_map:  # mjviser's constructor asks for an HDRI: skip it
            scene_api.configure_environment_map = lambda *a, **k: None
        try:
            self.scene = ViewScene(
                self.server, pb.model, pb.num_robots, payload=payload, adopt=adopt
            )
        finally:
            scene_api.__dict__.pop("configure_environment_map", None)
        trace("mjviser scene queued")
        if not environment_map:
            # no image-based lighting: a software WebGL skips its prefiltering pass
            scene_api.configure_environment_map(None)
        # no shadow pass by default: a software WebGL draws about twice as fast
        scene_api.configure_default_lights(cast_shadow=shadows)
        xpos, self._xmat = pb.body_poses("robot")
        self._xpos = xpos + pb.offsets[:, None, None, :]
        self.poses = ClipPoses(self.scene, self._xpos, self._xmat)
        """Every frame's robot poses, converted once (:class:`~.scene.ClipPoses`)."""
        self.fast_poses = True
        self.paced = True
        """Pace the playing timeline's sends by the page's drawn-frame reports."""
        """Send poses from :attr:`poses`, one message a mesh group (``False``: mjviser's
        ``update_from_arrays``, two a group, converted each frame; for the benchmark)."""
        self.overlays = Overlays(
            self.server,
            pb,
            self._xpos,
            self._root,
            terrain_rgb=_uint8(TERRAIN_RGBA),
            bodies=self.scene.payload.bodies,
        )
        self.overlays.human_offset = np.asarray(human_offset, dtype=float)
        camera = overview_camera(self._xpos, pb.offsets, self._root)
        if shown is not None:
            self.panel = shown.panel
        else:
            self.panel = Panel(
                self.server,
                title=pb.title,
                status=status_line(pb, self._frame),
                num_frames=pb.num_frames,
                frame=self._frame,
                playing=playing,
                loop=loop,
            )
        self.panel.attach(self, camera if pb.num_robots > 1 else None)
        if shown is not None:
            shown.attached = True
        from meshmimic_envs.view.client import DRAWN_LABEL

        # the page's drawn-frame count comes back as this hidden widget's value (.client)
        self._drawn = self.server.gui.add_number(DRAWN_LABEL, initial_value=0, visible=False)
        self.sends = 0
        """Pose batches the playing timeline sent (for the tests and the benchmark)."""
        self._deferred = threading.Event()
        self._watch_first_client()
        self.render()
        if first_key is not None:  # what the next start of this view shows first (.first)
            from meshmimic_envs.view.first import save_first

            save_first(self, first_key)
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

    @property
    def human_offset(self) -> np.ndarray:
        return self.overlays.human_offset

    def set_frame(self, frame: int) -> None:
        """Show ``frame`` (clamped to the timeline) now."""
        with self._lock:
            self._frame = int(np.clip(frame, 0, self.playback.num_frames - 1))
            self.render()

    def play(self, speed: float | None = None) -> None:
        if speed is not None:
            self.speed = float(speed)
        self.playing = True
        self.panel.sync_play_button()

    def pause(self) -> None:
        self.playing = False
        self.panel.sync_play_button()
        self.render()  # the frame reached (a paced timeline may not have sent it)

    def clients(self) -> int:
        return len(self.server.get_clients())

    def wait_for_client(self, timeout: float = 30.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.clients():
                return True
            time.sleep(0.02)
        return False

    def add_deferred(self) -> None:
        """Send what the first frame does not need (once; called by itself, see the module)."""
        with self._lock:
            if self._deferred.is_set():
                return
            self._deferred.set()
            with self.server.atomic():
                self.overlays.add_labels()
                self.panel.add_deferred()
            self.render()
        trace("deferred sent")

    def show_human(self) -> None:
        """Draw the human stick figure (call once ``playback.human`` is filled)."""
        with self._lock:
            self.overlays.add_human(self._frame)
            self.render()
        trace("human drawn")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()

    # -- drawing ------------------------------------------------------------------------------

    def render(self, *, exact: bool = True) -> None:
        """Send the current frame: the robots' poses, the overlays, the slider and status line,
        as one batch of messages."""
        with self._lock, self.server.atomic():
            i = self._frame
            if self.fast_poses:
                self.poses.show(i)
            else:
                self.scene.update_from_arrays(self._xpos[:, i], self._xmat[:, i])
            self.overlays.draw(i)
            self.panel.show(i, exact=exact)
        self.server.flush()

    @property
    def _root(self) -> int:
        return int(self.scene._tracked_body_id or 1)

    def _watch_first_client(self) -> None:
        """Defer the rest until a browser reports its camera (it has the scene) or
        :data:`DEFER_S` after it connected."""

        def watch(client) -> None:
            if self._deferred.is_set():
                return

            @client.camera.on_update
            def _(_) -> None:
                trace("camera reported")
                threading.Thread(target=self.add_deferred, daemon=True).start()

            threading.Timer(DEFER_S, self.add_deferred).start()

        @self.server.on_client_connect
        def _(client) -> None:
            trace("client connected")
            watch(client)

        for client in self.server.get_clients().values():  # connected to a first frame
            watch(client)

    # -- timeline thread ----------------------------------------------------------------------

    def drawn(self) -> int:
        """The frames the page reported drawing after applying a batch (the latest report)."""
        return int(self._drawn.value)

    def _run(self) -> None:
        last = time.perf_counter()
        carry = 0.0
        sent_at, seen, credit = -np.inf, self.drawn(), PACE_AHEAD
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
            with self._lock:
                nxt = self._frame + steps
                if nxt >= self.playback.num_frames:
                    if self.loop:
                        nxt %= self.playback.num_frames
                    else:
                        nxt = self.playback.num_frames - 1
                        self.playing = False
                        self.panel.sync_play_button()
                self._frame = nxt
                # each frame the page reports drawing gives back one send, at most PACE_AHEAD
                # ahead; without reports, one send a PACE_WAIT_S
                drawn = self.drawn()
                credit, seen = min(PACE_AHEAD, credit + max(drawn - seen, 0)), drawn
                if now - sent_at >= PACE_WAIT_S:
                    credit = max(credit, 1)
                if not self.playing or not self.paced or credit > 0:
                    self.render(exact=not self.playing)
                    self.sends += 1
                    sent_at, credit = now, credit - 1
