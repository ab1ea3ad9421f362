"""The page the viewer serves: viser's client with a script of ours in front of it, which picks
a *software renderer* mode when the browser draws WebGL without a GPU.

A software rasteriser (Mesa's llvmpipe, Chromium's SwiftShader) pays for every pixel of every
fragment shader, so a frame of viser's default picture costs it tens of milliseconds where a GPU
takes one. The script (:data:`PAGE_SCRIPT`, run before viser's own code) decides once, at page
load: ``?renderer=software`` or ``?renderer=full`` in the URL, else the server's choice
(``meshmimic view --renderer``), else ``auto``: the WebGL renderer string of a 1x1 probe canvas
(``WEBGL_debug_renderer_info``) names a software rasteriser (the same test as viser's own
"Software WebGL rendering detected" notice: swiftshader, llvmpipe, softpipe, software). In
software mode:

- the 3D view's WebGL context is created without multisampling (``antialias: false``);
- the meshes' physically based material (three.js ``MeshStandardMaterial``: GGX specular of each
  light) is drawn with a diffuse-only fragment shader of the same colours, vertex and instance
  colours, opacity and lights (``onBeforeCompile``; a textured material keeps its own);
- the floor grid is drawn over its own 10 m x 10 m square (viser's ``infiniteGrid`` off), not
  to the horizon: the same lines where the robots are.

A GPU browser gets viser's picture unchanged. ``window.__meshmimicView`` tells what was chosen
(``mode``, ``chosenBy``, ``webglRenderer``, ``antialias``, the materials and grids changed): the
browser test reads it. docs/view.md and docs/benchmarks.md have the measured gains.

The page is viser's ``client/build/index.html`` with the script added after ``<head>``, written
once to ``<cache>/view/client-<key>/index.html`` (``<key>``: a hash of viser's page and the
script) and served by viser's own HTTP handler from that folder (:func:`client_root`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Literal

Renderer = Literal["auto", "software", "full"]
RENDERERS: tuple[str, ...] = ("auto", "software", "full")
DRAWN_LABEL = "meshmimic-drawn"
"""The label of the hidden number widget through which the page reports the frames it drew
after applying the server's messages (:class:`~.app.ViewApp` paces its pose updates by it)."""
"""``auto``: software mode when the browser's WebGL has no GPU; ``software``/``full``: always."""

