"""``meshmimic view --record out.mp4``: the timeline rendered frame by frame into a video.

Two renderers draw the same :class:`~meshmimic_envs.view.playback.Playback`:

- ``mujoco`` (the default): MuJoCo's own offscreen renderer (:mod:`.offscreen`), no browser and no
  server; on these CPUs (EGL on Mesa's llvmpipe) 2.3x faster a frame than the browser path;
- ``browser``: the viewer's WebGL client (three.js) in a headless Chromium, which returns each
  frame over the viewer's websocket (viser's ``ClientHandle.get_render``): the browser view's
  exact picture, with its text labels, at seconds a frame without a GPU.

docs/benchmarks.md ("Viewer") has both, measured side by side by ``benchmarks/view.py``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Literal

import numpy as np
from tqdm import tqdm

from meshmimic_envs.atomic import atomic_path
from meshmimic_envs.errors import InvalidConfig
from meshmimic_envs.view.offscreen import OffscreenView
from meshmimic_envs.view.playback import Playback

RENDERERS = ("mujoco", "browser")


def render_frames(
    app,
    frames,
    *,
    width: int = 640,
    height: int = 480,
    timeout: float = 60.0,
    progress: bool = True,
):
    """Yield ``(H, W, 3)`` uint8 renders of ``frames`` (timeline indices) from a headless
    Chromium client of ``app`` (a :class:`~meshmimic_envs.view.app.ViewApp`)."""
    from meshmimic_envs.view.browser import BrowserUnavailable, HeadlessBrowser

    app.pause()
    with HeadlessBrowser(app.url, width=width, height=height, timeout=timeout):
        if not app.wait_for_client(timeout):
            raise BrowserUnavailable(f"chromium did not connect to {app.url} in {timeout:.0f} s")
        client = next(iter(app.server.get_clients().values()))
        client.get_render(height, width, timeout=timeout)  # the first render waits for the scene
        for i in tqdm(list(frames), desc="record", unit="frame", disable=not progress):
            app.set_frame(int(i))
            app.server.flush()
            yield np.asarray(client.get_render(height, width, timeout=timeout))[..., :3]


def offscreen_frames(
    playback: Playback,
    frames,
    *,
    width: int = 640,
    height: int = 480,
    human_offset=(0.0, 0.0, 0.0),
    progress: bool = True,
):
    """Yield ``(H, W, 3)`` uint8 renders of ``frames`` by MuJoCo's offscreen renderer."""

    with OffscreenView(playback, width=width, height=height, human_offset=human_offset) as view:
        for i in tqdm(list(frames), desc="record", unit="frame", disable=not progress):
            yield view.render(int(i))


def record(
    source,
    path: str | os.PathLike,
    *,
    via: Literal["mujoco", "browser"] = "mujoco",
    width: int = 640,
    height: int = 480,
    stride: int = 1,
    human_offset=(0.0, 0.0, 0.0),
    progress: bool = True,
) -> dict:
    """Write the whole timeline (every ``stride``-th frame) as an H.264 mp4 at the clip's rate
    divided by ``stride``; ``source`` is a :class:`Playback` (``via="mujoco"``) or a
    :class:`~meshmimic_envs.view.app.ViewApp` (either). Returns ``{"frames", "seconds",
    "s_per_frame", "via"}``."""
    import imageio.v2 as imageio

    if via not in RENDERERS:
        raise InvalidConfig(f"--record-via {via!r} is not valid; valid choices: mujoco, browser")
    playback = source if isinstance(source, Playback) else source.playback
    if via == "browser" and isinstance(source, Playback):
        raise InvalidConfig("record(via='browser') needs a ViewApp (the browser renders its page)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fps = max(1, int(round(playback.fps / stride)))
    picks = range(0, playback.num_frames, stride)
    t0 = time.perf_counter()
    if via == "mujoco":
        images = offscreen_frames(
            playback,
            picks,
            width=width,
            height=height,
            human_offset=human_offset,
            progress=progress,
        )
    else:
        images = render_frames(source, picks, width=width, height=height, progress=progress)
    with atomic_path(path) as tmp:
        writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, macro_block_size=1)
        try:
            n = 0
            for image in images:
                writer.append_data(image)
                n += 1
        finally:
            writer.close()
    seconds = time.perf_counter() - t0
    return {
        "frames": n,
        "seconds": round(seconds, 2),
        "s_per_frame": round(seconds / max(n, 1), 4),
        "via": via,
    }
