"""``meshmimic view``: time to the first frame on screen, playback rate, and ``--record``'s two
renderers against the old offscreen path, measured side by side.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl python benchmarks/view.py [--scene CB2] [--rounds 3]
        [--baseline DIR]   # an older checkout (e.g. `git archive <commit> | tar -x -C DIR`)

1. **First frame.** ``python -m meshmimic_envs.cli view SCENE --paused --port P`` starts as a
   subprocess; the clock starts just before it. Its first "serving" line is when the page can be
   loaded (this version serves the page before it builds the world; an older one only once the
   scene was sent). A headless Chromium then loads the page and is watched until a screenshot
   shows the robot and the terrain (the test's pixel check): "first frame on screen". The page
   counts its own WebGL draw calls per animation frame (a script added before the page loads), and
   a screenshot is taken only after a frame with at least 20 draw calls, so that screenshots (each
   of which draws the page again) do not slow the draw they wait for. Modes, alternated each round:
   ``new, open browser`` (Chromium started with the command, on ``about:blank``, sent to the URL
   when it is printed: a user's browser that is already open), ``new, cold browser`` (Chromium
   started when the URL is printed) and, with ``--baseline``, ``old`` (the older checkout, its
   browser started cold on SwiftShader, as the old benchmark did). CPU seconds of the viewer and of
   Chromium's processes until then come from ``/proc``: on a loaded machine they say what a quiet
   one needs, where wall time does not.
2. **Playback rate.** An in-process viewer at 1x with a Chromium client: timeline frames advanced
   per wall-clock second (the server's update rate), and animation frames with draw calls the
   browser rendered per second, over 3 s, against the clip's rate.
3. **Record.** The same clip frames, alternated: ``--record``'s MuJoCo offscreen renderer
   (:class:`OffscreenView`, the default), its browser renderer (viser ``get_render`` from a
   Chromium client) and the old offscreen path (``env.render()``, ``mujoco.Renderer`` of the env
   with the full meshes, the ghost added), at the same size. Medians of the seconds a frame.
"""

from __future__ import annotations

import argparse
import json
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

DRAW_COUNTER = r"""
(() => {
  const mm = window.__mm = {frames: [], draws: 0};
  for (const C of [WebGLRenderingContext, WebGL2RenderingContext]) {
    const calls = ['drawElements', 'drawArrays', 'drawElementsInstanced', 'drawArraysInstanced'];
    for (const f of calls) {
      const o = C.prototype[f];
      if (o) C.prototype[f] = function (...a) { mm.draws++; return o.apply(this, a); };
    }
  }
  const raf = window.requestAnimationFrame.bind(window);
  let last = 0;
  window.requestAnimationFrame = cb => raf(t => {
    cb(t);
    if (mm.draws > last) mm.frames.push([performance.now(), mm.draws - last]);
    last = mm.draws;
  });
})()
"""
"""Counts the page's WebGL draw calls per animation frame in ``window.__mm.frames``."""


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


def _frames(browser) -> list:
    try:
        return json.loads(browser.evaluate("JSON.stringify((window.__mm || {}).frames || [])"))
    except Exception:  # between two documents while the page navigates
        return []


def wait_drawn(browser, t0: float, timeout: float) -> float:
    """Seconds from ``t0`` until a screenshot shows the robot and the terrain (NaN: never)."""
    seen, last_shot = 0, time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        frames = _frames(browser)
        big = sum(1 for _, n in frames if n >= 20)
        if big > seen or time.perf_counter() - last_shot > 3.0:  # a new frame, or now and then
            seen, last_shot = big, time.perf_counter()
            if _drawn(browser.screenshot()):
                return time.perf_counter() - t0
        time.sleep(0.05)
    return float("nan")


def open_browser(gl: str | None = None, **size):
    """A headless Chromium on ``about:blank`` that counts draw calls in every page it opens."""
    from meshmimic_envs.view.browser import HeadlessBrowser

    browser = HeadlessBrowser("about:blank", gl=gl, **size)
    browser.call("Page.enable")
    browser.call("Page.addScriptToEvaluateOnNewDocument", source=DRAW_COUNTER)
    return browser


def first_frame(
    scene: str,
    mode: str,
    baseline: Path | None,
    timeout: float = 240.0,
    baseline_gl: str | None = None,
) -> dict:
    port = _free_port()
    root = baseline if mode.startswith("old") else REPO
    env = {**os.environ, "PYTHONPATH": str(root)}
    gl = baseline_gl if mode.startswith("old") else None
    cmd = [sys.executable, "-m", "meshmimic_envs.cli", "view", scene, "--paused"]
    browser = None
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [*cmd, "--port", str(port)],
        env=env,
        cwd=root,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        if mode.endswith("open browser"):
            browser = open_browser(gl, width=900, height=600)
        url = f"http://127.0.0.1:{port}/"
        for line in proc.stdout:  # the first "serving" line: the page can be loaded
            if "serving" in line:
                break
        else:
            raise RuntimeError("the viewer did not start")
        served = time.perf_counter() - t0
        if browser is None:
            browser = open_browser(gl, width=900, height=600)
        browser.navigate(url)
        shown = wait_drawn(browser, t0, timeout)
        viewer_cpu = _cpu_seconds(proc.pid)
        browser_cpu = _cpu_seconds(browser.proc.pid)
    finally:
        if browser is not None:
            browser.close()
        proc.terminate()
        proc.wait(timeout=30)
    return {
        "served_s": served,
        "first_frame_s": shown,
        "viewer_cpu_s": viewer_cpu,
        "browser_cpu_s": browser_cpu,
    }


