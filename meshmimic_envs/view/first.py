"""The first frame from a cache, on the page before the world is built.

Building the world for ``meshmimic view SCENE`` (the scene's clip and terrain, trimesh and scipy,
the MuJoCo model, mjviser) costs about 2 s of CPU, which a 2-core machine spends while the
browser starts viser's client on the other core. What the first frame shows is known from the
last start of the same view: the scene payload's meshes (:mod:`.scene`) at frame 0's poses, the
floor grid, the terrain copies, the camera, the title and the status line. A
:class:`FirstFrame` holds those (without the meshes' bytes: it names their payload), written
under ``<cache>/view/first-<key>.npz`` by :func:`record` once the full view is built, ``<key>``
a sha256 of what the picture depends on and can be read without building anything: the scene
folder's files (not ``collision/``), the decimated G1's key, the start frames and spacing, and
the versions of this format, the payload's and the libraries'.

:func:`show` sends it with viser alone (no trimesh, scipy, MuJoCo compile or mjviser); the full
:class:`~meshmimic_envs.view.app.ViewApp` then takes its handles over (``shown=``): the geometry
is not sent twice, the poses are set again by its first frame, and the timeline's widgets start
answering. If the payload it names is not the one the built world gives (a package change the
key does not see), the handles are removed and the full view sends its own.
"""

from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path

import numpy as np

from meshmimic_envs.assets import cache_dir
from meshmimic_envs.atomic import atomic_path
from meshmimic_envs.view import trace
from meshmimic_envs.view.payload import (
    PAYLOAD_VERSION,
    ScenePayload,
    add_floor_grid,
    payload_path,
)

FIRST_VERSION = 1
"""Bumped when what the first frame shows changes in a way the key does not see."""
WAIT_CONNECT_S, WAIT_REPORT_S = 3.0, 8.0
"""How long :meth:`Shown.wait` waits for a browser to connect, then for its first report (s)."""


@dataclass(kw_only=True, eq=False)
class FirstFrame:
    """What the page shows at frame 0 of a scene's view, by scene-tree name."""

    key: str
    payload_key: str
    """The :class:`~.scene.ScenePayload` whose meshes are drawn."""
    title: str
    status: str
    """The status line at frame 0 (HTML)."""
    num_frames: int
    fixed_offset: np.ndarray  # (3,) m
    """Where the ``/fixed_bodies`` frame is (mjviser's camera tracking moves the world)."""
    camera: np.ndarray  # (2, 3) m: position, look_at
    batched: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Body groups: ``(positions (n, 3), wxyzs (n, 4))`` of their instances."""
    fixed: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Fixed (terrain) groups and grids: ``(position (3,), wxyz (4,))``."""
    grids: tuple[str, ...] = ()
    """Which of :attr:`fixed` are mjviser's floor grids."""
    copies: dict[str, np.ndarray] = field(default_factory=dict)
    """Terrain copies beside shifted robots: name -> position (3,) of :attr:`copy_mesh`."""
    copy_mesh: tuple[np.ndarray, np.ndarray, tuple[int, int, int]] | None = None
    """``(vertices, faces, rgb)`` of the terrain copies."""

    def save(self, path: Path) -> None:
        arrays = {"fixed_offset": self.fixed_offset, "camera": self.camera}
        manifest = {
            "key": self.key,
            "payload_key": self.payload_key,
            "title": self.title,
            "status": self.status,
            "num_frames": self.num_frames,
            "grids": list(self.grids),
            "batched": [],
            "fixed": [],
            "copies": [],
            "copy_rgb": list(self.copy_mesh[2]) if self.copy_mesh else None,
        }
        for kind in ("batched", "fixed"):
            for j, (name, (pos, quat)) in enumerate(getattr(self, kind).items()):
                manifest[kind].append(name)
                arrays[f"{kind}_{j}_pos"], arrays[f"{kind}_{j}_quat"] = pos, quat
        for j, (name, pos) in enumerate(self.copies.items()):
            manifest["copies"].append(name)
            arrays[f"copy_{j}"] = pos
        if self.copy_mesh is not None:
            arrays["copy_v"], arrays["copy_f"] = self.copy_mesh[0], self.copy_mesh[1]
        arrays["manifest"] = np.frombuffer(json.dumps(manifest).encode(), dtype=np.uint8)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)

    @classmethod
    def load(cls, path: Path) -> FirstFrame:
        with np.load(path, allow_pickle=False) as z:
            m = json.loads(z["manifest"].tobytes())
            kinds = {
                kind: {
                    name: (z[f"{kind}_{j}_pos"], z[f"{kind}_{j}_quat"])
                    for j, name in enumerate(m[kind])
                }
                for kind in ("batched", "fixed")
            }
            copies = {name: z[f"copy_{j}"] for j, name in enumerate(m["copies"])}
            mesh = (z["copy_v"], z["copy_f"], tuple(m["copy_rgb"])) if m["copy_rgb"] else None
            return cls(
                key=m["key"],
                payload_key=m["payload_key"],
                title=m["title"],
                status=m["status"],
                num_frames=int(m["num_frames"]),
                fixed_offset=z["fixed_offset"],
                camera=z["camera"],
                grids=tuple(m["grids"]),
                copies=copies,
                copy_mesh=mesh,
                **kinds,
            )


