"""``meshmimic view``: a scene, its reference clip and policy rollouts in the browser.

Built on viser (the browser client, served from Python) and mjviser (a MuJoCo model drawn in
viser, batched over robots); install with ``pip install 'meshmimic-envs[view]'``. The data side
(:mod:`.playback`, :mod:`.rollout`) imports neither, so it can be used and tested on its own.
See docs/view.md.
"""
