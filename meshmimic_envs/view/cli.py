"""``meshmimic view SCENE [--policy BUNDLE|RUN] [--start 0,100,200] [--record out.mp4]``: a scene,
its reference clip and policy rollouts in the browser (docs/view.md)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from meshmimic_envs.errors import InvalidConfig, MeshMimicError
from meshmimic_envs.scenes import load_scene
from meshmimic_envs.view import trace

T0 = time.perf_counter()  # the command's start, for the "first frame" line
trace("cli imported")


def _starts(text: str) -> list[int]:

    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise InvalidConfig(
            f"--start {text!r}: expected frame numbers separated by commas, e.g. 0,100,200"
        ) from None


def _require_viewer(modules=("viser", "mjviser")) -> None:
    import importlib.util

    for name in modules:
        if importlib.util.find_spec(name) is None:
            raise MeshMimicError(
                f"meshmimic view needs the viewer extra ({name} is missing): "
                "pip install 'meshmimic-envs[view]'"
            )


def _since_start() -> str:
    return f"{time.perf_counter() - T0:.1f} s after start"


def _view(args) -> int:
    offscreen = bool(args.record) and args.record_via == "mujoco"
    _require_viewer(("fast_simplification",) if offscreen else ("viser", "mjviser"))
    starts = _starts(args.start)
    if not args.policy and not args.scene:
        from meshmimic_envs.errors import InvalidConfig

        raise InvalidConfig("view: name a scene (e.g. `meshmimic view CB2`) or give --policy")
    server = None
    if not offscreen:
        # serve the page first: the browser loads viser's client while the world is built
        from meshmimic_envs.view.app import start_server

        server = start_server(args.host, args.port, args.renderer)
        trace("server listening")
        url = f"http://{server.get_host()}:{server.get_port()}/"
        if not args.record:
            print(
                f"meshmimic view: serving {url} ({_since_start()}); building the scene", flush=True
            )
            if not any(Path("/dev/dri").glob("renderD*")):
                print(
                    "meshmimic view: no GPU on this machine: a browser here draws in software "
                    "(the page's software-renderer mode, docs/view.md); "
                    f"{url}?fixedDpr=0.5 draws more frames at half the resolution",
                    flush=True,
                )
    shown = key = None
    try:
        if server is not None and not args.policy and not args.record:
            shown, key = _first_frame(args, server, starts)
        playback, scene = _playback(args, starts)
        trace("playback built")
        if offscreen:
            return _record_offscreen(args, playback, scene)
        from meshmimic_envs.view.app import ViewApp

        app = ViewApp(
            playback,
            server=server,
            playing=not args.paused and not args.record,
            speed=args.speed,
            human_offset=tuple(args.human_offset),
            shown=shown,
            first_key=key if shown is None else None,
        )
    except BaseException:
        if server is not None:
            server.stop()
        raise
    trace("scene sent")
    if not args.no_human:
        _human(args, playback, scene, app, key)
    if args.record:
        from meshmimic_envs.view.record import record

        stats = record(
            app,
            args.record,
            via="browser",
            width=args.width,
            height=args.height,
            stride=args.stride,
        )
        app.close()
        print(
            f"{args.record}: {stats['frames']} frames in {stats['seconds']} s "
            f"({stats['s_per_frame']} s a frame, {stats['via']})"
        )
        return 0
    print(
        f"meshmimic view: {playback.title}, {playback.num_robots} robot(s), "
        f"{playback.num_frames} frames at {playback.fps:g} Hz; scene sent to {app.url} "
        f"({_since_start()}; Ctrl+C to quit)",
        flush=True,
    )
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
    return 0


def _first_frame(args, server, starts):
    """``(shown, key)``: the scene view's cached first frame sent to the page (None when there
    is none yet) and its cache key (None for a scene that does not load: the build says why)."""
    from meshmimic_envs.scenes.scene import scene_folder
    from meshmimic_envs.view.first import first_key, load_first, show

    try:
        key = first_key(scene_folder(args.scene), starts, args.spacing)
    except MeshMimicError:
        return None, None
    first = load_first(key)
    if first is None:
        return None, key
    shown = show(server, first, playing=not args.paused)
    trace("first frame sent")
    shown.wait()  # the page draws it before the world is built on the same cores
    return shown, key


def _human(args, playback, scene, app, key: str | None) -> None:
    """The human stick figure: from the cache beside the first frame's (:mod:`.first`), else
    sourced in the background (importing the scene recipes' sources loads torch: seconds) and
    cached for the next start."""
    from meshmimic_envs.view.first import load_human, save_human
    from meshmimic_envs.view.playback import load_human_async

    cached = load_human(key) if key is not None else None
    if cached is not None:
        playback.human = cached
        app.show_human()
        return

    def ready() -> None:
        app.show_human()
        if key is not None:
            save_human(key, playback.human)

    load_human_async(playback, scene, on_ready=ready).join(None if args.record else 0.0)


def _playback(args, starts):
    from meshmimic_envs.view.playback import scene_playback

    if args.policy:
        from meshmimic_envs.view.rollout import load_policy_source, rollout_playback

        bundle = load_policy_source(args.policy)
        scene = load_scene(args.scene or bundle.metadata.clip_id)
        playback = rollout_playback(
            bundle, scene=scene.name, starts=starts, seconds=args.seconds, spacing=args.spacing
        )
    else:
        scene = load_scene(args.scene)
        trace("scene loaded")
        playback = scene_playback(scene, starts=starts, spacing=args.spacing)
    return playback, scene


def _record_offscreen(args, playback, scene) -> int:
    from meshmimic_envs.view.playback import human_track
    from meshmimic_envs.view.record import record

    if not args.no_human:
        try:
            playback.human = human_track(scene, scene.clip.num_frames, float(scene.clip.fps))
        except Exception as exc:  # a missing capture file must not stop the video
            print(f"meshmimic view: no human motion for {scene.name}: {exc}", flush=True)
    stats = record(
        playback,
        args.record,
        via="mujoco",
        width=args.width,
        height=args.height,
        stride=args.stride,
        human_offset=tuple(args.human_offset),
    )
    print(
        f"{args.record}: {stats['frames']} frames in {stats['seconds']} s "
        f"({stats['s_per_frame']} s a frame, {stats['via']})"
    )
    return 0


def register(sub) -> None:
    p = sub.add_parser(
        "view",
        help="see a scene, its clip and policy rollouts in the browser (needs the [view] extra)",
        description=sys.modules[__name__].__doc__.split("\n\n")[0],
    )
    p.add_argument(
        "scene", nargs="?", help="scene name or folder (default with --policy: its clip)"
    )
    p.add_argument(
        "--policy",
        help="a policy bundle folder (policy.onnx + metadata.json) or a training run folder: "
        "its rollouts with the reference as a ghost and the reward terms plotted",
    )
    p.add_argument(
        "--start",
        default="0",
        help="start frame(s), comma-separated: one robot each, side by side (default 0)",
    )
    p.add_argument("--seconds", type=float, default=None, help="rollout length (default: clip)")
    p.add_argument(
        "--spacing",
        type=float,
        default=None,
        help="metres between robots side by side (default: the terrain's width + 0.5, >= 1.2)",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default localhost)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0: any free port)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (1: the clip's rate)")
    p.add_argument("--paused", action="store_true", help="start paused")
    p.add_argument("--no-human", action="store_true", help="do not draw the human motion")
    p.add_argument(
        "--human-offset",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "Z"),
        help="where the human stick figure is drawn relative to its capture (m; default 0 0 0)",
    )
    p.add_argument(
        "--record",
        metavar="OUT.mp4",
        help="render the timeline into an mp4 and exit (see --record-via)",
    )
    p.add_argument(
        "--record-via",
        choices=("mujoco", "browser"),
        default="mujoco",
        help="--record's renderer: MuJoCo's offscreen renderer (default, fast) or the viewer's "
        "page in a headless Chromium (its exact picture with labels, seconds a frame)",
    )
    p.add_argument(
        "--renderer",
        choices=("auto", "software", "full"),
        default="auto",
        help="the page's drawing: 'software' (no multisampling, diffuse materials, a finite "
        "floor grid: several times the frames on a software WebGL), 'full' (viser's own), or "
        "'auto' (default: software when the browser's WebGL has no GPU); ?renderer= in the URL "
        "overrides",
    )
    p.add_argument("--width", type=int, default=640, help="--record width (pixels)")
    p.add_argument("--height", type=int, default=480, help="--record height (pixels)")
    p.add_argument("--stride", type=int, default=1, help="--record every n-th frame")
    p.set_defaults(func=_view)
