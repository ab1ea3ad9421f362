"""``meshmimic view``: time to the first frame on screen, playback rate, and ``--record`` against
the MuJoCo offscreen path, measured side by side.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl python benchmarks/view.py [--scene CB2] [--frames 12]

1. **First frame.** ``python -m meshmimic_envs.cli view SCENE --paused --port P`` starts as a
   subprocess; the clock starts just before it. "scene served" is when it prints its URL (the
   world is built and its first frame sent to the server); a headless Chromium (SwiftShader
   WebGL) then opens the page and is screenshot until the robot and the terrain are on screen
   (the test's pixel check): "first frame on screen". Repeated ``--rounds`` times (medians). The
   CPU seconds the viewer (and Chromium's processes) used until then are read from ``/proc``: on
   a loaded machine they say what a quiet one would need, where wall time does not.
2. **Playback rate.** An in-process viewer at 1x with a Chromium client connected: timeline frames
   advanced per wall-clock second over 3 s (less than the clip), against the clip's rate.
3. **Record.** The same clip frames, alternated: the viewer's browser render (viser
   ``get_render`` from the Chromium client) against today's offscreen path (``render_mode=
   "rgb_array"`` of the env: ``mujoco.Renderer``, shadows and reflections off, the ghost added),
   at the same size. Medians of the seconds a frame.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_seconds(root: int) -> float:
    """CPU seconds (user + system) used so far by process ``root`` and its live descendants."""
    tick = os.sysconf("SC_CLK_TCK")
    stats = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            stats[int(d.name)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick)
    tree, grew = {root}, True
    while grew:
        more = {pid for pid, (ppid, _) in stats.items() if ppid in tree} - tree
        grew, tree = bool(more), tree | more
    return sum(stats[p][1] for p in tree if p in stats)


def _drawn(image) -> bool:
    from test_view import _drawn as drawn  # the test's pixel check

    return drawn(image)


def first_frame(scene: str, timeout: float = 180.0) -> dict:
    from meshmimic_envs.view.browser import HeadlessBrowser

    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "meshmimic_envs.cli", "view", scene, "--paused"]
    proc = subprocess.Popen(
        [*cmd, "--port", str(port)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        url = f"http://127.0.0.1:{port}/"
        for line in proc.stdout:  # "meshmimic view: ... serving URL": the scene is sent
            if "serving" in line:
                break
        else:
            raise RuntimeError("the viewer did not start")
        ready = time.perf_counter() - t0
        served_cpu = _cpu_seconds(proc.pid)
        shown, shown_cpu = float("nan"), float("nan")
        with HeadlessBrowser(url, width=900, height=600) as browser:
            while time.perf_counter() - t0 < timeout:
                image = browser.screenshot()
                if _drawn(image):
                    shown = time.perf_counter() - t0
                    shown_cpu = _cpu_seconds(proc.pid) + _cpu_seconds(browser.proc.pid)
                    break
                time.sleep(0.1)
            else:  # keep the last picture of a page that never drew
                from PIL import Image

                Image.fromarray(image).save(f"view_first_frame_timeout_{port}.png")
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    return {
        "scene_served_s": ready,
        "first_frame_s": shown,
        "served_cpu_s": served_cpu,
        "first_frame_cpu_s": shown_cpu,
    }


def playback_rate(app, seconds: float = 3.0) -> float:
    """Timeline frames a wall second at 1x, over less than the clip (no wrap-around)."""
    seconds = min(seconds, 0.8 * app.playback.num_frames / app.playback.fps)
    app.loop = False
    app.set_frame(0)
    app.play(1.0)
    f0, t0 = app.frame, time.perf_counter()
    time.sleep(seconds)
    f1, t1 = app.frame, time.perf_counter()
    app.pause()
    return (f1 - f0) / (t1 - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="CB2")
    ap.add_argument("--frames", type=int, default=12, help="frames per record path")
    ap.add_argument("--rounds", type=int, default=3, help="first-frame rounds")
    ap.add_argument("--first-frame-only", action="store_true", help="skip playback and record")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args()

    import gymnasium as gym

    import meshmimic_envs  # noqa: F401
    from meshmimic_envs.scenes import load_scene
    from meshmimic_envs.view.app import ViewApp
    from meshmimic_envs.view.browser import HeadlessBrowser
    from meshmimic_envs.view.playback import scene_playback

    print(f"load: {os.getloadavg()} on {os.cpu_count()} cores", flush=True)
    rows = []
    for _ in range(args.rounds):
        rows.append(first_frame(args.scene))
        print({k: round(v, 2) for k, v in rows[-1].items()}, flush=True)
    ready = statistics.median(r["scene_served_s"] for r in rows)
    shown = statistics.median(r["first_frame_s"] for r in rows)  # NaN: a page that never drew
    served_cpu = statistics.median(r["served_cpu_s"] for r in rows)
    shown_cpu = statistics.median(r["first_frame_cpu_s"] for r in rows)

    if args.first_frame_only:
        print(f"| scene served | {ready:.1f} s | first frame | {shown:.1f} s |")
        print(
            f"| CPU until served | {served_cpu:.1f} s | CPU until first frame | {shown_cpu:.1f} s |"
        )
        return 0
    scene = load_scene(args.scene)
    app = ViewApp(scene_playback(scene), port=0, playing=False)
    env = gym.make(
        f"MeshMimic-{args.scene}-v0",
        render_mode="rgb_array",
        play=True,
        width=args.width,
        height=args.height,
    )
    env.reset(seed=0)
    base = env.unwrapped
    picks = np.linspace(0, scene.clip.num_frames - 1, args.frames).astype(int)
    browser_s, mujoco_s = [], []
    try:
        with HeadlessBrowser(app.url, width=args.width + 40, height=args.height + 200):
            app.wait_for_client(120)
            rate = playback_rate(app)
            client = next(iter(app.server.get_clients().values()))
            client.get_render(args.height, args.width, timeout=300)  # warm: the scene is loaded
            env.render()  # warm: the GL context and the renderer
            for f in picks:
                t = time.perf_counter()
                app.set_frame(int(f))
                client.get_render(args.height, args.width, timeout=300)
                browser_s.append(time.perf_counter() - t)
                t = time.perf_counter()
                base.set_reference_state(int(f))
                env.render()
                mujoco_s.append(time.perf_counter() - t)
    finally:
        app.close()
        env.close()
    b, m = statistics.median(browser_s), statistics.median(mujoco_s)
    print(f"\nload after: {os.getloadavg()}")
    print("| measure | value |")
    print("|---|---|")
    print(
        f"| `meshmimic view {args.scene}`: scene served (median of {args.rounds}) | {ready:.1f} s |"
    )
    print(f"| first frame on screen in headless Chromium | {shown:.1f} s |")
    print(f"| CPU time until served (viewer) | {served_cpu:.1f} s |")
    print(f"| CPU time until the first frame (viewer + Chromium) | {shown_cpu:.1f} s |")
    print(f"| playback at 1x | {rate:.1f} frames/s (clip: {scene.clip.fps:g}) |")
    print(f"| record, browser render {args.width}x{args.height} | {b:.2f} s a frame |")
    print(f"| record, MuJoCo offscreen (env render) | {m:.2f} s a frame |")
    print(f"| offscreen / browser | {m / b:.2f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
