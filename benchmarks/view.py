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
   ``open browser`` (Chromium started on ``about:blank`` and settled before the command, sent to
   the URL when it is printed: a user's browser that is already open), ``cold browser`` (Chromium
   started when the URL is printed), ``new first start`` (the cached first frames deleted first:
   the world is built before anything is drawn) and, with ``--baseline``, ``old`` (the older
   checkout, on the same WebGL unless ``--baseline-gl``). ``--timeline`` prints each run's time
   line: the viewer's ``MESHMIMIC_VIEW_TRACE`` moments and the page's own. CPU seconds of the
   viewer and of Chromium's processes until then come from ``/proc``: on a loaded machine they
   say what a quiet one needs, where wall time does not.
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
  const now = () => performance.timeOrigin + performance.now();
  const mm = window.__mm = {frames: [], draws: 0, events: {}, msgs: 0, links: 0, link_ms: 0,
                            long_ms: 0, long_n: 0};
  const ev = k => { if (!(k in mm.events)) mm.events[k] = now(); };
  ev('page: document created');
  document.addEventListener('DOMContentLoaded', () => ev('page: DOMContentLoaded'));
  window.addEventListener('load', () => ev('page: load event'));
  try {
    new PerformanceObserver(l => { for (const e of l.getEntries()) {
      mm.long_ms += e.duration; mm.long_n++; } }).observe({type: 'longtask', buffered: true});
  } catch (e) {}
  const W = window.Worker;  // viser's websocket lives in a worker: count what it posts
  window.Worker = class extends W { constructor(...a) { super(...a); ev('page: worker started');
    this.addEventListener('message', () => { ev('page: first worker message'); mm.msgs++;
      mm.last_msg = now(); }); } };
  for (const C of [WebGLRenderingContext, WebGL2RenderingContext]) {
    const calls = ['drawElements', 'drawArrays', 'drawElementsInstanced', 'drawArraysInstanced'];
    for (const f of calls) {
      const o = C.prototype[f];
      if (o) C.prototype[f] = function (...a) { mm.draws++; return o.apply(this, a); };
    }
    const gp = C.prototype.getProgramParameter;  // three.js waits here for each link
    C.prototype.getProgramParameter = function (...a) {
      const t = performance.now(); const r = gp.apply(this, a);
      mm.link_ms += performance.now() - t; return r; };
    const lp = C.prototype.linkProgram;
    C.prototype.linkProgram = function (...a) { mm.links++; ev('page: first shader link');
      return lp.apply(this, a); };
  }
  const raf = window.requestAnimationFrame.bind(window);
  let last = 0;
  window.requestAnimationFrame = cb => raf(t => {
    const t0 = performance.now();
    cb(t);
    if (mm.draws > last) {
      mm.frames.push([performance.timeOrigin + t0, mm.draws - last, performance.now() - t0]);
      if (mm.draws - last >= 20) ev('page: first frame with >= 20 draw calls');
    }
    last = mm.draws;
  });
})()
"""
"""Counts the page's WebGL draw calls per animation frame in ``window.__mm.frames`` (``[epoch ms,
draw calls, ms in the frame's callbacks]``) and notes the time line's page events (epoch ms, the
clock of the viewer's ``MESHMIMIC_VIEW_TRACE`` lines) in ``window.__mm.events``: the document,
viser's worker and its first message, the first shader link, the first big frame; also the
shader links' count and blocking time and the main thread's long tasks."""


_CANVAS_SIZE = """(() => { const c = [...document.querySelectorAll('canvas')]
  .sort((a, b) => b.width * b.height - a.width * a.height)[0];
  return c ? `${c.width}x${c.height}` : '?'; })()"""
"""The 3D view's drawing-buffer size in pixels (the page's largest canvas)."""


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


def _settle(pid: int, timeout: float = 15.0) -> None:
    """Wait until process ``pid`` and its children use under 5 % of a core (a browser that has
    finished starting)."""
    end, last = time.monotonic() + timeout, _cpu_seconds(pid)
    while time.monotonic() < end:
        time.sleep(0.5)
        now = _cpu_seconds(pid)
        if now - last < 0.025:
            return
        last = now


def _drawn(image) -> bool:
    from test_view import _drawn as drawn  # the test's pixel check

    return drawn(image)


def _frames(browser) -> list:
    try:
        return json.loads(browser.evaluate("JSON.stringify((window.__mm || {}).frames || [])"))
    except Exception:  # between two documents while the page navigates
        return []


def wait_drawn(browser, t0: float, timeout: float) -> float:
    """Seconds from ``t0`` until a screenshot shows the robot and the terrain (NaN: never); the
    time is when that screenshot was asked for."""
    seen, last_shot = 0, time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        frames = _frames(browser)
        big = sum(1 for f in frames if f[1] >= 20)
        if big > seen or time.perf_counter() - last_shot > 3.0:  # a new frame, or now and then
            seen, asked = big, time.perf_counter()
            if _drawn(browser.screenshot()):
                return asked - t0
            last_shot = time.perf_counter()
        time.sleep(0.05)
    return float("nan")


def open_browser(gl: str | None = None, **size):
    """A headless Chromium on ``about:blank`` that counts draw calls in every page it opens."""
    from meshmimic_envs.view.browser import HeadlessBrowser

    browser = HeadlessBrowser("about:blank", gl=gl, **size)
    browser.call("Page.enable")
    browser.call("Page.addScriptToEvaluateOnNewDocument", source=DRAW_COUNTER)
    return browser


def _read_trace(stream, events: dict, lines: list) -> None:
    """The viewer's ``MESHMIMIC_VIEW_TRACE`` lines (epoch seconds) into ``events``."""
    for line in stream:
        lines.append(line)
        if line.startswith("meshmimic view trace: "):
            name, stamp = line[len("meshmimic view trace: ") :].rsplit(" ", 1)
            events.setdefault("viewer: " + name, float(stamp))


