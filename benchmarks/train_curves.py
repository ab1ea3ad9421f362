"""Learning curves of a chain of training stages, in play mode: every checkpoint of every stage
evaluated on each scene (deterministic, from frame 0 and from K seeded random start frames), plotted
against the samples of the whole chain, beside the training distribution's own curves (episode
length and per-episode tracking reward from SB3's logs). Issue 16.

    OMP_NUM_THREADS=1 python benchmarks/train_curves.py --stages runs/generic1 \\
        --scenes Walk1,JB1,CB2 --random-starts 10 --out docs/img/train16_generic.png \\
        --json runs/evals/curves_generic1.json [--offset 0] [--baseline runs/evals/replay.json]

A later stage that started from an earlier one (``--init``) continues its sample count: pass the
stages in order; each adds its own samples to the previous stage's last checkpoint. Checkpoints are
``checkpoints/model_<N>_steps.zip`` with their VecNormalize statistics (``meshmimic train``'s
``checkpoint_every``) plus the stage's final ``model.zip``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import tempfile
from pathlib import Path


def _point(stage: str, samples: int, scene: str, r: dict) -> dict:
    """One point of a scene's learning curve from a ``meshmimic eval`` report ``r``."""
    return {
        "stage": stage,
        "samples": samples,
        "scene": scene,
        "frame0_length": r["frame0"]["episode_length"],
        "frame0_success": r["frame0"]["success_rate"],
        "random_success": r["random_starts"]["success_rate"],
        "random_length": r["random_starts"]["episode_length"],
        "tracking_reward": r["tracking_reward"],
        "clip_sha256": r["clip_sha256"],
    }


def checkpoints(run: Path) -> list[tuple[int, Path, Path | None]]:
    """``(samples, model.zip, vecnormalize.pkl)`` of a run's checkpoints and its final model."""
    out = []
    for path in (run / "checkpoints").glob("model_*_steps.zip"):
        m = re.fullmatch(r"model_(\d+)_steps\.zip", path.name)
        if m:
            stats = run / "checkpoints" / f"model_vecnormalize_{m[1]}_steps.pkl"
            out.append((int(m[1]), path, stats if stats.is_file() else None))
    record = json.loads((run / "config.json").read_text())
    if (run / "model.zip").is_file() and record.get("num_timesteps"):
        n = int(record["num_timesteps"])
        if all(n != s for s, _, _ in out):
            stats = run / "vecnormalize.pkl"
            out.append((n, run / "model.zip", stats if stats.is_file() else None))
    return sorted(out)


def as_run(run: Path, model: Path, stats: Path | None, tmp: Path) -> Path:
    """A run dir (config.json, model.zip, vecnormalize.pkl) for one checkpoint, by links."""
    folder = Path(tempfile.mkdtemp(dir=tmp))
    shutil.copy(run / "config.json", folder / "config.json")
    os.symlink(model.resolve(), folder / "model.zip")
    if stats is not None:
        os.symlink(stats.resolve(), folder / "vecnormalize.pkl")
    return folder


def training_curves(run: Path, offset: int) -> dict[str, list[float]]:
    """The training distribution's curves of a stage from its ``progress.csv``."""
    from meshmimic_envs.train.curves import read_progress

    prog = read_progress(run / "progress.csv")
    steps = prog.get("time/total_timesteps")
    if steps is None:
        return {"samples": [], "ep_len": [], "ep_track": []}
    return {  # an --init stage counts from 0: ``offset`` is the samples of the stages before
        "samples": [float(s + offset) for s in steps],
        "ep_len": [float(x) for x in prog.get("rollout/ep_len_mean", [])],
        "ep_track": [float(x) for x in prog.get("tracking/episode_tracking_reward", [])],
    }