def first_key(folder: Path, starts, spacing: float | None) -> str:
    """sha256 of what a scene view's first frame depends on (see the module), read without
    building anything: the files of the scene ``folder`` (not ``collision/``), the decimated
    G1's key, ``starts`` and ``spacing``, and the versions."""
    from meshmimic_envs.robots.g1 import g1_spec
    from meshmimic_envs.view.lite import LITE_BUDGET, lite_key

    h = hashlib.sha256()
    params = [FIRST_VERSION, PAYLOAD_VERSION, list(map(int, starts)), spacing]
    params += [version(p) for p in ("mjviser", "viser", "trimesh", "mujoco", "meshmimic-envs")]
    params.append(lite_key(g1_spec(), LITE_BUDGET))
    h.update(json.dumps(params).encode())
    for path in sorted(p for p in Path(folder).iterdir() if p.is_file()):
        h.update(path.name.encode())
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()[:24]


def first_path(key: str) -> Path:
    return cache_dir() / "view" / f"first-{key}.npz"


def load_first(key: str) -> FirstFrame | None:
    """The cached first frame of ``key`` with its payload on disk, else None (a damaged file
    reads as missing)."""
    path = first_path(key)
    if not path.is_file():
        return None
    try:
        first = FirstFrame.load(path)
    except (OSError, ValueError, KeyError):
        return None
    return first if payload_path(first.payload_key).is_file() else None


def human_path(key: str) -> Path:
    return cache_dir() / "view" / f"human-{key}.npz"


def save_human(key: str, track) -> None:
    """Cache a scene view's :class:`~.playback.HumanTrack` beside its first frame (same key:
    the scene's files, whose card names the recipe's source data and parameters)."""
    from meshmimic_envs.npz import savez_deterministic

    if track is None:
        return
    with atomic_path(human_path(key), suffix=".npz") as tmp:
        savez_deterministic(
            tmp,
            {
                "positions": np.asarray(track.positions, np.float32),
                "parts": np.array(track.parts),
                "bones": np.asarray(track.bones, np.int32),
                "source": np.array(track.source),
            },
        )


def load_human(key: str):
    """The cached :class:`~.playback.HumanTrack` of ``key``, or None."""
    from meshmimic_envs.view.playback import HumanTrack

    path = human_path(key)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return HumanTrack(
                positions=z["positions"].astype(float),
                parts=tuple(z["parts"].tolist()),
                bones=z["bones"],
                source=str(z["source"]),
            )
    except (OSError, ValueError, KeyError):
        return None


