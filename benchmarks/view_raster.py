"""What a software WebGL (llvmpipe) spends a viewer frame on: one setting varied at a time.

    OMP_NUM_THREADS=1 MUJOCO_GL=egl python benchmarks/view_raster.py [--scene CB2] [--rounds 3]
        [--variants base,aa0,...]

An in-process viewer of the scene (as ``meshmimic view SCENE``) and one headless Chromium 900x600
(the tests' window) on llvmpipe. For each variant, alternated round by round, the page is loaded
afresh with the variant in its URL; a probe script added before the page's own code (DevTools
``Page.addScriptToEvaluateOnNewDocument``) applies it: WebGL context attributes (antialias,
preserveDrawingBuffer) at context creation, and, through three.js's ``__THREE_DEVTOOLS__`` hook
(which hands the renderer and the scenes to a page that defines it), a simpler material, hidden
grid / robot / terrain, see-through robot. Then, at one fixed frame, the in-page cost of a frame:
``renderer.render(scene, camera)`` followed by a 1-pixel ``readPixels`` (which waits for the
rasteriser), median ms of 15; and the real thing: frames the browser drew a second while the clip
plays at 1x for 3 s (animation frames with draw calls, the benchmark's counter), with the draw
calls and triangles of a frame. ``mode=software`` / ``mode=full`` force the viewer's own
software-renderer mode (:mod:`meshmimic_envs.view.client`), when it has one.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
sys.path.insert(0, str(REPO / "tests"))

from view import _CANVAS_SIZE, DRAW_COUNTER, _frames, wait_drawn  # noqa: E402

PROBE = r"""
(() => {
  const errs = window.__mmErrors = [];
  for (const k of ['error', 'warn']) {
    const f = console[k].bind(console);
    console[k] = (...a) => { errs.push(a.map(String).join(' ').slice(0, 3000)); f(...a); };
  }
  const cfg = Object.fromEntries(new URLSearchParams(location.search).entries());
  const gc = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, attrs) {
    if (type.startsWith('webgl') && attrs && !this.__mmProbe) {
      attrs = {...attrs};
      if (cfg.aa === '0') attrs.antialias = false;
      if (cfg.pdb === '0') attrs.preserveDrawingBuffer = false;
      window.__mmAttrs = attrs;
    }
    return gc.call(this, type, attrs);
  };
  const t3 = window.__mm3 = {renderer: null, scenes: [], last: null, patched: 0};
  const SIMPLE = `
    uniform vec3 diffuse;
    uniform float opacity;
    varying vec3 vViewPosition;
    #include <common>
    #include <color_pars_fragment>
    #include <normal_pars_fragment>
    #include <lights_pars_begin>
    void main() {
      vec4 diffuseColor = vec4(diffuse, opacity);
      #include <color_fragment>
      #ifdef FLAT_SHADED
      vec3 n = normalize(cross(dFdx(vViewPosition), dFdy(vViewPosition)));
      #else
      vec3 n = normalize(vNormal);
      n = gl_FrontFacing ? n : -n;
      #endif
      vec3 irr = ambientLightColor;
      #if NUM_DIR_LIGHTS > 0
      #pragma unroll_loop_start
      for (int i = 0; i < NUM_DIR_LIGHTS; i++) {
        irr += max(dot(n, directionalLights[i].direction), 0.0) * directionalLights[i].color;
      }
      #pragma unroll_loop_end
      #endif
      gl_FragColor = vec4(diffuseColor.rgb * irr * RECIPROCAL_PI, diffuseColor.a);
      #include <tonemapping_fragment>
      #include <colorspace_fragment>
    }`;
  const GRID = `
    varying vec3 localPosition;
    varying vec4 worldPosition;
    uniform vec3 worldCamProjPosition;
    uniform float cellSize;
    uniform float sectionSize;
    uniform vec3 cellColor;
    uniform vec3 sectionColor;
    uniform float fadeDistance;
    uniform float fadeFrom;
    uniform float cellThickness;
    uniform float sectionThickness;
    uniform vec3 planeColor;
    uniform float planeOpacity;
    void main() {
      vec2 r = localPosition.xz / cellSize;
      vec2 w = fwidth(r);
      vec2 g = abs(fract(r - 0.5) - 0.5) / w;
      float g1 = 1.0 - min(min(g.x, g.y) + 1.0 - cellThickness, 1.0);
      vec2 r2 = localPosition.xz / sectionSize;
      vec2 h = abs(fract(r2 - 0.5) - 0.5) / (w * (cellSize / sectionSize));
      float g2 = 1.0 - min(min(h.x, h.y) + 1.0 - sectionThickness, 1.0);
      float d = distance(worldCamProjPosition * vec3(fadeFrom), worldPosition.xyz);
      float fade = 1.0 - min(d / fadeDistance, 1.0);
      float a = (g1 + g2) * fade;
      a = mix(0.75 * a, a, g2);
      float pa = planeOpacity * fade;
      vec3 rgb = mix(cellColor, sectionColor, min(1.0, sectionThickness * g2)) * a
        + planeColor * pa * (1.0 - a);
      float alpha = a + pa * (1.0 - a);
      if (alpha <= 0.0) discard;
      gl_FragColor = vec4(rgb / alpha, alpha);
      #include <colorspace_fragment>
    }`;
  const apply = (scene) => {
    scene.traverse(o => {
      const m = o.material;
      if (o.isMesh && m && m.isMeshStandardMaterial && !m.__mm) {
        m.__mm = true;
        const col = o.geometry && o.geometry.attributes.color;
        const rgb = col ? [col.getX(0), col.getY(0), col.getZ(0)]
                        : [m.color.r, m.color.g, m.color.b];
        const robot = rgb[2] > rgb[0];
        o.__mmRobot = robot;
        if (cfg.mat === 'simple') {
          m.onBeforeCompile = s => { s.fragmentShader = SIMPLE; };
          m.customProgramCacheKey = () => 'mm-simple';
          m.needsUpdate = true; t3.patched++;
        }
        if (cfg.ghost === '1' && robot) {
          m.transparent = true; m.opacity = 0.4; m.depthWrite = false; m.needsUpdate = true;
        }
      }
      if (o.isMesh && m && m.uniforms && m.uniforms.fadeDistance) {
        if (cfg.grid === '0') o.visible = false;
        if (cfg.grid === 'finite') m.uniforms.infiniteGrid.value = false;
        if (cfg.grid === 'cheap' && !m.__mm) {
          m.__mm = true; m.fragmentShader = GRID; m.needsUpdate = true; t3.patched++;
        }
        if (cfg.grid === 'cheapfinite' && !m.__mm) {
          m.__mm = true; m.fragmentShader = GRID; m.needsUpdate = true; t3.patched++;
          m.uniforms.infiniteGrid.value = false;
        }
      }
      if (o.isMesh && cfg.robot === '0' && o.__mmRobot) o.visible = false;
      if (o.isMesh && cfg.terrain === '0' && o.__mmRobot === false) o.visible = false;
    });
  };
  const dt = window.__THREE_DEVTOOLS__ = new EventTarget();
  dt.addEventListener('observe', e => {
    const o = e.detail;
    if (o && o.isWebGLRenderer && !t3.renderer) {
      t3.renderer = o;
      const render = o.render.bind(o);
      o.render = (scene, camera) => {
        if (scene && scene.isScene) { t3.last = [scene, camera]; apply(scene); }
        return render(scene, camera);
      };
    }
  });
  const isRobot = (o) => {
    const col = o.geometry && o.geometry.attributes.color, m = o.material;
    const rgb = col ? [col.getX(0), col.getY(0), col.getZ(0)] : [m.color.r, m.color.g, m.color.b];
    return rgb[2] > rgb[0];
  };
  window.__mmSetup = (configs, k) => {  // two extra renderers at k x the canvas's size
    const r0 = t3.renderer, [scene, camera] = t3.last, R = r0.constructor;
    if (!t3.rs) {
      const make = (aa) => {
        const r = new R({canvas: document.createElement('canvas'), antialias: aa, alpha: true,
                         preserveDrawingBuffer: true, reversedDepthBuffer: true});
        r.toneMapping = r0.toneMapping; r.outputColorSpace = r0.outputColorSpace;
        r.setPixelRatio(1);
        return r;
      };
      t3.rs = {true: make(true), false: make(false)};
      t3.meshes = [];
      scene.traverse(o => {
        const m = o.material;
        if (!o.isMesh || !m) return;
        if (m.uniforms && m.uniforms.fadeDistance) t3.grid = o;
        else if (m.isMeshStandardMaterial && !m.map) {
          o.__std = m; o.__robot = isRobot(o);
          const c = m.clone();
          c.onBeforeCompile = sh => { sh.fragmentShader = SIMPLE; };
          c.customProgramCacheKey = () => 'mm-simple';
          o.__simple = c; t3.meshes.push(o);
        }
      });
    }
    t3.configs = configs;
    const w = r0.domElement.clientWidth, h = r0.domElement.clientHeight;
    for (const r of Object.values(t3.rs)) r.setSize(Math.round(w * k), Math.round(h * k), false);
    for (const n of Object.keys(configs)) window.__mmRun(n, 2);
    return `${Math.round(w * k)}x${Math.round(h * k)}`;
  };
  window.__mmRun = (name, n) => {  // ms of wall time a frame, over n renders
    const c = t3.configs[name], [scene, camera] = t3.last;
    for (const o of t3.meshes) {
      o.material = c.mat === 'simple' ? o.__simple : o.__std;
      o.visible = o.__robot ? c.robot !== false : c.terrain !== false;
    }
    if (t3.grid) {
      t3.grid.visible = c.grid !== 'hidden';
      t3.grid.material.uniforms.infiniteGrid.value = c.grid !== 'finite';
    }
    const r = t3.rs[c.aa !== false], gl = r.getContext(), px = new Uint8Array(4);
    const t0 = performance.now();
    for (let i = 0; i < n; i++) {
      r.render(scene, camera);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    }
    return (performance.now() - t0) / n;
  };
  window.__mmBench = (n) => {
    const r = t3.renderer, [s, c] = t3.last, gl = r.getContext(), px = new Uint8Array(4);
    const times = [];
    for (let i = 0; i < n + 2; i++) {
      const t0 = performance.now();
      r.render(s, c);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
      times.push(performance.now() - t0);
    }
    times.splice(0, 2);
    times.sort((a, b) => a - b);
    const info = r.info.render;
    return {ms: times[Math.floor(times.length / 2)], calls: info.calls,
            triangles: info.triangles, patched: t3.patched,
            attrs: window.__mmAttrs || null, errors: window.__mmErrors.slice(0, 3)};
  };
})()
"""
"""The probe added to the page before its own scripts (see the module docstring)."""

VARIANTS = {
    "base": "",
    "dpr1": "fixedDpr=1",
    "dpr1,aa0": "fixedDpr=1&aa=0",
    "dpr1,simple": "fixedDpr=1&mat=simple",
    "dpr1,grid0": "fixedDpr=1&grid=0",
    "dpr1,pdb0": "fixedDpr=1&pdb=0",
    "dpr1,robot0": "fixedDpr=1&robot=0",
    "dpr1,terrain0": "fixedDpr=1&terrain=0",
    "dpr1,ghost": "fixedDpr=1&ghost=1",
    "dpr1,gridfinite": "fixedDpr=1&grid=finite",
    "dpr1,gridcheap": "fixedDpr=1&grid=cheap",
    "dpr1,gridcheapfinite": "fixedDpr=1&grid=cheapfinite",
    "dpr0.75": "fixedDpr=0.75",
    "dpr0.5": "fixedDpr=0.5",
    "dpr1,aa0,simple": "fixedDpr=1&aa=0&mat=simple",
    "dpr1,aa0,simple,grid0": "fixedDpr=1&aa=0&mat=simple&grid=0",
}
"""Variant name -> the URL's query (see the module docstring)."""


