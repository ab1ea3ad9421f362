"""Render a contact sheet of the built scenes: each scene's reference clip at a few frames, posed
kinematically on its terrain (``docs/img/scenes.png``).

    python scripts/render_scenes.py [--out docs/img/scenes.png] [--frames 4]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import meshmimic_envs  # noqa: F401
    from meshmimic_envs.envs.registration import env_id as scene_env_id
    from meshmimic_envs.scenes import list_scenes
    from meshmimic_envs.scenes.recipes import SCENES

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/scenes.png")
    ap.add_argument("--frames", type=int, default=4)
    args = ap.parse_args()
    scenes = [s for s in SCENES if s in list_scenes()]
    size = (3.2 * args.frames, 2.5 * len(scenes))
    fig, axes = plt.subplots(len(scenes), args.frames, figsize=size)
    for row, name in enumerate(scenes):
        env = gym.make(
            scene_env_id(name), render_mode="rgb_array", play=True, width=320, height=240
        )
        base = env.unwrapped
        env.reset(seed=0)
        picks = np.linspace(0, base.ref.num_frames - 1, args.frames).astype(int)
        for col, frame in enumerate(picks):
            base.set_reference_state(int(frame))
            ax = axes[row, col]
            ax.imshow(env.render())
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{name}  t = {frame / base.ref.fps:.1f} s", fontsize=8)
        env.close()
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(args.out)


if __name__ == "__main__":
    main()