def main(argv=None) -> int:
    import numpy as np

    from meshmimic_envs.train.evaluate import evaluate

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stages", required=True, help="comma-separated run dirs, in training order")
    p.add_argument("--scenes", required=True, help="comma-separated scenes to evaluate on")
    p.add_argument("--random-starts", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--offset", type=int, default=0, help="samples before the first stage")
    p.add_argument("--every", type=int, default=1, help="evaluate every N-th checkpoint")
    p.add_argument("--baseline", default=None, help="train_scenes.py JSON drawn dashed")
    p.add_argument("--out", required=True, help="PNG")
    p.add_argument("--json", default=None, help="write the evaluated points here")
    p.add_argument("--title", default="")
    p.add_argument(
        "--start",
        default=None,
        help="train_scenes.py JSON of the first stage's starting policy (its points at --offset)",
    )
    p.add_argument(
        "--replot", action="store_true", help="plot the points of --json without evaluating"
    )
    args = p.parse_args(argv)
    scenes = [s for s in args.scenes.split(",") if s]
    points: list[dict] = []
    train_curves = []
    offset = args.offset
    if args.start:
        for scene, r in json.loads(Path(args.start).read_text())["scenes"].items():
            if scene in scenes:
                points.append(_point(args.start, args.offset, scene, r))
    if args.replot:
        saved = json.loads(Path(args.json).read_text())
        points, train_curves = points + saved["points"], saved["train"]
        args.json = None
    with tempfile.TemporaryDirectory() as tmp:
        for stage in [Path(s) for s in args.stages.split(",") if s and not args.replot]:
            cks = checkpoints(stage)
            train_curves.append(training_curves(stage, offset))
            chosen = cks[:: max(1, args.every)]
            if cks and cks[-1] not in chosen:
                if chosen and cks[-1][0] - chosen[-1][0] < 0.05 * cks[-1][0]:
                    chosen[-1] = cks[-1]  # an interrupted stage's last checkpoint, just after one
                else:
                    chosen.append(cks[-1])
            for samples, model, stats in chosen:
                run = as_run(stage, model, stats, Path(tmp))
                for scene in scenes:
                    one = json.loads((stage / "config.json").read_text())["train"]["scenes"]
                    r = evaluate(
                        run,
                        episodes=1,
                        scene=None if one == [scene] else scene,
                        random_starts=args.random_starts,
                        seed=args.seed,
                        out=run / scene,
                    )
                    point = _point(str(stage), samples + offset, scene, r)
                    points.append(point)
                    print(json.dumps(point), flush=True)
            if cks:
                offset += cks[-1][0]
    if args.json:
        from meshmimic_envs.atomic import write_json_atomic

        write_json_atomic(args.json, {"points": points, "train": train_curves})
    baseline = json.loads(Path(args.baseline).read_text())["scenes"] if args.baseline else {}

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(18, 3.8))
    for scene in scenes:
        pts = sorted((q for q in points if q["scene"] == scene), key=lambda q: q["samples"])
        x = np.array([q["samples"] for q in pts]) / 1e3
        (line,) = axes[0].plot(x, [q["random_length"] for q in pts], "o-", label=scene)
        axes[1].plot(x, [q["random_success"] for q in pts], "o-", color=line.get_color())
        axes[2].plot(x, [q["frame0_length"] for q in pts], "o-", color=line.get_color())
        b = baseline.get(scene)
        if b:
            axes[0].axhline(
                b["random_starts"]["episode_length"], ls="--", lw=0.8, color=line.get_color()
            )
            axes[2].axhline(b["frame0"]["episode_length"], ls="--", lw=0.8, color=line.get_color())
    for c in train_curves:
        if c["samples"]:
            axes[3].plot(np.array(c["samples"]) / 1e3, c["ep_len"], color="k", lw=1)
    labels = (
        f"mean steps from {args.random_starts} random starts",
        "success from random starts",
        "steps from frame 0",
        "training distribution: episode length",
    )
    for ax, label in zip(axes, labels, strict=True):
        ax.set_xlabel("samples (thousands)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in (axes[0], axes[2]):  # Walk1 survives ten times as long as the terrain scenes
        ax.set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.suptitle(args.title or "play mode, deterministic policy (dashed: the reference replay)")
    fig.tight_layout()
    from meshmimic_envs.atomic import atomic_path

    with atomic_path(args.out) as tmp_png:
        fig.savefig(tmp_png, dpi=90, format="png")
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
