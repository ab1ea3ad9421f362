"""``meshmimic view --record out.mp4``: the browser view rendered frame by frame into a video.

The frames are rendered by the viewer's own WebGL client (three.js) in a headless Chromium, which
returns each one over the viewer's websocket (viser's ``ClientHandle.get_render``). The old path,
``MuJoCo Renderer`` offscreen on these CPUs, takes about 1.4 s a 640x480 frame (docs/benchmarks.md
has both, measured side by side by ``benchmarks/view_record.py``).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from meshmimic_envs.view.app import ViewApp
from meshmimic_envs.view.browser import BrowserUnavailable, HeadlessBrowser


def render_frames(
    app: ViewApp,
    frames,
    *,
    width: int = 640,
    height: int = 480,
    timeout: float = 60.0,
    progress: bool = True,
):
    """Yield ``(H, W, 3)`` uint8 renders of ``frames`` (timeline indices) from a headless
    Chromium client of ``app``."""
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


def record(
    app: ViewApp,
    path: str | os.PathLike,
    *,
    width: int = 640,
    height: int = 480,
    stride: int = 1,
    progress: bool = True,
) -> dict:
    """Write the whole timeline (every ``stride``-th frame) as an H.264 mp4 at the clip's rate
    divided by ``stride``; returns ``{"frames", "seconds", "s_per_frame"}``."""
    import imageio.v2 as imageio

    from meshmimic_envs.atomic import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fps = max(1, int(round(app.playback.fps / stride)))
    picks = range(0, app.playback.num_frames, stride)
    t0 = time.perf_counter()
    with atomic_path(path) as tmp:
        writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, macro_block_size=1)
        try:
            n = 0
            for image in render_frames(app, picks, width=width, height=height, progress=progress):
                writer.append_data(image)
                n += 1
        finally:
            writer.close()
    seconds = time.perf_counter() - t0
    return {"frames": n, "seconds": round(seconds, 2), "s_per_frame": round(seconds / max(n, 1), 4)}