PAGE_SCRIPT = r"""
(() => {
  const SOFTWARE = /swiftshader|llvmpipe|softpipe|software/i;  // viser's BrowserWarning test
  const server = (window.__MESHMIMIC_VIEW__ || {}).renderer || 'auto';
  const asked = new URLSearchParams(location.search).get('renderer');
  let mode = ['software', 'full', 'auto'].includes(asked) ? asked : server;
  const info = window.__meshmimicView = {
    mode, chosenBy: asked === mode ? 'url' : (server === 'auto' ? 'auto' : 'server'),
    webglRenderer: '', antialias: null, materials: 0, grids: 0, renders: 0, skipped: 0};
  try {
    const gl = document.createElement('canvas').getContext('webgl');
    const ext = gl && gl.getExtension('WEBGL_debug_renderer_info');
    info.webglRenderer = gl ? String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL
                                                         : gl.RENDERER)) : '';
    const lose = gl && gl.getExtension('WEBGL_lose_context');
    if (lose) lose.loseContext();
  } catch (e) { /* no WebGL: viser says so */ }
  if (mode === 'auto') mode = SOFTWARE.test(info.webglRenderer) ? 'software' : 'full';
  info.mode = mode;
  const software = mode === 'software';
  const getContext = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, attrs) {
    if (/^webgl/.test(type) && attrs && typeof attrs === 'object') {  // three.js's context
      const ctx = getContext.call(this, type, software ? {...attrs, antialias: false} : attrs);
      if (ctx && ctx.getContextAttributes) info.antialias = ctx.getContextAttributes().antialias;
      return ctx;
    }
    return getContext.call(this, type, attrs);
  };
  // drawn frames: after each frame that applied a batch of the server's scene updates, the count
  // of such frames goes back as the value of the hidden number widget DRAWN_LABEL, through
  // viser's own websocket worker; the server sends the next poses only once it has (app.py)
  const Worker0 = window.Worker;
  let socket = null, drawnUuid = null, pending = false;
  // the software mode draws a frame only when something may have changed (below)
  // (``?redraw=always``: every frame viser asks for, as viser draws; for the benchmark)
  const SETTLE_MS = 2000, HEARTBEAT_MS = 1000;
  const skipping = new URLSearchParams(location.search).get('redraw') !== 'always';
  let changed = true, settleUntil = 0;
  const UPDATE = /^(SceneNodeUpdate|SetPosition|SetOrientation|SetSceneNodeVisibility)Message$/;
  info.drawn = 0;
  if (Worker0) window.Worker = class extends Worker0 {
    constructor(...args) {
      super(...args);
      this.addEventListener('message', (e) => {
        const d = e.data;
        if (!d || d.type !== 'message_batch') return;
        socket = this;
        for (const m of d.messages) {
          if (UPDATE.test(m.type)) {  // poses, positions, visibility
            pending = changed = true;  // drawn at the next frame
          } else if (/^Gui|Notification/.test(m.type)) {
            if (drawnUuid === null && m.type === 'GuiNumberMessage' && m.props
                && m.props.label === DRAWN_LABEL) drawnUuid = m.uuid;
          } else {
            changed = true;  // a new node: async tails (a mesh parsed, a texture uploaded)
            settleUntil = performance.now() + SETTLE_MS;
          }
        }
      });
    }
  };
  const report = () => {
    if (pending && socket && drawnUuid) {
      info.drawn++;
      socket.postMessage({type: 'send', message: {
        type: 'GuiUpdateMessage', uuid: drawnUuid, updates: {value: info.drawn}}});
    }
    pending = false;
    requestAnimationFrame(report);
  };
  requestAnimationFrame(report);
  if (!software) return;

  const DIFFUSE = `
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
      vec3 irradiance = ambientLightColor;
      #if NUM_DIR_LIGHTS > 0
      #pragma unroll_loop_start
      for (int i = 0; i < NUM_DIR_LIGHTS; i++) {
        irradiance += max(dot(n, directionalLights[i].direction), 0.0)
          * directionalLights[i].color;
      }
      #pragma unroll_loop_end
      #endif
      // 0.75 and the 0.12 fill: about the brightness of viser's metal-rough-1 glTF default,
      // kept below the filmic tone curve's shoulder (which would wash the colours out)
      vec3 light = 0.75 * RECIPROCAL_PI * irradiance + 0.12;
      gl_FragColor = vec4(diffuseColor.rgb * light, diffuseColor.a);
      #include <tonemapping_fragment>
      #include <colorspace_fragment>
    }`;
  const diffuseOnly = (shader) => { shader.fragmentShader = DIFFUSE; };
  const simplify = (scene) => scene.traverse((o) => {
    const m = o.material;
    if (!o.isMesh || !m || Array.isArray(m) || m.__meshmimic) return;
    if (m.isMeshStandardMaterial && !m.map && !m.envMap) {
      const before = m.onBeforeCompile;
      m.onBeforeCompile = function (shader, renderer) {
        before.call(this, shader, renderer);
        diffuseOnly(shader);
      };
      m.customProgramCacheKey = () => 'meshmimic-diffuse';
      m.needsUpdate = true;
      info.materials++;
    } else if (m.uniforms && m.uniforms.infiniteGrid && m.uniforms.fadeDistance) {
      m.uniforms.infiniteGrid.value = false;  // viser's grid: its own 10 m plane
      info.grids++;
    }
    m.__meshmimic = true;
  });
  const hook = window.__THREE_DEVTOOLS__ || (window.__THREE_DEVTOOLS__ = new EventTarget());
  hook.addEventListener('observe', (e) => {  // three.js hands every renderer to this hook
    const r = e.detail;
    if (!r || !r.isWebGLRenderer || r.__meshmimic) return;
    r.__meshmimic = true;
    const render = r.render;
    // viser draws on demand but keeps drawing for 250 ms after each request: with poses
    // arriving every 50-80 ms that is every frame, and on a software rasteriser each frame
    // costs ~50 ms of CPU. A frame of the default framebuffer is skipped when nothing it
    // shows can have changed since the last one drawn: no scene update arrived, the same
    // camera, size and object count, 2 s after a new node (its async tails), at least one
    // a second; the canvas keeps showing the last frame.
    let last = null, lastAt = 0, count = -1, lastSize = -1;
    const cam = new Float32Array(32);
    r.render = function (scene, camera) {
      if (!(scene && scene.isScene) || !camera || this.getRenderTarget() !== null) {
        return render.call(this, scene, camera);
      }
      const now = performance.now();
      const size = this.domElement.width * 100003 + this.domElement.height;
      let moved = size !== lastSize;
      const w = camera.matrixWorld.elements, p = camera.projectionMatrix.elements;
      for (let k = 0; k < 16; k++) {
        if (cam[k] !== Math.fround(w[k]) || cam[16 + k] !== Math.fround(p[k])) moved = true;
      }
      let n = 0;
      scene.traverse(() => { n++; });
      if (skipping && last === scene && !changed && !moved && n === count && now >= settleUntil
          && now - lastAt < HEARTBEAT_MS) {
        info.skipped++;
        return;
      }
      simplify(scene);
      for (let k = 0; k < 16; k++) { cam[k] = w[k]; cam[16 + k] = p[k]; }
      lastSize = size;
      last = scene; lastAt = now; count = n; changed = false;
      info.renders++;
      return render.call(this, scene, camera);
    };
  });
})();
"""
PAGE_SCRIPT = PAGE_SCRIPT.replace("DRAWN_LABEL", json.dumps(DRAWN_LABEL))
"""The page's script (see the module docstring); ``window.__MESHMIMIC_VIEW__`` before it holds
the server's choice."""


def _viser_page() -> Path:
    import viser

    return Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


def page_html(renderer: Renderer = "auto") -> str:
    """Viser's page with :data:`PAGE_SCRIPT` (and the server's ``renderer``) after ``<head>``."""
    if renderer not in RENDERERS:
        from meshmimic_envs.errors import InvalidConfig

        raise InvalidConfig(
            f"renderer={renderer!r} is not valid; valid choices: {', '.join(RENDERERS)}"
        )
    html = _viser_page().read_text(encoding="utf-8")
    config = json.dumps({"renderer": renderer})
    script = f"<script>window.__MESHMIMIC_VIEW__={config};{PAGE_SCRIPT}</script>"
    at = html.index("<head>") + len("<head>")
    return html[:at] + script + html[at:]


def client_root(renderer: Renderer = "auto") -> Path:
    """A folder holding the page (:func:`page_html`) as ``index.html``, written once into the
    cache; viser's HTTP handler serves from it."""
    from meshmimic_envs.assets import cache_dir
    from meshmimic_envs.atomic import write_text_atomic

    html = page_html(renderer)
    key = hashlib.sha256(html.encode()).hexdigest()[:16]
    root = cache_dir() / "view" / f"client-{key}"
    if not (root / "index.html").is_file():
        write_text_atomic(root / "index.html", html)
    return root
