"""``meshmimic view``: a scene, its reference clip and policy rollouts in the browser.

Built on viser (the browser client, served from Python) and mjviser (a MuJoCo model drawn in
viser, batched over robots); install with ``pip install 'meshmimic-envs[view]'``. The data side
(:mod:`.playback`, :mod:`.rollout`) imports neither, so it can be used and tested on its own.
See docs/view.md.
"""

from __future__ import annotations

import os
import sys
import time

TRACE_ENV = "MESHMIMIC_VIEW_TRACE"
"""Set (to anything) to print the viewer's start-up events (``benchmarks/view.py --timeline``)."""


def trace(event: str) -> None:
    """With :data:`TRACE_ENV` set, print ``meshmimic view trace: <event> <epoch seconds>`` to
    stderr: the moments of the time line to the first frame, on the clock the page's
    ``performance.timeOrigin`` uses."""
    if os.environ.get(TRACE_ENV):
        print(f"meshmimic view trace: {event} {time.time():.4f}", file=sys.stderr, flush=True)