def record(app, key: str) -> FirstFrame:
    """The first frame of a built :class:`~.app.ViewApp` showing frame 0, from its handles."""
    sc = app.scene
    fixed = {h.name: (np.asarray(h.position), np.asarray(h.wxyz)) for h in sc.grids}
    for h in sc._fixed_geom_handles.values():
        if h.visible:
            fixed[h.name] = (np.asarray(h.position), np.asarray(h.wxyz))
    batched = {
        mg.handle.name: (
            np.asarray(mg.handle.batched_positions),
            np.asarray(mg.handle.batched_wxyzs),
        )
        for mg in sc._mesh_groups
        if mg.handle.visible
    }
    copies = app.overlays.copies
    return FirstFrame(
        key=key,
        payload_key=sc.payload.key,
        title=app.playback.title,
        status=app.panel.status(0),
        num_frames=app.playback.num_frames,
        fixed_offset=np.asarray(sc.fixed_bodies_frame.position),
        camera=np.asarray(app.panel.camera, dtype=float),
        batched=batched,
        fixed=fixed,
        grids=tuple(h.name for h in sc.grids),
        copies={name: np.asarray(pos) for name, pos in copies.items()},
        copy_mesh=app.overlays.copy_mesh,
    )


def save_first(app, key: str) -> Path:
    path = first_path(key)
    record(app, key).save(path)
    return path


@dataclass(eq=False)
class Shown:
    """A first frame on the page: its scene handles by name and the panel, for the
    :class:`~.app.ViewApp` that takes them over."""

    first: FirstFrame
    handles: dict
    panel: object
    attached: bool = False
    connected: threading.Event = field(default_factory=threading.Event)
    """Set when a browser connected."""
    reported: threading.Event = field(default_factory=threading.Event)
    """Set when a browser reported its camera: it has the scene and draws it."""

    def wait(self, connect_s: float = WAIT_CONNECT_S, report_s: float = WAIT_REPORT_S) -> bool:
        """Wait until a browser that connects within ``connect_s`` reports its camera (at most
        ``report_s`` after it connected); True if one did. The caller builds the world after:
        on 2 cores that work would otherwise slow the page's first frame and the server's
        thread that sends it (the GIL)."""
        if not self.connected.wait(connect_s):
            return False
        return self.reported.wait(report_s)


def show(server, first: FirstFrame, *, playing: bool = True, loop: bool = True) -> Shown:
    """Send ``first`` to ``server``'s page (viser alone; see the module)."""
    from meshmimic_envs.view.panel import CAMERA_FOV, Panel

    payload = ScenePayload.load(payload_path(first.payload_key))
    glbs = {g.name: g for g in payload.bodies + payload.fixed}
    scene = server.scene
    handles: dict = {}
    with server.atomic():
        scene.configure_environment_map(None)
        scene.configure_default_lights(cast_shadow=False)
        handles["/fixed_bodies"] = scene.add_frame(
            "/fixed_bodies", show_axes=False, position=first.fixed_offset
        )
        for name, (pos, quat) in first.fixed.items():
            if name in first.grids:
                handles[name] = add_floor_grid(scene, name, position=pos, wxyz=quat)
            elif name in glbs:
                handles[name] = scene.add_glb(
                    name,
                    glbs[name].glb,
                    cast_shadow=False,
                    receive_shadow=0.2,
                    position=pos,
                    wxyz=quat,
                )
        for name, (pos, quat) in first.batched.items():
            if name in glbs:
                handles[name] = scene.add_batched_glb(
                    name, glbs[name].glb, batched_wxyzs=quat, batched_positions=pos, lod="off"
                )
        if first.copy_mesh is not None:
            vertices, faces, rgb = first.copy_mesh
            for name, pos in first.copies.items():
                handles[name] = scene.add_mesh_simple(
                    name, vertices, faces, color=rgb, position=pos
                )
        panel = Panel(
            server,
            title=first.title,
            status=first.status,
            num_frames=first.num_frames,
            playing=playing,
            loop=loop,
        )
    shown = Shown(first, handles, panel)
    position, look_at = first.camera
    server.initial_camera.position, server.initial_camera.look_at = position, look_at
    server.initial_camera.fov = np.deg2rad(CAMERA_FOV)

    @server.on_client_connect
    def _(client) -> None:
        trace("client connected")
        if shown.attached:  # afterwards mjviser's camera handler places new clients
            return
        client.camera.position, client.camera.look_at = position, look_at

        @client.camera.on_update
        def _(_) -> None:
            if not shown.reported.is_set():
                trace("camera reported")
            shown.reported.set()

        shown.connected.set()

    server.flush()
    return shown