def playback_rate(app, browser, seconds: float = 3.0) -> tuple[float, float]:
    """(timeline frames a wall second at 1x, frames the browser drew a second), over less
    than the clip (no wrap-around)."""
    seconds = min(seconds, 0.8 * app.playback.num_frames / app.playback.fps)
    app.loop = False
    app.set_frame(0)
    time.sleep(1.0)
    app.play(1.0)
    f0, t0, d0 = app.frame, time.perf_counter(), len(_frames(browser))
    time.sleep(seconds)
    f1, t1, d1 = app.frame, time.perf_counter(), len(_frames(browser))
    app.pause()
    return (f1 - f0) / (t1 - t0), (d1 - d0) / (t1 - t0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="CB2")
    ap.add_argument("--frames", type=int, default=8, help="frames per record path")
    ap.add_argument("--rounds", type=int, default=3, help="first-frame rounds")
    ap.add_argument("--baseline", type=Path, default=None, help="an older checkout to compare")
    ap.add_argument(
        "--baseline-gl",
        default=None,
        help="the baseline's WebGL backend (default: the same as the new version's)",
    )
    ap.add_argument("--first-frame-only", action="store_true", help="skip playback and record")
    ap.add_argument("--skip-first-frame", action="store_true", help="only playback and record")
    ap.add_argument(
        "--playback-only",
        action="store_true",
        help="only the playback rate (run with PYTHONPATH=DIR to measure an older checkout)",
    )
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args()

    print(f"load: {os.getloadavg()} on {os.cpu_count()} cores", flush=True)
    modes = ["new, open browser", "new, cold browser"]
    if args.baseline:
        modes = ["new, open browser", "old, open browser", "new, cold browser", "old, cold browser"]
    rows: dict[str, list[dict]] = {m: [] for m in modes}
    for _ in range(0 if args.skip_first_frame else args.rounds):
        for mode in modes:
            rows[mode].append(
                first_frame(args.scene, mode, args.baseline, baseline_gl=args.baseline_gl)
            )
            print(mode, {k: round(v, 2) for k, v in rows[mode][-1].items()}, flush=True)
    if rows[modes[0]]:
        print(f"\nfirst frame, {args.scene}, medians of {args.rounds}; load {os.getloadavg()}")
        print("| mode | page served | first frame on screen | CPU viewer | CPU Chromium |")
        print("|---|---|---|---|---|")
        for mode in modes:
            med = {k: statistics.median(r[k] for r in rows[mode]) for k in rows[mode][0]}
            print(
                f"| {mode} | {med['served_s']:.1f} s | {med['first_frame_s']:.1f} s | "
                f"{med['viewer_cpu_s']:.1f} s | {med['browser_cpu_s']:.1f} s |"
            )
    if args.first_frame_only:
        return 0

    import gymnasium as gym

    import meshmimic_envs  # noqa: F401
    from meshmimic_envs.scenes import load_scene
    from meshmimic_envs.view.app import ViewApp
    from meshmimic_envs.view.offscreen import OffscreenView
    from meshmimic_envs.view.playback import scene_playback

    scene = load_scene(args.scene)
    app = ViewApp(scene_playback(scene), port=0, playing=False)
    env = offscreen = None
    if not args.playback_only:
        env = gym.make(
            f"MeshMimic-{args.scene}-v0",
            render_mode="rgb_array",
            play=True,
            width=args.width,
            height=args.height,
        )
        env.reset(seed=0)
        base = env.unwrapped
        offscreen = OffscreenView(scene_playback(scene), width=args.width, height=args.height)
    picks = np.linspace(0, scene.clip.num_frames - 1, args.frames).astype(int)
    times: dict[str, list[float]] = {"mujoco": [], "browser": [], "env.render": []}
    try:
        with open_browser(width=args.width + 40, height=args.height + 200) as b:
            b.navigate(app.url)
            app.wait_for_client(120)
            wait_drawn(b, time.perf_counter(), 240)
            rate, drawn_rate = playback_rate(app, b)
            if args.playback_only:
                print(
                    f"playback at 1x: {rate:.1f} timeline frames/s (server), {drawn_rate:.1f} "
                    f"frames/s drawn (browser); load {os.getloadavg()}",
                    flush=True,
                )
                return 0
            client = next(iter(app.server.get_clients().values()))
            client.get_render(args.height, args.width, timeout=300)  # warm: the scene is loaded
            env.render()  # warm: the GL context and the renderer
            offscreen.render(0)
            for f in picks:
                t = time.perf_counter()
                offscreen.render(int(f))
                times["mujoco"].append(time.perf_counter() - t)
                t = time.perf_counter()
                app.set_frame(int(f))
                client.get_render(args.height, args.width, timeout=300)
                times["browser"].append(time.perf_counter() - t)
                t = time.perf_counter()
                base.set_reference_state(int(f))
                env.render()
                times["env.render"].append(time.perf_counter() - t)
    finally:
        app.close()
        if env is not None:
            env.close()
            offscreen.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"\nload after: {os.getloadavg()}")
    print("| measure | value |")
    print("|---|---|")
    clip_fps = f"{scene.clip.fps:g}"
    print(f"| playback at 1x: timeline frames a second (server) | {rate:.1f} (clip: {clip_fps}) |")
    print(f"| playback at 1x: frames the browser drew a second | {drawn_rate:.1f} |")
    for k, label in (
        ("mujoco", "--record (MuJoCo offscreen, the default)"),
        ("browser", "--record-via browser (get_render)"),
        ("env.render", "old offscreen path (env.render(), full meshes)"),
    ):
        print(f"| {label}, {args.width}x{args.height} | {med[k]:.3f} s a frame |")
    print(f"| browser / MuJoCo offscreen | {med['browser'] / med['mujoco']:.1f}x |")
    print(f"| env.render / MuJoCo offscreen | {med['env.render'] / med['mujoco']:.1f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