def first_frame(
    scene: str,
    mode: str,
    baseline: Path | None,
    timeout: float = 240.0,
    baseline_gl: str | None = None,
    extra: tuple[str, ...] = (),
) -> dict:
    """One start of the viewer to its first frame on screen (see the module); ``events``: the
    time line (seconds after the command), from the viewer's trace and the page's counters."""
    import threading

    port = _free_port()
    root = baseline if mode.startswith("old") else REPO
    if "first start" in mode:  # as at a first start: no cached first frame (it is recorded)
        from meshmimic_envs.assets import cache_dir

        for path in (cache_dir() / "view").glob("first-*.npz"):
            path.unlink()
    env = {**os.environ, "PYTHONPATH": str(root), "MESHMIMIC_VIEW_TRACE": "1"}
    gl = baseline_gl if mode.startswith("old") else None
    cmd = [sys.executable, "-m", "meshmimic_envs.cli", "view", scene, "--paused", *extra]
    browser, trace, lines = None, {}, []
    if mode.endswith("open browser"):  # already open: started and settled before the command
        browser = open_browser(gl, width=900, height=600)
        _settle(browser.proc.pid)
    browser_cpu0 = _cpu_seconds(browser.proc.pid) if browser is not None else 0.0
    t0, epoch0 = time.perf_counter(), time.time()
    proc = subprocess.Popen(
        [*cmd, "--port", str(port)],
        env=env,
        cwd=root,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    reader = threading.Thread(target=_read_trace, args=(proc.stderr, trace, lines), daemon=True)
    reader.start()
    try:
        url = f"http://127.0.0.1:{port}/"
        for line in proc.stdout:  # the first "serving" line: the page can be loaded
            if "serving" in line:
                break
        else:
            raise RuntimeError("the viewer did not start: " + "".join(lines[-5:]))
        served = time.perf_counter() - t0
        if browser is None:
            browser = open_browser(gl, width=900, height=600)
        browser.navigate(url)
        shown = wait_drawn(browser, t0, timeout)
        viewer_cpu = _cpu_seconds(proc.pid)
        browser_cpu = _cpu_seconds(browser.proc.pid) - browser_cpu0
        page = json.loads(browser.evaluate("JSON.stringify(window.__mm)") or "{}")
    finally:
        if browser is not None:
            browser.close()
        proc.terminate()
        proc.wait(timeout=30)
    events = {k: v - epoch0 for k, v in trace.items()}
    events.update({k: v / 1000.0 - epoch0 for k, v in page.get("events", {}).items()})
    before = [f for f in page.get("frames", []) if f[0] / 1000.0 - epoch0 <= shown]
    if before:
        events["page: last frame drawn before the screenshot"] = before[-1][0] / 1000.0 - epoch0
    events["screenshot shows robot and terrain"] = shown
    return {
        "served_s": served,
        "first_frame_s": shown,
        "viewer_cpu_s": viewer_cpu,
        "browser_cpu_s": browser_cpu,
        "events": events,
        "page": {k: page.get(k) for k in ("msgs", "links", "link_ms", "long_ms", "long_n")},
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
    s0, (u0, r0) = app.sends, _updated(browser)
    time.sleep(seconds)
    f1, t1, d1 = app.frame, time.perf_counter(), len(_frames(browser))
    s1, (u1, r1) = app.sends, _updated(browser)
    app.pause()
    dt = t1 - t0
    playback_rate.last = ((s1 - s0) / dt, (u1 - u0) / dt, (r1 - r0) / dt if r1 else None)
    return (f1 - f0) / (t1 - t0), (d1 - d0) / (t1 - t0)


def _updated(browser) -> tuple[int, int]:
    """Frames the page drew after applying scene updates (its drawn-frame reports), and the
    frames its renderer drew (software mode: the ones not skipped), :mod:`.client`'s counts."""
    got = browser.evaluate("(v => [v.drawn || 0, v.renders || 0])(window.__meshmimicView || {})")
    return int(got[0]), int(got[1])


def playback_modes(app, browser, args) -> int:
    """Playback at 1x in each of ``args.renderers`` (the page's ``?renderer=``), alternated
    ``args.rounds`` times in one browser; a table of medians."""
    paths = args.pose_sends.split(",")
    modes = [f"{m} {p}" if len(paths) > 1 else m for m in args.renderers.split(",") for p in paths]
    rows: dict[str, list[tuple]] = {m: [] for m in modes}
    for r in range(args.rounds):
        for mode in modes:
            mode, _, path = mode.partition(" ")
            path = path or paths[0]
            app.fast_poses, app.paced = path in ("new", "fast"), path == "new"
            query = [f"renderer={mode}"] + (["redraw=always"] if path == "old" else [])
            if args.fixed_dpr:
                query.append(f"fixedDpr={args.fixed_dpr:g}")
            app.pause()
            browser.navigate(app.url + "?" + "&".join(query))
            wait_drawn(browser, time.perf_counter(), 240)
            time.sleep(2.0)  # the deferred elements, the shaders compiled
            info = json.loads(browser.evaluate("JSON.stringify(window.__meshmimicView || {})"))
            c0, p0, t0 = _cpu_seconds(browser.proc.pid), time.process_time(), time.perf_counter()
            rate, drawn = playback_rate(app, browser)
            c1, p1, t1 = _cpu_seconds(browser.proc.pid), time.process_time(), time.perf_counter()
            # CPU ms of Chromium (all its processes) and of the viewer's process a drawn frame
            per = 1000 * (c1 - c0) / max(drawn * (t1 - t0 - 1.0), 1)
            viewer = 1000 * (p1 - p0) / max(drawn * (t1 - t0 - 1.0), 1)
            load = os.getloadavg()[0]
            mode = f"{mode} {path}" if len(paths) > 1 else mode
            sends, updated, _ = playback_rate.last
            cores = (c1 - c0) / (t1 - t0)  # Chromium's CPU, in cores
            rows[mode].append(
                (rate, drawn, browser.evaluate(_CANVAS_SIZE), load, per, viewer, sends, updated)
                + (cores,)
            )
            print(
                f"round {r} {mode}: {rate:.1f} timeline frames/s, {sends:.1f} pose batches "
                f"sent/s, {updated:.1f} frames/s drawn with new poses, {drawn:.1f} drawn/s at "
                f"{rows[mode][-1][2]} (mode {info.get('mode')}, antialias "
                f"{info.get('antialias')}); CPU a drawn frame: Chromium {per:.0f} ms, viewer "
                f"{viewer:.0f} ms; Chromium {cores:.2f} cores; load {load:.1f}",
                flush=True,
            )
    print(f"\nplayback at 1x, {args.scene}, medians of {args.rounds}; load {os.getloadavg()}")
    print(
        "| page mode | drawing buffer | timeline frames/s (server) | pose batches sent/s "
        "| frames drawn/s with new poses | frames drawn/s "
        "| CPU ms a drawn frame, Chromium / viewer | Chromium cores | load |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for mode in modes:
        rs = rows[mode]
        drawn = ", ".join(f"{x[1]:.1f}" for x in rs)
        print(
            f"| {mode} | {rs[-1][2]} | {statistics.median(x[0] for x in rs):.1f} | "
            f"{statistics.median(x[6] for x in rs):.1f} | "
            f"{statistics.median(x[7] for x in rs):.1f} | "
            f"**{statistics.median(x[1] for x in rs):.1f}** ({drawn}) | "
            f"{statistics.median(x[4] for x in rs):.0f} / {statistics.median(x[5] for x in rs):.0f}"
            f" | {statistics.median(x[8] for x in rs):.2f}"
            f" | {min(x[3] for x in rs):.1f}-{max(x[3] for x in rs):.1f} |"
        )
    return 0


def print_timeline(row: dict) -> None:
    """The time line of one first-frame run, in seconds after the command."""
    for name, t in sorted(row["events"].items(), key=lambda kv: kv[1]):
        print(f"  {t:7.2f} s  {name}")
    p = row["page"]
    print(
        f"  page: {p['msgs']} worker messages, {p['links']} shader programs linked "
        f"({p['link_ms']:.0f} ms waiting), {p['long_n']} long tasks ({p['long_ms']:.0f} ms)",
        flush=True,
    )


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
    ap.add_argument(
        "--fixed-dpr",
        type=float,
        default=None,
        help="open the page with viser's ?fixedDpr= (its pixel ratio; default: viser's adaptive)",
    )
    ap.add_argument(
        "--renderers",
        default=None,
        help="playback only: comma-separated page modes (?renderer=, e.g. software,full), "
        "measured alternately --rounds times in one browser, medians",
    )
    ap.add_argument(
        "--pose-sends",
        default="new",
        help="how poses are sent while playing, alternated: new (ClipPoses, one message a mesh "
        "group, paced by the page's drawn frames, the page skipping frames with nothing new), "
        "fast (one message a group only), old (mjviser's update_from_arrays at every "
        "timeline step, the page drawing as viser does: ?redraw=always), e.g. old,new",
    )
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument(
        "--timeline",
        action="store_true",
        help="print each first-frame run's time line (viewer trace and page events)",
    )
    args = ap.parse_args()

    print(f"load: {os.getloadavg()} on {os.cpu_count()} cores", flush=True)
    modes = ["new, open browser", "new, cold browser", "new first start, open browser"]
    if args.baseline:
        modes = [
            "new, open browser",
            "old, open browser",
            "new, cold browser",
            "old, cold browser",
            "new first start, open browser",
        ]
    rows: dict[str, list[dict]] = {m: [] for m in modes}
    for _ in range(0 if args.skip_first_frame else args.rounds):
        for mode in modes:
            row = first_frame(args.scene, mode, args.baseline, baseline_gl=args.baseline_gl)
            rows[mode].append(row)
            print(mode, {k: round(v, 2) for k, v in row.items() if isinstance(v, float)})
            if args.timeline:
                print_timeline(row)
    if rows[modes[0]]:
        print(f"\nfirst frame, {args.scene}, medians of {args.rounds}; load {os.getloadavg()}")
        print("| mode | page served | first frame on screen | CPU viewer | CPU Chromium |")
        print("|---|---|---|---|---|")
        for mode in modes:
            med = {
                k: statistics.median(r[k] for r in rows[mode])
                for k, v in rows[mode][0].items()
                if isinstance(v, float)
            }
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
        # the test's window: the robot stands clear of the control panel (the pixel check)
        size = dict(width=900, height=600) if args.playback_only else {}
        size = size or dict(width=max(args.width + 40, 900), height=args.height + 200)
        with open_browser(**size) as b:
            if args.playback_only and args.renderers:
                return playback_modes(app, b, args)
            b.navigate(app.url + (f"?fixedDpr={args.fixed_dpr:g}" if args.fixed_dpr else ""))
            app.wait_for_client(120)
            wait_drawn(b, time.perf_counter(), 240)
            rate, drawn_rate = playback_rate(app, b)
            canvas = b.evaluate(_CANVAS_SIZE)
            if args.playback_only:
                print(
                    f"playback at 1x: {rate:.1f} timeline frames/s (server), {drawn_rate:.1f} "
                    f"frames/s drawn (browser) at {canvas} pixels; load {os.getloadavg()}",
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