INPAGE = {
    "viser's picture (MSAA, PBR, infinite grid)": {"scaled": True},
    "antialias off": {"aa": False},
    "diffuse material": {"mat": "simple"},
    "grid over its 10 m plane": {"grid": "finite"},
    "grid hidden": {"grid": "hidden"},
    "robot hidden (35,700 triangles, 30 draw calls)": {"robot": False},
    "terrain hidden": {"terrain": False},
    "software mode (antialias off, diffuse, 10 m grid)": {
        "aa": False,
        "mat": "simple",
        "grid": "finite",
        "scaled": True,
    },
    "software mode, grid hidden": {"aa": False, "mat": "simple", "grid": "hidden"},
    "nothing drawn (clear only)": {"robot": False, "terrain": False, "grid": "hidden"},
    "nothing drawn, antialias off": {
        "aa": False,
        "robot": False,
        "terrain": False,
        "grid": "hidden",
    },
}
"""Configurations of the in-page benchmark (``--inpage``): what each changes from viser's
picture; ``scaled`` ones are also timed at 0.75 and 0.5 of the canvas's size."""


def inpage(app, browser, rounds: int, reps: int, block: int = 4) -> None:
    """One page (``?renderer=full``) per round, its scene rendered by two extra renderers of the
    page's three.js (with and without MSAA), each configuration of :data:`INPAGE` in turn, a
    block of ``block`` renders each, interleaved ``reps`` times: the wall ms a frame and the CPU
    ms a frame of all Chromium's processes (``/proc``: what a quiet machine would take, where
    wall time on loaded cores is the cores' share); medians over all blocks."""
    from view import _cpu_seconds

    wall: dict[str, list[float]] = {}
    cpu: dict[str, list[float]] = {}
    loads = []
    for _ in range(rounds):
        app.pause()
        app.set_frame(100)
        browser.navigate(app.url + "?renderer=full")
        wait_drawn(browser, time.perf_counter(), 120)
        time.sleep(2.5)
        for k in (1, 0.75, 0.5):
            configs = {n: c for n, c in INPAGE.items() if k == 1 or c.get("scaled")}
            size = browser.evaluate(f"window.__mmSetup({json.dumps(configs)}, {k})")
            loads.append(os.getloadavg()[0])
            for _ in range(reps):
                for n in configs:
                    c0 = _cpu_seconds(browser.proc.pid)
                    ms = browser.evaluate(f"window.__mmRun({json.dumps(n)}, {block})")
                    c1 = _cpu_seconds(browser.proc.pid)
                    wall.setdefault(f"{n} @ {size}", []).append(ms)
                    cpu.setdefault(f"{n} @ {size}", []).append(1000 * (c1 - c0) / block)
        print(f"round done, load {os.getloadavg()[0]:.1f}", flush=True)
    base_key = next(iter(cpu))
    base_cpu, base_wall = statistics.median(cpu[base_key]), statistics.median(wall[base_key])
    print(
        f"\nin-page frame cost (render + 1-pixel readPixels), medians of {rounds} pages x "
        f"{reps} interleaved blocks of {block}; load {min(loads):.1f}-{max(loads):.1f}"
    )
    print("| configuration @ drawing buffer | CPU ms a frame (Chromium) | / viser's | wall ms |")
    print("|---|---|---|---|")
    for k in cpu:
        mc, mw = statistics.median(cpu[k]), statistics.median(wall[k])
        print(f"| {k} | {mc:.1f} | {mc / base_cpu:.2f} | {mw:.1f} ({mw / base_wall:.2f}) |")


