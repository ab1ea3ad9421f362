"""``meshmimic view SCENE [--policy BUNDLE|RUN] [--start 0,100,200] [--record out.mp4]``: a scene,
its reference clip and policy rollouts in the browser (docs/view.md)."""

from __future__ import annotations

import sys
import time

T0 = time.perf_counter()  # the command's start, for the "first frame" line


def _starts(text: str) -> list[int]:
    from meshmimic_envs.errors import InvalidConfig

    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise InvalidConfig(
            f"--start {text!r}: expected frame numbers separated by commas, e.g. 0,100,200"
        ) from None


def _require_viewer() -> None:
    from meshmimic_envs.errors import MeshMimicError

    try:
        import mjviser  # noqa: F401
        import viser  # noqa: F401
    except ModuleNotFoundError as exc:
        raise MeshMimicError(
            f"meshmimic view needs the viewer extra ({exc.name} is missing): "
            "pip install 'meshmimic-envs[view]'"
        ) from None


def _view(args) -> int:
    _require_viewer()
    from meshmimic_envs.scenes import load_scene
    from meshmimic_envs.view.app import ViewApp
    from meshmimic_envs.view.playback import load_human_async, scene_playback

    starts = _starts(args.start)
    if args.policy:
        from meshmimic_envs.view.rollout import load_policy_source, rollout_playback

        bundle = load_policy_source(args.policy)
        scene = load_scene(args.scene or bundle.metadata.clip_id)
        playback = rollout_playback(
            bundle, scene=scene.name, starts=starts, seconds=args.seconds, spacing=args.spacing
        )
    else:
        if not args.scene:
            from meshmimic_envs.errors import InvalidConfig

            raise InvalidConfig("view: name a scene (e.g. `meshmimic view CB2`) or give --policy")
        scene = load_scene(args.scene)
        playback = scene_playback(scene, starts=starts, spacing=args.spacing)
    app = ViewApp(
        playback,
        host=args.host,
        port=args.port,
        playing=not args.paused and not args.record,
        speed=args.speed,
        human_offset=tuple(args.human_offset),
    )
    if not args.no_human:
        load_human_async(playback, scene, on_ready=app.show_human).join(
            None if args.record else 0.0
        )
    if args.record:
        from meshmimic_envs.view.record import record

        stats = record(app, args.record, width=args.width, height=args.height, stride=args.stride)
        app.close()
        print(
            f"{args.record}: {stats['frames']} frames in {stats['seconds']} s "
            f"({stats['s_per_frame']} s a frame)"
        )
        return 0
    print(
        f"meshmimic view: {playback.title}, {playback.num_robots} robot(s), "
        f"{playback.num_frames} frames at {playback.fps:g} Hz; serving {app.url} "
        f"(ready {time.perf_counter() - T0:.1f} s after start; Ctrl+C to quit)",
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
    p.add_argument("--spacing", type=float, default=1.2, help="metres between robots (along y)")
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
        help="render the timeline through a headless Chromium into an mp4 and exit",
    )
    p.add_argument("--width", type=int, default=640, help="--record width (pixels)")
    p.add_argument("--height", type=int, default=480, help="--record height (pixels)")
    p.add_argument("--stride", type=int, default=1, help="--record every n-th frame")
    p.set_defaults(func=_view)