def measure(app, browser, query: str, shot: Path | None = None) -> dict:
    """Load the page with ``query``, wait for the scene, then the in-page frame cost and the
    drawn rate while playing."""
    from view import playback_rate

    app.pause()
    app.set_frame(0)
    browser.navigate(app.url + ("?" + query if query else ""))
    t0 = time.perf_counter()
    while not app.clients() and time.perf_counter() - t0 < 60:
        time.sleep(0.05)
    hidden = "robot=0" in query or "terrain=0" in query  # never passes the pixel check
    wait_drawn(browser, time.perf_counter(), 12 if hidden else 120)
    time.sleep(2.5)  # the deferred elements (labels, tabs) and shader compiles
    app.set_frame(100)
    time.sleep(0.5)
    if shot is not None:
        browser.screenshot(shot)
    bench = browser.evaluate("JSON.stringify(window.__mmBench(15))")
    bench = json.loads(bench) if bench else {}
    rate, drawn = playback_rate(app, browser)
    frames = _frames(browser)[-30:]
    js_ms = statistics.median(f[2] for f in frames) if frames else float("nan")
    return {
        **bench,
        "rate": rate,
        "drawn": drawn,
        "js_ms": js_ms,
        "canvas": browser.evaluate(_CANVAS_SIZE),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="CB2")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument(
        "--variants", default=";".join(VARIANTS), help="';'-separated names, or raw queries"
    )
    ap.add_argument("--shots", type=Path, default=None, help="a folder for each variant's picture")
    ap.add_argument(
        "--inpage",
        type=int,
        default=0,
        metavar="REPS",
        help="the in-page benchmark instead (INPAGE configurations, REPS interleaved renders)",
    )
    args = ap.parse_args()
    if args.shots:
        args.shots.mkdir(parents=True, exist_ok=True)
    names = args.variants.split(";")
    unknown = [n for n in names if n not in VARIANTS and "=" not in n]
    if unknown:
        raise SystemExit(f"unknown variants {unknown}; valid: {'; '.join(VARIANTS)}")

    from meshmimic_envs.scenes import load_scene
    from meshmimic_envs.view.app import ViewApp
    from meshmimic_envs.view.browser import HeadlessBrowser
    from meshmimic_envs.view.playback import scene_playback

    print(f"load: {os.getloadavg()} on {os.cpu_count()} cores", flush=True)
    app = ViewApp(scene_playback(load_scene(args.scene)), port=0, playing=False)
    rows: dict[str, list[dict]] = {n: [] for n in names}
    try:
        with HeadlessBrowser("about:blank", width=900, height=600) as b:
            b.call("Page.enable")
            b.call("Page.addScriptToEvaluateOnNewDocument", source=DRAW_COUNTER)
            b.call("Page.addScriptToEvaluateOnNewDocument", source=PROBE)
            if args.inpage:
                return inpage(app, b, args.rounds, args.inpage)
            for r in range(args.rounds):
                for n in names:
                    shot = args.shots / f"{n.replace(',', '_')}.png" if args.shots else None
                    row = measure(app, b, VARIANTS.get(n, n), shot if r == 0 else None)
                    row["load"] = os.getloadavg()[0]
                    rows[n].append(row)
                    print(
                        f"round {r} {n:24s} render {row.get('ms', float('nan')):6.1f} ms, "
                        f"drawn {row['drawn']:5.1f}/s (server {row['rate']:4.1f}), js "
                        f"{row['js_ms']:4.1f} ms, {row['canvas']}, calls {row.get('calls')}, "
                        f"tris {row.get('triangles')}, patched {row.get('patched')}, "
                        f"load {row['load']:.1f}",
                        flush=True,
                    )
    finally:
        app.close()
    for n in names:
        for e in rows[n][-1].get("errors") or []:
            print(n, "console:", e[:1500])
    print(f"\n{args.scene}, medians of {args.rounds}; load now {os.getloadavg()}")
    print(
        "| variant | drawing buffer | render + readPixels (ms) | drawn frames/s | draw calls "
        "| triangles | load |"
    )
    print("|---|---|---|---|---|---|---|")
    for n in names:
        rs = rows[n]
        med = {
            k: statistics.median(r[k] for r in rs if r.get(k) is not None)
            for k in ("ms", "drawn", "load")
            if any(r.get(k) is not None for r in rs)
        }
        runs = ", ".join(f"{r['drawn']:.1f}" for r in rs)
        print(
            f"| {n} | {rs[-1]['canvas']} | {med.get('ms', float('nan')):.1f} | "
            f"{med['drawn']:.1f} ({runs}) | "
            f"{rs[-1].get('calls')} | {rs[-1].get('triangles')} | {med['load']:.1f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
